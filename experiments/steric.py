"""The platelets' steric contact against a sound speed that holds the springs' tension.

    python experiments/steric.py run --dx 2e-6 --re 0.01 --scheme tension --t-end 0.05
    python experiments/steric.py run --dx 2e-6 --re 0.01 --scheme steric --t-end 0.05
    python experiments/steric.py run --dx 2e-6 --re 0.01 --scheme flow --t-end 0.05
    python experiments/steric.py report

Schemes (``scenes.vessel`` at its defaults, seed 0, dt from the limits):

- ``tension``: the present model, c0 covering the springs' tension (``scene.spring_scale``);
- ``steric``: the platelets' steric contact (``Platelets.steric`` = ``--steric``, default 1),
  c0 from the flow alone;
- ``flow``: the control, c0 from the flow alone and no contact: what the contact changes.

``--dt`` forces a step past the limits (``force=True``): a probe of a stiffer contact at
the step the springs allow (key suffix ``_dt...``).

Each run records c0, dt, every ``--every`` s the densest fluid particle's |rho / rho0 - 1|
(platelets, a body's members included, and plasma apart), at the end the thrombus
(``observables.thrombus``) and the distances between the centres of touching activated
platelets, and the cost: wall and process CPU seconds of stepping (the first chunk, which
compiles, left out) per simulated second. Writes the block ``dx{dx}um_re{re}_{scheme}``
of ``results/steric.json``.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from common import stored
from scipy.spatial import cKDTree

from sphjax import build, scenes
from sphjax.analysis import observables
from sphjax.physics import bodies
from sphjax.running.simulation import NonFiniteError
from sphjax.scene import limits
from sphjax.state import FLUID

OUT = Path("results/steric.json")


def revision() -> str:
    """The commit the measured code came from (with -dirty if it was edited)."""
    root = Path(__file__).resolve().parents[1]
    cmd = ["git", "describe", "--always", "--dirty"]
    return subprocess.run(cmd, cwd=root, capture_output=True, text=True).stdout.strip()


def scene_of(dx: float, re: float, scheme: str, c: float, dt: float | None = None):
    """The vessel of a scheme (module docstring); ``dt`` forces a step past the limits."""
    forced = {} if dt is None else {"dt": dt, "force": True}
    if scheme == "tension":
        return scenes.vessel(re=re, dx=dx, **forced)
    if scheme == "steric":
        return scenes.vessel(re=re, dx=dx, steric=c, **forced)
    flow = scenes.vessel(re=re, dx=dx, platelet_density=None).c0  # the flow's own sound speed
    return scenes.vessel(re=re, dx=dx, c0=flow, **forced)


def density(sim, state) -> dict:
    """The largest |rho / rho0 - 1| of fluid platelets (members included) and of plasma."""
    fluid = np.asarray(state.kind) == FLUID
    err = np.abs(np.asarray(state.rho) / sim.scene.fluid.rho0 - 1.0)
    plate = bodies.shown(state)[0]
    row = {"t": float(state.t)}
    for name, mask in (("platelet", fluid & plate), ("plasma", fluid & ~plate)):
        row[name] = float(err[mask].max()) if mask.any() else 0.0
    return row


def contacts(state, r0: float) -> dict:
    """Centre distances of the activated platelets to their nearest activated neighbour,
    in r0: the smallest and the median over those with a neighbour within 1.5 r0."""
    x = np.asarray(bodies.points(state))
    act = (
        np.asarray(state.platelet)
        & (np.asarray(state.kind) == FLUID)
        & (np.asarray(state.activation) >= 0.5)
    )
    pts = x[act]
    if len(pts) < 2:
        return {"activated": int(len(pts))}
    d, _ = cKDTree(pts).query(pts, 2)
    near = d[:, 1][d[:, 1] <= 1.5 * r0] / r0
    return {
        "activated": int(len(pts)),
        "touching": int(len(near)),
        "nearest_min_r0": float(near.min()) if len(near) else None,
        "nearest_median_r0": float(np.median(near)) if len(near) else None,
    }


def run(dx, re, scheme: str, c: float, t_end: float, every: float, dt=None) -> dict:
    scene = scene_of(dx, re, scheme, c, dt)
    sim = build(scene)
    params = sim.params()
    carry = sim.init(params)
    n_every = max(round(every / scene.dt), 1)
    n_total = round(t_end / scene.dt)
    rows = [density(sim, carry.state)]
    stopped = None
    wall = cpu = 0.0
    timed_steps = 0
    first = True
    while int(carry.state.step) < n_total:
        n = min(n_every, n_total - int(carry.state.step))
        w, p = time.perf_counter(), time.process_time()
        try:
            carry = sim.advance(carry, params, n)
        except NonFiniteError as err:
            stopped = str(err).splitlines()[0]
            break
        if not first:  # the first chunk compiles
            wall += time.perf_counter() - w
            cpu += time.process_time() - p
            timed_steps += n
        first = False
        carry = sim.refresh(carry)
        rows.append(density(sim, carry.state))
        print(f"t = {rows[-1]['t']:.4f} s  {rows[-1]}", flush=True)
    state = carry.state
    simulated = timed_steps * scene.dt
    hard = observables.thrombus(state, sim.layout, params, scene.platelets.persist)
    return {
        "settings": {
            "dx": dx,
            "re": re,
            "scheme": scheme,
            "steric": c,
            "t_end": t_end,
            "forced_dt": dt,
        },
        "limits": limits(scene),
        "c0": scene.c0,
        "dt": scene.dt,
        "steps": int(state.step),
        "t": float(state.t),
        "stopped": stopped,
        "max_density_deviation": {k: max(r[k] for r in rows) for k in ("platelet", "plasma")},
        "thrombus_at_end": {
            k: hard[k] for k in ("thrombus", "activated", "adhered", "height", "robust_height")
        },
        "contacts_at_end": contacts(state, float(params.r0)),
        "wall_s_per_simulated_s": wall / simulated if simulated else None,
        "cpu_s_per_simulated_s": cpu / simulated if simulated else None,
        "load_average_1min": os.getloadavg()[0],
        "series": rows[:: max(len(rows) // 100, 1)],
    }


def save(key: str, block: dict, rev: str) -> None:
    """The block under ``key`` in ``OUT``, locked against runs that finish beside it."""
    OUT.parent.mkdir(parents=True, exist_ok=True)
    with open(Path(tempfile.gettempdir()) / "sphjax-steric.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        data = stored(OUT)
        data[key] = {"revision": rev, **block}
        tmp = OUT.with_suffix(".tmp")
        tmp.write_text(json.dumps(dict(sorted(data.items())), indent=1))
        tmp.replace(OUT)


def report() -> None:
    data = json.loads(OUT.read_text())
    print(
        f"{'case':34s} {'c0':>6s} {'dt':>9s} {'t':>6s} {'plt %':>6s} {'pls %':>6s} "
        f"{'thr':>4s} {'min r0':>6s} {'cpu s/s':>8s}"
    )
    for key, b in data.items():
        d, th, ct = b["max_density_deviation"], b["thrombus_at_end"], b["contacts_at_end"]
        print(
            f"{key:34s} {b['c0']:6.3f} {b['dt']:9.3g} {b['t']:6.3f} {100 * d['platelet']:6.2f} "
            f"{100 * d['plasma']:6.2f} {th['thrombus']:4d} "
            f"{ct.get('nearest_min_r0') or float('nan'):6.3f} "
            f"{b['cpu_s_per_simulated_s'] or float('nan'):8.0f}"
            + (f"  stopped: {b['stopped']}" if b["stopped"] else "")
        )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=("run", "report"))
    ap.add_argument("--dx", type=float, default=2e-6)
    ap.add_argument("--re", type=float, default=0.01)
    ap.add_argument("--scheme", choices=("tension", "steric", "flow"), default="steric")
    ap.add_argument("--steric", type=float, default=1.0, help="Platelets.steric of 'steric'")
    ap.add_argument("--t-end", type=float, default=0.05)
    ap.add_argument("--every", type=float, default=2.5e-4)
    ap.add_argument("--dt", type=float, default=None, help="force this dt past the limits")
    a = ap.parse_args(argv)
    if a.mode == "report":
        report()
        return
    rev = revision()  # of the code imported now, not of the tree when the run ends
    block = run(a.dx, a.re, a.scheme, a.steric, a.t_end, a.every, a.dt)
    key = f"dx{a.dx * 1e6:g}um_re{a.re:g}_{a.scheme}"
    if a.scheme == "steric" and a.steric != 1.0:
        key += f"{a.steric:g}"
    if a.dt is not None:
        key += f"_dt{a.dt:.3g}"
    save(key, block, rev)
    print(key, json.dumps({k: v for k, v in block.items() if k != "series"}, indent=1))


if __name__ == "__main__":
    main()
