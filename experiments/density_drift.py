"""What let fluid particles through the vessel's walls, and what keeps them out.

    PYTHONPATH=. python experiments/density_drift.py [--cases plug plasma corrected default]

The vessel at Re 0.03, dx = 2 um, dt from the limits, in four variants:

- ``plug``: plasma only, the paper's uniform inlet, continuity without the correction;
- ``plasma``: plasma only, the developed inlet profile (the default);
- ``corrected``: with platelets, the Bonet-Kulasegaram correction in the continuity
  equation as well (the default up to this experiment);
- ``default``: with platelets, the defaults (developed inlet, plain continuity).

Measured every ``--interval`` s over the fluid particles:

- packing: the summation density sum_b m_b W_ab (walls and buffers included) over the
  continuity density rho, lowest and highest. It is 0.991-1.001 on the starting lattice;
  far from 1 the particles are packed closer (or looser) than their rho, and so their
  pressure, says;
- the particles in each 2 um lattice row across the channel, fewest and most (65 each on
  the lattice): in laminar flow along the walls the rows keep their counts;
- the closest approach of a plasma particle to a wall surface, in dx (0.5 on the lattice;
  below 0 it is inside the wall), and of any fluid particle, platelets included (adhered
  platelets sit ~0.22 dx above the injured wall, held by their springs).

Writes results/density_drift.json and results/density_drift.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np
from common import RESULTS, panels

from sphjax import scenes
from sphjax.analysis import diagnostics
from sphjax.physics import kernels
from sphjax.running.simulation import build
from sphjax.state import FLUID, RESERVE

CASES = {
    "plug": (dict(platelet_density=None, inlet_profile="uniform"), 0.03),
    "plasma": (dict(platelet_density=None), 0.03),
    "corrected": (dict(corrected_continuity=True), 0.03),
    "default": (dict(), 0.03),
}


def measure(scene, state) -> dict:
    dx, wl = scene.numerics.dx, scene.geometry.wall_layers
    kern = kernels.get(scene.numerics.kernel, scene.dim)
    x, rho, kind = np.asarray(state.x), np.asarray(state.rho), np.asarray(state.kind)
    fl = kind == FLUID
    plasma = ~np.asarray(state.platelet)[fl]
    r2 = ((x[fl][:, None, :] - x[kind != RESERVE][None, :, :]) ** 2).sum(-1)
    rho_sum = scene.particle_mass * np.asarray(kern.w(jnp.asarray(r2), scene.numerics.h)).sum(1)
    packing = rho_sum / rho[fl]
    width = scene.geometry.width
    y = x[fl, 1] - wl * dx
    gap = diagnostics.wall_gap(scene, state)[1]
    ny = round(width / dx)
    rows = np.bincount(np.clip((y // dx).astype(int), 0, ny - 1), minlength=ny)
    return {
        "t": float(state.t),
        "packing": [float(packing.min()), float(packing.max())],
        "rows": [int(rows.min()), int(rows.max())],
        "plasma_wall_gap": float(gap[plasma].min()),
        "wall_gap": float(gap.min()),
    }


def run(name: str, interval: float) -> dict:
    changes, t_end = CASES[name]
    scene = scenes.vessel(re=0.03, dx=2e-6, dt=None, reserve_columns=12, **changes)
    sim = build(scene)
    params = sim.params()
    carry = sim.init(params)
    series, wall = [measure(scene, carry.state)], 0.0
    for k in range(1, int(round(t_end / interval)) + 1):
        n = round(k * interval / scene.dt) - int(carry.state.step)
        start = time.perf_counter()
        carry = sim.advance(carry, params, n)
        carry.state.x.block_until_ready()
        wall += time.perf_counter() - start
        series.append(measure(scene, carry.state))
        print(json.dumps({"case": name, **series[-1]}), flush=True)
    return {"case": name, "changes": changes, "dt": scene.dt, "wall_s": wall, "series": series}


def figure(runs: list[dict], path: Path) -> None:
    with panels(path, 1, 3, figsize=(14, 3.8), dpi=120) as (_, axes):
        for r in runs:
            t = [s["t"] for s in r["series"]]
            (line,) = axes[0].plot(t, [s["packing"][1] for s in r["series"]], label=r["case"])
            axes[0].plot(t, [s["packing"][0] for s in r["series"]], color=line.get_color(), ls=":")
            axes[1].plot(t, [s["rows"][1] - s["rows"][0] for s in r["series"]], label=r["case"])
            axes[2].plot(t, [s["plasma_wall_gap"] for s in r["series"]], label=r["case"])
        axes[0].set(
            xlabel="t (s)", ylabel="summation / continuity density", title="packing, max and min"
        )
        axes[1].set(
            xlabel="t (s)", ylabel="most - fewest per row", title="particles per lattice row"
        )
        axes[2].axhline(0.0, color="k", lw=0.5)
        axes[2].set(xlabel="t (s)", ylabel="dx", title="closest plasma particle to a wall surface")
        for a in axes:
            a.legend(fontsize=8)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--interval", type=float, default=0.005)
    args = ap.parse_args()
    path = RESULTS / "density_drift.json"
    kept = json.loads(path.read_text())["runs"] if path.exists() else []
    runs = {r["case"]: r for r in kept if r.get("case") in CASES}  # the cases not re-run
    RESULTS.mkdir(exist_ok=True)
    for name in args.cases:
        runs[name] = run(name, args.interval)
        ordered = [runs[c] for c in CASES if c in runs]
        path.write_text(
            json.dumps({"scene": "vessel, Re 0.03, dx 2 um", "runs": ordered}, indent=1)
        )
    figure(ordered, RESULTS / "density_drift.png")


if __name__ == "__main__":
    main()
