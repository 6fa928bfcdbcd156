"""An ensemble loss's members batched (``jax.vmap``) against run in turn (``jax.lax.map``).

    PYTHONPATH=. python experiments/ensemble_loss_bench.py [--steps 2000 --seeds 4]

Scene: the paper's vessel at dx = 2 um (1,344 particles), Re 0.02, the paper's rules and K,
smoothing 0.2 um. The robust height after ``--steps`` steps of each of ``--seeds`` seeds
(``gradients.observed_fn`` on ``gradients.seeded`` inputs), three ways, each compiled
first and timed on a second call: the members batched by ``jax.vmap``, the members in turn
within one program by ``jax.lax.map`` (what ``gradients.observed_run`` does with seeds),
and one program called per seed from Python. Prints and writes
results/ensemble_loss_bench.json: seconds, ms per member-step and the heights (equal to
round-off).
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
from common import ROOT

from sphjax import build, scenes
from sphjax.analysis import observables
from sphjax.numerics import gradients


def timed(fn, *args) -> tuple[float, list]:
    jax.block_until_ready(fn(*args))
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0, [float(v) for v in jnp.ravel(jnp.asarray(out))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seeds", type=int, default=4)
    args = ap.parse_args()
    scene = scenes.vessel(re=0.02, dx=2e-6, paper_rules=True, persist=0.0, smoothing=2e-7)
    sim, n = build(scene), args.steps
    p = sim.params()
    observed = gradients.observed_fn(sim, observables.measure(sim), [n * scene.dt])
    inputs = gradients.seeded(sim, range(args.seeds), 8)
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *inputs)
    one = jax.jit(lambda q, *i: observed(q, *i).values[-1])
    ways = {
        "vmap": jax.jit(lambda q: jax.vmap(observed, in_axes=(None, 0, 0, 0))(q, *stacked).values),
        "lax_map": jax.jit(lambda q: jax.lax.map(lambda i: observed(q, *i).values, stacked)),
        "in_turn_from_python": lambda q: jnp.stack([one(q, *i) for i in inputs]),
    }
    rows = {}
    for name, fn in ways.items():
        wall, heights = timed(fn, p)
        rows[name] = {
            "wall_s": wall,
            "ms_per_member_step": wall / (n * args.seeds) * 1e3,
            "heights_m": heights,
        }
        print(name, json.dumps(rows[name]), flush=True)
    out = {
        "scene": "the paper's vessel, dx 2 um, 1344 particles, Re 0.02, paper rules, "
        "smoothing 0.2 um",
        "steps": n,
        "seeds": args.seeds,
        "ways": rows,
        "vmap_over_lax_map": rows["vmap"]["wall_s"] / rows["lax_map"]["wall_s"],
    }
    (ROOT / "results" / "ensemble_loss_bench.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"vmap / lax.map: {out['vmap_over_lax_map']:.2f}")


if __name__ == "__main__":
    main()
