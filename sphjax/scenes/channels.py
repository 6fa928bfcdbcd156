"""Validation scenes with analytic solutions (Morris, Fox & Zhu 1997; Womersley 1955;
Taylor & Green 1937; lubrication theory, Reynolds 1886).

Defaults are the usual benchmark: plates 1 mm apart, nu = 1e-6 m^2/s, rho = 1000 kg/m^3,
Re = 0.0125 (Poiseuille body force F = 1e-4 m/s^2, u_max = 1.25e-5 m/s; Couette plate speed
V0 = 1.25e-5 m/s); the Womersley channel pulses that body force.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sphjax.physics import drive, kernels, lumen
from sphjax.scene import (
    Fluid,
    Geometry,
    Numerics,
    Platelets,
    Scales,
    Scene,
    SceneError,
    typed_arguments,
)
from sphjax.state import Params


def _positive(where: str, **values) -> None:
    """Refuse a resolution, length or viscosity that is not a positive finite number (a
    division by it would fail, or make no channel)."""
    for name, value in values.items():
        if not (math.isfinite(value) and value > 0):
            raise SceneError(f"{where}: {name} must be a positive finite number, got {value!r}")


def _channel_length(num: Numerics) -> float:
    """The periodic length (m): the shortest strip whose pairs both pair finders list exactly.

    The flow is uniform along x, so the length changes nothing but the cost (the error at
    t = 0.1125 s is the same to five digits at 7 and 11 spacings, 10-14 across). Twice the
    list radius (cutoff + skin) keeps each pair at one periodic image (``neighbors``); the
    scene is the same whichever backend runs it.
    """
    radius = kernels.get(num.kernel).support * num.h_ratio + num.skin  # in spacings
    return math.ceil(2.0 * radius) * num.dx


@typed_arguments
def poiseuille(
    resolution: int = 20,
    width: float = 1e-3,
    body_force: float = 1e-4,
    nu: float = 1e-6,
    **numerics,
) -> Scene:
    """Plane Poiseuille flow driven by a body force, periodic in x, from rest."""
    _positive("poiseuille", resolution=resolution, width=width, nu=nu)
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


ACOUSTIC_CROSSINGS = 5  # sound crossings of the constricted period per viscous time W^2 / nu
PHASES = 16  # the Womersley scene's dt divides its period into a multiple of this many steps
STEPS_PER_PERIOD = 50  # the fewest steps per period of the Womersley scene


@typed_arguments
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
    _positive("womersley", resolution=resolution, width=width, nu=nu)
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


@typed_arguments
def constriction(
    resolution: int = 20,
    severity: float = 0.3,
    aspect: float = 8.0,
    width: float = 1e-3,
    body_force: float = 1e-4,
    nu: float = 1e-6,
    eccentricity: float = 0.0,
    **numerics,
) -> Scene:
    """A periodic channel narrowed by a smooth constriction, driven by a body force, from
    rest: ``aspect`` widths long, its width W (1 - s b(x)) with the raised cosine b spanning
    the period (``lumen``), so the walls are smooth everywhere and the throat, (1 - s) W
    wide, lies in the middle, shared between the walls by ``eccentricity`` (0: alike). In
    the Stokes limit the flow rate tends to the lubrication
    one (``lumen.lubrication_flux``) as the aspect grows; the scales cover the throat's
    centreline speed 1.5 Q / ((1 - s) W) and the pressure's swing along the period. The
    pressure that holds the flow back must cross the period by sound: c0 is set so that it
    does so ``ACOUSTIC_CROSSINGS`` (5) times in a viscous time W^2 / nu (at the speed of
    sound the density alone asks for, 3.7e-3 m/s at s = 0.3 and 8 widths, one crossing
    takes 2.2 W^2 / nu, and the flow rate at t = W^2 / nu is 11 % above its steady value;
    at 10 crossings a straight channel of 16 widths went unstable by t = 0.18 W^2 / nu).
    From rest the flow is steady to 1e-4 by t = W^2 / nu (``validate``'s Poiseuille)."""
    _positive("constriction", resolution=resolution, width=width, nu=nu, aspect=aspect)
    dx = width / resolution
    length = aspect * width
    num = Numerics(dx=dx, **numerics)
    shape = lumen.constriction(severity, 0.5 * length, length, eccentricity)
    walls = lumen.Lumen(0.0, width, *shape)
    flux = lumen.lubrication_flux(walls, body_force, nu, 0.0, length)
    p = lumen.periodic_pressure(walls, body_force, nu, 0.0, length, np.linspace(0, length, 401))
    return Scene(
        name="constriction",
        geometry=Geometry(length=length, width=width, constriction=shape),
        numerics=num,
        scales=Scales(
            velocity=1.5 * flux / ((1.0 - severity) * width),
            length=width,
            acceleration=body_force,
            pressure=1000.0 * float(p.max() - p.min()),
        ),
        fluid=Fluid(nu=nu, c0=ACOUSTIC_CROSSINGS * length * nu / width**2),
        params=Params(body_force=(body_force, 0.0)),
    )


@typed_arguments
def couette(
    resolution: int = 20,
    width: float = 1e-3,
    velocity: float = 1.25e-5,
    nu: float = 1e-6,
    **numerics,
) -> Scene:
    """Plane Couette flow: the upper plate moves at ``velocity`` from t = 0."""
    _positive("couette", resolution=resolution, width=width, nu=nu)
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


@typed_arguments
def taylor_green(
    resolution: int = 32, side: float = 1e-3, velocity: float = 1e-3, nu: float = 1e-6, **numerics
) -> Scene:
    """Decaying Taylor-Green vortex in a periodic square (Re = U side / nu = 1 by default)."""
    _positive("taylor_green", resolution=resolution, side=side, nu=nu)
    dx = side / resolution
    return Scene(
        name="taylor-green",
        geometry=Geometry(length=side, width=side, wall_layers=0),
        numerics=Numerics(dx=dx, **numerics),
        scales=Scales(velocity=velocity, length=side, pressure=0.5 * 1000.0 * velocity**2),
        fluid=Fluid(nu=nu),
        initial="taylor_green",
    )


@typed_arguments
def diffusion_box(
    resolution: int = 40, side: float = 40e-6, diffusivity: float = 1e-6, **numerics
) -> Scene:
    """Plasma at rest in a periodic square that carries an agonist of diffusivity D and no
    platelets, nor springs (``sphjax.physics.agonist``; ``analytic.gaussian``). The default D = nu makes the
    diffusion's time-step limit 0.125 h^2 / D the viscous one: a Gaussian of width side / 10
    doubles its variance in about 40 steps at 40 particles across."""
    _positive("diffusion_box", resolution=resolution, side=side, diffusivity=diffusivity)
    return Scene(
        name="diffusion-box",
        geometry=Geometry(length=side, width=side, wall_layers=0),
        numerics=Numerics(dx=side / resolution, **numerics),
        scales=Scales(velocity=1e-4, length=side),
        params=Params(K_ad=0.0, K_ag=0.0, diffusivity=diffusivity),
        platelets=Platelets(density=0.0, agonist=True),
    )
