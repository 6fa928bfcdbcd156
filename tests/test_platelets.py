"""Platelet springs and activation (paper Eqs. 6-7) on small hand-built configurations.

Each test calls the spring pass of ``sphjax.platelets`` once on a few particles placed by
hand, so the expected forces follow from Eqs. 6-7 directly: a = K (|r| - r0) n for
|r| <= d, zero beyond.
"""

import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import platelets, scenes
from sphjax.lattice import Layout
from sphjax.state import FLUID, INLET, WALL, State

UM = 1e-6
SCENE = scenes.vessel()  # the paper's parameters: K_ad 9e9, K_ag 4.5e9, d 3 um, r0 2 um
P = SCENE.params._replace(inlet_velocity=0.0).asarrays()


def configuration(points, kind=None, platelet=None, injured=None, activation=None):
    """A layout and state of the given particles (um); wall particles have kind WALL."""
    x = np.asarray(points, float) * UM
    n = len(x)
    kind = np.full(n, FLUID, np.int32) if kind is None else np.asarray(kind, np.int32)
    platelet = np.asarray(platelet if platelet is not None else kind != WALL, bool)
    injured = np.zeros(n, bool) if injured is None else np.asarray(injured, bool)
    lay = Layout(
        x=x,
        kind=kind,
        wall_side=np.where(kind == WALL, 1, 0).astype(np.int8),
        injured=injured,
        platelet=platelet & (kind != WALL),
        extent=np.array([60 * UM, 40 * UM]),
        x_in=0.0,
        x_out=60 * UM,
        y_lo=0.0,
        y_hi=40 * UM,
    )
    act = np.zeros(n) if activation is None else np.asarray(activation, float)
    z2, z1 = jnp.zeros((n, 2)), jnp.zeros(n)
    state = State(
        x=jnp.asarray(x),
        v=z2,
        rho=z1 + 1000.0,
        acc=z2,
        drho=z1,
        bsum=jnp.zeros((n, 6)),
        moment=jnp.zeros((n, 3)),
        kind=jnp.asarray(kind),
        platelet=jnp.asarray(lay.platelet),
        activation=jnp.asarray(act),
        t=jnp.asarray(0.0),
        step=jnp.asarray(0, jnp.int32),
    )
    return lay, state


def springs(lay, state, params=P):
    fns = platelets.platelet_fns(SCENE, lay)
    pairs = fns.allocate(state.x)
    acc, act = fns.forces(state, pairs, params)
    return np.asarray(acc), np.asarray(act)


def test_pair_forces_sum_to_zero():
    # a cluster of platelets, half activated, at distances on both sides of r0 and d
    rng = np.random.default_rng(1)
    pts = rng.uniform(10, 20, size=(12, 2))
    act = (np.arange(12) % 2).astype(float)
    lay, state = configuration(pts, activation=act)
    acc, _ = springs(lay, state)
    assert np.count_nonzero(np.abs(acc).sum(1)) >= 4  # springs do act in this cluster
    # equal masses: Newton's third law makes the accelerations sum to zero (round-off of
    # K (r - r0) ~ 1e4 m/s^2 in float64: 1e-11 m/s^2)
    assert np.abs(acc.sum(0)).max() < 1e-9 * np.abs(acc).max()


def test_aggregation_spring_follows_eq7():
    # activated platelet at the origin, a resting one 2.5 um to the right: stretched 0.5 um
    lay, state = configuration([[10, 10], [12.5, 10]], activation=[1, 0])
    acc, act = springs(lay, state)
    expected = 4.5e9 * 0.5 * UM  # K_ag (|r| - r0)
    np.testing.assert_allclose(acc[0], [expected, 0], rtol=1e-12)
    np.testing.assert_allclose(acc[1], [-expected, 0], rtol=1e-12)
    assert act[1] == 1.0  # within d_ag of an activated platelet: activated
    # compressed below r0 the spring pushes apart
    lay, state = configuration([[10, 10], [11.5, 10]], activation=[1, 0])
    acc, _ = springs(lay, state)
    assert acc[0, 0] == pytest.approx(-4.5e9 * 0.5 * UM, rel=1e-12)


def test_adhesion_to_injured_wall_activates():
    # injured wall particle at the origin; platelet 2.5 um above it; a plasma particle and a
    # platelet above a healthy wall particle at the same distance
    pts = [[10, -0.5], [10, 2.0], [30, -0.5], [30, 2.0], [12, 1.0]]
    kind = [WALL, FLUID, WALL, FLUID, FLUID]
    lay, state = configuration(
        pts,
        kind=kind,
        platelet=[False, True, False, True, False],
        injured=[True, False, False, False, False],
    )
    acc, act = springs(lay, state)
    np.testing.assert_allclose(acc[1], [0, -9.0e9 * 0.5 * UM], rtol=1e-12)  # K_ad (r - r0)
    assert act[1] == 1.0
    assert act[3] == 0.0 and np.all(acc[3] == 0)  # healthy wall: nothing
    assert act[4] == 0.0 and np.all(acc[4] == 0)  # plasma: never
    assert np.all(acc[0] == 0)  # the wall does not move


def test_activation_rules():
    # wall at x = 10; platelets at heights 2 (adheres), 4.5 (2.5 from it), 7.7 (3.2 from that)
    pts = [[10, -0.5], [10, 2.0], [10, 4.5], [10, 7.7], [12, 2.0]]
    kind = [WALL, FLUID, FLUID, FLUID, FLUID]
    lay, state = configuration(
        pts,
        kind=kind,
        platelet=[False, True, True, True, False],
        injured=[True, False, False, False, False],
    )
    _, act = springs(lay, state)
    np.testing.assert_array_equal(act, [0, 1, 0, 0, 0])  # one hop per pass
    _, act = springs(lay, state._replace(activation=jnp.asarray(act)))
    np.testing.assert_array_equal(act, [0, 1, 1, 0, 0])  # within d_ag of an activated one
    _, act = springs(lay, state._replace(activation=jnp.asarray(act)))
    np.testing.assert_array_equal(act, [0, 1, 1, 0, 0])  # 3.2 um > d_ag: never
    # two resting platelets within d_ag neither attract nor activate each other
    lay, state = configuration([[10, 10], [12.5, 10]])
    acc, act = springs(lay, state)
    assert np.all(acc == 0) and np.all(act == 0)
    # a platelet in the inlet buffer is not yet in the vessel: no spring, no activation
    lay, state = configuration([[10, 10], [12.5, 10]], kind=[FLUID, INLET], activation=[1, 0])
    acc, act = springs(lay, state)
    assert np.all(acc == 0) and act[1] == 0


def test_activation_is_permanent():
    lay, state = configuration([[10, 10], [30, 10]], activation=[1, 0])
    _, act = springs(lay, state)
    np.testing.assert_array_equal(act, [1, 0])


def test_bond_breaks_beyond_cutoff():
    d = 3.0
    for r, on in [(d - 1e-3, True), (d + 1e-3, False), (4.0, False)]:
        lay, state = configuration([[10, 10], [10 + r, 10]], activation=[1, 1])
        acc, _ = springs(lay, state)
        if on:  # just inside: the full K_ag (d - r0) pull
            assert acc[0, 0] == pytest.approx(4.5e9 * (r - 2.0) * UM, rel=1e-12)
        else:
            assert np.all(acc == 0)
    # adhesion the same at d_ad
    for r, on in [(d - 1e-3, True), (d + 1e-3, False)]:
        lay, state = configuration(
            [[10, -0.5], [10, r - 0.5]], kind=[WALL, FLUID], injured=[True, False]
        )
        acc, act = springs(lay, state)
        assert (acc[1, 1] != 0) == on and act[1] == float(on)


def test_smooth_cutoff_is_continuous_and_tends_to_hard():
    w = 0.05 * UM
    smooth = P._replace(smoothing=jnp.asarray(w))
    pull = []
    for r in np.linspace(2.9, 3.1, 21):
        lay, state = configuration([[10, 10], [10 + r, 10]], activation=[1, 1])
        acc, _ = springs(lay, state, smooth)
        pull.append(acc[0, 0])
    pull = np.asarray(pull)
    # logistic step of width 0.05 um sampled every 0.01 um: neighbours differ by < 6 % of the
    # peak pull (the hard rule jumps by 100 %)
    assert np.abs(np.diff(pull)).max() < 0.06 * pull.max()
    # 0.1 um = 2 widths beyond d: sigmoid(-2) = 0.12 of the stretched pull K (r - r0)
    assert pull[-1] == pytest.approx(4.5e9 * 1.1 * UM / (1 + np.exp(2.0)), rel=1e-9)
