"""The agonist the plasma carries (``sphjax.physics.agonist``): its diffusion against the analytic
Gaussian, its budget in the vessel, a passive field that changes no trajectory, the
agonist rule of activation, and the refusals."""

import dataclasses
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_bodies import tiny

import sphjax
from sphjax.analysis import analytic
from sphjax.numerics import gradients
from sphjax.physics import agonist
from sphjax.physics.platelets import ACTIVE
from sphjax.scene import SceneError
from sphjax.state import FLUID, OUTLET

D = 1e-6  # the box's diffusivity (diffusion_box)


def gaussian_error(n: int) -> float:
    """Relative L2 error of a Gaussian of width side / 10 in the periodic box of n
    particles across once its variance has doubled, at the scene's dt."""
    sim = sphjax.build(sphjax.scenes.diffusion_box(resolution=n, diffusivity=D))
    side = sim.scene.geometry.length
    sigma0 = side / 10
    state = sim.initial_state()
    state = state._replace(agonist=jnp.asarray(analytic.gaussian(state.x, 0.0, sigma0, D, side)))
    carry = sim.advance(
        sim.init(state=state), sim.params(), round(sigma0**2 / (2 * D) / sim.scene.dt)
    )
    s = carry.state
    return analytic.l2_rel(s.agonist, analytic.gaussian(s.x, float(s.t), sigma0, D, side))


def test_a_gaussian_diffuses_as_the_analytic_solution_at_second_order():
    # measured: 0.51 % at 20 across, 0.12 % at 40, 0.030 % at 80 (experiments/agonist.py);
    # the normalised Laplacian's error and Euler's at dt ~ h^2 both fall as h^2, so that
    # halving dx must divide the error by 4 (3 allows an order down to 1.6)
    coarse, fine = gaussian_error(20), gaussian_error(40)
    assert fine <= 0.01
    assert coarse / fine >= 3.0, (coarse, fine)


def test_the_lattice_norm_removes_the_discrete_second_moment():
    # the cubic spline at h = 1.3 dx overshoots the continuous second moment by 1.05 %
    kernel = sphjax.physics.kernels.get("cubic")
    norm = agonist.lattice_norm(kernel, 1.3, 1.0)
    assert 0.985 < norm < 0.995
    assert abs(agonist.lattice_norm(kernel, 1.3e-6, 1e-6) - norm) < 1e-12


def vessel(rule="contact", start="random", tau_act=0.0, **params):
    """The vessel at dx = 2 um carrying the agonist, under ``rule``, ``params`` changed."""
    scene = sphjax.scenes.vessel(re=0.03, dx=2e-6, tau_act=tau_act)
    pl = dataclasses.replace(scene.platelets, agonist=True, activation=rule, start=start)
    return scene.replace(platelets=pl, params=scene.params._replace(**params))


def test_the_vessel_keeps_its_agonist_budget_to_round_off():
    # every term at work: the (developed) flow starts at 1 uM, which the outlet carries away,
    # the platelets on the injury release their dose and 1e-15 mol/s, it decays at 10 /s
    sim = sphjax.build(vessel(release_rate=1e-15, decay=10.0))
    volume = agonist.volume(sim.scene)
    state = sim.initial_state()
    fluid = state.kind == FLUID
    state = state._replace(agonist=jnp.where(fluid, 1e-3, 0.0))
    held0 = float(agonist.held(state, volume))
    carry = sim.advance(sim.init(state=state), sim.params(), 1000)
    s = carry.state
    released, decayed, out = (float(v) for v in s.budget)
    held = float(agonist.held(s, volume))
    assert min(released, decayed, out) > 0, (released, decayed, out)
    # a sum of ~600 terms of one sign each step, over 1000 steps: round-off ~1e-13 of them
    assert abs(held0 + released - decayed - out - held) <= 1e-12 * (held0 + released)
    assert np.all(np.asarray(s.agonist)[~np.isin(np.asarray(s.kind), (FLUID, OUTLET))] == 0)


def test_a_passive_agonist_changes_no_trajectory():
    plain = sphjax.scenes.vessel(re=0.03, dx=2e-6)
    plain = plain.replace(platelets=dataclasses.replace(plain.platelets, start="random"))
    carried = vessel()
    a, b = sphjax.build(plain), sphjax.build(carried)
    assert a.parts.step.args[0].agonist is None and a.initial_state().agonist is None
    sa = a.advance(a.init(), a.params(), 200).state
    sb = b.advance(b.init(), b.params(), 200).state
    assert float(sb.budget[0]) > 0  # the agonist was released
    for name in ("x", "v", "rho", "activation", "hops"):
        assert np.array_equal(getattr(sa, name), getattr(sb, name)), name


def activated(state):
    return np.asarray(state.platelet & (state.kind == FLUID) & (state.activation >= ACTIVE))


def test_under_the_agonist_rule_contact_with_an_activated_platelet_no_longer_activates():
    # no release: only the injury activates; under the paper's contact rule the dense
    # random start's clusters on the injury activate platelets beyond d_ad at once
    far = {}
    for rule in ("contact", "agonist"):
        sim = sphjax.build(vessel(rule, release_dose=0.0))
        s = sim.advance(sim.init(), sim.params(), 50).state
        lay = sim.layout
        gap = np.linalg.norm(np.asarray(lay.lumen.to_injury(s.x, lay.injury)), axis=-1)
        # 50 steps move a platelet by < 0.01 um: 0.1 um of room beyond d_ad
        far[rule] = int(np.sum(activated(s) & (gap > float(sim.params().d_ad) + 1e-7)))
        assert np.sum(activated(s)) > 0
    assert far["contact"] > 0 and far["agonist"] == 0, far


def test_the_agonist_activates_a_platelet_once_held_for_tau_act():
    dt = sphjax.scenes.vessel(re=0.03, dx=2e-6).dt
    sim = sphjax.build(vessel("agonist", start="quiet", tau_act=10.5 * dt, release_dose=0.0))
    state = sim.initial_state()
    c_act = float(sim.params().c_act)
    state = state._replace(agonist=jnp.where(state.kind == FLUID, 2 * c_act, 0.0))
    carry = sim.init(state=state)
    live = np.asarray(state.platelet & (state.kind == FLUID))
    before = sim.advance(carry, sim.params(), 10).state
    assert not activated(before).any()  # held for 10 dt < tau_act
    after = sim.advance(carry, sim.params(), 12).state
    # the agonist decays by nothing and diffuses little over 12 steps: all stay above c_act
    assert np.mean(activated(after)[live]) > 0.95


def test_a_body_shares_its_release_and_sees_its_members_mean():
    # 10 particles: a body of 4 anchored at 2, a pending anchor at 7, plasma elsewhere
    n, body = 10, np.full(10, 10, np.int32)
    body[[2, 3, 5, 6]] = 2
    amount = jnp.zeros(n).at[2].set(8.0).at[7].set(3.0)
    shared = np.asarray(agonist._deposit(amount, jnp.asarray(body), 4))
    assert np.array_equal(shared[[2, 3, 5, 6]], [2.0] * 4) and shared[7] == 3.0
    assert shared.sum() == 11.0 and np.count_nonzero(shared) == 5
    s = types.SimpleNamespace(agonist=jnp.arange(n, dtype=float), body=jnp.asarray(body))
    seen = np.asarray(agonist._seen(s, 4))
    assert seen[2] == (2 + 3 + 5 + 6) / 4 and seen[7] == 7.0


def test_the_hold_resets_when_the_trigger_lapses():
    s = sphjax.build(vessel("agonist")).initial_state()
    p = sphjax.Params(tau_act=1.0)
    s = s._replace(t=jnp.asarray(2.0), contact=jnp.full_like(s.rho, 1.5))
    on = jnp.zeros_like(s.rho).at[0].set(1.0)
    activation, contact = agonist.hold(s, on, p)
    assert float(contact[0]) == 1.5 and np.all(np.isinf(np.asarray(contact[1:])))
    assert float(activation[0]) == 0.0  # held for 0.5 s of the 1 s
    _, contact = agonist.hold(s._replace(contact=jnp.full_like(s.rho, 0.5)), on, p)
    activation, _ = agonist.hold(s._replace(contact=contact), on, p)
    assert float(activation[0]) == 1.0


@pytest.mark.parametrize(
    "change, words",
    [
        ({"diffusivity": -1e-10}, "diffusivity must be >= 0"),
        ({"decay": -1.0}, "decay must be >= 0"),
        ({"release_rate": -1e-18}, "release_rate must be >= 0"),
        ({"release_dose": -1e-17}, "release_dose must be >= 0"),
        ({"c_act": 0.0}, "needs a threshold c_act > 0"),
    ],
)
def test_bad_agonist_constants_are_refused(change, words):
    scene = vessel("agonist")
    with pytest.raises(SceneError, match=words):
        scene.replace(params=scene.params._replace(**change))


def test_the_diffusion_limit_is_checked_with_the_others():
    fast = 4 * D  # D > nu: the diffusion's limit is below the viscous one
    scene = sphjax.scenes.diffusion_box(resolution=20, diffusivity=fast)
    limit = 0.125 * scene.numerics.h**2 / fast
    assert sphjax.scene.limits(scene)["diffusion"] == pytest.approx(limit, rel=1e-12)
    assert scene.dt == pytest.approx(limit, rel=1e-12)
    with pytest.raises(SceneError, match="diffusion stability limit"):
        scene.replace(numerics=dataclasses.replace(scene.numerics, dt=1.01 * limit))
    with pytest.raises(SceneError, match="diffusion limit"):
        sphjax.build(scene).check(scene.params._replace(diffusivity=2 * fast))


def test_the_agonist_rule_needs_the_agonist_and_the_surface_adhesion():
    scene = sphjax.scenes.vessel(dx=2e-6)
    with pytest.raises(SceneError, match="agonist=True"):
        scene.replace(platelets=dataclasses.replace(scene.platelets, activation="agonist"))
    with pytest.raises(SceneError, match="adhesion='surface'"):
        pl = dataclasses.replace(
            scene.platelets, agonist=True, activation="agonist", adhesion="particles"
        )
        scene.replace(platelets=pl)
    with pytest.raises(SceneError, match="depth must be a positive length"):
        scene.replace(platelets=dataclasses.replace(scene.platelets, agonist=True, depth=0.0))


def test_paper_rules_keep_the_contact_rule():
    scene = sphjax.scenes.vessel(dx=2e-6, paper_rules=True)
    assert scene.platelets.activation == "contact" and not scene.platelets.agonist


@pytest.mark.slow  # ~100 s: the compile of a reverse pass over 300 steps at dx = 1 um
def test_the_gradient_through_the_agonist_matches_finite_differences():
    # the small vessel of the gradient tests (test_bodies.TINY: 2 x 2 bodies at dx = 1 um,
    # a random start on the injury) under the agonist rule, releasing while activated; the
    # observable, sum c^2 V over the fluid, is quadratic in what is released and shaped by
    # the diffusion between the outputs
    scene = tiny()
    pl = dataclasses.replace(scene.platelets, agonist=True, activation="agonist")
    # a low threshold tapered over its own value, so that resting platelets beside the
    # released doses are on its edge within the run
    agonist_params = {"release_rate": 1e-15, "c_act": 2e-5, "c_width": 2e-5}
    scene = scene.replace(platelets=pl, params=scene.params._replace(**agonist_params))
    sim = sphjax.build(scene)
    volume = agonist.volume(scene)

    def observe(state, params):
        return jnp.sum(jnp.where(state.kind == FLUID, state.agonist, 0.0) ** 2) * volume

    times = [150 * scene.dt, 300 * scene.dt]
    run = gradients.observed_run(sim, observe, times)
    p = sim.params()
    scale = float(jnp.sum(run(p).values))

    def loss(q):
        out = run(q)
        return jnp.sum(out.values) / scale, out

    (value, out), g = jax.jit(jax.value_and_grad(loss, has_aux=True))(p)
    assert not bool(out.overflow) and bool(out.finite)
    final = out.final.state
    assert final.body is not None and float(final.budget[0]) > 0
    # the bodies' release (shared by their members) is counted whole: the budget holds
    released, decayed, gone = (float(v) for v in final.budget)
    held = float(agonist.held(final, volume))
    assert abs(released - decayed - gone - held) <= 1e-12 * released
    forward = jax.jit(lambda q: loss(q)[0])
    assert np.isclose(float(forward(p)), float(value), rtol=1e-12)
    # relative step: the loss has kinks (an activation is the max of its past and its
    # trigger), so the central difference converges only linearly in the step: c_act's is
    # 6.15e-3 at 1e-3, 4.356e-3 at 1e-4, 4.1389e-3 at 1e-5, 4.13926e-3 at 1e-6 against
    # 4.13926e-3 by reverse mode; round-off, ~1e-16 / 1e-6 of the loss, stays below 1e-7
    # of each difference
    eps = 1e-6
    for name in ("release_rate", "release_dose", "c_act"):
        p0 = float(getattr(p, name))
        plus = float(forward(p._replace(**{name: jnp.asarray(p0 * (1 + eps))})))
        minus = float(forward(p._replace(**{name: jnp.asarray(p0 * (1 - eps))})))
        fd = (plus - minus) / (2 * eps)
        ad = float(getattr(g, name)) * p0
        assert abs(ad) > 1e-3, (name, ad)
        assert abs(ad - fd) <= 1e-4 * abs(fd), (name, ad, fd)
