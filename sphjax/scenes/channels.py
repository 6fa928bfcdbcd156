"""Validation scenes with analytic solutions (Morris, Fox & Zhu 1997; Womersley 1955;
Taylor & Green 1937).

Defaults are the usual benchmark: plates 1 mm apart, nu = 1e-6 m^2/s, rho = 1000 kg/m^3,
Re = 0.0125 (Poiseuille body force F = 1e-4 m/s^2, u_max = 1.25e-5 m/s; Couette plate speed
V0 = 1.25e-5 m/s); the Womersley channel pulses that body force.
"""

from __future__ import annotations

import dataclasses
import math

from sphjax import drive, kernels
from sphjax.scene import Fluid, Geometry, Numerics, Scales, Scene, SceneError
from sphjax.state import Params


def _channel_length(num: Numerics) -> float:
    """The periodic length (m): the shortest strip whose pairs both pair finders list exactly.

    The flow is uniform along x, so the length changes nothing but the cost (the error at
    t = 0.1125 s is the same to five digits at 7 and 11 spacings, 10-14 across). Twice the
    list radius (cutoff + skin) keeps each pair at one periodic image (``neighbors``); the
    scene is the same whichever backend runs it.
    """
    radius = kernels.get(num.kernel).support * num.h_ratio + num.skin  # in spacings
    return math.ceil(2.0 * radius) * num.dx


def poiseuille(
    resolution: int = 20,
    width: float = 1e-3,
    body_force: float = 1e-4,
    nu: float = 1e-6,
    **numerics,
) -> Scene:
    """Plane Poiseuille flow driven by a body force, periodic in x, from rest."""
    dx = width / resolution
    num = Numerics(dx=dx, **numerics)
    u_max = body_force * width**2 / (8 * nu)
    return Scene(
        name="poiseuille",
        geometry=Geometry(length=_channel_length(num), width=width),
        numerics=num,
        scales=Scales(velocity=u_max, length=width, acceleration=body_force),
        fluid=Fluid(nu=nu),
        params=Params(body_force=(body_force, 0.0)),
    )


PHASES = 16  # the Womersley scene's dt divides its period into a multiple of this many steps
STEPS_PER_PERIOD = 50  # the fewest steps per period of the Womersley scene


def womersley(
    resolution: int = 20,
    alpha: float = 3.0,
    amplitude: float = 1.0,
    width: float = 1e-3,
    body_force: float = 1e-4,
    nu: float = 1e-6,
    **numerics,
) -> Scene:
    """Pulsatile plane channel flow, periodic in x, from rest: the body force
    F (1 + a sin(2 pi t / T)) with the period T = 2 pi / omega of the Womersley number
    alpha = (W/2) sqrt(omega / nu), i.e. omega = nu (2 alpha / W)^2 (``analytic.womersley``).

    The scales cover the peak drive: speed (1 + a) F W^2 / (8 nu), the largest Poiseuille
    speed (the flow lies between the steady flows of the least and the largest force),
    acceleration (1 + a) F. Unless ``dt`` is given, dt = T / n with n the smallest multiple
    of ``PHASES`` (16) that is at least ``STEPS_PER_PERIOD`` (50) and T / (the largest
    stable dt): at least 64 steps per period, and 16 equally spaced phases on steps.
    """
    if not (math.isfinite(alpha) and alpha > 0):
        raise SceneError(f"the Womersley number alpha must be a positive number, got {alpha!r}")
    dx = width / resolution
    num = Numerics(dx=dx, **numerics)
    period = 2 * math.pi / (nu * (2 * alpha / width) ** 2)
    peak = drive.peak(amplitude, period)
    scene = Scene(
        name="womersley",
        geometry=Geometry(length=_channel_length(num), width=width),
        numerics=num,
        scales=Scales(
            velocity=peak * body_force * width**2 / (8 * nu),
            length=width,
            acceleration=peak * body_force,
        ),
        fluid=Fluid(nu=nu),
        params=Params(body_force=(body_force, 0.0), pulse_amplitude=amplitude, pulse_period=period),
    )
    if num.dt is not None:
        return scene
    steps = max(STEPS_PER_PERIOD, period / scene.dt)
    steps = PHASES * math.ceil(steps / PHASES)
    return scene.replace(numerics=dataclasses.replace(num, dt=period / steps))


def couette(
    resolution: int = 20,
    width: float = 1e-3,
    velocity: float = 1.25e-5,
    nu: float = 1e-6,
    **numerics,
) -> Scene:
    """Plane Couette flow: the upper plate moves at ``velocity`` from t = 0."""
    dx = width / resolution
    num = Numerics(dx=dx, **numerics)
    return Scene(
        name="couette",
        geometry=Geometry(length=_channel_length(num), width=width),
        numerics=num,
        scales=Scales(velocity=velocity, length=width),
        fluid=Fluid(nu=nu),
        params=Params(wall_velocity=velocity),
    )


def taylor_green(
    resolution: int = 32, side: float = 1e-3, velocity: float = 1e-3, nu: float = 1e-6, **numerics
) -> Scene:
    """Decaying Taylor-Green vortex in a periodic square (Re = U side / nu = 1 by default)."""
    dx = side / resolution
    return Scene(
        name="taylor-green",
        geometry=Geometry(length=side, width=side, wall_layers=0),
        numerics=Numerics(dx=dx, **numerics),
        scales=Scales(velocity=velocity, length=side, pressure=0.5 * 1000.0 * velocity**2),
        fluid=Fluid(nu=nu),
        initial="taylor_green",
    )
