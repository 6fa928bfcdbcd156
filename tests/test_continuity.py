"""The continuity equation against the summation density it should track."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphjax.numerics.neighbors import pair_list
from sphjax.physics import fluid, kernels


@pytest.mark.parametrize(
    "corrected_continuity", [False, pytest.param(True, marks=pytest.mark.slow)]
)
def test_continuity_rate_against_the_summation_density_rate(corrected_continuity):
    # disordered particles at a uniform density, random velocities, periodic box
    rng = np.random.default_rng(5)
    side, h = 16, 2.0 / 16
    g = (np.arange(side) + 0.5) / side
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    x = jnp.asarray(x + rng.uniform(-0.2, 0.2, x.shape) / side)
    v = jnp.asarray(rng.normal(size=x.shape))
    n, extent = len(x), jnp.ones(2)
    kern = kernels.get("wendland", 2)
    pairs = pair_list(np.ones(2), (True, True), 2 * h, 0.1 * h).allocate(x)
    m = jnp.full(n, 1000.0 / n)
    rho = jnp.full(n, 1000.0)
    identity = fluid.Correction(jnp.broadcast_to(jnp.eye(2), (n, 2, 2)), jnp.ones(n))
    moment = fluid.pair_pass(kern, h, 0.0, extent, (True, True), boundaries=False)(
        fluid.PassInput(x, v, rho, 0 * rho, m, 0 * rho, identity, None, None), pairs.i, pairs.j
    ).moment
    corr = fluid.correction(moment, jnp.ones(n, bool))
    inp = fluid.PassInput(x, v, rho, 0 * rho, m, 0 * rho, corr, None, None)
    rates = fluid.pair_pass(
        kern,
        h,
        1e-6,
        extent,
        (True, True),
        boundaries=False,
        corrected_continuity=corrected_continuity,
    )(inp, pairs.i, pairs.j)

    def summation(y):
        dr = y[pairs.i.clip(0, n - 1)] - y[pairs.j.clip(0, n - 1)]
        dr = dr - jnp.round(dr)  # periodic, unit box
        w = jnp.where(pairs.i < n, kern.w(jnp.sum(dr**2, -1), h), 0.0)
        return m[0] * jax.ops.segment_sum(w, pairs.i, n) + m[0] * jnp.zeros(n).at[pairs.j].add(
            w, mode="drop"
        )

    rate = jax.jvp(summation, (x,), (v,))[1]
    scale = float(jnp.max(jnp.abs(rate)))
    gap = float(jnp.max(jnp.abs(rates.drho - rate))) / scale
    if corrected_continuity:
        # the corrected divergence is another rate: on this disorder (20 % of dx) it departs
        # from the summation density's by several per cent, so the two drift apart
        assert gap > 0.01
    else:
        # the plain kernel gradient at a uniform density is the summation density's time
        # derivative to round-off, whatever the correction does to the other terms
        assert gap < 1e-10


def _disordered_box(seed=5, side=16):
    """Particles 20 % of dx off a lattice in a periodic unit box, and their pair list."""
    rng = np.random.default_rng(seed)
    h = 2.0 / side
    g = (np.arange(side) + 0.5) / side
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    x = jnp.asarray(x + rng.uniform(-0.2, 0.2, x.shape) / side)
    pairs = pair_list(np.ones(2), (True, True), 2 * h, 0.1 * h).allocate(x)
    return x, h, pairs, rng


def test_density_diffusion_moves_density_from_dense_to_light_and_keeps_its_volume_sum():
    x, h, pairs, rng = _disordered_box()
    n, kern = len(x), kernels.get("wendland", 2)
    m = jnp.full(n, 1000.0 / n)
    rho = jnp.asarray(1000.0 * (1 + 0.01 * rng.normal(size=n)))
    zero = jnp.zeros((n, 2))
    inp = fluid.PassInput(x, zero, rho, 0 * rho, m, 0 * rho, None, None, None)

    def rate(diffusion, density=rho):
        rates = fluid.pair_pass(kern, h, 0.0, jnp.ones(2), (True, True), False, diffusion=diffusion)
        return rates(inp._replace(rho=density), pairs.i, pairs.j).drho

    # at rest only the diffusion acts; a uniform density is left alone
    assert float(jnp.max(jnp.abs(rate(0.1, jnp.full(n, 1000.0))))) == 0.0
    d = rate(0.1)
    # it is antisymmetric pair by pair in V_a D_a, so sum_a V_a D_a = 0 (to round-off)
    vol = m / rho
    assert abs(float(jnp.sum(vol * d))) < 1e-12 * float(jnp.sum(vol * jnp.abs(d)))
    # and it is a diffusion: it lowers the density variance, the densest particle loses
    assert float(jnp.sum((rho - rho.mean()) * d)) < 0
    assert float(d[jnp.argmax(rho)]) < 0 < float(d[jnp.argmin(rho)])
    # linear in its coefficient
    np.testing.assert_allclose(np.asarray(rate(0.2)), 2 * np.asarray(d), rtol=1e-12)


def test_delta_sph_diffusion_leaves_a_linear_density_alone_where_its_support_is_cut():
    # Only the middle band of a periodic box is fluid, so the diffusion sum (fluid pairs
    # only) is one-sided at the band's edges. The Molteni-Colagrossi term alone (psi =
    # 2 (rho_b - rho_a) x_ba / r^2) then diffuses the gradient of a linear density; with
    # delta-SPH's renormalised gradient G subtracted, psi . grad W vanishes pair by pair.
    x, h, pairs, rng = _disordered_box(seed=9)
    n, kern = len(x), kernels.get("wendland", 2)
    m = jnp.full(n, 1000.0 / n)
    rho = 1000.0 * (1 + 0.01 * x[:, 0] - 0.005 * x[:, 1])  # no wrap within 2h of the band
    band = ((x[:, 0] > 0.3) & (x[:, 0] < 0.7) & (x[:, 1] > 0.3) & (x[:, 1] < 0.7)).astype(float)
    zero = jnp.zeros((n, 2))
    ident = fluid.correction(jnp.tile(jnp.array([1.0, 0.0, 1.0]), (n, 1)), jnp.ones(n, bool))
    inp = fluid.PassInput(x, zero, rho, 0 * rho, m, 0 * rho, ident, None, None, band)
    rates = fluid.pair_pass(kern, h, 0.0, jnp.ones(2), (True, True), False, diffusion=0.1)
    first = rates(inp, pairs.i, pairs.j)
    L = fluid.correction(first.moment, jnp.ones(n, bool)).L
    grad = jnp.einsum("nij,nj->ni", L, first.grad_rho)
    inside = np.asarray(band, bool)
    np.testing.assert_allclose(np.asarray(grad)[inside], [[10.0, -5.0]] * inside.sum(), rtol=1e-9)
    plain = np.asarray(first.drho)[inside]  # G = 0: the Molteni-Colagrossi form
    delta = np.asarray(rates(inp._replace(grad_rho=grad), pairs.i, pairs.j).drho)[inside]
    scale = np.abs(plain).max()
    assert scale > 1.0  # kg/m^3/s: the one-sided sums at the band's edge are not small
    assert np.abs(delta).max() < 1e-9 * scale


@pytest.mark.parametrize("block", [0, 64, 1000])
def test_pairs_taken_in_blocks_give_the_sums_of_one_sweep(block):
    x, h, pairs, rng = _disordered_box(seed=7)
    n, kern = len(x), kernels.get("cubic", 2)
    v = jnp.asarray(rng.normal(size=x.shape))
    rho = jnp.asarray(1000.0 * (1 + 0.01 * rng.normal(size=n)))
    m, p = jnp.full(n, 1000.0 / n), jnp.asarray(rng.normal(size=n))
    source = jnp.asarray(rng.uniform(size=n) > 0.5, float)
    corr = fluid.correction(jnp.tile(jnp.array([1.1, 0.05, 0.9]), (n, 1)), jnp.ones(n, bool))
    inp = fluid.PassInput(x, v, rho, p, m, source, corr, None, None)

    def rates(block):
        fn = fluid.pair_pass(kern, h, 1e-3, jnp.ones(2), (True, True), True, block=block)
        return fn(inp, pairs.i, pairs.j)

    one, blocked = rates(10**9), rates(block)
    assert pairs.i.shape[0] > 1000  # several blocks for every block size but 0
    for a, b in zip(one, blocked, strict=True):
        np.testing.assert_allclose(
            np.asarray(b), np.asarray(a), rtol=1e-12, atol=1e-12 * float(jnp.max(jnp.abs(a)))
        )
