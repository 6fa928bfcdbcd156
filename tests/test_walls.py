"""The walls keep the fluid out: the repulsion within half a spacing of a surface, the
reflection guard, and the packing that gives the dummy wall its pressure."""

import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import scenes
from sphjax.physics import kernels, walls
from sphjax.physics.lumen import Lumen
from sphjax.running.simulation import build
from sphjax.state import FLUID, RESERVE


def test_reflect_mirrors_only_mobile_particles_that_crossed_and_stops_them():
    x = jnp.asarray([[0.0, -0.2], [1.0, 0.5], [2.0, 10.3], [3.0, -0.4], [4.0, 9.9]])
    v = jnp.asarray([[1.0, -2.0], [1.0, -2.0], [1.0, 3.0], [1.0, -2.0], [1.0, 3.0]])
    mobile = jnp.asarray([True, True, True, False, True])
    x1, v1 = walls.reflect(x, v, mobile, Lumen(0.0, 10.0))
    np.testing.assert_allclose(np.asarray(x1[:, 1]), [0.2, 0.5, 9.7, -0.4, 9.9])
    np.testing.assert_allclose(np.asarray(v1[:, 1]), [0.0, -2.0, 0.0, -2.0, 3.0])
    np.testing.assert_array_equal(np.asarray(x1[:, 0]), np.asarray(x[:, 0]))
    np.testing.assert_array_equal(np.asarray(v1[:, 0]), np.asarray(v[:, 0]))


def test_repulsion_acts_within_half_a_spacing_of_a_surface_and_into_the_fluid():
    dx, c0 = 1e-6, 0.5
    y = jnp.asarray([0.0, 0.2, 0.5, 3.0, 9.5, 9.8, 10.0]) * dx
    x = jnp.stack([jnp.zeros_like(y), y], -1)
    a = np.asarray(walls.repel(jnp.zeros_like(x), x, Lumen(0.0, 10 * dx), dx, c0))
    expected = (c0 / dx) ** 2 * np.array([0.5, 0.3, 0.0, 0.0, 0.0, -0.3, -0.5]) * dx
    np.testing.assert_allclose(a[:, 1], expected, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(a[:, 0], 0.0)


def test_a_particle_put_on_the_wall_surface_is_pushed_back_to_the_first_row():
    # The extrapolated wall pressure is the pressure of the fluid around the wall, so it
    # barely pushes back a particle closer to the surface than its neighbours: without the
    # repulsion two plasma particles put 0.05 dx above the lower surface (mid-vessel and
    # next to the outlet) were still there 1,000 steps later (0.055 dx). The repulsion
    # returns them to the first lattice row, 0.5 dx, within 100 steps.
    scene = scenes.vessel(re=0.01, dx=2e-6, dt=None, platelet_density=None)
    sim = build(scene)
    params = sim.params()
    carry = sim.init(params)
    lay, dx = sim.layout, scene.numerics.dx
    x, kind = np.asarray(carry.state.x).copy(), np.asarray(carry.state.kind)
    first_row = np.flatnonzero((kind == FLUID) & (np.abs(x[:, 1] - lay.y_lo - 0.5 * dx) < 1e-9))
    for along in (60e-6, 120e-6):
        k = first_row[np.argmin(np.abs(x[first_row, 0] - lay.x_in - along))]
        x[k, 1] = lay.y_lo + 0.05 * dx
    carry = sim.refresh(carry._replace(state=carry.state._replace(x=jnp.asarray(x))))
    carry = sim.advance(carry, params, 200)
    s = carry.state
    y = np.asarray(s.x)[np.asarray(s.kind) == FLUID, 1]
    gap = np.minimum(y - lay.y_lo, lay.y_hi - y) / dx
    assert gap.min() > 0.45, gap.min()


@pytest.mark.slow
def test_no_fluid_particle_comes_within_0_3_dx_of_a_wall_surface():
    # Without the repulsion, at Re 0.03 and dx = 2 um, plasma particles came within
    # 0.24 dx of a surface by 0.012 s and 0.14 dx by 0.08 s (experiments/vessel_symptoms.py).
    scene = scenes.vessel(re=0.03, dx=2e-6, dt=None)
    sim = build(scene)
    params = sim.params()
    carry = sim.init(params)
    lay, dx = sim.layout, scene.numerics.dx
    closest = []
    for _ in range(20):  # 0.02 s, sampled every ms
        carry = sim.advance(carry, params, round(1e-3 / scene.dt))
        s = carry.state
        y = np.asarray(s.x)[np.asarray(s.kind) == FLUID, 1]
        closest.append((np.minimum(y - lay.y_lo, lay.y_hi - y) / dx).min())
    assert min(closest) > 0.3, closest


def packing(scene, state):
    """Summation density sum_b m_b W_ab over the continuity density, for the fluid."""
    kern = kernels.get(scene.numerics.kernel, scene.dim)
    x, rho, kind = np.asarray(state.x), np.asarray(state.rho), np.asarray(state.kind)
    fl = kind == FLUID
    r2 = ((x[fl][:, None, :] - x[kind != RESERVE][None, :, :]) ** 2).sum(-1)
    w = np.asarray(kern.w(jnp.asarray(r2), scene.numerics.h))
    return scene.particle_mass * w.sum(1) / rho[fl]


@pytest.mark.parametrize("t_end", [0.02, pytest.param(0.1, marks=pytest.mark.slow)])
def test_density_tracks_the_packing_as_the_thrombus_forms(t_end):
    # The pressure that holds fluid out of a dummy wall is the fluid's own: it rises only
    # if a particle's density rises as it is packed closer. With the gradient correction in
    # the continuity equation the density drifted from the packing while platelets were
    # captured (summation over continuity density 0.96-1.02 after 0.02 s, 0.94-1.03 after
    # 0.03 s: experiments/density_drift.py), particles crowded against the wall at low
    # pressure and, over 0.1-0.4 s, passed through it.
    # With plain continuity the density is the summation density up to the density
    # variations themselves (delta = 1 % by the choice of c0), so the ratio stays within
    # twice delta of its lattice value 0.991-1.001; the plasma also stays out of the wall
    # without the reflection guard having to act (it would leave a particle at the surface).
    scene = scenes.vessel(re=0.03, dx=2e-6, dt=None, reserve_columns=12)
    sim = build(scene)
    params = sim.params()
    carry = sim.init(params)
    ratio0 = packing(scene, carry.state)
    carry = sim.advance(carry, params, round(t_end / scene.dt))
    ratio = packing(scene, carry.state)
    delta = scene.fluid.delta
    assert ratio.min() > ratio0.min() - 2 * delta and ratio.max() < ratio0.max() + 2 * delta, (
        ratio.min(),
        ratio.max(),
    )
    s = carry.state
    fl = np.asarray(s.kind) == FLUID
    plasma = fl & ~np.asarray(s.platelet)
    y = np.asarray(s.x)[plasma, 1] - sim.layout.y_lo
    assert np.minimum(y, scene.geometry.width - y).min() > 0.01 * scene.numerics.dx
    assert int(np.asarray(s.activation)[fl].sum()) > 0  # a thrombus did form


@pytest.mark.slow
def test_a_platelet_pulled_to_the_wall_stays_off_it_and_keeps_its_density():
    # At the paper's dx = 1 um the adhesion springs of ~11 injured-wall particles (r0 = 2 dx)
    # sum to a pull whose rest point lies 0.1 um above the wall surface, so platelets of the
    # first rows were pulled onto the surface and held there by the reflection (the one that
    # starts at (74.5, 4.5) um from 2.05 ms on). When the reflection reversed their normal
    # velocity, continuity saw them leave the wall at every step: that platelet expanded to
    # 713 kg/m^3 and the run stopped with Mach > 1 at step 4,832; stopped instead of
    # reversed, it rested on the surface (< 0.01 dx) at 1013 kg/m^3. The wall's repulsion
    # (walls.repulsion) now holds every platelet near the first row (0.49 dx at step 5,000),
    # and every fluid density stays within 3 delta of rho0 (delta = 1 %, the variation c0
    # is chosen for). The paper's adhesion (the model's rests at r0 above the surface), and
    # a platelet placed where that one started.
    scene = scenes.vessel(re=0.01, reserve_columns=12, paper_rules=True)
    sim = build(scene)
    params = sim.params()
    state = sim.initial_state(params)
    start = np.argmin(np.sum((sim.layout.x - np.array([74.5e-6, 4.5e-6])) ** 2, -1))
    state = state._replace(platelet=state.platelet.at[start].set(True))  # the case above
    carry = sim.advance(sim.init(params, state), params, 5000)
    s = carry.state
    fl = np.asarray(s.kind) == FLUID
    y = np.asarray(s.x)[:, 1] - sim.layout.y_lo
    platelet = fl & np.asarray(s.platelet)
    assert y[platelet].min() > 0.3 * scene.numerics.dx, y[platelet].min()
    rho = np.asarray(s.rho)[fl] / scene.fluid.rho0
    assert np.abs(rho - 1.0).max() < 3 * scene.fluid.delta, (rho.min(), rho.max())
