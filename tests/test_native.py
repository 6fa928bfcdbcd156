"""The compiled pair pass (``sphjax.numerics.native``) computes what the XLA pass computes.

Both backends step the same state once; the rates they give (accelerations, density rates,
boundary sums, moment matrices, density gradients) agree to round-off: each is a sum of a
few dozen pair terms added in another order, so they may differ by some ulps of the
largest term: 1e-12 of a column's largest value, or, for the sums whose terms cancel
(density rate, density gradient), of the size of one term, leaving three orders of margin. Every
optional term is on in one of the scenes: walls and inflow (vessel, with platelets),
periodic axes (Poiseuille, Taylor-Green), no boundaries at all (Taylor-Green), the
Wendland and cubic kernels, delta-SPH diffusion and the corrected continuity equation.
The platelet springs (``csrc/springs.cc``) are checked the same way. In reverse mode the
compiled adjoints (``csrc/pair_adjoint.cc``, the springs' in ``csrc/springs.cc``) give the
cotangents XLA's vjp gives, to round-off; the gradient through a few steps is the XLA
backend's, and a batch under ``vmap`` runs, forward and backward.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import build, scenes
from sphjax.numerics import gradients, integrate, native
from sphjax.running.runner import pressure
from sphjax.scene import SceneError

pytestmark = pytest.mark.skipif(not native.available(), reason="no C++ compiler here")

RTOL = 1e-12


def backend(scene, name):
    """The scene on another backend. Channels are laid out for the XLA one (``CHANNEL``),
    whose cell list needs a longer periodic strip than the compiled finder."""
    return dataclasses.replace(
        scene, numerics=dataclasses.replace(scene.numerics, pair_backend=name)
    )


CHANNEL = {"pair_backend": "xla"}
SCENES = {
    "vessel": scenes.vessel(dx=2e-6, dt=None),
    "vessel, diffusion": scenes.vessel(dx=2e-6, dt=None, density_diffusion=0.02),
    # adhesion to the injured wall particles: both branches of the spring kernel from t = 0
    "vessel, paper rules": scenes.vessel(dx=2e-6, dt=None, paper_rules=True),
    "poiseuille, cubic": scenes.poiseuille(12, **CHANNEL),
    "poiseuille, corrected continuity": scenes.poiseuille(12, corrected_continuity=True, **CHANNEL),
    "taylor-green, wendland": scenes.taylor_green(16, kernel="wendland", h_ratio=2.0),
}


def term_scales(state, rates, h, p_max):
    """The size of one pair term of each column of the rates (round-off is relative to it):
    the column's largest value where its terms add up, the size of a term where they cancel
    (acceleration: a pressure term 2 p / (rho h), which in a developed channel flow is ~500
    times the sum; density rate, density gradient, the boundary sums of rho x_ab and v, the
    off-diagonal moment)."""
    big = lambda a: np.max(np.abs(np.asarray(a)), axis=0)  # noqa: E731
    rho, v_max = big(state.rho), np.max(big(state.v))
    w = big(rates.bsum[:, 0])  # the largest sum W (0 without boundaries)
    return {
        "acc": np.maximum(big(rates.acc), 2 * p_max / (np.min(np.asarray(state.rho)) * h)),
        "drho": rho * v_max / h,
        "bsum": np.maximum(big(rates.bsum), w * np.array([1, 0, rho * h, rho * h, v_max, v_max])),
        "moment": np.max(big(rates.moment)),
        "grad_rho": (np.max(np.asarray(state.rho)) - np.min(np.asarray(state.rho))) / h,
        "v": big(rates.v),
        "rho": rho,
    }


# the variants beyond the plain vessel and the paper's rules run with -m slow (the suite's
# time on 2 cores); they exercise the same kernel with other columns switched on
SLOW_SCENES = {"vessel, diffusion", "poiseuille, cubic", "poiseuille, corrected continuity"}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=[pytest.mark.slow] if n in SLOW_SCENES else []) for n in SCENES]
)
def test_native_pass_matches_xla(name):
    assert_pass_matches_xla(SCENES[name], lambda pairs, n: pairs)


def assert_pass_matches_xla(scene, listed):
    """The fluid pass on both backends, over ``listed(pairs, n)`` of a state that has moved,
    agrees to round-off of each column's terms, and its accelerations are not all zero."""
    sim_x = build(backend(scene, "xla"))
    params = sim_x.params()
    carry = sim_x.advance(sim_x.init(params), params, 20)
    pairs = listed(carry.pairs, carry.state.x.shape[0])
    out = {}
    for b in ("xla", "native"):
        sim = build(backend(scene, b))
        out[b] = jax.jit(sim.parts.fluid_pass)(carry.state, pairs, params)
    p_max = np.max(np.abs(np.asarray(pressure(sim_x, carry.state))))
    for field, scale in term_scales(carry.state, out["xla"], scene.numerics.h, p_max).items():
        a, b = (np.asarray(getattr(out[k], field)) for k in ("xla", "native"))
        assert np.all(np.abs(a - b) <= RTOL * scale), field
    assert np.any(np.asarray(out["native"].acc))


def test_native_pass_over_padding_alone_matches_xla():
    """An outer list of padding pairs alone (as a list or a thread's chunk can be) adds
    nothing: the rates are the inner pairs' on both backends (which still act)."""

    def padding_outside(pairs, n):
        pad = jnp.full_like(pairs.i, n)
        return pairs._replace(i=pad, j=pad)

    assert_pass_matches_xla(SCENES["vessel"], padding_outside)


def test_native_step_calls_the_kernel_and_xla_does_not():
    scene = scenes.poiseuille(8, **CHANNEL)
    for b, expected in (("native", True), ("xla", False)):
        sim = build(backend(scene, b))
        params = sim.params()
        carry = sim.init(params)
        hlo = jax.jit(sim.parts.step).lower(carry, params).as_text()
        assert (native.TARGET in hlo) is expected, b


def grad(loss):
    return jax.grad(loss)(jnp.asarray(1.0))


def jvp(loss):
    return jax.jvp(loss, (jnp.asarray(1.0),), (jnp.asarray(1.0),))[1]


def assert_native_derivative_is_xla(scene, scaled, observe, derivative, **params):
    """d/dk at k = 1 of ``observe(state)`` after 5 steps with the ``scaled`` parameters
    multiplied by k: non-zero on the XLA backend, and the same to 1e-10 on the native one."""
    out = {}
    for b in ("xla", "native"):
        sim = build(backend(scene, b))
        base = sim.params(**params)
        carry = sim.init(base)

        def loss(k, sim=sim, carry=carry, base=base):
            p = base._replace(**{name: k * getattr(base, name) for name in scaled})
            c = jax.lax.fori_loop(0, 5, lambda _, c: sim.parts.step(c, p), carry)
            return observe(c.state)

        out[b] = float(derivative(loss))
    assert out["xla"] != 0.0
    assert out["native"] == pytest.approx(out["xla"], rel=1e-10)


@pytest.mark.slow  # the adjoints' own tests below cover the compiled kernels' vjp
def test_gradient_through_native_steps_is_the_xla_gradient():
    assert_native_derivative_is_xla(
        scenes.poiseuille(8, **CHANNEL), ["body_force"], lambda s: jnp.sum(s.v[:, 0] ** 2), grad
    )


def test_native_pass_under_vmap_matches_each_member():
    scene = scenes.poiseuille(8, **CHANNEL)
    sim = build(backend(scene, "native"))
    params = sim.params()
    carry = sim.init(params)
    states = jax.tree.map(lambda a: jnp.stack([a, a]), carry.state)
    states = states._replace(v=states.v * jnp.asarray([1.0, 2.0])[:, None, None])
    batched = jax.vmap(lambda s: sim.parts.fluid_pass(s, carry.pairs, params))(states)
    for m in range(2):
        one = sim.parts.fluid_pass(jax.tree.map(lambda a, m=m: a[m], states), carry.pairs, params)
        np.testing.assert_array_equal(np.asarray(batched.acc[m]), np.asarray(one.acc))


@pytest.mark.parametrize("scene", [scenes.poiseuille, scenes.taylor_green])
def test_native_backend_refuses_float32(scene):
    # a channel refuses as it is laid out (its length depends on the finder), others at build
    with pytest.raises(SceneError, match="float64"):
        build(scene(8, dtype="float32", pair_backend="native"))


@pytest.mark.parametrize("smoothing", [0.0, pytest.param(2e-7, marks=pytest.mark.slow)])
def test_native_springs_match_xla(smoothing):
    """The platelet springs agree to round-off (sums of a few terms in another order: 1e-12
    of the largest spring acceleration), the activations exactly with hard cutoffs (a max
    of the same values) and to round-off with tapered ones."""
    scene = SCENES["vessel, paper rules"]
    sim_x = build(backend(scene, "xla"))
    params = sim_x.params(smoothing=smoothing)
    carry = sim_x.advance(sim_x.init(params), params, 50)
    out = {}
    for b in ("xla", "native"):
        fns = build(backend(scene, b)).parts.platelet_fns
        hlo = jax.jit(fns.forces).lower(carry.state, carry.platelet_pairs, params).as_text()
        assert (native.SPRINGS in hlo) is (b == "native"), b
        out[b] = [
            np.asarray(a) for a in jax.jit(fns.forces)(carry.state, carry.platelet_pairs, params)
        ]
    (acc_x, act_x), (acc_n, act_n) = out["xla"], out["native"]
    assert np.max(np.abs(acc_x)) > 0 and np.max(act_x) > 0  # springs act, platelets activate
    np.testing.assert_allclose(acc_n, acc_x, rtol=0, atol=RTOL * np.max(np.abs(acc_x)))
    if smoothing:
        np.testing.assert_allclose(act_n, act_x, rtol=0, atol=RTOL)
    else:
        np.testing.assert_array_equal(act_n, act_x)


@pytest.mark.parametrize("smoothing", [0.0, pytest.param(2e-7, marks=pytest.mark.slow)])
def test_native_springs_adjoint_is_the_xla_vjp(smoothing):
    """Reverse mode through the compiled springs runs their compiled adjoint, and the
    cotangents of the positions, the activations and all six spring parameters are XLA's:
    to 1e-12 of the largest (a platelet has a few springs, so a few terms in another
    order). With hard cutoffs an activation's maximum is attained by several offers at
    once (1 against 1), and its cotangent is shared among them as jax shares a
    scatter-max's; with tapers the cutoffs' edges carry cotangents to d_ad, d_ag and w."""
    scene = SCENES["vessel, paper rules"]
    sim_x = build(backend(scene, "xla"))
    params = sim_x.params(smoothing=smoothing)
    carry = sim_x.advance(sim_x.init(params), params, 50)
    state, pairs = carry.state, carry.platelet_pairs
    rng = np.random.default_rng(2)
    out, cts = {}, None
    for b in ("xla", "native"):
        fns = build(backend(scene, b)).parts.platelet_fns

        def cotangents(x, act, p, cts, fns=fns):
            forces = lambda x, act, p: fns.forces(state._replace(x=x, activation=act), pairs, p)  # noqa: E731
            return jax.vjp(forces, x, act, p)[1](cts)

        if cts is None:
            acc, act = fns.forces(state, pairs, params)
            cts = (
                rng.standard_normal(acc.shape) / np.max(np.abs(acc)),
                rng.standard_normal(act.shape),
            )
        args = (state.x, state.activation, params, cts)
        hlo = jax.jit(cotangents).lower(*args).as_text()
        assert (native.SPRINGS_ADJOINT in hlo) is (b == "native"), b
        out[b] = jax.jit(cotangents)(*args)
    for k, name in enumerate(("x", "activation")):
        a, b = (np.asarray(out[m][k]) for m in ("xla", "native"))
        assert np.any(a), name
        np.testing.assert_allclose(b, a, rtol=0, atol=RTOL * np.max(np.abs(a)), err_msg=name)
    for name in native_spring_params(smoothing):
        a, b = (float(getattr(out[m][2], name)) for m in ("xla", "native"))
        assert a != 0.0 and b == pytest.approx(a, rel=RTOL), name


def native_spring_params(smoothing):
    """The spring parameters a run's springs depend on: the cutoffs only through tapers."""
    tapered = ("d_ad", "d_ag", "smoothing") if smoothing else ()
    return ("K_ad", "K_ag", "r0", *tapered)


@pytest.mark.slow  # ~25 s; the batching rule itself is checked in test_jax_private
def test_gradient_of_a_batch_through_native_steps_is_each_members():
    """Under vmap the compiled adjoints run member by member (the linear call that holds
    them has a batching rule of its own): the gradients of a batch, taken either way round,
    are the members' own."""
    sim = build(scenes.poiseuille(8))
    base = sim.params()
    carry = sim.init(base)

    def loss(k):
        p = base._replace(body_force=k * base.body_force)
        c = jax.lax.fori_loop(0, 3, lambda _, c: sim.parts.step(c, p), carry)
        return jnp.sum(c.state.v[:, 0] ** 2)

    ks = jnp.asarray([1.0, 2.0])
    alone = np.asarray([jax.grad(loss)(k) for k in ks])
    assert np.all(alone != 0.0)
    np.testing.assert_allclose(np.asarray(jax.vmap(jax.grad(loss))(ks)), alone, rtol=1e-12)
    batch = jax.grad(lambda ks: jnp.sum(jax.vmap(loss)(ks)))(ks)
    np.testing.assert_allclose(np.asarray(batch), alone, rtol=1e-12)


def test_a_checkpointed_step_keeps_the_kernels_results():
    """The backward pass of a checkpointed step (``gradients.nested``) re-runs the step's
    XLA part only: the compiled kernels' results are kept (``native.KEPT``), so the
    gradient's program runs the pair pass and the springs once per step, in its forward
    loop, where without the policy the backward loop runs them again."""
    sim = build(SCENES["vessel, paper rules"])
    params = sim.params()
    carry = sim.init(params)
    one = jax.checkpoint(sim.parts.step)  # without the policy
    runs = {
        "nested": gradients.nested(sim.parts.step, 4, levels=1),
        "plain": lambda c, p: jax.lax.scan(lambda c, _: (one(c, p), None), c, length=4)[0],
    }
    targets = (native.TARGET, native.SPRINGS, native.ADJOINT, native.SPRINGS_ADJOINT)
    counts = {}
    for name, run in runs.items():
        loss = lambda p, run=run: jnp.sum(run(carry, p).state.v ** 2)  # noqa: E731
        hlo = jax.jit(jax.grad(loss)).lower(params).compile().as_text()
        counts[name] = [hlo.count(f'custom_call_target="{t}"') for t in targets]
    assert counts == {"nested": [1, 1, 1, 1], "plain": [2, 2, 1, 1]}


@pytest.mark.slow  # the springs' adjoint is checked in the default suite
def test_gradient_through_native_springs_is_the_xla_gradient():
    assert_native_derivative_is_xla(
        SCENES["vessel, paper rules"],
        ["K_ad", "K_ag"],
        lambda s: jnp.sum(s.v[:, 1] ** 2) + jnp.sum(s.activation),
        grad,
        smoothing=2e-7,
    )


# The adjoints against XLA's vjp: each cotangent adds up some hundred pair terms of either
# sign, which cancel as the forward sums' do (a developed channel's pressure terms are ~500
# times their sum), so the two orders of addition differ by up to ~1e-11 of a field's
# largest cotangent (measured: 2e-11 in the channel with the corrected continuity, 1e-13 in
# the vessel); a wrong or missing term shows at its own size, far above.
ADJOINT_RTOL = 1e-10


def perturbed_pass_input(sim, carry, params):
    """The pass's fields at a moved state, the constant ones (masses, boundary sources,
    fluid flags) given generic values, so that every cotangent has something to carry."""
    ctx = integrate.context(sim.scene, sim.layout)
    inp = integrate._pass_input(ctx, carry.state, params, jnp.zeros(2))
    rng = np.random.default_rng(0)
    jitter = lambda a: None if a is None else a * rng.uniform(0.5, 1.5, a.shape)  # noqa: E731
    return inp._replace(m=jitter(inp.m), source=jitter(inp.source), fluid=jitter(inp.fluid))


SLOW_ADJOINTS = SLOW_SCENES | {"vessel, paper rules"}  # its pass is the vessel's, rules aside


@pytest.mark.parametrize(
    "name",
    [pytest.param(n, marks=[pytest.mark.slow] if n in SLOW_ADJOINTS else []) for n in SCENES],
)
def test_native_pass_adjoint_is_the_xla_vjp(name):
    """Reverse mode through the compiled pass runs its compiled adjoint, and the cotangents
    of every field the pass reads (positions, velocities, densities, pressures, masses,
    sources, correction matrices and their Laplacian factors, wall distances, the
    diffusion's flags and density gradients) are XLA's to ``ADJOINT_RTOL`` of each field's
    largest; the wall flags, which only select a branch, and the fields a scene's pass
    does not read have none on either backend."""
    scene = SCENES[name]
    sim_x = build(backend(scene, "xla"))
    params = sim_x.params()
    carry = sim_x.advance(sim_x.init(params), params, 20)
    inp = perturbed_pass_input(sim_x, carry, params)
    pairs = carry.pairs
    rng = np.random.default_rng(1)
    out, cts = {}, None
    for b in ("xla", "native"):
        ctx = integrate.context(backend(scene, b), sim_x.layout)

        def cotangents(inp, cts, ctx=ctx):
            _, vjp = jax.vjp(lambda f: ctx.rates(f, pairs.i, pairs.j, pairs.i_in, pairs.j_in), inp)
            return vjp(cts)[0]

        if cts is None:
            rates = ctx.rates(inp, pairs.i, pairs.j, pairs.i_in, pairs.j_in)
            cts = jax.tree.map(
                lambda a: rng.standard_normal(a.shape) / (np.max(np.abs(a)) or 1), rates
            )
        hlo = jax.jit(cotangents).lower(inp, cts).as_text()
        assert (native.ADJOINT in hlo) is (b == "native"), b
        out[b] = jax.jit(cotangents)(inp, cts)
    leaves = {k: jax.tree_util.tree_leaves_with_path(v) for k, v in out.items()}
    for (path, a), (_, b) in zip(leaves["xla"], leaves["native"], strict=True):
        field, a, b = jax.tree_util.keystr(path), np.asarray(a), np.asarray(b)
        if not np.any(a):  # the wall flags, or a field this scene's pass does not read
            assert not np.any(b), field
            continue
        np.testing.assert_allclose(
            b, a, rtol=0, atol=ADJOINT_RTOL * np.max(np.abs(a)), err_msg=field
        )
    assert np.any(np.asarray(out["xla"].x))


def pair_set(i, j, n):
    i, j = np.asarray(i), np.asarray(j)
    return set(zip(i[i < n].tolist(), j[i < n].tolist(), strict=True))


@pytest.mark.parametrize(
    "name",
    [
        "vessel",
        pytest.param("poiseuille, cubic", marks=pytest.mark.slow),  # periodic: two-cell test
        pytest.param("taylor-green, wendland", marks=pytest.mark.slow),
    ],
)
def test_native_finder_lists_the_pairs_jax_md_lists(name):
    """The same pairs, split the same way (outer and inner lists, parked particles and
    wall-wall pairs left out), from a state that has moved off the lattice; and a particle
    moved past half the skin, and only then, triggers a rebuild."""
    scene = SCENES[name]
    sim = build(backend(scene, "xla"))
    params = sim.params()
    s = sim.advance(sim.init(params), params, 20).state
    s = s._replace(x=s.x + 0.3 * scene.numerics.dx * jnp.sin(1e6 * s.x[:, ::-1]))
    lists = {}
    for b in ("xla", "native"):
        parts = build(backend(scene, b)).parts
        pairs = parts.pair_fns.allocate(s.x, role=parts.roles(s))
        lists[b] = [pair_set(pairs.i, pairs.j, len(s.x))]
        if pairs.i_in is not None:
            lists[b].append(pair_set(pairs.i_in, pairs.j_in, len(s.x)))
        for frac, expected in ((0.4, False), (0.6, True)):  # of the skin; half triggers
            moved = s.x.at[7, 0].add(frac * scene.numerics.skin * scene.numerics.dx)
            need = parts.pair_fns.needs_rebuild(moved, pairs, parts.roles(s))
            assert bool(need) is expected, (b, frac)
    assert lists["native"] == lists["xla"] and all(lists["xla"])


def test_native_finder_holds_in_a_periodic_box_of_two_cells():
    """Below three list radii across a periodic box jax-md's cell list misses pairs (the XLA
    path then tests every pair); the compiled finder lists exactly the brute-force set."""
    scene = scenes.taylor_green(12, kernel="wendland", h_ratio=2.0)
    for b in ("native", "xla"):
        sim = build(backend(scene, b))
        x, extent = np.asarray(sim.layout.x), sim.layout.extent
        x = (x + 0.2 * scene.numerics.dx * np.sin(1e6 * x[:, ::-1])) % extent
        pairs = sim.parts.pair_fns.allocate(jnp.asarray(x))
        dr = x[:, None] - x[None]
        dr -= extent * np.round(dr / extent)
        radius = scene.cutoff + scene.numerics.skin * scene.numerics.dx
        i, j = np.nonzero(np.triu(np.sum(dr**2, -1) < radius**2, 1))
        expected = set(zip(i.tolist(), j.tolist(), strict=True))
        assert pair_set(pairs.i, pairs.j, len(x)) == expected, b


def test_a_channel_scene_is_the_same_on_either_backend():
    # the strip's length used to depend on whether a C++ compiler was found (7 spacings
    # or 11), so a scene file written on one machine failed to build on another
    for make in (scenes.poiseuille, scenes.couette):
        native_scene, xla_scene = (make(20, pair_backend=b) for b in ("native", "xla"))
        assert native_scene.geometry == xla_scene.geometry
        build(xla_scene)  # lists its pairs without cells


@pytest.mark.slow
def test_forward_mode_through_native_steps_is_the_xla_derivative():
    """jax.jvp (and so jacfwd) runs through the compiled pass and springs: the directional
    derivative of a loss after 5 vessel steps, in K_ag and the inlet velocity, is the XLA one."""
    assert_native_derivative_is_xla(
        SCENES["vessel, paper rules"],
        ["K_ag", "inlet_velocity"],
        lambda s: jnp.sum(s.v**2) + jnp.sum(s.activation),
        jvp,
        smoothing=2e-7,
    )
