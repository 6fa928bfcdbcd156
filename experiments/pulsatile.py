"""Pulsatile channel flow against the plane Womersley solution.

    python experiments/pulsatile.py                # alpha 1, 3, 10 at 10, 20, 40 across
    python experiments/pulsatile.py --plot-only    # re-draw from the JSON

Each case is ``sphjax.analysis.validate.womersley``: the periodic channel of ``scenes.womersley``
(W = 1 mm, nu = 1e-6 m^2/s, F = 1e-4 m/s^2, amplitude a = 1) from rest, run until the
start-up transient is below 1e-4 of the oscillation's amplitude, then sampled at 16
phases of one period. Per case: the relative L2 error of u(y, t) over all samples
(``l2_rel``) and of its oscillating part alone (u less its mean over the phases,
``l2_rel_oscillation``), the observed order between successive resolutions, steps and
wall time. A resolution is skipped once one of its runs took longer than ``--budget`` s.

Writes results/pulsatile.json and results/pulsatile.png (u(y) at four phases, SPH points
against the analytic lines, and the oscillating part u - u_steady, for alpha 1 and 10 at
20 particles across).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from common import panels

from sphjax.analysis import analytic
from sphjax.analysis.validate import exact_profile, validate

SHOWN = (1.0, 10.0)  # the alphas of the figure, at 20 particles across
KEYS = (
    "alpha",
    "resolution",
    "l2_rel",
    "l2_rel_oscillation",
    "particles",
    "steps",
    "steps_per_period",
    "startup_periods",
    "period",
    "dt",
    "wall_s",
    "compile_s",
)


def run(alphas, resolutions, budget):
    """(rows, profiles of the figure's cases) over every alpha and resolution."""
    rows, shown = [], {}
    for res in resolutions:
        for alpha in alphas:
            result = validate("womersley", res, alpha=alpha)
            row = {k: result[k] for k in KEYS}
            rows.append(row)
            print(json.dumps(row), flush=True)
            if res == 20 and alpha in SHOWN:
                shown[str(alpha)] = {
                    k: result[k]
                    for k in ("case", "width", "scale", "nu", "amplitude", "period", "profiles")
                }
            if result["wall_s"] + result["compile_s"] > budget:
                print(f"resolution {res}: over the {budget:g} s budget, finer ones skipped")
                return rows, shown
    return rows, shown


def orders(rows) -> list[dict]:
    """Observed order log(e_coarse / e_fine) / log(res_fine / res_coarse) per alpha."""
    out = []
    for alpha in sorted({r["alpha"] for r in rows}):
        own = sorted((r for r in rows if r["alpha"] == alpha), key=lambda r: r["resolution"])
        for a, b in zip(own, own[1:], strict=False):
            ratio = math.log(b["resolution"] / a["resolution"])
            out.append(
                {
                    "alpha": alpha,
                    "resolutions": [a["resolution"], b["resolution"]],
                    "order": math.log(a["l2_rel"] / b["l2_rel"]) / ratio,
                    "order_oscillation": math.log(a["l2_rel_oscillation"] / b["l2_rel_oscillation"])
                    / ratio,
                }
            )
    return out


def plot(shown: dict, path: Path) -> None:
    """u(y) and its oscillating part at four phases: SPH points, analytic lines. The
    oscillating part is u less its mean over the 16 phases (for the analytic solution, the
    steady Poiseuille flow), as ``l2_rel_oscillation`` compares it."""
    with panels(path, 2, len(shown), figsize=(4.2 * len(shown), 7), squeeze=False, dpi=120) as (
        _,
        axes,
    ):
        for col, (alpha, result) in enumerate(shown.items()):
            exact = exact_profile(result)
            width, period = result["width"], result["period"]
            yy = np.linspace(0, width, 200)
            steady = analytic.womersley(yy, 0.0, width, result["scale"], result["nu"], 0.0, 0.0)
            profiles = result["profiles"]
            mean = np.mean([p["u"] for p in profiles], axis=0)
            t0 = profiles[0]["t"]
            for prof in profiles[::4]:
                y, u, t = np.asarray(prof["y"]), np.asarray(prof["u"]), prof["t"]
                label = f"t = t0 + {(t - t0) / period:.2f} T"
                for row, (line, dots) in enumerate(
                    ((exact(yy, t), u), (exact(yy, t) - steady, u - mean))
                ):
                    drawn = axes[row, col].plot(line * 1e6, yy * 1e3, lw=1)
                    axes[row, col].plot(
                        dots * 1e6, y * 1e3, ".", ms=2.5, color=drawn[0].get_color(), label=label
                    )
            axes[0, col].set_title(f"alpha = {float(alpha):g}, 20 across, t0 = {t0 / period:.0f} T")
            axes[1, col].set_title("u less its mean over the period")
            for ax in axes[:, col]:
                ax.set_xlabel("u (µm/s)")
                ax.set_ylabel("y (mm)")
            axes[0, col].legend(fontsize=7)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--alphas", default="1,3,10", help="Womersley numbers")
    ap.add_argument("--resolutions", default="10,20,40", help="particles across the channel")
    ap.add_argument("--budget", type=float, default=300.0, help="most s of one run")
    ap.add_argument("--plot-only", action="store_true")
    ap.add_argument("--out", default="results/pulsatile.json")
    a = ap.parse_args()
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not a.plot_only:
        alphas = [float(x) for x in a.alphas.split(",")]
        resolutions = [int(x) for x in a.resolutions.split(",")]
        rows, shown = run(alphas, resolutions, a.budget)
        data = {"rows": rows, "orders": orders(rows), "profiles": shown}
        out.write_text(json.dumps(data, indent=1))
    data = json.loads(out.read_text())
    print(json.dumps(data["orders"], indent=1))
    plot(data["profiles"], out.with_suffix(".png"))
    print(f"wrote {out} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
