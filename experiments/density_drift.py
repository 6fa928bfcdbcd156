"""Long-run drift of the vessel's particle arrangement, with the continuity equation
corrected (the default) and uncorrected (``Numerics.corrected_continuity``).

    PYTHONPATH=. python experiments/density_drift.py [--t-end 0.1]

Plasma only (no platelets), Re 0.03, dx = 2 um, dt from the limits. Over a long run the
continuity density of a weakly compressible flow need not stay tied to the particles'
arrangement: particles can crowd against a wall while their rho (hence their pressure)
stays put. Measured every ``--interval`` s, with the Bonet-Kulasegaram correction in the
continuity equation and without it (kept in the pressure and viscous terms):

- fluid particles in the vessel between 15 and 125 um from its start (550 on the lattice)
  and the particles left in the park;
- in each 2 um row across the channel (x 15-125 um): the summation density
  sum_b m_b W_ab (walls included) over the continuity density rho, averaged, and the
  particle count. The ratio is 0.9965 on the starting lattice (the kernel's lattice sum);
  it rises where particles crowd closer than their rho says, but also changes with the
  arrangement alone (a sheared, banded lattice has another kernel sum at the same number
  density), so read it together with the counts;
- the velocity profile there against plane Poiseuille with mean U (relative L2).

Writes results/density_drift.json and results/density_drift.png.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax.numpy as jnp
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from sphjax import kernels, scenes  # noqa: E402
from sphjax.simulation import build  # noqa: E402
from sphjax.state import FLUID, RESERVE  # noqa: E402

RESULTS = Path(__file__).resolve().parents[1] / "results"
X_LO, X_HI = 15e-6, 125e-6


def measure(scene, state) -> dict:
    """Counts, row-wise packing (summation over continuity density) and profile error."""
    dx, wl = scene.numerics.dx, scene.geometry.wall_layers
    kern = kernels.get(scene.numerics.kernel, scene.dim)
    x, v, rho = (np.asarray(a) for a in (state.x, state.v, state.rho))
    kind = np.asarray(state.kind)
    y_lo, width = wl * dx, scene.geometry.width
    mid = (kind == FLUID) & (x[:, 0] > X_LO + wl * dx) & (x[:, 0] < X_HI + wl * dx)
    massive = kind != RESERVE
    r2 = ((x[mid][:, None, :] - x[massive][None, :, :]) ** 2).sum(-1)
    rho_sum = scene.particle_mass * np.asarray(kern.w(jnp.asarray(r2), scene.numerics.h)).sum(1)
    ratio = rho_sum / rho[mid]
    y = x[mid, 1] - y_lo
    rows = np.clip((y // dx).astype(int), 0, int(round(width / dx)) - 1)
    n_rows = int(round(width / dx))
    u = float(scene.params.inlet_velocity)
    exact = 6 * u * y / width * (1 - y / width)
    return {
        "t": float(state.t),
        "fluid_mid": int(mid.sum()),
        "park": int((kind == RESERVE).sum()),
        "packing_by_row": [float(ratio[rows == k].mean()) for k in range(n_rows)],
        "count_by_row": [int((rows == k).sum()) for k in range(n_rows)],
        "profile_l2": float(np.linalg.norm(v[mid, 0] - exact) / np.linalg.norm(exact)),
    }


def run(corrected: bool, t_end: float, interval: float) -> dict:
    scene = scenes.vessel(
        re=0.03,
        dx=2e-6,
        dt=None,
        platelet_fraction=None,
        corrected_continuity=corrected,
        reserve_columns=20,
    )
    sim = build(scene)
    params = sim.params()
    carry = sim.init(params)
    rows, wall = [measure(scene, carry.state)], 0.0
    for k in range(1, int(round(t_end / interval)) + 1):
        n = round(k * interval / scene.dt) - int(carry.state.step)
        start = time.perf_counter()
        carry = sim.advance(carry, params, n)
        carry.state.x.block_until_ready()
        wall += time.perf_counter() - start
        rows.append(measure(scene, carry.state))
        print(json.dumps({"corrected_continuity": corrected, **rows[-1]}), flush=True)
    return {"corrected_continuity": corrected, "dt": scene.dt, "wall_s": wall, "series": rows}


def figure(out: dict, path: Path) -> None:
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for r in out["runs"]:
        t = [s["t"] for s in r["series"]]
        label = "continuity " + ("corrected" if r["corrected_continuity"] else "uncorrected")
        a.plot(t, [s["fluid_mid"] for s in r["series"]], label=label)
        last = r["series"][-1]["packing_by_row"]
        b.plot(np.arange(len(last)) * 2 + 1, last, "o-", label=f"{label}, t = {t[-1]:.2f} s")
    a.set(xlabel="t (s)", ylabel="fluid particles, x 15-125 um", title="vessel particle count")
    b.axhline(1.0, color="k", lw=0.5)
    b.set(xlabel="y above the lower wall (um)", ylabel="summation / continuity density")
    b.set_title("packing across the channel")
    a.legend(), b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-end", type=float, default=0.1)
    ap.add_argument("--interval", type=float, default=0.01)
    args = ap.parse_args()
    out = {"scene": "vessel, plasma only, Re 0.03, dx 2 um", "runs": []}
    for corrected in (True, False):
        out["runs"].append(run(corrected, args.t_end, args.interval))
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "density_drift.json").write_text(json.dumps(out, indent=1))
    figure(out, RESULTS / "density_drift.png")


if __name__ == "__main__":
    main()
