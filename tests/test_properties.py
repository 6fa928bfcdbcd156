"""Property-based checks (hypothesis) of the invariants the discretisation is built on.

- kernels integrate to one and are radial (W(x_ab) = W(x_ba), grad_a W_ab = -grad_b W_ba)
  for any smoothing length;
- every pair contribution to a is mirrored on b, so in a periodic scene the total force
  sum_a m_a a_a vanishes to round-off for any configuration, corrected SPH included;
- particles are never created or destroyed: with inflow the inlet buffer stays full and
  fluid + outlet + parked particles keep their number, so the mass N m is exact.
"""

import functools

import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sphjax import scenes
from sphjax.physics import kernels
from sphjax.running.simulation import build
from sphjax.state import FLUID, INLET, OUTLET, RESERVE, WALL

FEW = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])

lengths = st.floats(1e-7, 1e-2)  # smoothing lengths from 0.1 um to 1 cm


@FEW
@given(h=lengths, name=st.sampled_from(sorted(kernels.KERNELS)))
def test_kernel_normalised_for_any_h(h, name):
    k = kernels.get(name)
    r = np.linspace(0.0, 2.0 * h, 40001)
    w = np.asarray(k.w(jnp.asarray(r**2), h))
    # trapezoid rule on a C1/C2 kernel with 40k points: error ~ (2/40000)^2, far below 1e-7
    assert abs(np.trapezoid(w * 2 * np.pi * r, r) - 1.0) < 1e-7
    assert float(k.w(jnp.asarray((2.0 * h * (1 + 1e-9)) ** 2), h)) == 0.0  # compact support


@FEW
@given(
    h=lengths,
    name=st.sampled_from(sorted(kernels.KERNELS)),
    q=st.floats(0.0, 2.5),
    angle=st.floats(0.0, 2 * np.pi),
    turn=st.floats(0.0, 2 * np.pi),
)
def test_kernel_radial_and_gradient_antisymmetric(h, name, q, angle, turn):
    k = kernels.get(name)
    dr = q * h * np.array([np.cos(angle), np.sin(angle)])
    rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    r2 = jnp.asarray(dr @ dr)
    r2_turned = jnp.asarray((rot @ dr) @ (rot @ dr))
    # radial: a rotation changes r2 only by rounding, W by a few ulps of its scale
    scale = float(k.w(jnp.asarray(0.0), h))
    assert abs(float(k.w(r2, h)) - float(k.w(r2_turned, h))) <= 1e-12 * scale
    grad_ab = dr * float(k.f(r2, h))
    grad_ba = -dr * float(k.f(jnp.asarray((-dr) @ (-dr)), h))
    assert np.array_equal(grad_ab, -grad_ba)


@functools.cache
def taylor_green(kernel: str, h_ratio: float):
    sim = build(scenes.taylor_green(16, kernel=kernel, h_ratio=h_ratio))
    return sim, sim.params()


@settings(max_examples=5, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    jitter=st.floats(0.0, 0.3),
    case=st.sampled_from([("cubic", 1.3), ("wendland", 2.0)]),
)
def test_total_force_vanishes_in_periodic_scene(seed, jitter, case):
    sim, params = taylor_green(*case)
    rng = np.random.default_rng(seed)
    s0 = sim.initial_state(params)
    dx, u = sim.scene.numerics.dx, sim.scene.scales.velocity
    n = sim.n_particles
    x = np.asarray(s0.x) + jitter * dx * rng.uniform(-1, 1, (n, 2))
    v = np.asarray(s0.v) + 0.5 * u * rng.standard_normal((n, 2))
    rho = np.asarray(s0.rho) * (1 + 0.01 * rng.uniform(-1, 1, n))
    state = s0._replace(
        x=jnp.asarray(np.mod(x, sim.layout.extent)), v=jnp.asarray(v), rho=jnp.asarray(rho)
    )
    acc = np.asarray(sim.init(params, state).state.acc)  # two full passes (lagged sums too)
    m = sim.scene.particle_mass
    total = np.abs(np.sum(m * acc, axis=0))
    scale = np.sum(np.abs(m * acc))
    # pairwise cancellation leaves only summation round-off: ~ sqrt(pairs) eps << 1e-12
    assert np.all(total <= 1e-12 * scale), (total, scale)
    assert scale > 0


@functools.cache
def short_vessel():
    # re = 0.4: fast enough inflow that particles cross the inlet and outlet within 100s of steps
    scene = scenes.vessel(
        re=0.4,
        length=40e-6,
        injury_start=10e-6,
        injury_length=20e-6,
        dx=2e-6,
        dt=None,
        platelet_density=None,
    )
    sim = build(scene)
    return sim, sim.init()


def counts(kind):
    kind = np.asarray(kind)
    return {k: int(np.count_nonzero(kind == k)) for k in (FLUID, WALL, INLET, OUTLET, RESERVE)}


@settings(max_examples=3, deadline=None)
@given(steps=st.integers(250, 500), speed=st.floats(0.6, 1.0))
def test_inflow_conserves_particles_and_mass(steps, speed):
    sim, carry = short_vessel()
    params = sim.params(inlet_velocity=speed * float(sim.scene.params.inlet_velocity))
    before = counts(carry.state.kind)
    kind = sim.advance(carry, params, steps).state.kind
    after = counts(kind)
    # the first inlet column (half a spacing upstream) crosses within ~150 steps at 0.6 U
    assert np.any(np.asarray(kind) != np.asarray(carry.state.kind))
    # the walls are the same particles; the inlet buffer holds as many as before (one
    # refilled from the park for each that entered the vessel); the park takes what left
    was, now = np.asarray(carry.state.kind), np.asarray(kind)
    assert np.array_equal(was == WALL, now == WALL) and after[INLET] == before[INLET]
    entered = np.count_nonzero((was == INLET) & (now != INLET))
    refilled = np.count_nonzero((was != INLET) & (now == INLET))
    assert entered == refilled > 0
