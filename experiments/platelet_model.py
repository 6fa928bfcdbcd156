"""The thrombus model's checks, measured on the vessel: writes results/platelet_model.json.

Sections (each saved as it finishes, so they can be run one at a time, in any order):

- ``flux``: platelets entering through the inlet over ``--t-end`` (default 0.2 s) at
  Re 0.01, against the scene's density: the share of entering particles that are
  platelets, with its binomial 95 % interval, for the open supply at dx = 2 and 1 um and
  the paper's closed one at dx = 2 um;
- ``start``: platelets activated in the first 1 ms farther than d_ad from the injury, over
  10 seeds, for the quiet start and the paper's random one (dx = 1 um, Re 0.01);
- ``adhesion``: rest height and pull-off (the largest pull back to the wall, per unit mass)
  of one platelet above the injury at dx = 0.5, 1 and 2 um, surface and paper adhesion;
- ``vessel``: max |rho/rho0 - 1| of the fluid and the smallest fluid-to-wall-surface gap
  (in dx) over a run of each Re of the paper at dx = 2 um, to ``--t-end``;
- ``snapshots``: the same two (the density of plasma and platelets apart), and the largest
  particle-free disc in the lumen with where it lay (``void``), from the snapshots (every
  output, to ``--until``) of the runs under ``--root`` (one directory per Re, or per Re
  and seed, as ``reproduce_paper.py run`` and ``ensembles.py run`` write them).

    python experiments/platelet_model.py adhesion start flux
    python experiments/platelet_model.py flux --dx 1e-6 --t-end 0.05
    python experiments/platelet_model.py vessel --t-end 0.08
    python experiments/platelet_model.py snapshots --root runs/reproduce_paper/dx2_model
    python experiments/platelet_model.py snapshots --root runs/ensembles/dx2 --until 0.05
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from common import RESULTS, keep, stored

from sphjax import scenes
from sphjax.analysis import diagnostics, observables
from sphjax.physics.lumen import to_segment
from sphjax.running import config, io
from sphjax.running.simulation import build
from sphjax.state import FLUID, RESERVE

OUT = RESULTS / "platelet_model.json"
UM = 1e-6


def save(key: str, value) -> None:
    keep(OUT, {key: value})
    print(json.dumps({key: value}, indent=1))


def binomial_interval(k: int, n: int) -> tuple[float, float]:
    """Wilson's 95 % interval of a proportion k / n."""
    z, p = 1.959964, k / n
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / (1 + z**2 / n)
    return centre - half, centre + half


def inlet_flux(dx: float, t_end: float, paper: bool) -> dict:
    """Entries through the inlet between outputs 1 ms apart (a particle needs more than
    1.8 ms to cross a buffer at these speeds, so none enters twice within one output)."""
    scene = scenes.vessel(re=0.01, dx=dx, dt=None if dx != 1e-6 else 5e-7, paper_rules=paper)
    sim = build(scene)
    params = sim.params()
    carry = sim.init(params)
    every = max(round(1e-3 / scene.dt), 1)
    entered = platelets_in = 0
    start = time.perf_counter()
    while float(carry.state.t) < t_end - 0.5 * scene.dt:
        before = np.asarray(carry.state.kind)
        carry = sim.advance(carry, params, every)
        carry = sim.refresh(sim.drain(carry)[0])
        kind, plate = np.asarray(carry.state.kind), np.asarray(carry.state.platelet)
        new = (before != FLUID) & (kind == FLUID)
        entered += int(new.sum())
        platelets_in += int((new & plate).sum())
    target = scene.platelets.fraction(dx)
    lo, hi = binomial_interval(platelets_in, entered)
    return {
        "dx_um": dx / UM,
        "t_end": float(carry.state.t),
        "entered": entered,
        "platelets": platelets_in,
        "share": platelets_in / entered,
        "interval95": [lo, hi],
        "target": target,
        "target_inside": bool(lo <= target <= hi),
        "wall_s": round(time.perf_counter() - start, 1),
    }


def flux(t_end: float, dxs, supplies=("open", "closed")) -> None:
    """The inlet's platelet share for the open supply at each dx of ``dxs`` and the paper's
    closed one at dx = 2 um (if among them), as ``supplies`` says."""
    out = stored(OUT).get("inlet_flux", {})
    cases = [(dx, False) for dx in dxs] * ("open" in supplies)
    cases += [(2e-6, True)] * (2e-6 in dxs and "closed" in supplies)
    for dx, paper in cases:
        key = f"dx{dx / UM:g}_{'closed' if paper else 'open'}_{t_end:g}s"
        out[key] = inlet_flux(dx, t_end, paper)
        print(key, out[key])
        save("inlet_flux", out)


def start() -> None:
    out = {}
    for paper in (False, True):
        scene = scenes.vessel(re=0.01, paper_rules=paper)
        sim = build(scene)
        params, lay = sim.params(), sim.layout
        d_ad = float(params.d_ad)
        rows = []
        for seed in range(10):
            carry = sim.init(params, sim.initial_state(params, seed=seed))
            s = sim.advance(carry, params, round(1e-3 / scene.dt)).state
            act = np.asarray(s.activation) >= 0.5
            gap = np.asarray(to_segment(np.asarray(s.x), lay.injury, lay.y_lo))
            far = act & (np.sqrt(np.sum(gap**2, -1)) > d_ad * (1 + 1e-9))
            rows.append({"seed": seed, "activated": int(act.sum()), "beyond_d_ad": int(far.sum())})
        out["random" if paper else "quiet"] = rows
        print(out)
    save("activation_first_ms", out)


def rest_and_pull_off(dx: float, paper: bool) -> dict:
    sim = build(scenes.vessel(dx=dx, dt=None, paper_rules=paper))
    rest, pull = observables.adhesion(sim, np.linspace(0.5, 3.5, 601) * UM)
    return {"dx_um": dx / UM, "rest_height_um": rest / UM, "pull_off_m_s2": pull}


def adhesion() -> None:
    out = {}
    for paper in (False, True):
        out["particles" if paper else "surface"] = [
            rest_and_pull_off(dx, paper) for dx in (0.5e-6, 1e-6, 2e-6)
        ]
    save("adhesion", out)


def vessel(t_end: float) -> None:
    out = {}
    for re in (0.01, 0.02, 0.03):
        scene = scenes.vessel(re=re, dx=2e-6, dt=None)
        sim = build(scene)
        params = sim.params()
        carry = sim.init(params)
        every = max(round(1e-3 / scene.dt), 1)
        worst, gap = 0.0, np.inf
        while float(carry.state.t) < t_end - 0.5 * scene.dt:
            carry = sim.refresh(sim.drain(sim.advance(carry, params, every))[0])
            s = carry.state
            worst = max(worst, float(np.abs(diagnostics.density_error(scene, s)[1]).max()))
            gap = min(gap, float(diagnostics.wall_gap(scene, s)[1].min()))
        out[f"re{re}"] = {
            "t_end": float(carry.state.t),
            "max_density_deviation": worst,
            "min_wall_gap_dx": gap,
            "c0": scene.c0,
            "dt": scene.dt,
        }
        print(re, out[f"re{re}"])
    save(f"vessel_dx2_{t_end:g}s", out)


def void(s, dx: float, y_lo: float, y_hi: float, length: float) -> dict:
    """The largest particle-free disc in the lumen: the largest distance from a point of a
    grid of spacing dx / 4 (5 um clear of the inlet and outlet) to the nearest particle, in
    dx (0.71 on the square lattice), where it lies, and its distance to the nearest activated
    platelet (um; inf with none). ``away`` is the same largest disc at least 6 um from every
    activated platelet: the flow's own disorder, against which a void at the thrombus is
    judged."""
    from scipy.spatial import cKDTree

    x, kind = np.asarray(s.x), np.asarray(s.kind)
    tree = cKDTree(x[kind != RESERVE])
    gx, gy = np.meshgrid(
        np.arange(5 * UM, length - 5 * UM, dx / 4), np.arange(y_lo, y_hi + dx / 8, dx / 4)
    )
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    gap = tree.query(grid)[0]
    active = x[(np.asarray(s.activation) >= 1) & np.asarray(s.platelet) & (kind == FLUID)]
    near = cKDTree(active).query(grid)[0] if len(active) else np.full(len(grid), np.inf)
    worst, away = int(np.argmax(gap)), near >= 6 * UM
    return {
        "radius_dx": float(gap[worst] / dx),
        "at_um": (grid[worst] / UM).round(2).tolist(),
        "from_thrombus_um": float(near[worst] / UM),
        "away_radius_dx": float(gap[away].max() / dx) if away.any() else 0.0,
    }


def snapshots(root: Path, until: float = np.inf) -> None:
    """Per run: max |rho / rho0 - 1| of the fluid (and of its plasma and platelets), the
    smallest fluid-to-wall gap (dx) and the largest void (``void``) over its snapshots to
    time ``until``, and where that void was."""
    out = {}
    for run in sorted(root.glob("re*")):
        scene = config.from_dict(json.loads((run / "scene.json").read_text()))
        dx, (_, y_lo, y_hi) = scene.numerics.dx, diagnostics.frame(scene)
        worst, gap, t, largest = {"plasma": 0.0, "platelets": 0.0}, np.inf, 0.0, None
        away, near_thrombus = 0.0, []
        for f in io.snapshot_files(run):
            s = io.read_state(f)
            if float(s.t) > until * (1 + 1e-9):
                break
            fluid, deviation = diagnostics.density_error(scene, s)
            plate = np.asarray(s.platelet)[fluid]
            for name, which in (("plasma", ~plate), ("platelets", plate)):
                if which.any():
                    worst[name] = max(worst[name], float(np.abs(deviation[which]).max()))
            gap = min(gap, float(diagnostics.wall_gap(scene, s)[1].min()))
            t = float(s.t)
            v = void(s, dx, y_lo, y_hi, scene.geometry.length)
            away = max(away, v["away_radius_dx"])
            near_thrombus.append(v["from_thrombus_um"] < 6.0)
            if largest is None or v["radius_dx"] > largest["radius_dx"]:
                largest = v | {"t": t}
        out[run.name] = {
            "t_end": t,
            "max_density_deviation": max(worst.values()),
            "max_density_deviation_plasma": worst["plasma"],
            "max_density_deviation_platelets": worst["platelets"],
            "min_wall_gap_dx": gap,
            "largest_void": largest,
            "largest_void_away_from_thrombus_dx": away,
            "share_of_snapshots_with_largest_void_at_thrombus": float(np.mean(near_thrombus)),
        }
        print(run.name, out[run.name])
    save(f"snapshots_{root.name}" + (f"_to{until:g}s" if np.isfinite(until) else ""), out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sections = ["flux", "start", "adhesion", "vessel", "snapshots"]
    ap.add_argument("sections", nargs="+", choices=sections)
    ap.add_argument("--t-end", type=float, default=None, help="s (flux 0.2, vessel 0.08)")
    ap.add_argument("--root", type=Path, help="run directories, for snapshots")
    ap.add_argument("--until", type=float, default=np.inf, help="s, last snapshot time read")
    ap.add_argument("--dx", type=float, nargs="+", default=[2e-6, 1e-6], help="m, for flux")
    ap.add_argument("--supply", nargs="+", choices=["open", "closed"], default=["open", "closed"])
    args = ap.parse_args()
    for name in args.sections:
        if name == "flux":
            flux(args.t_end or 0.2, args.dx, args.supply)
        elif name == "start":
            start()
        elif name == "adhesion":
            adhesion()
        elif name == "snapshots":
            snapshots(args.root, args.until)
        else:
            vessel(args.t_end or 0.08)


if __name__ == "__main__":
    main()
