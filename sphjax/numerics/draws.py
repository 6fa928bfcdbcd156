"""Counter-based random draws: a uniform number from (seed, particle, counter) alone.

A draw depends on nothing but its three keys, so a run restarted from a snapshot repeats
its draws exactly, a batch of seeds is one program (the seed is data, not a static choice),
and no generator state has to be carried or stored. Each key passes through an integer
mixing function (Wellons' "lowbias32": xor-shifts and two odd multipliers, a bijection of
the 32-bit integers with full avalanche) and is combined with the next; the top 24 bits of
the result give a uniform number in [0, 1).
"""

from __future__ import annotations

import jax.numpy as jnp

Array = jnp.ndarray

INITIAL = 0xFFFFFFFF  # the counter of the initial placement (steps count from 0)


def _mix(h: Array) -> Array:
    h = h ^ (h >> 16)
    h = h * jnp.uint32(0x7FEB352D)
    h = h ^ (h >> 15)
    h = h * jnp.uint32(0x846CA68B)
    return h ^ (h >> 16)


def uniform(seed, particle, counter) -> Array:
    """U[0, 1) from the keys (any integer arrays that broadcast together), float64 where
    enabled: the same keys give the same number on every backend and in every batch."""
    u32 = lambda a: jnp.asarray(a).astype(jnp.uint32)  # noqa: E731
    h = _mix(u32(seed) ^ jnp.uint32(0x9E3779B9))
    h = _mix(h ^ u32(particle))
    h = _mix(h ^ u32(counter))
    return (h >> 8).astype(jnp.result_type(float)) * (1.0 / (1 << 24))
