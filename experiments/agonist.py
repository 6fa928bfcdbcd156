"""The agonist field validated: writes results/agonist.json.

    python experiments/agonist.py diffusion
    python experiments/agonist.py balance
    python experiments/agonist.py cost

- ``diffusion``: a Gaussian of width side / 10 (peak 1 mol/m^3) in the periodic box of
  ``scenes.diffusion_box`` (40 um, plasma at rest, D = nu = 1e-6 m^2/s, so that the
  diffusion's own limit sets dt), diffused until its variance has doubled, against the
  analytic solution (``analytic.gaussian``, images within two periods): the relative L2
  error at 20, 40 and 80 particles across, at the scene's dt (0.125 h^2 / D) and at a
  quarter of it, and the convergence order log2(e_coarse / e_fine) between spacings.
  ``diffusion.error`` is the one at 40 across and the scene's dt.
- ``balance``: the vessel at dx = 2 um, Re 0.03, in its developed flow, the platelets at
  random (some on the injury from t = 0), the fluid at 1 uM of agonist at t = 0, released
  as each platelet's dose and at 1e-15 mol/s while activated, decaying at 10 /s, for
  ``--steps`` steps: the amounts released, decayed and carried out (``State.budget``) and
  held in the fluid; ``mass_balance.relative`` is
  |held0 + released - decayed - out - held| / (held0 + released).
- ``cost``: the vessel's step at dx = 2 um without and with the agonist (the agonist
  rule), ms per step over ``--steps`` steps after a warm-up chunk, with the machine's load
  average.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time

import jax
import jax.numpy as jnp
from common import RESULTS, keep

import sphjax
from sphjax.analysis import analytic
from sphjax.physics import agonist
from sphjax.state import FLUID

OUT = RESULTS / "agonist.json"
D = 1e-6
RESOLUTIONS = (20, 40, 80)


def save(block: str, value: dict) -> None:
    keep(OUT, {block: value})
    print(json.dumps({block: value}, indent=1))


def gaussian(n: int, dt_fraction: float) -> dict:
    """The Gaussian's error at n across, dt a fraction of the diffusion's limit."""
    side = 40e-6
    h = 1.3 * side / n  # the box's h_ratio
    dt = dt_fraction * 0.125 * h**2 / D
    sim = sphjax.build(sphjax.scenes.diffusion_box(resolution=n, side=side, diffusivity=D, dt=dt))
    sigma0 = side / 10
    state = sim.initial_state()
    state = state._replace(agonist=jnp.asarray(analytic.gaussian(state.x, 0.0, sigma0, D, side)))
    steps = round(sigma0**2 / (2 * D) / dt)
    start = time.perf_counter()
    s = sim.advance(sim.init(state=state), sim.params(), steps).state
    exact = analytic.gaussian(s.x, float(s.t), sigma0, D, side)
    return {
        "n": n,
        "steps": steps,
        "dt": dt,
        "t": float(s.t),
        "error": analytic.l2_rel(s.agonist, exact),
        "wall_s": time.perf_counter() - start,
    }


def orders(rows: list[dict]) -> list[float]:
    return [math.log2(a["error"] / b["error"]) for a, b in zip(rows, rows[1:], strict=False)]


def diffusion(_args) -> None:
    block = {"D": D, "side": 40e-6, "sigma0": 4e-6}
    for name, fraction in (("limit_dt", 1.0), ("quarter_dt", 0.25)):
        rows = [gaussian(n, fraction) for n in RESOLUTIONS]
        block[name] = {"rows": rows, "orders": orders(rows)}
    block["error"] = block["limit_dt"]["rows"][1]["error"]
    block["orders"] = block["limit_dt"]["orders"]
    save("diffusion", block)


def vessel(rule: str = "contact", carried: bool = True):
    scene = sphjax.scenes.vessel(re=0.03, dx=2e-6)
    pl = dataclasses.replace(scene.platelets, start="random", agonist=carried, activation=rule)
    return scene.replace(platelets=pl)


def balance(args) -> None:
    scene = vessel()
    scene = scene.replace(params=scene.params._replace(release_rate=1e-15, decay=10.0))
    sim = sphjax.build(scene)
    volume = agonist.volume(scene)
    state = sim.initial_state()
    state = state._replace(agonist=jnp.where(state.kind == FLUID, 1e-3, 0.0))
    held0 = float(agonist.held(state, volume))
    s = sim.advance(sim.init(state=state), sim.params(), args.steps).state
    released, decayed, out = (float(v) for v in s.budget)
    held = float(agonist.held(s, volume))
    residual = held0 + released - decayed - out - held
    save(
        "mass_balance",
        {
            "steps": args.steps,
            "t": float(s.t),
            "held0": held0,
            "released": released,
            "decayed": decayed,
            "out": out,
            "held": held,
            "residual": residual,
            "relative": abs(residual) / (held0 + released),
        },
    )


def timed(scene, steps: int) -> float:
    sim = sphjax.build(scene)
    p = sim.params()
    carry = sim.advance(sim.init(), p, steps)  # compiles, and grows the lists if needed
    jax.block_until_ready(carry.state.x)
    start = time.perf_counter()
    carry = sim.advance(carry, p, steps)
    jax.block_until_ready(carry.state.x)
    return 1e3 * (time.perf_counter() - start) / steps


def cost(args) -> None:
    load_before = os.getloadavg()
    without = timed(vessel(carried=False), args.steps)
    with_agonist = timed(vessel("agonist"), args.steps)
    save(
        "cost",
        {
            "scene": "vessel dx = 2 um, Re 0.03, random start",
            "steps": args.steps,
            "ms_per_step_without": without,
            "ms_per_step_with": with_agonist,
            "ratio": with_agonist / without,
            "load_average_before": load_before,
            "load_average_after": os.getloadavg(),
            "cpus": os.cpu_count(),
        },
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    sub.add_parser("diffusion")
    for name, steps in (("balance", 5000), ("cost", 2000)):
        p = sub.add_parser(name)
        p.add_argument("--steps", type=int, default=steps)
    args = parser.parse_args()
    {"diffusion": diffusion, "balance": balance, "cost": cost}[args.what](args)


if __name__ == "__main__":
    main()
