"""Truncated gradients against the horizon: what a window buys and what it costs.

    PYTHONPATH=. python experiments/grad_window.py [--windows 1000:100,300 ...]

``experiments/grad_ensemble.py`` measured, on the twin vessel at the paper's K, the
ensemble's gradient G = theta dE[h(T)]/dtheta of the robust height at the horizon T (by
central differences of the mean over 16 seeds) and each seed's pathwise gradient g_s.
Here each seed's gradient is truncated to the last w steps before T (``gradients.rollout``
with ``window``: the state at T - w counts as given), on the same scene, seeds and pair
lists, for each horizon and window of ``--windows`` (T:w,w,...). Per parameter and
(T, w), against that file's G at the smaller step and its interval:

- the mean of the truncated g_s and its standard deviation over seeds;
- its bias, mean g - G, and the standard error of the mean, sd / sqrt(seeds): the two
  parts of the mean's error (the trade-off a window makes);
- whether the mean lies inside G's 95 % interval, and the seeds with G's sign;

beside the same numbers for the whole run (w = T, from ``results/grad_ensemble.json``).
The heights are the same runs' (checked against that file). Writes
results/grad_window.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from common import ROOT
from twin import NAMES, PAPER, RE, SCENE, height_fn, pathwise

from sphjax import build, scenes
from sphjax.analysis import ensemble, fit
from sphjax.numerics import gradients


def windowed(sim, row: dict, windows, seeds) -> list[dict]:
    """Each seed's gradient of h(T) truncated to each window, with the heights."""
    n, p = row["steps"], sim.params()
    inputs = gradients.seeded(sim, seeds, row["extra_slots"])
    out = []
    for w in windows:
        t0 = time.perf_counter()
        h, g, bad = pathwise(height_fn(sim, n, w), p, inputs)
        if bad:
            raise fit.PairOverflowError(
                f"T = {n}, w = {w}: {bad} runs overflowed or went non-finite"
            )
        wall = time.perf_counter() - t0
        out.append({"steps": n, "window": w, "height_um": h, "grad_um": g, "wall_s": wall})
        print(f"T = {n} w = {w}: {wall:.0f} s", flush=True)
    return out


def summarise(ref: dict, runs: list[dict], small: float) -> list[dict]:
    """Bias, spread and agreement with G of each window's mean gradient, the whole run's
    (w = T, ``ref``) first."""
    whole = {
        "steps": ref["steps"],
        "window": ref["steps"],
        "grad_um": ref["grad_um"],
        "height_um": ref["height_um"],
    }
    rows = []
    for run in [whole, *runs]:
        for name in NAMES:
            per_seed = np.array(ref["fd_um"][f"{name}@{small:g}"])
            G = float(per_seed.mean())
            e = ensemble.interval(per_seed.tolist())
            g = np.array([s[name] for s in run["grad_um"]])
            rows.append(
                {
                    "steps": run["steps"],
                    "window": run["window"],
                    "param": name,
                    "grad_mean": float(g.mean()),
                    "grad_std": float(g.std(ddof=1)),
                    "standard_error": float(g.std(ddof=1) / np.sqrt(len(g))),
                    "bias": float(g.mean() - G),
                    "ensemble": e,
                    "inside_interval": bool(e["lo"] <= g.mean() <= e["hi"]),
                    "seeds_with_ensemble_sign": int(np.sum(np.sign(g) == np.sign(G))),
                    "seeds": len(g),
                    "height_max_diff_um": float(
                        np.max(np.abs(np.subtract(run["height_um"], ref["height_um"])))
                    ),
                }
            )
    return rows


def table(rows: list[dict]) -> str:
    lines = [
        "| T | w | param | mean g | sd | bias (mean g - G) | se of mean | G (95 %) "
        "| inside | seeds with G's sign |",
        "|" + "---|" * 10,
    ]
    for r in rows:
        e = r["ensemble"]
        lines.append(
            f"| {r['steps']} | {r['window']} | {r['param']} | {r['grad_mean']:.3g} "
            f"| {r['grad_std']:.3g} | {r['bias']:+.3g} | {r['standard_error']:.2g} "
            f"| {e['mean']:.3g} ({e['lo']:.3g}, {e['hi']:.3g}) | {r['inside_interval']} "
            f"| {r['seeds_with_ensemble_sign']}/{r['seeds']} |"
        )
    return "\n".join(lines)


def parse(spec: str) -> tuple[int, list[int]]:
    horizon, windows = spec.split(":")
    return int(horizon), [int(w) for w in windows.split(",")]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--windows",
        type=parse,
        nargs="+",
        default=[parse("1000:100,300"), parse("3000:300,1000"), parse("10000:1000,3000")],
    )
    args = ap.parse_args()
    ref = json.loads((ROOT / "results" / "grad_ensemble.json").read_text())
    small = min(ref["fd_steps"])
    seeds = list(range(len(ref["rows"][0]["height_um"])))
    sim = build(scenes.vessel(re=RE, **{**SCENE, **PAPER}))
    t0, rows = time.perf_counter(), []
    for horizon, windows in args.windows:
        base = next(r for r in ref["rows"] if r["steps"] == horizon)
        rows += summarise(base, windowed(sim, base, windows, seeds), small)
        print(table([r for r in rows if r["steps"] == horizon]), flush=True)
    out = {
        "scene": ref["scene"],
        "params": PAPER,
        "observable": ref["observable"],
        "reference": "results/grad_ensemble.json: G at the relative step "
        f"{small:g}, the whole run's pathwise gradients",
        "seeds": len(seeds),
        "wall_s": time.perf_counter() - t0,
        "summary": rows,
    }
    (ROOT / "results" / "grad_window.json").write_text(json.dumps(out, indent=1) + "\n")
    print(table(rows))


if __name__ == "__main__":
    main()
