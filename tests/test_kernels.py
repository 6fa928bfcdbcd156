"""Kernel properties: normalisation, compact support, monotonic decrease, gradient."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphjax.physics import kernels


@pytest.mark.parametrize("name", ["cubic", "wendland"])
@pytest.mark.parametrize("dim", [2, 3])
def test_normalised(name, dim):
    k = kernels.get(name, dim)
    h = 0.7
    r = np.linspace(0, 2 * h, 20001)
    w = np.asarray(k.w(jnp.asarray(r**2), h))
    shell = 2 * np.pi * r if dim == 2 else 4 * np.pi * r**2
    integral = np.trapezoid(w * shell, r)
    # trapezoid on 20k points of a C1/C2 function: error far below 1e-6
    assert integral == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("name", ["cubic", "wendland"])
def test_compact_support_positive_and_decreasing_inside(name):
    k = kernels.get(name)
    h = 1.3
    r2 = jnp.asarray([(2 * h) ** 2, (2.5 * h) ** 2, 100.0])
    assert np.all(np.asarray(k.w(r2, h)) == 0)
    assert np.all(np.asarray(k.f(r2, h)) == 0)
    # a function of r^2 alone (so W(x_ab) = W(x_ba)), positive and strictly decreasing in r
    # inside the support, and (1/r) dW/dr < 0 there
    r = np.linspace(0.01, 2 * h - 1e-3, 400)
    w = np.asarray(k.w(jnp.asarray(r**2), h))
    assert np.all(w > 0) and np.all(np.diff(w) < 0)
    assert np.all(np.asarray(k.f(jnp.asarray(r**2), h)) < 0)


@pytest.mark.parametrize("name", ["cubic", "wendland"])
@pytest.mark.parametrize("dim", [2, 3])
def test_gradient_matches_autodiff(name, dim):
    k = kernels.get(name, dim)
    h = 0.9
    for r in [0.05, 0.3, 0.89, 1.2, 1.7]:
        dwdr = jax.grad(lambda s: k.w(s**2, h))(r)
        assert float(k.f(jnp.asarray(r * r), h)) * r == pytest.approx(float(dwdr), rel=1e-10)


def test_finite_at_zero_distance():
    for name in ["cubic", "wendland"]:
        k = kernels.get(name)
        g = jax.grad(lambda r2, k=k: k.w(r2, 1.0) + k.f(r2, 1.0))(jnp.asarray(0.0))
        assert np.isfinite(float(g))
        assert np.isfinite(float(k.f(jnp.asarray(0.0), 1.0)))


def test_unknown_kernel():
    with pytest.raises(ValueError, match="choose one of"):
        kernels.get("gauss")
