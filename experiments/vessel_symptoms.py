"""Two numerical symptoms near the thrombus, and the sound speed, measured in the vessel.

    PYTHONPATH=. python experiments/vessel_symptoms.py gap --dx 2e-6 --t-end 0.02 [--plasma]
    PYTHONPATH=. python experiments/vessel_symptoms.py density --re 0.03 --t-end 0.08
    PYTHONPATH=. python experiments/vessel_symptoms.py void --re 0.03 --t-end 0.1
    PYTHONPATH=. python experiments/vessel_symptoms.py report

- ``gap``: the distance of every fluid particle (plasma and platelets) to the nearer wall
  surface y = y_lo or y_hi, in dx, sampled every ``--every`` s: its minimum and 1st
  percentile per sample, plasma and platelets apart, and the fraction of samples whose
  minimum is below 0.3 dx (on the lattice every row sits 0.5 dx or more from a surface);
- ``density``: max |rho / rho0 - 1| over the fluid particles against time, and the scene's
  c0 and dt;
- ``void``: the largest disk free of particles (any kind) whose centre lies in the fluid
  within 15 um of the injured segment, sampled like ``gap``, with where it sits.

Each run writes its block into results/vessel_symptoms.json (key: mode and settings); the
block records the commit of the code it ran (``git describe``). ``report`` prints them.
The stored blocks (``--tag before``: the code before the wall repulsion and the springs'
sound speed, commit 0def429; ``--tag after``: both) came from

    python experiments/vessel_symptoms.py density --re R --t-end 0.08 --tag T   # R = 0.01, 0.02, 0.03
    python experiments/vessel_symptoms.py gap --re 0.01 --dx 2e-6 --t-end 0.08 --plasma --tag before
    python experiments/vessel_symptoms.py gap --re 0.01 --dx 1e-6 --t-end 0.02 --tag before
    python experiments/vessel_symptoms.py gap --re 0.01 --dx 1e-6 --t-end 0.1 --every 0.001 --tag after
    python experiments/vessel_symptoms.py void --re 0.03 --t-end 0.1 --every 0.002 --tag T
    python experiments/vessel_symptoms.py density --re 0.03 --t-end 0.08 --c0 0.9486832980505139 --tag springs_c0_only   # on 0def429

(dx = 1 um runs at the paper's dt = 5e-7 s, the others at dt from the limits).
"""

from __future__ import annotations

import argparse
import dataclasses
import fcntl
import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from common import RESULTS, keep

from sphjax import scenes
from sphjax.analysis import diagnostics
from sphjax.running.simulation import build
from sphjax.state import FLUID

OUT = RESULTS / "vessel_symptoms.json"


def revision() -> str:
    """The commit the measured code came from (with -dirty if it was edited)."""
    root = Path(__file__).resolve().parents[1]
    cmd = ["git", "describe", "--always", "--dirty"]
    return subprocess.run(cmd, cwd=root, capture_output=True, text=True).stdout.strip()


def wall_distance(sim, state) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(distance of each fluid particle to the nearer wall surface in dx, platelet flags,
    x from the inlet in um)."""
    fl, d = diagnostics.wall_gap(sim.scene, state)
    x = np.asarray(state.x)[fl]
    return d, np.asarray(state.platelet)[fl], (x[:, 0] - sim.layout.x_in) * 1e6


def density_error(sim, state) -> dict:
    """max |rho / rho0 - 1| over the fluid particles, and where it is (um from the inlet
    and the lower wall surface; platelet or not)."""
    fl, err = diagnostics.density_error(sim.scene, state)
    k = int(np.argmax(np.abs(err)))
    x, lay = np.asarray(state.x)[fl[k]], sim.layout
    return {
        "rho_err": float(abs(err[k])),
        "rho_err_signed": float(err[k]),
        "rho_err_at_um": [float((x[0] - lay.x_in) * 1e6), float((x[1] - lay.y_lo) * 1e6)],
        "rho_err_platelet": bool(np.asarray(state.platelet)[fl[k]]),
    }


def largest_void(sim, state, margin: float = 15e-6, grid: float = 0.1) -> dict:
    """The largest empty disk (radius in dx) centred in the fluid near the injury.

    Centres on a grid of ``grid`` dx over the injured span +- ``margin``, between the wall
    surfaces; the radius is the distance to the nearest particle of any kind (walls
    included), so a lattice gives 0.71 dx at a cell corner. With it: how many of the six
    particles around the disk are platelets, their mean pressure (equation of state) and
    the lowest pressure of any fluid particle.
    """
    from scipy.spatial import cKDTree

    lay, scene = sim.layout, sim.scene
    dx = scene.numerics.dx
    start, length = scene.geometry.injury
    x0, x1 = lay.x_in + start - margin, lay.x_in + start + length + margin
    gx = np.arange(x0, x1, grid * dx)
    gy = np.arange(lay.y_lo, lay.y_hi, grid * dx)
    cx, cy = np.meshgrid(gx, gy, indexing="ij")
    centres = np.stack([cx.ravel(), cy.ravel()], -1)
    x = np.asarray(state.x)
    tree = cKDTree(x)
    dist, _ = tree.query(centres)
    k = int(np.argmax(dist))
    rim = tree.query(centres[k], 6)[1]  # the six particles around the disk
    fl = scene.fluid
    p = fl.rho0 * scene.c0**2 / fl.gamma * ((np.asarray(state.rho) / fl.rho0) ** fl.gamma - 1)
    return {
        "radius_dx": float(dist[k] / dx),
        "x_um": float((centres[k, 0] - lay.x_in) * 1e6),
        "y_um": float((centres[k, 1] - lay.y_lo) * 1e6),
        "rim_platelets": int(np.asarray(state.platelet)[rim].sum()),
        "rim_pressure_pa": float(p[rim].mean()),
        "min_fluid_pressure_pa": float(p[np.asarray(state.kind) == FLUID].min()),
    }


def run(scene, t_end: float, every: float, probe):
    """Step ``scene`` to ``t_end``; ``probe(sim, state)`` at t = 0 and every ``every`` s."""
    sim = build(scene)
    params = sim.params()
    carry = sim.init(params)
    dt = scene.dt
    n_every = max(round(every / dt), 1)
    n_total = round(t_end / dt)
    rows = [probe(sim, carry.state)]
    start = time.perf_counter()
    while int(carry.state.step) < n_total:
        carry = sim.advance(carry, params, min(n_every, n_total - int(carry.state.step)))
        carry = sim.refresh(carry)
        rows.append(probe(sim, carry.state))
    wall = time.perf_counter() - start
    info = {"c0": scene.c0, "dt": dt, "steps": int(carry.state.step), "wall_s": wall}
    return rows, info


def gap_probe(sim, state) -> dict:
    d, plt, x_um = wall_distance(sim, state)
    row = {"t": float(state.t), **density_error(sim, state)}
    for name, sel in (("plasma", ~plt), ("platelet", plt)):
        if sel.any():
            k = np.flatnonzero(sel)[np.argmin(d[sel])]
            row[f"{name}_min"] = float(d[k])
            row[f"{name}_min_x_um"] = float(x_um[k])
            row[f"{name}_p1"] = float(np.percentile(d[sel], 1))
    return row


def void_probe(sim, state) -> dict:
    return {"t": float(state.t), **largest_void(sim, state)}


def summarise_gap(rows: list[dict]) -> dict:
    out = {}
    for name in ("plasma", "platelet"):
        mins = [r[f"{name}_min"] for r in rows[1:] if f"{name}_min" in r]
        if not mins:
            continue
        p1 = [r[f"{name}_p1"] for r in rows[1:]]
        out[name] = {
            "min_dx": min(mins),
            "median_of_sample_min_dx": float(np.median(mins)),
            "min_p1_dx": min(p1),
            "samples_below_0.3dx": float(np.mean(np.asarray(mins) < 0.3)),
        }
    out["max_rho_err"] = max(r["rho_err"] for r in rows)
    return out


SERIES_ROWS = 40  # rows of a block's series kept in the results file (evenly spaced, last kept)


def thinned(series: list) -> list:
    step = max(1, -(-len(series) // SERIES_ROWS))
    return series[::step] + ([series[-1]] if (len(series) - 1) % step else [])


def save(key: str, block: dict, rev: str) -> None:
    """Add one block to the results file (locked: several runs may finish together)."""
    with open(Path(tempfile.gettempdir()) / "vessel_symptoms.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if "series" in block:
            block = {**block, "series": thinned(block["series"])}
        keep(OUT, {key: {"revision": rev, **block}})


def report() -> None:
    """One line per stored block: c0, dt, steps and the summary."""
    for key, block in json.loads(OUT.read_text()).items():
        head = f"{key} [{block['revision']}] c0 = {block['c0']:.4g} m/s, dt = {block['dt']:.4g} s"
        print(f"{head}, {block['steps']} steps, {block['wall_s']:.0f} s")
        print("   ", json.dumps(block["summary"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=("gap", "density", "void", "report"))
    ap.add_argument("--re", type=float, default=0.01)
    ap.add_argument("--dx", type=float, default=2e-6)
    ap.add_argument("--t-end", type=float, default=0.02)
    ap.add_argument("--every", type=float, default=5e-4)
    ap.add_argument("--plasma", action="store_true", help="no platelets")
    ap.add_argument("--dt-limits", action="store_true", help="dt from the limits (dt=None)")
    ap.add_argument("--c0", type=float, default=None, help="sound speed (default: the scene's)")
    ap.add_argument("--tag", default="", help="suffix of the result key (e.g. before)")
    a = ap.parse_args(argv)
    if a.mode == "report":
        report()
        return
    kw = dict(re=a.re, dx=a.dx)
    if a.plasma:
        kw["platelet_density"] = None
    if a.dt_limits or a.mode == "density" or a.dx != 1e-6:
        kw["dt"] = None
    rev = revision()  # of the code imported now, not of the tree when the run ends
    scene = scenes.vessel(**kw)
    if a.c0 is not None:
        scene = scene.replace(fluid=dataclasses.replace(scene.fluid, c0=a.c0))
        kw["c0"] = a.c0
    probe = void_probe if a.mode == "void" else gap_probe
    rows, info = run(scene, a.t_end, a.every, probe)
    key = f"{a.mode}_re{a.re:g}_dx{a.dx * 1e6:g}um{'_plasma' if a.plasma else ''}"
    key += f"_{a.tag}" if a.tag else ""
    block = {"settings": {**kw, "t_end": a.t_end, "every": a.every}, **info}
    if a.mode == "void":
        radii = [r["radius_dx"] for r in rows]
        block["summary"] = {"max_radius_dx": max(radii), "median_radius_dx": np.median(radii)}
    else:
        block["summary"] = summarise_gap(rows)
    block["series"] = rows
    save(key, block, rev)
    print(key, json.dumps({k: v for k, v in block.items() if k != "series"}, indent=1))


if __name__ == "__main__":
    main()
