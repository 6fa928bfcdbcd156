"""Dummy-particle walls: pressure extrapolated from the fluid, prescribed velocity.

For a boundary particle w with fluid neighbours f (Adami, Hu & Adams 2012, Eq. 27):

    p_w = [sum_f p_f W_wf + (g - a_w) . sum_f rho_f x_wf W_wf] / sum_f W_wf

and rho_w follows from p_w by the equation of state. The wall's own velocity enters
continuity and the viscous term; no slip at the wall surface comes from the distance ratio
of Morris et al. (1997) in the pair pass (``fluid.pair_pass``). A wall that moves at
constant velocity has a_w = 0 (Couette).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

Array = jnp.ndarray


class Extrapolated(NamedTuple):
    p: Array  # (N,) extrapolated pressure, 0 where no fluid is near
    v_mean: Array  # (N, 2) kernel-weighted fluid velocity, or ``fallback`` where none is near
    near: Array  # (N,) bool, some fluid within the support


def extrapolate(bsum: Array, body_force: Array, fallback: Array) -> Extrapolated:
    """Shepard-weighted pressure and velocity of the fluid around each particle."""
    sw = bsum[:, 0]
    near = sw > 0
    inv = jnp.where(near, 1.0 / jnp.where(near, sw, 1.0), 0.0)
    p = (bsum[:, 1] + bsum[:, 2:4] @ body_force) * inv
    v_mean = jnp.where(near[:, None], bsum[:, 4:6] * inv[:, None], fallback)
    return Extrapolated(p, v_mean, near)


def wall_velocity(wall_side: Array, upper_velocity: Array) -> Array:
    """(N, 2) prescribed velocity: 0 on the lower wall, (upper_velocity, 0) on the upper."""
    vx = jnp.where(wall_side == 2, upper_velocity, 0.0)
    return jnp.stack([vx, jnp.zeros_like(vx)], -1)
