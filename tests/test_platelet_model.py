"""The thrombus model: surface adhesion, links, the open supply, the quiet start, events.

Hand-built configurations with known answers, and short runs of the vessel at dx = 2 um.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_platelets import SCENE, UM, configuration, springs

from sphjax import scenes
from sphjax.analysis import events, observables
from sphjax.numerics import draws
from sphjax.physics import inflow, platelets
from sphjax.physics.lumen import to_segment
from sphjax.running.simulation import build
from sphjax.state import FLUID, INLET, OUTLET, RESERVE

P = SCENE.params._replace(inlet_velocity=0.0).asarrays()
SURFACE = dict(params=P, scene=SCENE)


def test_surface_adhesion_is_one_spring_to_the_nearest_point():
    # injury from x = 0 to 20 um on y = 0: a platelet 2.5 um above its middle, one beyond its
    # end (nearest point: the end), one 3.2 um above it (beyond d_ad) and a plasma particle
    pts = [[10, 2.5], [22, 1.0], [5, 3.2], [15, 1.0]]
    lay, state = configuration(pts, platelet=[True, True, True, False], span=(0, 20))
    acc, act = springs(lay, state, **SURFACE)
    np.testing.assert_allclose(acc[0], [0, -9.0e9 * 0.5 * UM], rtol=1e-12)  # K_ad (r - r0)
    r = np.hypot(2.0, 1.0)  # to the segment's end (20, 0)
    np.testing.assert_allclose(acc[1], 9.0e9 * (r - 2.0) * UM * np.array([-2, -1]) / r, rtol=1e-12)
    np.testing.assert_array_equal(act[:4], [1, 1, 0, 0])
    assert np.all(acc[2:4] == 0)


def _rest_and_pull_off(dx, paper=False):
    heights = np.linspace(0.5, 3.5, 301) * UM  # every 0.01 um
    return observables.adhesion(build(scenes.vessel(dx=dx, dt=None, paper_rules=paper)), heights)


@pytest.mark.parametrize("dx", [pytest.param(0.5e-6, marks=pytest.mark.slow), 1e-6, 2e-6])
def test_rest_height_and_pull_off_do_not_depend_on_dx(dx):
    # one spring to the surface: rest at r0 = 2 um, pulled off by K_ad (d_ad - r0) = 9e3 m/s^2
    # at every dx, to 1 % (the heights are sampled every 0.01 um; the 5 % of the model's
    # claim is met with room)
    rest, pull = _rest_and_pull_off(dx)
    assert rest == pytest.approx(2.0 * UM, rel=0.01)
    assert pull == pytest.approx(9.0e9 * 1.0 * UM, rel=0.01)


def test_paper_adhesion_depends_on_dx():
    # the paper's rule (a spring to each injured wall particle within d_ad): what the
    # surface spring fixes, measured: the pull-off grows by far more than 5 % from dx = 2 to
    # 0.5 um
    pulls = [_rest_and_pull_off(dx, paper=True)[1] for dx in (2e-6, 0.5e-6)]
    assert pulls[1] > 2.0 * pulls[0]


def _hops_by_breadth_first(points, adhered, d):
    """Graph distance (bonds <= d) from the adhered points; LINK_CAP where unreachable."""
    near = np.sum((points[:, None] - points[None]) ** 2, -1) <= d**2
    hops = np.where(adhered, 0, platelets.LINK_CAP)
    for k in range(1, len(points)):
        nxt = near[hops == k - 1].any(0) & (hops == platelets.LINK_CAP)
        hops[nxt] = k
    return hops


def test_links_follow_chains_of_bonds_and_break():
    # a chain of 6 up from the injury (2.5 um steps), a branch, and a cluster floating apart
    chain = [[10, 2.0 + 2.5 * k] for k in range(6)]
    branch = [[12.5, 2.0 + 2.5 * 3], [15.0, 2.0 + 2.5 * 3]]
    apart = [[40, 20], [42, 20], [44, 21]]
    pts = chain + branch + apart
    lay, state = configuration(pts, activation=np.ones(len(pts)), span=(0, 30))
    fns = platelets.platelet_fns(SCENE, lay)
    state = state._replace(kind=state.kind.at[len(pts) :].set(RESERVE))  # padding out of play
    pairs = fns.allocate(state.x, 0, state.platelet)
    link = jax.jit(fns.link)
    for _ in range(12):
        state = link(state, pairs, P)
    x = np.asarray(state.x)[: len(pts)]
    gap = np.asarray(to_segment(x, lay.injury, 0.0))
    want = _hops_by_breadth_first(x, np.sum(gap**2, -1) <= (3 * UM) ** 2, 3 * UM)
    np.testing.assert_array_equal(np.asarray(state.hops)[: len(pts)], want)
    assert want[5] == 5 and want[7] == 5 and np.all(want[8:] == platelets.LINK_CAP)
    # break the chain above its third platelet: the part above is unlinked within LINK_CAP
    # steps, the rest keeps its values and its time of linking
    moved = state.x.at[3:8, 0].add(30 * UM)
    state = state._replace(x=moved, t=jnp.asarray(1.0))
    pairs = fns.rebuild(moved, pairs, state.platelet)
    for _ in range(platelets.LINK_CAP):
        state = link(state, pairs, P)
    hops = np.asarray(state.hops)[: len(pts)]
    np.testing.assert_array_equal(hops[:3], [0, 1, 2])
    assert np.all(hops[3:] == platelets.LINK_CAP)
    assert np.all(np.asarray(state.linked_since)[:3] == 0.0)
    assert np.all(np.isinf(np.asarray(state.linked_since)[3:8]))


def test_thrombus_measures_on_a_hand_built_thrombus():
    # injury 0 ... 30 um; ten platelets held for 5 ms: a column of 4 at x = 10 (heights 2, 4,
    # 6, 8), a column of 5 at x = 20 (2 ... 10) and one at x = 21 height 12, plus a platelet
    # linked only 1 ms ago at height 14 (not yet part of the thrombus) and a free one
    held = [[10, 2.0 * k] for k in range(1, 5)] + [[20, 2.0 * k] for k in range(1, 6)]
    held += [[21, 12.0]]
    pts = held + [[21, 14.0], [50, 10.0]]
    n = len(pts)
    lay, state = configuration(pts, activation=np.ones(n), span=(0, 30))
    hops = np.full(len(state.kind), platelets.LINK_CAP)
    hops[: n - 1] = 1
    since = np.full(len(state.kind), np.inf)
    since[: n - 2], since[n - 2] = 0.0, 4e-3
    state = state._replace(
        hops=jnp.asarray(hops, jnp.int32), linked_since=jnp.asarray(since), t=jnp.asarray(5e-3)
    )
    obs = observables.thrombus(state, lay, P, persist=3e-3)
    heights = np.array([p[1] for p in held]) * UM
    assert obs["thrombus"] == 10 and obs["linked"] == 11 and obs["embolised"] == 1
    assert obs["height"] == pytest.approx(12 * UM, rel=1e-12)
    assert obs["robust_height"] == pytest.approx(np.percentile(heights, 90), rel=1e-12)
    area = 0.5 * np.sqrt(3.0) * (2 * UM) ** 2
    assert obs["thickness"] == pytest.approx(10 * area / (30 * UM), rel=1e-12)
    # adhered (within d_ad = 3 um of the surface): the two at height 2; each covers r0 = 2 um
    assert obs["adhered"] == 2 and obs["footprint"] == pytest.approx(4 * UM, rel=1e-12)
    assert obs["instant_height"] == pytest.approx(14 * UM, rel=1e-12)


def test_event_rows_and_merging():
    lay, before = configuration([[10, 2.0], [10, 4.5], [10, 7.0]], activation=[0, 1, 1])
    before = before._replace(
        hops=before.hops.at[1:3].set(1), linked_since=before.linked_since.at[1:3].set(0.0)
    )
    before = before._replace(t=jnp.asarray(0.01), step=jnp.asarray(100, jnp.int32))
    # the next step: the first is caught (hops 0), the other two broke off (hops at the cap)
    after = before._replace(
        hops=before.hops.at[0].set(0).at[1:3].set(platelets.LINK_CAP),
        step=jnp.asarray(101, jnp.int32),
        t=jnp.asarray(0.01 + 5e-7),
    )
    log = events.rows(events.record(events.empty(8), before, after, persist=3e-3))
    assert [r["kind"] for r in log] == ["adhesion", "embolisation"]
    assert log[0]["count"] == 1 and log[0]["step"] == 101
    assert log[1]["count"] == 2 and log[1]["y"] == pytest.approx(5.75 * UM)
    # rows of one piece seen over a few steps are one event; a later piece is another
    later = [dict(log[1], step=105, count=1, y=9 * UM), dict(log[1], step=900)]
    merged = events.merged(log + later)
    emb = [e for e in merged if e["kind"] == "embolisation"]
    assert [e["count"] for e in emb] == [3, 2] and emb[0]["step"] == 101
    assert emb[0]["y"] == pytest.approx((2 * 5.75 + 9) / 3 * UM)


@pytest.mark.parametrize("spacing", [1e-6, 2e-6])
def test_open_supply_carries_the_scene_density(spacing):
    # a synthetic inlet: 4 rows of 10 slots moving at one speed, each entering particle
    # refilled from the park; over 20,000 entries the platelet share is the scene's
    # fraction at that dx (8.8 % at 1 um, 35.2 % at 2 um) within its binomial 95 % interval
    # (the vessel's own inlet over 0.2 s: experiments/platelet_model.py flux)
    fraction = SCENE.platelets.fraction(spacing)
    n_rows, depth, dx = 4, 10, 1.0
    col = np.arange(depth) + 0.5
    x0 = np.stack([np.repeat(col, n_rows), np.tile(np.arange(n_rows) + 0.5, depth)], -1)
    park = np.stack([np.full(n_rows, 100.0), np.arange(n_rows) + 0.5], -1)
    x = jnp.asarray(np.concatenate([x0, park]))
    kind = jnp.asarray([INLET] * len(x0) + [RESERVE] * n_rows, jnp.int32)
    n = len(kind)

    def body(c, step):
        x, kind, plate, entered, plates = c
        x = jnp.where((kind == INLET)[:, None], x + jnp.asarray([0.25 * dx, 0.0]), x)
        # what entered the vessel goes straight to the park (an outlet at the inlet plane)
        x = jnp.where((kind == FLUID)[:, None], jnp.asarray([100.0, 0.0]) + x * 0, x)
        kind = jnp.where(kind == FLUID, OUTLET, kind)
        draw = draws.uniform(7, jnp.arange(n), step) < fraction
        r = inflow.recycle(
            x, x * 0, jnp.ones(n), kind, jnp.zeros(n), plate, depth, 1e9, depth, x[:, 0] * 0,
            1.0, draw,
        )  # fmt: skip
        new = (r.kind == FLUID) & (kind == INLET)
        kind = jnp.where(r.kind == OUTLET, RESERVE, r.kind)
        c = (r.x, kind, r.platelet, entered + jnp.sum(new), plates + jnp.sum(new & r.platelet))
        return c, None

    start = (x, kind, jnp.zeros(n, bool), 0, 0)
    (_, _, _, entered, plates), _ = jax.lax.scan(body, start, jnp.arange(20_000, dtype=jnp.uint32))
    entered, plates = int(entered), int(plates)
    assert entered > 19_000
    sigma = np.sqrt(entered * fraction * (1 - fraction))
    assert abs(plates - entered * fraction) < 1.96 * sigma


# a vessel half as long as the paper's, the injury 20 um from the inlet
SHORT = scenes.vessel(re=0.03, dx=2e-6, dt=None, length=60e-6, injury_start=20e-6)


@pytest.mark.slow  # ~35 s
def test_quiet_start_over_ten_seeds():
    # no platelet farther than d_ad from the injury is activated in the first 1 ms (10 seeds)
    sim = build(SHORT)
    params = sim.params()
    d_ad, lay = float(params.d_ad), sim.layout
    n = round(1e-3 / SHORT.dt)
    for seed in range(10):
        carry = sim.init(params, sim.initial_state(params, seed=seed))
        s = sim.advance(carry, params, n).state
        act = np.asarray(s.activation) >= 0.5
        gap = np.sqrt(
            np.sum(np.asarray(to_segment(np.asarray(s.x), lay.injury, lay.y_lo)) ** 2, -1)
        )
        assert not np.any(act & (gap > d_ad * (1 + 1e-9))), seed


def test_the_activation_delay_holds_a_triggered_platelet_back():
    # a platelet 2.5 um above the injury (within d_ad) is triggered at once; with a delay
    # of 1 ms it is neither activated nor pulled to the surface until 1 ms after that
    lay, state = configuration([[10, 2.5]], platelet=[True], span=(0, 20))
    delayed = P._replace(tau_act=jnp.asarray(1e-3))
    acc, triggered = springs(lay, state, params=delayed, scene=SCENE)
    assert float(triggered[0]) == 1.0 and np.all(np.asarray(acc[0]) == 0.0)
    act, contact = platelets.delay(state, triggered, delayed)
    assert float(act[0]) == 0.0 and float(contact[0]) == float(state.t)
    later = state._replace(contact=contact, t=state.t + 0.999e-3)
    assert float(platelets.delay(later, triggered, delayed)[0][0]) == 0.0
    later = state._replace(contact=contact, t=state.t + 1e-3)
    act, again = platelets.delay(later, triggered, delayed)
    assert float(act[0]) == 1.0 and float(again[0]) == float(contact[0])  # the first contact
    # no delay: the paper's rule, the triggered activation itself, whatever its value
    for a in (0.0, 0.3, 1.0):
        t = jnp.full_like(triggered, a)
        assert float(platelets.delay(state, t, P)[0][0]) == a


def test_the_delay_shifts_activation_in_the_vessel():
    # the paper's random start puts platelets on the injury at t = 0: without a delay they
    # are activated in the first step; with a delay of 40 steps, none before step 40
    scene = scenes.vessel(
        re=0.03,
        length=20e-6,
        width=10e-6,
        injury_start=5e-6,
        injury_length=10e-6,
        dx=2e-6,
        dt=None,
        platelet_fraction=0.3,
        paper_rules=True,
    )
    sim = build(scene)
    counts = {}
    for tau in (0.0, 40 * scene.dt):
        params = sim.params(tau_act=tau)
        carry = sim.init(params)
        seen = []
        for n in (1, 38, 21):  # to steps 1, 39 and 60
            carry = sim.advance(carry, params, n)
            s = carry.state
            seen.append(int(np.sum(np.asarray(s.platelet) & (np.asarray(s.activation) >= 0.5))))
        counts[tau] = seen
    undelayed, delayed = counts.values()
    assert undelayed[0] > 0 and delayed[:2] == [0, 0] and delayed[2] > 0, counts
