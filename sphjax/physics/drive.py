"""The time dependence of the flow's drive: a steady or pulsatile body force and inflow.

The body force and the inlet's mean velocity are ``Params.body_force`` and
``Params.inlet_velocity`` times the waveform g(t) = 1 + a sin(2 pi t / T) (``pulse``),
a = ``Params.pulse_amplitude``, T = ``Params.pulse_period``; T = 0 (the default) or a = 0
is the steady drive g = 1.
"""

from __future__ import annotations

import jax.numpy as jnp

from sphjax.state import Params


def pulse(params: Params, t):
    """g(t) = 1 + a sin(2 pi t / T), or 1 where T = 0 (no NaN there, in values or gradients)."""
    period = jnp.asarray(params.pulse_period)
    steady = period <= 0
    phase = 2 * jnp.pi * t / jnp.where(steady, 1.0, period)
    return jnp.where(steady, 1.0, 1.0 + params.pulse_amplitude * jnp.sin(phase))


def peak(amplitude: float, period: float) -> float:
    """The largest |g(t)| for an amplitude a >= 0: 1 + a, or 1 for a steady drive (T = 0)."""
    return 1.0 + amplitude if period > 0 else 1.0
