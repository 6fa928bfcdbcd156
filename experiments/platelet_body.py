"""A platelet body against resolution, in simple shear: writes results/platelet_body.json.

    python experiments/platelet_body.py shear --dx 2e-6 1e-6 5e-7
    python experiments/platelet_body.py hold --dx 2e-6 1e-6 5e-7
    python experiments/platelet_body.py doublet --dx 2e-6 1e-6 5e-7
    python experiments/platelet_body.py ramp --dx 2e-6 1e-6 --ramp 16e-3
    python experiments/platelet_body.py stokes --dx 4e-7 2e-7 1e-7

A plane Couette flow 20 um wide and 20 um long (periodic), nu = 1e-6 m^2/s, holds platelet
bodies of the default area (2 um)^2 (``sphjax.physics.bodies``: 1 particle at 2 um, 2 x 2 at 1 um,
4 x 4 at 0.5 um), placed on the lattice's k x k blocks:

- ``shear``: one free body at mid-channel in a shear rate of 500 /s. Its speed against the
  flow's at its centre, and its mean rotation rate (the slope of its angle over the second
  half of 12 ms, six viscous times W^2 / nu; and over 0.25-2 ms, once it has spun up)
  against -gamma / 2, the rate of a free circular body (Jeffery 1922).
- ``hold``: one body resting on the lower wall (its centre 1 um above it), held still in a
  wall shear of 0.5 Pa (gamma = 500 /s): the force the fluid exerts on it (N per m of
  depth), averaged over the second half of 2 ms, and the drag coefficient F / (tau_w a).
- ``doublet``: two activated bodies side by side on the wall, 2 um apart (the bond's rest
  length r0), bonded by the aggregation spring (K_ag = 4.5e9 /s^2, d_ag = 3 um); the upstream
  one held (adhered), a wall shear of 0.5 Pa: the bond's mean stretch s over the second half
  of 2 ms, the load it carries, K_ag rho0 A_p s (N per m of depth), and the wall shear that
  breaks it, tau_w (d_ag - r0) / s (Stokes flow: the load is linear in tau_w, and the
  sheltered body is at rest, so no sliding on the wall enters);
- ``ramp``: the same doublet with the wall shear raised from 0 to 10 Pa over ``--ramp`` s:
  the wall shear at which the centres are d_ag apart. It depends on the ramp (4.48 Pa over
  4 ms, 2.66 Pa over 16 ms at 2 um; 4.86 and 3.05 Pa at 1 um): the body separates at a
  speed its sliding along the wall limits, so a ramp measures that speed, not the bond's
  threshold, which ``doublet`` measures;
- ``stokes``: the resolved reference of ``hold``, the drag coefficient of the same square
  in the same channel from a Stokes solve on a grid of spacing ``--dx``
  (``experiments/stokes_reference.py``).

The pass is what ``Simulation.advance`` runs; a held body has its members put back at
rest after each step. Each block is written to results/platelet_body.json under its name
and spacing, with the wall time.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
import stokes_reference
from common import RESULTS, keep, stored

from sphjax.physics import bodies
from sphjax.running import simulation
from sphjax.scene import Platelets
from sphjax.scenes import channels

OUT = RESULTS / "platelet_body.json"
WIDTH = LENGTH = 20e-6
NU, RHO0 = 1e-6, 1000.0
K_AG, D_AG, R0 = 4.5e9, 3e-6, 2e-6
AREA = R0**2  # the default platelet area (``Platelets.area``)


def save(block: str, dx: float, value: dict, key: str | None = None) -> None:
    key = f"{dx:g}" if key is None else key
    keep(OUT, {block: stored(OUT).get(block, {}) | {key: value}})
    print(json.dumps({block: {key: value}}, indent=1))


def channel(dx: float, wall_speed: float):
    """The Couette channel with room for bodies (none placed) and the aggregation spring."""
    scene = channels.couette(resolution=round(WIDTH / dx), width=WIDTH, velocity=wall_speed)
    params = scene.params._replace(K_ag=K_AG, d_ag=D_AG, r0=R0, d_ad=D_AG)
    return dataclasses.replace(
        scene,
        geometry=dataclasses.replace(scene.geometry, length=LENGTH),
        platelets=Platelets(density=0.0, start="random"),
        params=params,
    )


def placed(sim, centres, activated=False):
    """The initial state with a body on the lattice's block nearest each of ``centres``
    (m, from the lower wall's surface at mid-length), and the member indices of each."""
    lay, state = sim.layout, sim.initial_state()
    dx = sim.scene.numerics.dx
    k = sim.scene.platelets.side(dx)
    x = np.asarray(lay.x)
    members, cen = bodies.tile(x, np.asarray(lay.kind), k, dx)
    origin = np.array([x[:, 0].mean(), lay.y_lo])
    chosen = [members[np.argmin(np.sum((cen - origin - c) ** 2, 1))] for c in centres]
    plate = np.asarray(state.platelet).copy()
    act = np.asarray(state.activation).copy()
    for m in chosen:
        plate[m[0]] = True
        act[m[0]] = 1.0 if activated else 0.0
    state = state._replace(
        platelet=jnp.asarray(plate), activation=jnp.asarray(act, state.rho.dtype)
    )
    if state.body is not None:
        body, off = np.asarray(state.body).copy(), np.asarray(state.offset).copy()
        for m in chosen:
            body[m] = m[0]
            off[m] = x[m] - x[m].mean(0)
        state = state._replace(
            body=jnp.asarray(body, state.body.dtype), offset=jnp.asarray(off, state.x.dtype)
        )
    return state, chosen


def stepper(sim, held=None):
    """jit(carry, params, n) -> n steps, the members ``held`` put back at rest each step."""
    step = sim.parts.step

    def run(carry, params, n, x0):
        def body(_, c):
            c = step(c, params)
            if held is None:
                return c
            s = c.state
            return c._replace(state=s._replace(x=s.x.at[held].set(x0), v=s.v.at[held].set(0.0)))

        return jax.lax.fori_loop(0, n, body, carry)

    return jax.jit(run, static_argnums=2)


def advance(sim, run, carry, params, n, x0):
    """n steps on lists large enough (``simulation.fitted``); stops on an unhealthy state."""

    def check(new):
        ok, *over, starved = simulation.chunk_flags(new, sim.guard)
        return ok, over, False, starved

    new, ok, *_ = simulation.fitted(
        lambda c: run(c, params, n, x0), carry, check, sim.allocate, sim.grow
    )
    if not ok:
        raise FloatingPointError(f"unhealthy at t = {float(new.state.t):g} s")
    return sim.refresh(new)


def _kinematics(state, m):
    """A body's centroid, its members' offsets from it and its mean velocity, the members
    taken by the minimum image across the channel's periodic length (a body that
    straddles the end is whole)."""
    x, v = np.asarray(state.x)[m], np.asarray(state.v)[m]
    rel = x - x[0]
    rel[:, 0] -= LENGTH * np.round(rel[:, 0] / LENGTH)
    r = rel - rel.mean(0)
    return x[0] + rel.mean(0), r, v.mean(0)


def shear(dx: float, rate: float = 500.0, t_end: float = 12e-3) -> dict:
    sim = simulation.build(channel(dx, rate * WIDTH))
    state, (m,) = placed(sim, [(0.0, 0.5 * WIDTH)])
    q = np.asarray(state.x)[m] - np.asarray(state.x)[m].mean(0)
    carry, params = sim.init(state=state), sim.params()
    run, chunk = stepper(sim), max(1, round(2e-5 / sim.scene.dt))
    rows, wall = [], time.perf_counter()
    while float(carry.state.t) < t_end:
        carry = advance(sim, run, carry, params, chunk, None)
        centre, r, v = _kinematics(carry.state, m)
        angle = np.arctan2(np.sum(q[:, 0] * r[:, 1] - q[:, 1] * r[:, 0]), np.sum(q * r))
        rows.append((float(carry.state.t), centre[1], v[0], angle))
    t, y, u, angle = map(np.array, zip(*rows, strict=True))
    late = t > 0.5 * t_end
    flow = rate * (y[late] - sim.layout.y_lo)
    out = {
        "particles_per_body": len(m),
        "speed_ratio": float(np.mean(u[late] / flow)),
        "height_over_width": float(np.mean((y[late] - sim.layout.y_lo) / WIDTH)),
        "wall_s": round(time.perf_counter() - wall, 1),
    }
    if len(m) > 1:
        turned = np.unwrap(angle)
        early = (t >= 0.25e-3) & (t <= 2e-3)
        slope, first = (np.polyfit(t[w], turned[w], 1)[0] for w in (late, early))
        out |= {
            "rotation_rate": float(slope),
            "rotation_ratio": float(slope / (-0.5 * rate)),
            "rotation_ratio_early": float(first / (-0.5 * rate)),
            "turned_at_2ms_rad": float(turned[np.argmin(np.abs(t - 2e-3))]),
            "turned_at_end_rad": float(turned[-1]),
        }
    return out


def hold(dx: float, rate: float = 500.0, t_end: float = 2e-3) -> dict:
    sim = simulation.build(channel(dx, rate * WIDTH))
    state, (m,) = placed(sim, [(0.0, 1e-6)])
    held = jnp.asarray(m)
    x0 = state.x[held]
    carry, params = sim.init(state=state), sim.params()
    run, chunk = stepper(sim, held), max(1, round(2e-5 / sim.scene.dt))
    mass = sim.scene.particle_mass
    rows, wall = [], time.perf_counter()
    while float(carry.state.t) < t_end:
        carry = advance(sim, run, carry, params, chunk, x0)
        rows.append((float(carry.state.t), *(mass * np.asarray(carry.state.acc)[m].sum(0))))
    t, fx, fy = map(np.array, zip(*rows, strict=True))
    late = t > 0.5 * t_end
    tau = RHO0 * NU * rate
    return {
        "particles_per_body": len(m),
        "wall_shear": tau,
        "force": [float(fx[late].mean()), float(fy[late].mean())],
        "force_spread": float(fx[late].std()),
        "drag_coefficient": float(fx[late].mean() / (tau * 2e-6)),
        "wall_s": round(time.perf_counter() - wall, 1),
    }


def _doublet(sim):
    """The doublet's initial state: two activated bodies on the wall, r0 apart."""
    return placed(sim, [(0.0, 1e-6), (R0, 1e-6)], activated=True)


def doublet(dx: float, tau: float = 0.5, t_end: float = 2e-3) -> dict:
    sim = simulation.build(channel(dx, tau / (RHO0 * NU) * WIDTH))
    state, (a, b) = _doublet(sim)
    held = jnp.asarray(a)
    x0 = state.x[held]
    carry, params = sim.init(state=state), sim.params()
    run, chunk = stepper(sim, held), max(1, round(2e-5 / sim.scene.dt))
    rows, wall = [], time.perf_counter()
    while float(carry.state.t) < t_end:
        carry = advance(sim, run, carry, params, chunk, x0)
        ca, cb = (_kinematics(carry.state, m)[0] for m in (a, b))
        rows.append((float(carry.state.t), float(np.linalg.norm(cb - ca))))
    t, gap = map(np.array, zip(*rows, strict=True))
    late = t > 0.5 * t_end
    stretch = float(gap[late].mean() - R0)
    load = K_AG * RHO0 * AREA * stretch
    return {
        "particles_per_body": len(a),
        "wall_shear": tau,
        "stretch": stretch,
        "stretch_spread": float(gap[late].std()),
        "load": load,
        "drag_coefficient": load / (tau * np.sqrt(AREA)),
        "break_wall_shear": tau * (D_AG - R0) / stretch,
        "wall_s": round(time.perf_counter() - wall, 1),
    }


def ramp(dx: float, tau_max: float = 10.0, ramp: float = 4e-3) -> dict:
    sim = simulation.build(channel(dx, tau_max / (RHO0 * NU) * WIDTH))
    state, (a, b) = _doublet(sim)
    held = jnp.asarray(a)
    x0 = state.x[held]
    params = sim.params(wall_velocity=0.0)
    carry = sim.init(params, state=state)
    run, chunk = stepper(sim, held), max(1, round(1e-5 / sim.scene.dt))
    wall, tau, gap = time.perf_counter(), 0.0, R0
    while tau < tau_max:
        t = float(carry.state.t)
        tau = tau_max * min(t / ramp, 1.0)
        params = params._replace(wall_velocity=jnp.asarray(tau / (RHO0 * NU) * WIDTH))
        carry = advance(sim, run, carry, params, chunk, x0)
        ca, cb = (_kinematics(carry.state, m)[0] for m in (a, b))
        gap = float(np.linalg.norm(cb - ca))
        if gap > D_AG:
            break
    return {
        "particles_per_body": len(a),
        "ramp_s": ramp,
        "broken": gap > D_AG,
        "break_wall_shear": tau if gap > D_AG else None,
        "gap_at_end": gap,
        "wall_s": round(time.perf_counter() - wall, 1),
    }


def stokes(h: float) -> dict:
    wall = time.perf_counter()
    value = stokes_reference.drag(h, LENGTH, WIDTH, 2e-6, 500.0, RHO0 * NU)
    return {"grid": h, "drag_coefficient": value, "wall_s": round(time.perf_counter() - wall, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("check", choices=("shear", "hold", "doublet", "ramp", "stokes"))
    ap.add_argument(
        "--dx", type=float, nargs="+", default=[2e-6, 1e-6, 5e-7], help="spacings (stokes: grid)"
    )
    ap.add_argument("--ramp", type=float, default=4e-3, help="ramp: seconds from 0 to 10 Pa")
    args = ap.parse_args()
    for dx in args.dx:
        if args.check == "ramp":
            save("ramp", dx, ramp(dx, ramp=args.ramp), key=f"{dx:g}@{args.ramp:g}s")
        else:
            check = {"shear": shear, "hold": hold, "doublet": doublet, "stokes": stokes}
            save(args.check, dx, check[args.check](dx))


if __name__ == "__main__":
    main()
