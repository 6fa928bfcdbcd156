"""Validation scenes with analytic solutions (Morris, Fox & Zhu 1997; Taylor & Green 1937).

Defaults are the usual benchmark: plates 1 mm apart, nu = 1e-6 m^2/s, rho = 1000 kg/m^3,
Re = 0.0125 (Poiseuille body force F = 1e-4 m/s^2, u_max = 1.25e-5 m/s; Couette plate speed
V0 = 1.25e-5 m/s).
"""

from __future__ import annotations

import math

from sphjax import kernels
from sphjax.scene import Fluid, Geometry, Numerics, Scales, Scene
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
