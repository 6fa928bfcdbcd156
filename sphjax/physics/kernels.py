"""SPH smoothing kernels with compact support 2h, in 2D and 3D.

A kernel is a pair of functions of the squared distance ``r2`` and the smoothing length
``h``: ``w(r2, h)`` = W(r) and ``f(r2, h)`` = (1/r) dW/dr, so that the gradient with respect
to the first particle is ``grad_a W_ab = x_ab * f``. Writing the gradient as (1/r) dW/dr
removes the 1/r singularity: both are finite, and differentiable, at r = 0.

- Cubic spline (Monaghan & Lattanzio 1985):
  W = a_d [1 - 3/2 q^2 + 3/4 q^3] (q < 1), a_d/4 (2 - q)^3 (1 <= q < 2), with
  a_2 = 10 / (7 pi h^2), a_3 = 1 / (pi h^3).
- Wendland C2 (Wendland 1995; Dehnen & Aly 2012):
  W = a_d (1 - q/2)^4 (2q + 1), q < 2, with a_2 = 7 / (4 pi h^2), a_3 = 21 / (16 pi h^3).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax.numpy as jnp

Array = jnp.ndarray


# the normalisation a_d of each kernel in 2D and 3D (W = a_d / h^d w(q))
NORMS = {
    "cubic": {2: 10.0 / (7.0 * math.pi), 3: 1.0 / math.pi},
    "wendland": {2: 7.0 / (4.0 * math.pi), 3: 21.0 / (16.0 * math.pi)},
}


class Kernel(NamedTuple):
    """W(r) and (1/r) dW/dr as functions of (r2, h); support radius ``support * h``."""

    name: str
    w: Callable[[Array, Array], Array]
    f: Callable[[Array, Array], Array]
    support: float = 2.0


def safe_sqrt(x: Array) -> Array:
    """sqrt with a finite gradient at 0 (padding pairs and coincident particles)."""
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def _q(r2: Array, h: Array) -> Array:
    return jnp.minimum(safe_sqrt(r2) / h, 2.0)


def cubic_spline(dim: int = 2) -> Kernel:
    """Cubic B-spline M4 kernel."""
    norm = NORMS["cubic"][_check_dim(dim)]

    def w(r2, h):
        q = _q(r2, h)
        inner = 1.0 - 1.5 * q**2 + 0.75 * q**3
        outer = 0.25 * (2.0 - q) ** 3
        return norm / h**dim * jnp.where(q < 1.0, inner, outer)

    def f(r2, h):
        q = _q(r2, h)
        # dW/dq / q: inner (-3 + 9/4 q), outer -3/4 (2 - q)^2 / q (q >= 1, no singularity)
        inner = -3.0 + 2.25 * q
        outer = -0.75 * (2.0 - q) ** 2 / jnp.maximum(q, 1.0)
        return norm / h ** (dim + 2) * jnp.where(q < 1.0, inner, outer)

    return Kernel("cubic", w, f)


def wendland_c2(dim: int = 2) -> Kernel:
    """Wendland C2 kernel: no pairing instability, positive Fourier transform."""
    norm = NORMS["wendland"][_check_dim(dim)]

    def w(r2, h):
        q = _q(r2, h)
        return norm / h**dim * (1.0 - 0.5 * q) ** 4 * (2.0 * q + 1.0)

    def f(r2, h):
        q = _q(r2, h)
        return -5.0 * norm / h ** (dim + 2) * (1.0 - 0.5 * q) ** 3

    return Kernel("wendland", w, f)


KERNELS = {"cubic": cubic_spline, "wendland": wendland_c2}


def get(name: str, dim: int = 2) -> Kernel:
    """The kernel called ``name`` ("cubic" or "wendland") in ``dim`` dimensions."""
    if name not in KERNELS:
        raise ValueError(f"unknown kernel {name!r}: choose one of {sorted(KERNELS)}")
    return KERNELS[name](dim)


def _check_dim(dim: int) -> int:
    if dim not in (2, 3):
        raise ValueError(f"kernels are defined for dim 2 or 3, got {dim}")
    return dim
