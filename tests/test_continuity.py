"""The continuity equation against the summation density it should track."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import fluid, kernels
from sphjax.neighbors import pair_list


@pytest.mark.parametrize("corrected_continuity", [False, True])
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
