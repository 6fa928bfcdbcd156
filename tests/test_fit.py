"""Gradients through 1,000 steps of a small vessel against finite differences, and the
pieces of the fit (target file, log-space bounds, checkpoint blocks)."""

import json
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import sphjax
from sphjax.analysis import fit, observables
from sphjax.numerics import gradients
from sphjax.scene import SceneError

STEPS = 1000
# 20 um x 10 um vessel, injury 5-15 um, springs 10x softer than the paper's (``small``),
# platelets on the injury from t = 0 (a random start), the thrombus from a platelet's first
# link (the runs are under a millisecond, below the default persistence of 3 ms)
TINY = {
    "length": 20e-6,
    "width": 10e-6,
    "injury_start": 5e-6,
    "injury_length": 10e-6,
    "K_ad": 9e8,
    "K_ag": 4.5e8,
    "paper_rules": True,
    "persist": 0.0,
}


def TIMES(sim):
    return [STEPS // 2 * sim.scene.dt, STEPS * sim.scene.dt]


@pytest.fixture(scope="module")
def small():
    # 20 um x 10 um vessel, dx = 1 um (534 particles, 27 platelets), injury 5-15 um.
    # Springs 10x softer than the paper's: the tapered spring force K (r - r0) phi(r) of
    # width w has on its falling edge a negative stiffness of up to ~1.5 K (d - r0 - w/2) / w
    # (``platelets.taper``), which amplifies perturbations of a platelet inside the edge;
    # at the paper's K that growth limits the horizon (``experiments/grad_horizon.py``).
    scene = sphjax.scenes.vessel(dx=1e-6, smoothing=2.5e-7, **TINY)
    sim = sphjax.build(scene)
    p = sim.params()
    # the dry run that sizes the pair lists is the first forward evaluation itself
    probe = jax.jit(fit.make_loss(sim, TIMES(sim), [0.0, 0.0]))
    _, aux = probe(p)
    assert not bool(aux.overflow)
    return sim, p, probe, 1.1 * np.asarray(aux.values)  # targets 10 % above the model


def test_gradient_matches_finite_differences(small):
    sim, p, probe, target = small
    dx = sim.scene.numerics.dx
    loss = fit.make_loss(sim, TIMES(sim), target)
    (value, aux), g = jax.jit(jax.value_and_grad(loss, has_aux=True))(p)
    assert not bool(aux.overflow) and not bool(aux.starved)
    # platelets adhere during the window: at its end some are within d_ad of the injured
    # wall (hard observables) and the adhesion stiffness moves the loss (below)
    hard = observables.thrombus(aux.final, sim.layout, p)
    assert hard["adhered"] >= 1, hard
    # no NaN or Inf anywhere in the backward pass (padding pairs, coincident particles)
    assert all(bool(jnp.all(jnp.isfinite(leaf))) for leaf in jax.tree_util.tree_leaves(g))

    def value_at(q):  # the same loss from the forward heights (one compiled forward)
        h = np.asarray(probe(q)[1].values)
        return np.mean(((h - target) / dx) ** 2)

    assert np.isclose(value_at(p), float(value), rtol=1e-12)
    eps = 1e-4  # relative step: truncation error O(eps^2) ~ 1e-8, roundoff ~ 1e-16 / eps
    for name in ("K_ad", "K_ag", "d_ad"):
        p0 = float(getattr(p, name))
        plus = value_at(p._replace(**{name: jnp.asarray(p0 * (1 + eps))}))
        minus = value_at(p._replace(**{name: jnp.asarray(p0 * (1 - eps))}))
        fd = (plus - minus) / (2 * eps)  # dL / dlog(theta)
        ad = float(getattr(g, name)) * p0
        # a meaningful gradient, far above the round-off of the differences (1e-16 L / eps):
        # a 1 % change moves the loss by more than 1e-8 of itself (K_ag, which acts only
        # within d_ag of the few activated platelets, by 6e-7; K_ad by 1.4e-5)
        assert abs(ad) > 1e-6 * float(value), (name, ad, float(value))
        assert abs(ad - fd) <= 1e-4 * abs(fd), (name, ad, fd)


@pytest.mark.slow  # ~20 s; test_gradient_matches_finite_differences is the default check
def test_at_the_paper_stiffness_the_gradient_matches_finite_differences_over_1000_steps():
    # the twin vessel (20 x 10 um, dx = 2 um, 30 % platelets, Re 0.05) at the paper's
    # K_ad = 9e9, K_ag = 4.5e9 1/s^2, springs tapered over 0.5 um; L = (h / dx)^2 of the
    # robust height at 1,000 steps. A placement whose loss is smooth at the scale of the
    # differences (seed 1: on other placements an outlet crossing within the step makes a
    # jump there; results/grad_horizon.json)
    paper = {**TINY, "K_ad": 9e9, "K_ag": 4.5e9, "smoothing": 5e-7, "seed": 1}
    scene = sphjax.scenes.vessel(re=0.05, dx=2e-6, dt=5e-7, platelet_fraction=0.3, **paper)
    sim = sphjax.build(scene)
    p = sim.params()
    assert (float(p.K_ad), float(p.K_ag)) == (9e9, 4.5e9)
    loss = fit.make_loss(sim, [STEPS * scene.dt], [0.0])
    (value, aux), g = jax.jit(jax.value_and_grad(loss, has_aux=True))(p)
    assert not bool(aux.overflow) and float(aux.values[-1]) > 0  # a thrombus to move
    forward = jax.jit(lambda q: loss(q)[0])

    def central(name, eps):  # dL / dlog(theta)
        p0 = float(getattr(p, name))
        at = [forward(p._replace(**{name: jnp.asarray(p0 * (1 + s * eps))})) for s in (1, -1)]
        return float(at[0] - at[1]) / (2 * eps)

    for name in ("K_ad", "K_ag", "d_ad"):
        coarse, fine = central(name, 1e-3), central(name, 1e-4)
        ad = float(getattr(g, name)) * float(getattr(p, name))
        # the two differences agree (no jump within the steps; truncation O(eps^2) and
        # round-off 1e-16 L / eps are far below 1e-3), and reverse mode agrees with them
        assert abs(coarse - fine) <= 2e-3 * abs(fine), (name, coarse, fine)
        assert abs(ad - fine) <= 1e-3 * abs(fine), (name, ad, fine)


def test_block_sizes_cover_the_horizon():
    for n, levels in [(1000, 2), (1000, 3), (100_000, 2), (997, 2), (7, 3)]:
        b = gradients.block_size(n, levels)
        assert 1 <= b <= n
    assert gradients.block_size(10_000, 2) == 100
    assert gradients.block_size(1000, 3) == 100


def test_auto_levels_fit_the_carries_in_the_budget():
    mib = 2**20
    assert gradients.auto_levels(1000, 100 * 1024) == 1  # 1,000 carries of 100 kB: 98 MiB
    assert gradients.auto_levels(100_000, 100 * 1024) == 2  # 2 x 317 carries
    assert gradients.auto_levels(10**6, 100 * mib) == 8  # nothing fits: the deepest
    for n, size in [(10**4, 10**5), (10**5, 10**6), (3, 10**9)]:
        L = gradients.auto_levels(n, size)
        assert L == 8 or L * math.ceil(n ** (1 / L)) * size <= 2**28


def test_nested_scan_gives_the_plain_result_and_gradient():
    # a linear recurrence x <- a x + 1: exact results to compare, any n and nesting
    def step(c, a):
        return a * c + 1.0

    for n, levels in [(1, 2), (37, 2), (100, 3), (61, 3), (300, None)]:
        run = gradients.nested(step, n, levels)
        ref = gradients.plain(step, n)
        a = jnp.asarray(0.97)
        assert jnp.allclose(run(jnp.asarray(0.5), a), ref(jnp.asarray(0.5), a), rtol=1e-14)
        g1 = jax.grad(lambda a: run(jnp.asarray(0.5), a))(a)  # noqa: B023
        g2 = jax.grad(lambda a: ref(jnp.asarray(0.5), a))(a)  # noqa: B023
        assert jnp.allclose(g1, g2, rtol=1e-12)


class _Point(NamedTuple):
    x: jnp.ndarray


class _Toy(NamedTuple):  # a carry: a state with a position
    state: _Point


def test_a_window_truncates_the_gradient_to_the_segments_before_the_end():
    # x <- a x + 1, observed at steps 40 and 100 with windows of 30: the cuts fall at
    # steps 70, 40 and 10, so x_100 depends on a through its last 30 steps with x_70
    # given, and x_40 through 30 steps with x_10 given (an exact derivative of each)
    def step(c, a):
        return _Toy(_Point(a * c.state.x + 1.0))

    a, x0, w = jnp.asarray(0.97), 0.5, 30
    xs = [x0]
    for _ in range(100):
        xs.append(0.97 * xs[-1] + 1.0)

    def truncated(n):  # d/da of a^w x_(n-w) + sum_(j<w) a^j, x_(n-w) held
        return w * 0.97 ** (w - 1) * xs[n - w] + sum(j * 0.97 ** (j - 1) for j in range(1, w))

    def observed(a, window):
        run = gradients.rollout(step, lambda s, a: s.x, [40, 100], levels=2, window=window)
        return run(_Toy(_Point(jnp.asarray(x0))), a)[1]

    np.testing.assert_allclose(observed(a, w), observed(a, None), rtol=1e-14)  # values kept
    jac = jax.jacrev(observed)(a, w)
    np.testing.assert_allclose(jac, [truncated(40), truncated(100)], rtol=1e-12)
    full = jax.jacrev(observed)(a, None)
    np.testing.assert_allclose(jax.jacrev(observed)(a, 100), full, rtol=1e-14)  # no cut
    assert np.all(np.asarray(jac) < np.asarray(full))  # the earlier steps' terms are dropped
    with pytest.raises(ValueError, match="window must be a positive"):
        gradients.rollout(step, lambda s, a: s.x, [10], window=0)


def test_target_file_errors(tmp_path):
    good = {
        "scene": {"length": 20e-6, "width": 10e-6, "smoothing": 2e-7},
        "series": [{"re": 0.01, "times": [5e-4], "heights": [3e-6]}],
        "fit": {"K_ad": 6e9, "d_ad": 2e-6},
    }
    path = tmp_path / "t.json"
    path.write_text(json.dumps(good))
    t = fit.Targets.load(path)
    assert t.start == {"K_ad": 6e9, "d_ad": 2e-6} and t.series[0].heights == (3e-6,)
    assert t.observable == "robust_height" and t.seeds is None
    assert fit.Targets.from_dict({**good, "seeds": 3}).seeds == (0, 1, 2)
    assert fit.Targets.from_dict({**good, "window": 1e-4}).to_dict()["window"] == 1e-4
    for bad, words in [
        ({**good, "fit": {"rho0": 1.0}}, "cannot fit"),
        ({**good, "fit": {"K_ad": -1.0}}, "positive"),
        ({**good, "series": [{"re": 0.01, "times": [1e-4], "heights": []}]}, "heights"),
        ({**good, "extra": 1}, "unknown"),
        ({**good, "seeds": 0}, "seeds"),
        ({**good, "seeds": [1, 1]}, "seeds"),
        ({**good, "observable": "volume"}, "cannot fit"),
        ({**good, "window": -1e-4}, "window"),
    ]:
        with pytest.raises(SceneError, match=words):
            fit.Targets.from_dict(bad)
    with pytest.raises(SceneError, match="whole number of steps"):
        gradients.target_steps([1.3e-7], 5e-7)
    hard = fit.Targets.from_dict({**good, "scene": {"smoothing": 0.0}})
    with pytest.raises(SceneError, match="smoothing"):
        hard.scene_for(0.01)


def test_a_fit_whose_cutoff_may_reach_the_rest_length_is_refused():
    # below d = r0 + w (the taper's full strength ends at d - w) no bond holds a platelet
    # beyond its rest length: the loss is the flat one of no thrombus, so a box that
    # reaches there is refused before any run, saying what to change
    scene = {**TINY, "smoothing": 2e-7, "r0": 2e-6}
    del scene["K_ad"]
    series = [{"re": 0.01, "times": [5e-4], "heights": [3e-6]}]
    wide = fit.Targets.from_dict({"scene": scene, "series": series, "fit": {"d_ad": 3e-6}})
    with pytest.raises(SceneError, match=r"d_ad = 1\.5 um \(start / span\).*raise its start"):
        wide.scene_for(0.01)  # span 2: down to 1.5 um
    # a span per parameter keeps d_ad above 2.2 um while the stiffness ranges widely
    spans = {"K_ad": 3.0, "d_ad": 1.3}
    narrow = fit.Targets.from_dict(
        {"scene": scene, "series": series, "fit": {"K_ad": 9e9, "d_ad": 3e-6}, "span": spans}
    )
    built = narrow.scene_for(0.01)
    assert float(built.params.K_ad) == pytest.approx(2.7e10) and narrow.spans() == spans
    np.testing.assert_allclose(narrow.bounds(), np.log([3.0, 1.3]))
    with pytest.raises(SceneError, match="one factor for each"):
        fit.Targets.from_dict({**narrow.to_dict(), "span": {"d_ad": 1.3}})
    # the same rule for any point a fit asks for (``Objective.params``)
    p = built.params
    fit.check_cutoffs(p._replace(d_ad=2.21e-6))
    with pytest.raises(SceneError, match="d_ag = 2.1 um is at or below r0 \\+ smoothing"):
        fit.check_cutoffs(p._replace(d_ag=2.1e-6))


def test_a_non_finite_parameter_gives_a_nan_loss(small):
    # a NaN stiffness used to yield a finite, plausible loss (with NaN gradients) that a
    # fit carried on from: the loss now says what happened
    sim, p, probe, _ = small
    value, aux = probe(p._replace(K_ad=jnp.asarray(jnp.nan, p.K_ad.dtype)))
    assert math.isnan(float(value)) and not bool(aux.finite)
    value, aux = probe(p)
    assert math.isfinite(float(value)) and bool(aux.finite)


class _Bowl:
    """A stand-in objective, L = log(K_ad / 6e9)^2, and its gradient in K_ad."""

    targets = fit.Targets((fit.Series(0.01, (1e-3,), (1e-6,)),), {"K_ad": 9e9}, {}, None, 2.0)

    def value_and_grad(self, values):
        u = math.log(values["K_ad"] / 6e9)
        return u**2, {"K_ad": 2 * u / values["K_ad"]}, [[0.0]]


def test_the_loop_takes_any_optax_optimizer_and_stays_within_the_span(tmp_path):
    import optax

    # Adam moves u = log(K / K_start) by about its step size each iteration, so it ends
    # within the last step, lr x decay = 0.005, of the minimum; plain gradient descent on
    # this bowl converges geometrically, to the loss tolerance 1e-10 (|u| < 1e-5)
    for optimizer, tol in ((None, 0.05 * 0.1), (optax.sgd(0.3), 1e-5)):
        result = fit.fit(
            _Bowl(),
            iterations=200,
            progress=False,
            optimizer=optimizer,
            record=tmp_path / "h.json",
            loss_tol=1e-10,
        )
        assert abs(math.log(result.best["K_ad"] / 6e9)) <= tol, optimizer
        assert fit.read_history(tmp_path / "h.json")[-1]["loss"] == result.history[-1]["loss"]
    # a target outside the span: the fit stops at its edge, 9e9 / 2
    far = _Bowl()
    far.value_and_grad = lambda v: (
        math.log(v["K_ad"] / 1e9) ** 2,
        {"K_ad": 2 * math.log(v["K_ad"] / 1e9) / v["K_ad"]},
        [[0]],
    )
    edge = fit.fit(far, iterations=300, progress=False, optimizer=optax.sgd(0.3))
    assert edge.best["K_ad"] == pytest.approx(4.5e9, rel=1e-9)


class _Valley:
    """A stand-in objective, L = a^2 + 100 b^2 in a = log(K_ad / 6e9), b = log(d_ad /
    2.5e-6): a valley a hundred times steeper across than along."""

    targets = fit.Targets(
        (fit.Series(0.01, (1e-3,), (1e-6,)),), {"K_ad": 9e9, "d_ad": 3e-6}, {}, None, 2.0
    )

    def value(self, values):
        a, b = math.log(values["K_ad"] / 6e9), math.log(values["d_ad"] / 2.5e-6)
        return a * a + 100 * b * b, [[0.0]]

    def value_and_grad(self, values):
        a, b = math.log(values["K_ad"] / 6e9), math.log(values["d_ad"] / 2.5e-6)
        grad = {"K_ad": 2 * a / values["K_ad"], "d_ad": 200 * b / values["d_ad"]}
        return self.value(values)[0], grad, [[0.0]]


def test_lbfgs_with_a_line_search_crosses_a_steep_valley_in_few_iterations():
    import optax

    # L-BFGS learns the valley's curvature from its first steps and, with steps the
    # search has checked, reaches the minimum to the tolerance in a handful of
    # iterations; Adam at its default step has not reached it in 60
    kw = {"iterations": 60, "progress": False, "loss_tol": 1e-12}
    lbfgs = fit.fit(_Valley(), optimizer=optax.lbfgs(linesearch=None), linesearch=True, **kw)
    assert lbfgs.best_loss < 1e-12 and len(lbfgs.history) <= 12
    assert all(row["line_search_runs"] >= 1 for row in lbfgs.history[:-1])
    adam = fit.fit(_Valley(), **kw)
    assert adam.best_loss > 1e-6


class _Staircase:
    """A piecewise constant objective in (K_ad, d_ad), 0 within 1/8 in log of (6e9, 2.5e-6),
    with gradient 0 everywhere: the kind of loss a thrombus membership makes."""

    targets = fit.Targets(
        (fit.Series(0.01, (1e-3,), (1e-6,)),), {"K_ad": 9e9, "d_ad": 3e-6}, {}, None, 2.0
    )

    def value(self, values):
        steps = [
            round(4 * math.log(values["K_ad"] / 6e9)),
            round(4 * math.log(values["d_ad"] / 2.5e-6)),
        ]
        return float(sum(k * k for k in steps)), [[0.0]]

    def value_and_grad(self, values):
        return self.value(values)[0], dict.fromkeys(values, 0.0), [[0.0]]


def test_the_derivative_free_search_crosses_plateaus_a_gradient_cannot(tmp_path):
    pytest.importorskip("cma")
    stairs = _Staircase()
    stuck = fit.fit(stairs, iterations=20, progress=False)
    start_loss = stairs.value(stairs.targets.start)[0]
    assert start_loss > 0 and stuck.best_loss == start_loss  # gradient 0: never improves
    found = fit.search(stairs, evaluations=300, progress=False, record=tmp_path / "h.json")
    assert found.best_loss == 0.0 and found.stopped.startswith("loss below")
    # the zero plateau: within exp(1/8) of the minimum in each parameter
    assert abs(math.log(found.best["K_ad"] / 6e9)) <= 0.125
    assert abs(math.log(found.best["d_ad"] / 2.5e-6)) <= 0.125
    assert fit.read_history(tmp_path / "h.json")[-1]["loss"] == found.history[-1]["loss"]


def test_a_search_resumed_from_its_record_goes_on_as_if_never_stopped(tmp_path):
    pytest.importorskip("cma")

    class Counted(_Staircase):
        calls = 0

        def value(self, values):
            Counted.calls += 1
            return super().value(values)

    whole = fit.search(Counted(), evaluations=24, progress=False, loss_tol=-1.0)
    Counted.calls = 0
    record = tmp_path / "h.json"
    fit.search(Counted(), evaluations=12, progress=False, loss_tol=-1.0, record=record)
    kept = fit.read_history(record)
    Counted.calls = 0
    resumed = fit.search(
        Counted(), evaluations=24, progress=False, loss_tol=-1.0, record=record, resume=kept
    )
    # the kept evaluations are replayed, not run again; the rest are those of the whole run
    assert Counted.calls == len(whole.history) - len(kept) > 0
    assert [r["params"] for r in resumed.history] == [r["params"] for r in whole.history]
    assert [r["loss"] for r in resumed.history] == [r["loss"] for r in whole.history]
    with pytest.raises(ValueError, match="same targets"):
        fit.search(Counted(), evaluations=24, progress=False, seed=2, resume=kept)


def test_the_command_line_resumes_only_a_search_it_can_read(tmp_path, capsys):
    from sphjax import cli

    targets = tmp_path / "t.json"
    series = [{"re": 0.01, "times": [5e-4], "heights": [3e-6]}]
    targets.write_text(json.dumps({"series": series, "fit": {"K_ad": 6e9}}))
    out = tmp_path / "fit.json"
    fit_args = ["fit", "--targets", str(targets), "--out", str(out), "--resume"]
    assert cli.main(fit_args) == 2  # adam: nothing to resume
    assert "--optimizer cma" in capsys.readouterr().err
    assert cli.main([*fit_args, "--optimizer", "cma"]) == 2  # no history at --out
    assert "fit.history.json" in capsys.readouterr().err
    assert not out.exists()


def _ensemble_scene(seed: int = 0):
    # the twin experiment's vessel (249 particles)
    return sphjax.scenes.vessel(
        re=0.05, dx=2e-6, dt=5e-7, platelet_fraction=0.3, smoothing=2e-7, seed=seed, **TINY
    )


@pytest.mark.slow  # three programs to compile: ~200 s on a loaded CPU
def test_an_ensemble_loss_compares_the_members_mean():
    # one run per seed in one program: each member is its seed's run alone (the same
    # arithmetic in another program: round-off of the order of 1e-12 of a height over 200
    # steps), and the loss is that of the members' mean
    times, target = [5e-5, 1e-4], [3e-6, 3e-6]
    sims = {k: sphjax.build(_ensemble_scene(k)) for k in (0, 3)}
    alone = {}
    for k, sim in sims.items():
        _, aux = jax.jit(fit.make_loss(sim, times, target, extra=8))(sim.params())
        alone[k] = np.asarray(aux.values)
    assert not np.array_equal(alone[0], alone[3])  # two placements, two thrombi
    sim = sims[0]
    value, aux = jax.jit(fit.make_loss(sim, times, target, extra=8, seeds=[0, 3]))(sim.params())
    mean = 0.5 * (alone[0] + alone[3])
    np.testing.assert_allclose(np.asarray(aux.values), mean, rtol=1e-9, atol=1e-15)
    dx = sim.scene.numerics.dx
    expected = np.mean(((mean - np.asarray(target)) / dx) ** 2)
    assert float(value) == pytest.approx(expected, rel=1e-9)
    assert aux.final.x.shape[0] == 2 and not bool(aux.overflow)
    # one compiled program run on each seed's inputs in turn gives each member alone
    observed = jax.jit(gradients.observed_fn(sim, observables.measure(sim), times))
    for k, inputs in zip((0, 3), gradients.seeded(sim, [0, 3], extra=8), strict=True):
        values = np.asarray(observed(sim.params(), *inputs).values)
        np.testing.assert_allclose(values, alone[k], rtol=1e-9, atol=1e-15)


@pytest.mark.slow  # two gradient programs to compile: ~30 s beside other runs
def test_a_windowed_gradient_is_that_of_the_last_steps_from_their_start():
    # on the twin's vessel: the gradient of the robust height at 200 steps within a window
    # of 60 equals that of a 60-step run from the state at step 140 taken as given (the
    # same steps in another program: round-off), and differs from the whole run's
    sim = sphjax.build(_ensemble_scene())
    p, dt = sim.params(), sim.scene.dt
    observe = observables.measure(sim)
    drawn = sim.initial_state()
    lists = sim.allocate(drawn, 8)

    def height(params, window):
        run = gradients.observed_fn(sim, observe, [200 * dt], window=window)
        return run(params, drawn, *lists).values[-1]

    whole = jax.jit(jax.grad(lambda q: height(q, None)))(p)
    windowed = jax.jit(jax.grad(lambda q: height(q, 60)))(p)
    start = jax.jit(gradients.observed_fn(sim, observe, [140 * dt]))(p, drawn, *lists).final
    tail = gradients.rollout(sim.parts.step, observe, [60])
    ref = jax.jit(jax.grad(lambda q: tail(start, q)[1][-1]))(p)
    for name in ("K_ad", "K_ag", "d_ad"):
        g, r, w = (float(getattr(x, name)) for x in (windowed, ref, whole))
        assert g == pytest.approx(r, rel=1e-9, abs=1e-12 * abs(w))
    assert any(float(getattr(windowed, n)) != float(getattr(whole, n)) for n in ("K_ag", "d_ad"))
