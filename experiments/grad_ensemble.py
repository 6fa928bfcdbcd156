"""Does one trajectory's gradient predict the ensemble's? Against the horizon, at the paper's K.

    python experiments/grad_ensemble.py [--horizons 1000 3000 10000] [--seeds 16]
        [--fd-steps 0.1 0.05]

What a fit needs is the gradient of the expected observable, d E[h(T)] / d theta, over the
placements and inflow draws of the platelets (the seeds); what reverse mode gives is the
gradient of one seed's run. Where a platelet joins or leaves the thrombus the reported
measure jumps, so each seed's h(T) is piecewise smooth in theta and its gradient misses the
jumps, which the ensemble mean averages into a slope.

Scene: the twin experiment's vessel (``experiments/twin.py``: 20 x 10 um,
dx = 2 um, 30 % platelets, Re = 0.05, dt = 5e-7 s) at the paper's K_ad = 9e9, K_ag = 4.5e9
1/s^2, d_ad = 3 um. Observable: the robust height h at the horizon T, the one a run
reports (``observables.measure``). For each horizon and each of ``--seeds`` seeds, on one
compiled program (``gradients.observed_fn`` on ``gradients.seeded`` inputs):

- the pathwise gradient g_s = theta dh_s/dtheta of each seed (reverse mode), in um;
- the ensemble gradient G = theta dE[h]/dtheta by central differences of the seed mean with
  common seeds, (mean h(theta (1 + e)) - mean h(theta (1 - e))) / 2e, at the relative steps
  ``--fd-steps`` (whether the two agree says whether G is resolved), with the bootstrap
  interval of G at the smaller step over seeds;
- per parameter: mean and spread of g_s, |mean g - G| / |G|, the sign agreement, and the
  share of seeds whose g_s has G's sign.

Writes results/grad_ensemble.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np
from common import ROOT, scaled
from twin import NAMES, PAPER, RE, SCENE, height_fn, pathwise

from sphjax import build, scenes
from sphjax.analysis import ensemble, fit
from sphjax.numerics import gradients


def horizon(sim, n: int, seeds, fd_steps) -> dict:
    """Per-seed pathwise gradients and the ensemble's finite differences at ``n`` steps."""
    p = sim.params()
    extra = fit.capacity(sim, p, n) + 4  # room for the perturbed runs' extra pairs
    inputs = gradients.seeded(sim, seeds, extra)
    height = height_fn(sim, n)
    forward = jax.jit(height)
    t0 = time.perf_counter()
    h, g, bad = pathwise(height, p, inputs)
    t_grad = time.perf_counter() - t0
    t0 = time.perf_counter()
    fd = {}
    for e in fd_steps:
        for name in NAMES:
            diffs = []
            for args in inputs:
                (plus, f1), (minus, f2) = (
                    forward(scaled(p, name, 1 + s * e), *args) for s in (1.0, -1.0)
                )
                bad += int(f1) + int(f2)
                diffs.append((float(plus) - float(minus)) * 1e6 / (2 * e))
            fd[f"{name}@{e:g}"] = diffs
    t_fd = time.perf_counter() - t0
    if bad:
        raise fit.PairOverflowError(f"{bad} runs overflowed a pair list or went non-finite")
    return {
        "steps": n,
        "t_s": n * sim.scene.dt,
        "extra_slots": extra,
        "height_um": h,
        "grad_um": g,
        "fd_um": fd,
        "wall_s_gradients": t_grad,
        "wall_s_fd": t_fd,
    }


def summarise(row: dict, fd_steps) -> list[dict]:
    out = []
    small, large = min(fd_steps), max(fd_steps)
    for name in NAMES:
        g = np.array([s[name] for s in row["grad_um"]])
        per_seed = np.array(row["fd_um"][f"{name}@{small:g}"])
        big = float(np.mean(row["fd_um"][f"{name}@{large:g}"]))
        G = float(per_seed.mean())
        out.append(
            {
                "steps": row["steps"],
                "param": name,
                "seeds": len(g),
                "grad_mean": float(g.mean()),
                "grad_std": float(g.std(ddof=1)),
                "ensemble": ensemble.interval(per_seed.tolist()),
                f"ensemble_at_{large:g}": big,
                "fd_steps_disagree": abs(big - G) / max(abs(G), 1e-300),
                "rel_error_of_mean": abs(g.mean() - G) / max(abs(G), 1e-300),
                "sign_of_mean_as_ensemble": bool(np.sign(g.mean()) == np.sign(G)),
                "seeds_with_ensemble_sign": int(np.sum(np.sign(g) == np.sign(G))),
                "seeds_with_zero_gradient": int(np.sum(g == 0.0)),
            }
        )
    return out


def table(summary: list) -> str:
    lines = [
        "| steps | param | mean g (um) | g std | G (um), 95 % | G at larger step "
        "| |mean g - G| / |G| | seeds with G's sign | g = 0 |",
        "|" + "---|" * 9,
    ]
    for s in summary:
        e = s["ensemble"]
        big = next(v for k, v in s.items() if k.startswith("ensemble_at_"))
        lines.append(
            f"| {s['steps']} | {s['param']} | {s['grad_mean']:.3g} | {s['grad_std']:.3g} "
            f"| {e['mean']:.3g} ({e['lo']:.3g}, {e['hi']:.3g}) | {big:.3g} "
            f"| {s['rel_error_of_mean']:.2g} | {s['seeds_with_ensemble_sign']}/{s['seeds']} "
            f"| {s['seeds_with_zero_gradient']}/{s['seeds']} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizons", type=int, nargs="+", default=[1000, 3000, 10000])
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--fd-steps", type=float, nargs=2, default=[0.1, 0.05])
    args = ap.parse_args()
    sim = build(scenes.vessel(re=RE, **{**SCENE, **PAPER}))
    seeds = list(range(args.seeds))
    t0 = time.perf_counter()
    rows = []
    for n in args.horizons:
        rows.append(horizon(sim, n, seeds, args.fd_steps))
        print(table(summarise(rows[-1], args.fd_steps)), flush=True)
    summary = [s for r in rows for s in summarise(r, args.fd_steps)]
    out = {
        "scene": "vessel 20 x 10 um, dx 2 um, 30 % platelets, Re 0.05, dt 5e-7 s",
        "params": PAPER,
        "observable": "robust height at T (observables.measure), um",
        "fd_steps": args.fd_steps,
        "wall_s": time.perf_counter() - t0,
        "summary": summary,
        "rows": rows,
    }
    (ROOT / "results" / "grad_ensemble.json").write_text(json.dumps(out, indent=1) + "\n")
    print(table(summary))


if __name__ == "__main__":
    main()
