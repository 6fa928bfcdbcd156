"""The private JAX surface (``sphjax.numerics.jax_private``) is there and does what ``native`` needs.

A jax upgrade that moves or changes one of its names fails here, before it fails as a
confusing error deep inside a batched gradient."""

import jax
import jax.numpy as jnp
import numpy as np

from sphjax.numerics import jax_private, native  # noqa: F401  (native registers the batching rule)


def test_the_installed_jax_is_the_one_the_private_surface_was_checked_against():
    assert jax.__version__ == jax_private.CHECKED, (
        f"jax {jax.__version__} is installed, sphjax/numerics/jax_private.py was checked against "
        f"jax {jax_private.CHECKED}: check its three private names against the new jax, run "
        "tests/test_jax_private.py and tests/test_native.py, then set CHECKED"
    )


def test_a_linear_call_runs_under_vmap_forward_and_transposed():
    """y = A x as a linear call, batched over A and x (jax alone refuses it): the values and
    the cotangents are those of the unbatched product, member by member."""

    def apply(a, x):
        return jax.custom_derivatives.linear_call(lambda a, x: a @ x, lambda a, ct: a.T @ ct, a, x)

    a = jnp.arange(12.0).reshape(3, 2, 2)
    x = jnp.arange(6.0).reshape(3, 2) + 1.0
    np.testing.assert_array_equal(jax.vmap(apply)(a, x), jnp.einsum("bij,bj->bi", a, x))
    grad = jax.vmap(jax.grad(lambda a, x: jnp.sum(apply(a, x)), argnums=1))(a, x)
    np.testing.assert_array_equal(grad, jnp.einsum("bij,bi->bj", a, jnp.ones((3, 2))))


def test_a_closed_jaxpr_runs_as_a_function():
    closed = jax.make_jaxpr(lambda x: 2.0 * x + 1.0)(1.0)
    assert jax_private.jaxpr_as_fun(closed)(3.0) == [7.0]
