"""Inlet/outlet recycling and the developed plasma flow of the vessel.

The recycling tests call ``inflow.recycle`` on a few hand-placed particles. The flow tests
run the vessel without platelets from its initial state (the developed plane Poiseuille
profile with mean inlet velocity U and the matching linear pressure): acoustic transients
cross the 130 um channel in 0.3 ms (c ~ 0.4 m/s) and are damped by viscosity on
(20 um)^2 / nu = 0.4 ms, so the flow is steady after ~1 ms and is sampled from then on.
"""

import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import scenes
from sphjax.physics import inflow
from sphjax.running.simulation import build
from sphjax.state import FLUID, INLET, OUTLET, RESERVE

DX = 1.0
DEPTH = 2 * DX
X_IN, X_OUT = 2.0, 8.0
U, RHO0 = 1e-3, 1000.0


def buffers():
    """Three rows: a full inlet buffer (its front column just crossed the inlet plane), fluid,
    a fluid particle that crossed the outlet plane, an outlet particle that left the buffer
    (an activated platelet, moving), and three parked particles."""
    rows = np.array([0.5, 1.5, 2.5])
    pts, kind = [], []
    for x, k in [(2.0001, INLET), (1.0001, INLET), (3.5, FLUID), (5.5, FLUID), (9.0, OUTLET)]:
        pts += [[x, y] for y in rows]
        kind += [k] * 3
    pts += [[8.0002, 0.5], [10.0003, 1.5], [11.5, 0.5], [11.5, 1.5], [11.5, 2.5]]
    kind += [FLUID, OUTLET, RESERVE, RESERVE, RESERVE]
    n = len(pts)
    x = jnp.asarray(pts, float)
    v = jnp.tile(jnp.asarray([[U, 0.0]]), (n, 1)).at[16].set([2e-3, 3e-4]).at[15].set([U, 2e-4])
    rho = jnp.full(n, 1001.0)
    act = jnp.zeros(n).at[16].set(1.0)
    return x, v, rho, jnp.asarray(kind, jnp.int32), act


def inlet_speed(x):
    """A made-up profile across the three rows, so that each row's speed is its own."""
    return U * (1.0 + x[:, 1])


def recycle(x, v, rho, kind, act):
    plate = jnp.zeros(len(kind), bool)
    return inflow.recycle(x, v, rho, kind, act, plate, X_IN, X_OUT, DEPTH, inlet_speed(x), RHO0)


def test_recycle_transitions_and_resets():
    x, v, rho, kind, act = buffers()
    r = recycle(x, v, rho, kind, act)
    kind1 = np.asarray(r.kind)
    assert not bool(r.starved)
    assert np.all(kind1[0:3] == FLUID)  # the front inlet column entered the vessel ...
    np.testing.assert_array_equal(np.asarray(r.x[0:3]), np.asarray(x[0:3]))  # ... unchanged
    assert kind1[15] == OUTLET  # crossed the outlet plane; its velocity is the pass's to set
    np.testing.assert_array_equal(np.asarray(r.v[15]), np.asarray(v[15]))
    # the inlet buffer was refilled one buffer depth behind the entered column
    new = np.flatnonzero((kind1 == INLET) & (np.asarray(kind) != INLET))
    assert len(new) == 3
    np.testing.assert_allclose(np.asarray(r.x[new]), np.asarray(x[0:3]) - [DEPTH, 0.0])
    # at the inlet speed of its row
    speed = np.asarray(inlet_speed(r.x[new]))
    np.testing.assert_allclose(np.asarray(r.v[new]), np.stack([speed, 0 * speed], -1))
    np.testing.assert_array_equal(np.asarray(r.rho[new]), RHO0)
    np.testing.assert_array_equal(np.asarray(r.activation[new]), 0.0)
    # the particle that left the outlet buffer is reset (velocity, density, activation)
    assert kind1[16] in (RESERVE, INLET)
    if kind1[16] == RESERVE:
        np.testing.assert_array_equal(np.asarray(r.v[16]), [0.0, 0.0])
    else:
        np.testing.assert_allclose(np.asarray(r.v[16]), [float(inlet_speed(r.x[16:17])[0]), 0])
    assert float(r.rho[16]) == RHO0 and float(r.activation[16]) == 0.0
    # counts: every particle kept, the inlet buffer stays full, one fewer parked
    assert len(kind1) == len(kind)
    count = lambda k, a: int(np.sum(a == k))  # noqa: E731
    assert count(INLET, kind1) == count(INLET, np.asarray(kind)) == 6
    assert count(RESERVE, kind1) == 3 - 3 + 1
    # no two particles in the vessel and its buffers overlap (the lattice spacing is DX)
    live = np.asarray(r.x)[kind1 != RESERVE]
    gaps = np.sqrt(np.sum((live[:, None] - live[None]) ** 2, -1)) + 1e9 * np.eye(len(live))
    assert gaps.min() > 0.99 * DX


def test_recycle_reports_an_empty_park():
    x, v, rho, kind, act = buffers()
    kind = kind.at[17:19].set(FLUID)  # only one parked particle left, three to refill
    x = x.at[17:19, 0].set([4.5, 4.5])
    assert bool(recycle(x, v, rho, kind, act).starved)


def plasma_flow(dx, dt, re, periods, t_sample=1e-3, per_period=8, density_diffusion=0.0):
    """Run the vessel without platelets; sample the flow from t_sample on, ``per_period``
    times per inlet period dx / U, for ``periods`` periods.

    Each row of the inlet buffer enters the vessel one particle at a time, every dx / u(y),
    and each entry sends a small pressure pulse down the channel: averaging over whole
    inlet periods removes most of it from the flux (it is the discreteness of the inflow,
    not a leak).
    """
    scene = scenes.vessel(
        re=re, dx=dx, dt=dt, platelet_density=None, density_diffusion=density_diffusion
    )
    sim = build(scene)
    lay, params = sim.layout, sim.params()
    carry = sim.init(params)
    state0 = carry.state
    u_in = float(params.inlet_velocity)
    d, m = scene.geometry.width, scene.particle_mass
    x_inj = lay.x_in + np.array([scene.geometry.injury[0], sum(scene.geometry.injury)])
    slab = 10e-6
    edges = np.arange(lay.x_in, lay.x_out + 1e-12, slab)
    ny = round(d / dx)
    prof_sum, exact_sum = np.zeros(ny), np.zeros(ny)  # per row of particles, over samples
    flux, counts, gaps, wall_gaps, rows = [], [], [], [], []
    period = dx / u_in
    times = t_sample + period * (np.arange(periods * per_period) + 1) / per_period
    y0 = np.asarray(state0.x)[np.asarray(state0.kind) == FLUID, 1] - lay.y_lo
    rows0 = np.bincount(np.clip((y0 / dx).astype(int), 0, ny - 1), minlength=ny)
    done = 0
    for t in times:
        n = round(t / scene.dt) - done
        carry = sim.advance(carry, params, n)
        done += n
        s = carry.state
        x, v, kind = np.asarray(s.x), np.asarray(s.v), np.asarray(s.kind)
        fl = kind == FLUID
        over = fl & (x[:, 0] >= x_inj[0]) & (x[:, 0] < x_inj[1])
        sy = (x[over, 1] - lay.y_lo) / d
        row = np.clip((sy * ny).astype(int), 0, ny - 1)
        prof_sum += np.bincount(row, weights=v[over, 0], minlength=ny)
        exact_sum += np.bincount(row, weights=6 * u_in * sy * (1 - sy), minlength=ny)
        # mass flux through each slab: sum of m u over the particles in it / slab width
        which = np.digitize(x[fl, 0], edges) - 1
        ok = (which >= 0) & (which < len(edges) - 1)
        q = np.bincount(which[ok], weights=m * v[fl, 0][ok], minlength=len(edges) - 1)
        flux.append(q[: len(edges) - 1] / slab / (scene.fluid.rho0 * u_in * d))
        counts.append({k: int(np.sum(kind == k)) for k in (FLUID, INLET, OUTLET, RESERVE)})
        live = x[kind != RESERVE]
        gaps.append(_min_gap(live))
        y = x[fl, 1] - lay.y_lo
        wall_gaps.append(min(y.min(), d - y.max()))
        rows.append(np.bincount(np.clip((y / dx).astype(int), 0, ny - 1), minlength=ny))
    return {
        "scene": scene,
        "state0": state0,
        "state": carry.state,
        # the time-averaged profile over the injury against plane Poiseuille with mean U,
        # each row of particles compared with the exact velocity at the same particles
        "l2": float(np.linalg.norm(prof_sum - exact_sum) / np.linalg.norm(exact_sum)),
        "flux": np.mean(flux, 0),  # time-averaged, relative to rho0 U D
        "counts": counts,
        "min_gap": min(gaps),
        "wall_gap": min(wall_gaps),  # closest approach of a fluid particle to a wall surface
        "rows": np.array(rows),  # fluid particles per lattice row across the channel
        "rows0": rows0,  # the same on the starting lattice
        "ny": ny,
    }


def _min_gap(points):
    """Smallest distance between two points (sort by x; compare within a 1.5 spacing band)."""
    order = np.argsort(points[:, 0])
    p = points[order]
    best = np.inf
    for k in range(1, 40):
        dd = np.sqrt(np.sum((p[k:] - p[:-k]) ** 2, -1))
        best = min(best, dd.min())
    return best


def check_flow(res, l2_tol, flux_tol):
    scene, dx = res["scene"], res["scene"].numerics.dx
    assert res["l2"] < l2_tol, res["l2"]
    flux = res["flux"]
    assert np.abs(flux / flux.mean() - 1).max() < flux_tol, flux
    # and it is the inflow rho0 U D, within the weak compressibility: the sound speed is
    # chosen for density variations delta = 1 % (Morris et al. 1997), and the particles
    # settle to that density field on the pressure-diffusion time ~ 1 ms; measured +1.0 %
    # at dx = 1 um, +1.2 % at dx = 2 um
    assert abs(flux.mean() - 1) < 2 * scene.fluid.delta, flux
    s0, s1 = res["state0"], res["state"]
    assert s1.x.shape == s0.x.shape  # particle count
    k0 = np.asarray(s0.kind)
    for c in res["counts"]:
        assert c[INLET] == int(np.sum(k0 == INLET))  # the inlet buffer is always full
        # the vessel's particles (hence its mass, m each) change only by the particles that
        # are entering at that moment: at most one per row, ny in all
        assert abs(c[FLUID] - int(np.sum(k0 == FLUID))) <= res["ny"]
    assert res["min_gap"] > 0.5 * dx  # no particle lost into another or duplicated
    # laminar flow along the walls: the particles stay in their rows (each row holds its
    # starting count, give or take the particle entering or leaving it) and keep their
    # half-spacing from the walls, which a plug inlet breaks within a few ms (Geometry)
    assert np.abs(res["rows"] - res["rows0"]).max() <= 1, res["rows"]
    assert res["wall_gap"] > 0.4 * dx, res["wall_gap"] / dx
    assert np.all(np.isfinite(np.asarray(s1.rho)))


def test_plasma_flow_coarse():
    # dx = 2 um: 10 particles across, Re = 0.03 (the fastest inflow: 1333 steps per inlet
    # period), sampled over 2 inlet periods. Tolerances are the (2 % profile, 1 %
    # flux) scaled to this resolution: the profile error is second order in dx (4x the
    # ~0.5 % of the paper's resolution) and each 10 um slab holds 5 columns, so one
    # column's inflow pulse not yet averaged out is worth ~2 % (measured with the developed
    # inlet: 1.4 % and 0.4 %; with the paper's plug 1.3 % and 1.1 %).
    res = plasma_flow(2e-6, None, 0.03, 2)
    check_flow(res, 0.03, 0.02)


@pytest.mark.slow
def test_plasma_flow_paper_resolution():
    # the bounds at the paper's dx = 1 um and dt = 5e-7 s, over 2 inlet periods
    res = plasma_flow(1e-6, 5e-7, 0.03, 2)
    check_flow(res, 0.02, 0.01)
