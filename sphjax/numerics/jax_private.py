"""The private JAX this package relies on, in one place, so that moving the jax pin means
reading this file and running ``tests/test_jax_private.py``.

``native`` needs ``jax.custom_derivatives.linear_call`` under ``vmap``, which jax leaves
undefined: it registers a batching rule for the linear call's primitive and, inside it,
evaluates the callee's closed jaxpr as a function. Neither the primitive, nor the table of
batching rules, nor ``jaxpr_as_fun`` is public API. The jax these were checked against is
``CHECKED``; the test fails, naming this file, when the installed jax is another one or
when one of the three is gone.
"""

from __future__ import annotations

from collections.abc import Callable

from jax._src.core import jaxpr_as_fun
from jax._src.custom_derivatives import linear_call_p
from jax._src.interpreters.batching import fancy_primitive_batchers

CHECKED = "0.10.1"

__all__ = ["CHECKED", "jaxpr_as_fun", "batch_linear_call"]


def batch_linear_call(rule: Callable) -> None:
    """Make ``rule(axis_data, args, dims, **params) -> (outputs, out_dims)`` the linear
    call's batching rule (the signature of jax's "fancy" batchers)."""
    fancy_primitive_batchers[linear_call_p] = rule
