"""Platelet springs and activation (paper Eqs. 6-7) on small hand-built configurations.

Each test calls the spring pass of ``sphjax.physics.platelets`` once on a few particles placed by
hand, so the expected forces follow from Eqs. 6-7 directly: a = K (|r| - r0) n for
|r| <= d, zero beyond; with ``Params.smoothing`` w, a = K (|r| - r0) phi(|r|) n with the
taper phi of ``platelets.taper``.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import scenes
from sphjax.numerics import backend, native
from sphjax.numerics.lattice import Layout
from sphjax.physics import platelets
from sphjax.physics.lumen import Lumen
from sphjax.state import FLUID, INLET, WALL, State

UM = 1e-6
SCENE = scenes.vessel()  # the paper's parameters: K_ad 9e9, K_ag 4.5e9, d 3 um, r0 2 um
PAPER = scenes.vessel(paper_rules=True)  # adhesion to every injured wall particle within d_ad
P = SCENE.params._replace(inlet_velocity=0.0).asarrays()


N_PAD, SUBSET_PAD = 64, 48  # one array shape for every small test: each op compiles once


def configuration(points, kind=None, platelet=None, injured=None, activation=None, span=None):
    """A layout and state of the given particles (um); wall particles have kind WALL.

    Small sets are padded to N_PAD particles (resting platelets, then plasma, 10 um apart
    far above everything: they take part in nothing) so that every test reuses one shape.
    ``span``: the injured segment (um) of the wall surface y = 0, for surface adhesion.
    """
    x = np.asarray(points, float) * UM
    n = len(x)
    kind = np.full(n, FLUID, np.int32) if kind is None else np.asarray(kind, np.int32)
    platelet = np.asarray(platelet if platelet is not None else kind != WALL, bool)
    injured = np.zeros(n, bool) if injured is None else np.asarray(injured, bool)
    activation = np.zeros(n) if activation is None else np.asarray(activation, float)
    if n <= N_PAD:
        extra = N_PAD - n
        n_plate = max(SUBSET_PAD - int(np.sum(platelet & (kind != WALL)) + np.sum(injured)), 0)
        far = np.stack([np.arange(extra) * 10.0 * UM, np.full(extra, 500 * UM)], -1)
        x = np.concatenate([x, far])
        kind = np.concatenate([kind, np.full(extra, FLUID, np.int32)])
        platelet = np.concatenate([platelet, np.arange(extra) < n_plate])
        injured = np.concatenate([injured, np.zeros(extra, bool)])
        activation = np.concatenate([activation, np.zeros(extra)])
        n = N_PAD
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
        lumen=Lumen(0.0, 40 * UM),
        injury=None if span is None else (span[0] * UM, span[1] * UM),
    )
    z2, z1 = jnp.zeros((n, 2)), jnp.zeros(n)
    state = State(
        x=jnp.asarray(x),
        v=z2,
        rho=z1 + 1000.0,
        acc=z2,
        drho=z1,
        bsum=jnp.zeros((n, 6)),
        moment=jnp.zeros((n, 3)),
        grad_rho=z2,
        kind=jnp.asarray(kind),
        platelet=jnp.asarray(lay.platelet),
        activation=jnp.asarray(activation),
        hops=jnp.full(n, platelets.LINK_CAP, jnp.int32),
        linked_since=jnp.full(n, jnp.inf),
        contact=jnp.full(n, jnp.inf),
        t=jnp.asarray(0.0),
        step=jnp.asarray(0, jnp.int32),
        seed=jnp.asarray(0, jnp.uint32),
    )
    return lay, state


def springs(lay, state, params=P, scene=PAPER, pair_backend=backend.XLA):
    """One spring pass over the platelet list (every pair of the platelet/injured-wall subset
    within the list radius, found by brute force), on ``pair_backend``."""
    fns = platelets.platelet_fns(scene, lay, pair_backend)
    acc, act = fns.forces(state, fns.allocate(state.x, 0, state.platelet), params)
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
    np.testing.assert_array_equal(act[:5], [0, 1, 0, 0, 0])  # one hop per pass
    _, act = springs(lay, state._replace(activation=jnp.asarray(act)))
    np.testing.assert_array_equal(act[:5], [0, 1, 1, 0, 0])  # within d_ag of an activated one
    _, act = springs(lay, state._replace(activation=jnp.asarray(act)))
    np.testing.assert_array_equal(act[:5], [0, 1, 1, 0, 0])  # 3.2 um > d_ag: never
    # two resting platelets within d_ag neither attract nor activate each other
    lay, state = configuration([[10, 10], [12.5, 10]])
    acc, act = springs(lay, state)
    assert np.all(acc == 0) and np.all(act == 0)
    # a platelet in the inlet buffer is not yet in the vessel: no spring, no activation
    lay, state = configuration([[10, 10], [12.5, 10]], kind=[FLUID, INLET], activation=[1, 0])
    acc, act = springs(lay, state)
    assert np.all(acc == 0) and act[1] == 0


def test_activation_is_permanent():
    # an activated platelet 2.5 um from a resting one activates it (within d_ag = 3 um);
    # the pair then pulled 20 um apart, the bond is gone (no force) but both stay activated
    lay, state = configuration([[10, 10], [12.5, 10]], activation=[1, 0])
    _, act = springs(lay, state)
    np.testing.assert_array_equal(act[:2], [1, 1])
    lay, state = configuration([[10, 10], [30, 10]], activation=act[:2])
    acc, act = springs(lay, state)
    assert np.all(acc[:2] == 0)
    np.testing.assert_array_equal(act[:2], [1, 1])


def test_bond_breaks_beyond_cutoff():
    # activated pairs 20 um apart, stretched to just inside d, just beyond it, and far beyond
    seps = [3.0 - 1e-3, 3.0 + 1e-3, 4.0]
    pts = [[10 + 20 * k + dr * side, 10] for k, dr in enumerate(seps) for side in (0, 1)]
    lay, state = configuration(pts, activation=np.ones(len(pts)))
    acc, _ = springs(lay, state)
    assert acc[0, 0] == pytest.approx(4.5e9 * (seps[0] - 2.0) * UM, rel=1e-12)  # K_ag (r - r0)
    assert np.all(acc[2:] == 0)  # the bond broke: no force past d_ag
    # adhesion the same at d_ad: platelets 3 um -/+ 1e-3 um from an injured wall particle
    pts = [[10, -0.5], [10, 2.5 - 1e-3], [30, -0.5], [30, 2.5 + 1e-3]]
    lay, state = configuration(pts, kind=[WALL, FLUID] * 2, injured=[True, False] * 2)
    acc, act = springs(lay, state)
    assert acc[1, 1] == pytest.approx(-9.0e9 * (1.0 - 1e-3) * UM, rel=1e-12)
    assert act[1] == 1.0 and act[3] == 0.0 and np.all(acc[3] == 0)


W = 0.25 * UM  # taper width of these tests (that of experiments/grad_horizon.py)


def edge_configuration(seps, heights):
    """Pairs of an activated and a resting platelet at separations ``seps`` (um), the pairs
    20 um apart, and resting platelets at ``heights`` (um) above the injured surface y = 0,
    10 um apart."""
    pairs = [
        [10 + 20 * (k % 5) + dr * side, 30 + 20 * (k // 5)]
        for k, dr in enumerate(seps)
        for side in (0, 1)
    ]
    above = [[5 + 10 * k, h] for k, h in enumerate(heights)]
    act = [1.0, 0.0] * len(seps) + [0.0] * len(above)
    lay, state = configuration(pairs + above, activation=act, span=(0, 120))
    return lay._replace(extent=np.array([120 * UM, 120 * UM])), state


def edge_springs(w, seps, pair_backend=backend.XLA):
    """(aggregation pull on the activated platelet of each pair towards its partner, the
    partners' activations, adhesion pull of each platelet at those heights towards the
    surface, their activations): one spring pass at taper width ``w`` (m)."""
    lay, state = edge_configuration(seps, seps)
    acc, act = springs(lay, state, P._replace(smoothing=jnp.asarray(w)), SCENE, pair_backend)
    n, above = 2 * len(seps), slice(2 * len(seps), 3 * len(seps))
    return acc[0:n:2, 0], act[1:n:2], -acc[above, 1], act[above]


@pytest.mark.parametrize("w", [W, 1e-12])
def test_taper_is_one_inside_its_edge_and_zero_from_the_cutoff_on(w):
    d = 3.0 * UM
    inside = np.linspace(0.0, d - w, 1001)
    beyond = d + np.concatenate([[0.0], np.logspace(-30, -5, 200)])
    edge = np.linspace(d - w, d, 101)[1:-1]
    assert np.all(np.asarray(platelets.taper(inside, d, w)) == 1.0)
    assert np.all(np.asarray(platelets.taper(beyond, d, w)) == 0.0)
    phi = np.asarray(platelets.taper(edge, d, w))
    assert np.all((phi > 0) & (phi < 1)) and np.all(np.diff(phi) < 0)
    # w = 0: the hard indicator r <= d itself
    hard = np.asarray(platelets.taper(np.concatenate([inside, beyond]), d, 0.0))
    np.testing.assert_array_equal(hard, np.concatenate([inside, beyond]) <= d)


def test_tapered_force_and_its_slope_are_continuous_across_both_edges():
    # separations (and heights above the injured surface) 1e-12 relative inside and
    # outside d - w and d
    d, r0, eps = 3.0, 2.0, 1e-12
    edges = [d - W / UM, d]
    seps = [e * (1 + side * eps) for e in edges for side in (-1, 1)]
    pull, act_ag, lift, act_ad = edge_springs(W, seps)
    for force, act, K in ((pull, act_ag, 4.5e9), (lift, act_ad, 9.0e9)):
        assert force[0] == pytest.approx(K * (d - W / UM - r0) * UM, rel=1e-10)  # hard value
        assert force[3] == 0.0  # beyond d: no tail
        jumps = np.abs(force[[1, 3]] - force[[0, 2]])
        assert np.all(jumps <= 1e-9 * K * (d - r0) * UM), jumps  # the hard rule's is 100 %
        assert act[0] == 1.0 and act[3] == 0.0
        assert np.all(np.abs(act[[1, 3]] - act[[0, 2]]) < 1e-9)
    # phi' -> 0 at both edges, so the force's slope is continuous too (max |phi'| = 1.5 / w)
    slope = jax.vmap(jax.grad(platelets.taper), (0, None, None))(jnp.asarray(seps) * UM, d * UM, W)
    assert np.all(np.abs(np.asarray(slope)) <= 1e-9 / W)
    # the hard rule jumps by the whole K (d - r0) at d
    hard = edge_springs(0.0, seps)[0]
    assert hard[2] - hard[3] == pytest.approx(4.5e9 * (d - r0) * UM, rel=1e-9)


def test_narrow_taper_is_the_hard_rule_away_from_the_cutoff():
    # w = 1e-12 m: every separation and height is at least 1e-4 um = 1e8 w from d
    seps = [1.5, 2.5, 2.9, 2.99, 2.9999, 3.0001, 3.01, 3.1]
    narrow = edge_springs(1e-12, seps)
    hard = edge_springs(0.0, seps)
    for a, b in zip(narrow, hard, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.all(hard[0][:5] != 0) and np.all(hard[0][5:] == 0)  # bonds act, then break


@pytest.mark.skipif(not native.available(), reason="no C++ compiler here")
def test_compiled_taper_matches_xla_across_the_edge():
    # 12 separations through the edge, 2.7 ... 3.05 um (w = 0.25 um): the C++ kernel's
    # aggregation forces and activations to round-off of the largest (1e-12)
    seps = np.linspace(2.7, 3.05, 12)
    xla = edge_springs(W, seps)
    compiled = edge_springs(W, seps, backend.NATIVE)
    assert np.count_nonzero((xla[1] > 0) & (xla[1] < 1)) >= 6  # most lie on the edge
    for a, b in zip(xla, compiled, strict=True):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * np.max(np.abs(a)))


def test_list_holds_a_packed_thrombus():
    # allocated on scattered platelets (10 um apart), the list's rows must still hold every
    # pair once they pack at the spring length r0 on the injured wall (a grown thrombus);
    # the compacted list holds them too, grown as the runner grows it if need be
    wall = [[x, -0.5 - k] for x in np.arange(0.0, 40.0) for k in range(4)]
    grid = [[5 + 2.0 * i + (j % 2), 1.0 + np.sqrt(3.0) * j] for j in range(4) for i in range(10)]
    scattered = [[5 + 10.0 * (k % 8), 30 + 10.0 * (k // 8)] for k in range(40)]
    kind = [WALL] * len(wall) + [FLUID] * 40
    injured = [True] * len(wall) + [False] * 40
    lay, state = configuration(wall + scattered, kind=kind, injured=injured)
    lay = lay._replace(extent=np.array([80 * UM, 90 * UM]))
    fns = platelets.platelet_fns(PAPER, lay)
    packed = state.x.at[len(wall) : len(wall) + 40].set(jnp.asarray(grid) * UM)
    extra = 0
    while bool(fns.rebuild(packed, fns.allocate(state.x, extra), state.platelet).overflow):
        extra = max(4, 2 * extra)  # as Simulation._grow
    assert extra <= 64
    rebuilt = fns.rebuild(packed, fns.allocate(state.x, extra), state.platelet)
    # every pair within the list radius is listed (against a distance matrix)
    sub = np.concatenate([np.asarray(rebuilt.members), np.flatnonzero(lay.injured)])
    got = {
        tuple(sorted(sub[[a, b]]))
        for a, b in zip(rebuilt.i, rebuilt.j, strict=True)
        if a < len(sub)
    }
    x = np.asarray(packed)
    real = np.flatnonzero(lay.platelet | lay.injured)
    radius = fns.cutoff + SCENE.numerics.skin * SCENE.numerics.dx
    want = {
        (a, b)
        for a in real
        for b in real
        if a < b
        and not (lay.injured[a] and lay.injured[b])
        and np.sum((x[a] - x[b]) ** 2) <= radius**2
    }
    assert got == want
