"""Wall time of a batched Re sweep against the same members run one after another.

The paper's vessel at the quick preset (dx = 2 um, the largest stable dt), members at Re
spread over [0.01, 0.03]. For B = 1, 3, 8: the batched program (one jitted fori_loop of the
vmapped step, the rebuild decided for the batch) against B sequential runs of the plain
compiled step, both advancing ``--steps`` steps from the same primed states, compile
excluded (both are warmed up first), best of ``--repeat``. Memory per member: XLA's buffer
assignment of the compiled batched chunk (arguments + temporaries), and the carry itself.

    PYTHONPATH=. python experiments/sweep_bench.py --steps 200 --out results/sweep_bench.json
    PYTHONPATH=. python experiments/sweep_bench.py --axis seed --sizes 1 8 \
        --out results/sweep_bench_seeds.json       # an ensemble of 8 seeds against 8 runs
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import jax
import numpy as np

import sphjax  # noqa: F401  (float64)
from sphjax.running.sweep import batched, member, re_sweep, stack


def nbytes(tree) -> int:
    return int(sum(np.asarray(a).nbytes for a in jax.tree.leaves(tree)))


def timed(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def bench(bat, b: int, steps: int, repeat: int, axis: str = "re") -> dict:
    """B members on the scene built for Re = 0.03 (shared dt, c0): at Re in [0.01, 0.03]
    (``axis`` "re"), or at Re 0.03 with seeds 0..B-1 (``axis`` "seed": an ensemble)."""
    seeds = list(range(b)) if axis == "seed" else None
    re = [0.03] * b if seeds or b == 1 else list(np.linspace(0.01, 0.03, b))
    sim, scene = bat.sim, bat.sim.scene
    width, nu = scene.geometry.width, scene.fluid.nu
    params_b = stack([scene.params._replace(inlet_velocity=r * nu / width) for r in re])
    carry_b = bat.init(params_b, seeds)
    advance_b = bat.loop()
    jax.block_until_ready(bat.advance(carry_b, params_b, 1))  # compile
    t_batch = timed(lambda: bat.advance(carry_b, params_b, steps), repeat)
    after = bat.advance(carry_b, params_b, steps)

    members = [member(carry_b, k) for k in range(b)]
    params = [member(params_b, k) for k in range(b)]
    jax.block_until_ready(sim.advance(members[0], params[0], 1))  # compile

    def sequential():
        return [sim.advance(c, p, steps) for c, p in zip(members, params, strict=True)]

    t_seq = timed(sequential, repeat)
    alone = sequential()
    mem = advance_b.lower(carry_b, params_b, steps).compile().memory_analysis()
    row = {
        "B": b,
        "axis": axis,
        "re": [float(r) for r in re],
        "seeds": seeds,
        "particles": sim.n_particles,
        "steps": steps,
        "batched_s": t_batch,
        "sequential_s": t_seq,
        "speedup": t_seq / t_batch,
        "ms_per_member_step_batched": 1e3 * t_batch / (b * steps),
        "ms_per_member_step_sequential": 1e3 * t_seq / (b * steps),
        "rebuilds_batched": int(np.asarray(after.pairs.rebuilds)[0]),
        "rebuilds_alone": [int(a.pairs.rebuilds) for a in alone],
        "carry_bytes_per_member": nbytes(carry_b) // b,
        "xla_argument_bytes": int(mem.argument_size_in_bytes),
        "xla_temp_bytes": int(mem.temp_size_in_bytes),
    }
    print(
        f"B={b}: batched {t_batch:.3f} s, sequential {t_seq:.3f} s, ratio {row['speedup']:.2f}; "
        f"rebuilds batched {row['rebuilds_batched']} vs alone {row['rebuilds_alone']}; "
        f"XLA args {mem.argument_size_in_bytes / 2**20:.2f} MiB, "
        f"temps {mem.temp_size_in_bytes / 2**20:.2f} MiB",
        flush=True,
    )
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 3, 8])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--axis", choices=["re", "seed"], default="re", help="what members differ in")
    ap.add_argument("--out", default="results/sweep_bench.json")
    args = ap.parse_args(argv)
    load = os.getloadavg()
    scene, _ = re_sweep([0.03], dx=2e-6, dt=None)
    bat = batched(scene, devices=jax.devices()[:1])  # one program per B, one compiled alone step
    rows = [bench(bat, b, args.steps, args.repeat, args.axis) for b in args.sizes]
    sizes = np.array([r["B"] for r in rows])
    args_b = np.array([r["xla_argument_bytes"] for r in rows])
    temp_b = np.array([r["xla_temp_bytes"] for r in rows])
    per_member = {
        "xla_argument_bytes": float(np.polyfit(sizes, args_b, 1)[0]) if len(rows) > 1 else None,
        "xla_temp_bytes": float(np.polyfit(sizes, temp_b, 1)[0]) if len(rows) > 1 else None,
        "carry_bytes": rows[-1]["carry_bytes_per_member"],
    }
    result = {
        "device": f"CPU ({platform.processor() or platform.machine()}), "
        f"{os.cpu_count()} cores, {jax.devices()[0].platform}",
        "gpu": "no GPU on the machine that ran it: no GPU numbers",
        "load_average_at_start": load,
        "load_average_at_end": os.getloadavg(),
        "jax": jax.__version__,
        "rows": rows,
        "memory_per_member_slope": per_member,
    }
    print(json.dumps(per_member))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
