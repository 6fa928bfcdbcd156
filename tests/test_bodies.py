"""Platelets as rigid bodies of k x k particles (``sphjax.physics.bodies``): the projection keeps
each body's momenta, the members stay rigid and whole through the inlet and the outlet, a
one-particle platelet is what it was, and gradients through the bodies are exact."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_fit import TINY as FIT_TINY

import sphjax
from sphjax.analysis import fit, observables
from sphjax.physics import bodies
from sphjax.scene import Platelets, SceneError
from sphjax.state import FLUID, OUTLET

# the small vessel of the gradient tests (20 um x 10 um, injury 5-15 um, springs 10x softer
# than the paper's, ``test_fit``) under the default rules with a random start, so that
# platelets lie on the injury from t = 0; at dx = 1 um its bodies are 2 x 2
TINY = {k: v for k, v in FIT_TINY.items() if k != "paper_rules"} | {"smoothing": 2.5e-7}


def tiny(dx=1e-6, re=0.03, **changes):
    scene = sphjax.scenes.vessel(re=re, dx=dx, dt=None, **TINY)
    pl = dataclasses.replace(scene.platelets, start="random", **changes)
    return scene.replace(platelets=pl)


def _bodies(n=40, k=2, seed=0):
    """n particles, the first 3 k^2 in three bodies, at random positions and velocities."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1e-5, (n, 2))
    v = rng.normal(0, 1e-3, (n, 2))
    body = np.full(n, n, np.int32)
    for b in range(3):
        members = np.arange(b * k * k, (b + 1) * k * k)
        body[members] = members[0]
    return jnp.asarray(x), jnp.asarray(v), jnp.asarray(body)


def test_the_projection_keeps_each_bodys_momentum_and_angular_momentum():
    x, v, body = _bodies()
    period, periodic = jnp.zeros(2), (False, False)
    f = bodies.frame(x, body, period, periodic)
    assert np.array_equal(bodies.frame(x, body, period, periodic, 4).r, f.r)  # k^2 given
    w = bodies.project(f, v, body, 4)
    for b in (0, 4, 8):
        m = np.asarray(body) == b
        p0, p1 = np.sum(np.asarray(v)[m], 0), np.sum(np.asarray(w)[m], 0)
        r = np.asarray(f.r)[m]
        l0 = np.sum(r[:, 0] * np.asarray(v)[m][:, 1] - r[:, 1] * np.asarray(v)[m][:, 0])
        l1 = np.sum(r[:, 0] * np.asarray(w)[m][:, 1] - r[:, 1] * np.asarray(w)[m][:, 0])
        scale = np.abs(np.asarray(v)).max()
        assert np.allclose(p0, p1, rtol=0, atol=1e-14 * scale)
        assert abs(l0 - l1) <= 1e-14 * scale * 1e-5
        # the members move rigidly: no relative velocity along any member pair
        xm, wm = np.asarray(x)[m], np.asarray(w)[m]
        for i in range(len(xm)):
            for j in range(i):
                assert abs(np.dot(xm[i] - xm[j], wm[i] - wm[j])) <= 1e-14 * scale * 1e-5
    assert np.array_equal(np.asarray(w)[12:], np.asarray(v)[12:])  # plasma untouched


def test_a_kick_and_a_drift_give_the_frame_of_their_positions():
    # ``kick`` is ``frame`` and ``project`` from one sum, ``rigidify`` returns the frame of
    # the positions it places: the same quantities regrouped, equal to round-off (positions
    # of 1e-5 m carry 1.7e-21 m per ulp: 1e-20 m is a few ulps of a body's sums; the
    # velocities within ten ulps of their scale)
    x, v, body = _bodies()
    period, periodic = jnp.zeros(2), (False, False)
    f0 = bodies.frame(x, body, period, periodic)
    f, w = bodies.kick(x, v, body, period, periodic, 4)
    assert np.array_equal(f.member, f0.member)
    assert np.allclose(f.centre, f0.centre, rtol=0, atol=1e-20)
    assert np.allclose(f.r, f0.r, rtol=0, atol=1e-20)
    scale = float(np.abs(np.asarray(v)).max())
    assert np.allclose(w, bodies.project(f0, v, body, 4), rtol=0, atol=1e-15 * scale)
    # a drift of 1 ms at the rigid velocities (~1 um) with 10 nm of strain on top
    strain = np.random.default_rng(1).normal(0, 1e-8, x.shape)
    drifted = x + 1e-3 * w + strain
    placed, f1 = bodies.rigidify(drifted, body, f0.r, f, period, periodic, 4)
    again = bodies.frame(placed, body, period, periodic)
    assert np.allclose(f1.centre, again.centre, rtol=0, atol=1e-20)
    assert np.allclose(f1.r, again.r, rtol=0, atol=1e-20)
    assert np.array_equal(np.asarray(placed)[12:], np.asarray(drifted)[12:])  # plasma moved freely


def test_a_platelet_area_that_does_not_tile_is_refused_with_the_spacings_that_do():
    with pytest.raises(SceneError, match=r"whole number of spacings.*dx = 1e-06"):
        sphjax.build(tiny(area=(1.5e-6) ** 2 * 1.4))
    with pytest.raises(SceneError, match="open supply"):
        sphjax.build(tiny(supply="closed"))
    with pytest.raises(SceneError, match="area >= 0"):
        sphjax.build(tiny(area=-1e-12))
    assert Platelets(area=4e-12).side(2e-6) == 1 and Platelets(area=0.0).side(5e-7) == 1
    assert Platelets().side(1e-6) == 2 and Platelets().side(5e-7) == 4


def test_at_2um_a_platelet_is_one_particle_as_before():
    # the default body of (2 um)^2 at dx = 2 um is one particle: no body is compiled and the
    # run is bit-identical to one-particle platelets (area 0)
    runs = []
    for area in (4e-12, 0.0):
        sim = sphjax.build(tiny(dx=2e-6, area=area))
        p = sim.params()
        state = sim.advance(sim.init(p), p, 200).state
        assert state.body is None and state.offset is None
        runs.append(state)
    for a, b in zip(runs[0], runs[1], strict=True):
        if a is not None:
            assert np.array_equal(np.asarray(a), np.asarray(b))


@pytest.fixture(scope="module")
def run_1um():
    sim = sphjax.build(tiny())
    p = sim.params()
    carry = sim.init(p)
    first = carry.state
    carry = sim.advance(carry, p, 1000)
    return sim, first, carry.state


def _groups(state):
    body = np.asarray(state.body)
    n = len(body)
    return {b: np.flatnonzero(body == b) for b in np.unique(body[body < n])}


def test_bodies_stay_rigid_and_whole(run_1um):
    sim, first, state = run_1um
    k2 = 4
    x, off = np.asarray(state.x), np.asarray(state.offset)
    kind, plate = np.asarray(state.kind), np.asarray(state.platelet)
    groups = _groups(state)
    assert len(groups) >= 10
    start = {int(a) for a in _groups(first)}
    entered = [b for b in groups if b not in start]
    assert entered, "no body was formed at the inlet within the run"
    for b, m in groups.items():
        assert len(m) == k2 and plate[b] and np.all(kind[m] == FLUID)
        r = x[m] - x[m].mean(0)
        # the members sit at their body-frame offsets, rotated: distances kept to round-off
        dist = np.linalg.norm(r[:, None] - r[None], axis=-1)
        ref = np.linalg.norm(off[m][:, None] - off[m][None], axis=-1)
        assert np.abs(dist - ref).max() <= 1e-15  # m: round-off of 1e-6 m offsets
    # a platelet flag outside a body is a pending anchor in the fluid or one in a buffer
    n = len(plate)
    lone = plate & (np.asarray(state.body) == n)
    assert np.sum(lone & (kind == FLUID)) <= 2


def test_dissolve_and_nucleate_keep_the_frame_of_the_new_bodies(run_1um):
    # the frame a step carries through its transitions is ``frame`` of the new bodies: a
    # body one of whose members entered the outlet is gone from it, and a pending anchor's
    # new body is in it (to round-off of its centroid's sum, 1e-4 m positions: 1e-20 m)
    sim, _, state = run_1um
    n = state.x.shape[0]
    period, periodic = jnp.zeros(2), (False, False)
    dx = sim.scene.numerics.dx
    fns = bodies.body_fns(sim.scene.platelets.side(dx), dx, period, periodic)
    body = np.asarray(state.body)
    anchors = np.flatnonzero(body == np.arange(n))
    leaving = np.flatnonzero(body == anchors[0])[-1]
    free = np.flatnonzero(
        (np.asarray(state.kind) == FLUID) & ~np.asarray(state.platelet) & (body == n)
    )
    x = np.asarray(state.x)
    # a plasma particle with the most free neighbours becomes a pending anchor
    near = np.sum(np.linalg.norm(x[free][:, None] - x[free][None], axis=-1) <= 2e-6, 1)
    pending = free[np.argmax(near)]
    s = state._replace(
        kind=state.kind.at[leaving].set(OUTLET),
        platelet=state.platelet.at[pending].set(True),
    )
    f = fns.frame(s.x, s.body)
    s, f = fns.nucleate(*fns.dissolve(s, f))
    new_body = np.asarray(s.body)
    assert np.all(new_body[body == anchors[0]] == n)  # dissolved
    assert np.sum(new_body == pending) == 4  # formed
    again = fns.frame(s.x, s.body)
    assert np.array_equal(f.member, again.member)
    assert np.allclose(f.centre, again.centre, rtol=0, atol=1e-19)
    assert np.allclose(f.r, again.r, rtol=0, atol=1e-19)


def test_the_thrombus_counts_bodies(run_1um):
    sim, _, state = run_1um
    hard = observables.thrombus(state, sim.layout, sim.params(), persist=0.0)
    n_bodies = len(_groups(state))
    assert 0 < hard["thrombus"] <= n_bodies
    # the differentiable measures are the reported ones on bodies too: the same members,
    # the same centres (round-off of the same arithmetic)
    smooth = observables.differentiable(state, sim.layout, sim.params(), persist=0.0)
    assert float(smooth["count"]) == hard["thrombus"]
    for name in ("robust_height", "thickness"):
        assert float(smooth[name]) == pytest.approx(hard[name], rel=1e-12), name


@pytest.mark.slow  # ~45 s: two compiles of 600 steps at dx = 1 um and seven forward runs
def test_the_gradient_through_the_bodies_matches_finite_differences():
    # 1.5e11 platelets per m^2 (60 % of the lattice's blocks at t = 0), so that bodies bond
    # within the 600 steps and K_ag moves the loss
    sim = sphjax.build(tiny(density=1.5e11))
    p = sim.params()
    steps = 600
    times = [steps // 2 * sim.scene.dt, steps * sim.scene.dt]
    probe = jax.jit(fit.make_loss(sim, times, [0.0, 0.0]))
    _, aux = probe(p)
    assert not bool(aux.overflow)
    target = 1.1 * np.asarray(aux.values)
    dx = sim.scene.numerics.dx
    loss = fit.make_loss(sim, times, target)
    (value, aux), g = jax.jit(jax.value_and_grad(loss, has_aux=True))(p)
    assert aux.final.body is not None
    assert observables.thrombus(aux.final, sim.layout, p)["adhered"] >= 1

    def value_at(q):
        h = np.asarray(probe(q)[1].values)
        return np.mean(((h - target) / dx) ** 2)

    assert np.isclose(value_at(p), float(value), rtol=1e-12)
    # relative step: the loss curves in d_ad on the springs' taper (the central difference
    # is 4.8305e-4 at 1e-3, 4.8456e-4 at 1e-4, 4.8427e-4 at 1e-5, 4.8422e-4 at 1e-6), so
    # the step is small; round-off, ~1e-16 L / eps, stays below 1e-6 of each difference
    eps = 1e-6
    for name in ("K_ad", "K_ag", "d_ad"):
        p0 = float(getattr(p, name))
        plus = value_at(p._replace(**{name: jnp.asarray(p0 * (1 + eps))}))
        minus = value_at(p._replace(**{name: jnp.asarray(p0 * (1 - eps))}))
        fd = (plus - minus) / (2 * eps)
        ad = float(getattr(g, name)) * p0
        assert abs(ad) > 1e-6 * float(value), (name, ad, float(value))
        assert abs(ad - fd) <= 1e-4 * abs(fd), (name, ad, fd)
