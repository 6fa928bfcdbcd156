"""The paper's vessel: a straight 2D channel with an injured segment of the lower wall.

Defaults (paper Sec. 4, except the inlet profile): 130 um x 20 um, dx = 1 um, 4 layers of dummy wall particles,
injury 30 um long starting 40 um from the inlet, rho = 1000 kg/m^3, nu = 1e-6 m^2/s,
Re = U D / nu on the inlet velocity, platelets 0.088 per um^2 (8.8 % of the particles at dx = 1 um),
K_ad = 9.0e9, K_ag = 4.5e9 (1/s^2, per unit mass), d_ad = d_ag = 3 um, r0 = 2 um. dt comes
from the limits at the sound speed that holds the springs' tension (``scene.spring_scale``):
3.04e-7 s at dx = 1 um, where the paper ran 5e-7 s; the paper's dt is in the acoustic
limit for c0 <= 1 m/s (``c0=0.95, dt=5e-7``: the springs then compress the thrombus by up
to 6 %).
"""

from __future__ import annotations

import dataclasses

from sphjax.physics import drive, lumen
from sphjax.scene import (
    PAPER_RULES,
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

# the arguments of ``vessel`` that a part of its scene takes under the same name (``_named``)
_GEOMETRY = ("length", "width", "wall_layers", "reserve_columns", "inlet_profile")
_NUMERICS = ("dx", "dt", "kernel", "h_ratio", "density_diffusion")
_PLATELET_MODEL = ("K_ad", "K_ag", "d_ad", "d_ag", "r0", "smoothing", "tau_act")
_PULSE = ("pulse_amplitude", "pulse_period")


@typed_arguments
def vessel(
    re: float = 0.01,
    length: float = 130e-6,
    width: float = 20e-6,
    injury_start: float = 40e-6,
    injury_length: float = 30e-6,
    dx: float = 1e-6,
    dt: float | None = None,
    nu: float = 1e-6,
    rho0: float = 1000.0,
    c0: float | None = None,
    platelet_density: float | None = 8.8e10,
    platelet_fraction: float | None = None,
    platelet_area: float = 4e-12,
    paper_rules: bool = False,
    agonist: bool = False,
    activation: str = "contact",
    steric: float = 0.0,
    seed: int | None = None,
    persist: float = 3e-3,
    K_ad: float = 9.0e9,
    K_ag: float = 4.5e9,
    d_ad: float = 3e-6,
    d_ag: float = 3e-6,
    r0: float = 2e-6,
    smoothing: float = 0.0,
    tau_act: float = 0.0,
    pulse_amplitude: float = 0.0,
    pulse_period: float = 0.0,
    wall_layers: int = 4,
    kernel: str = "wendland",
    h_ratio: float = 2.0,
    reserve_columns: int = 3,
    inlet_profile: str = "poiseuille",
    density_diffusion: float = 0.0,
    stenosis: float = 0.0,
    stenosis_centre: float = 55e-6,
    stenosis_length: float = 30e-6,
    stenosis_eccentricity: float = 0.0,
    **numerics: object,
) -> Scene:
    """The paper's vessel with its injured lower wall: the thrombus scene.

    The paper's dt = 5e-7 s at dx = 1 um meets the viscous limit 0.125 h^2 / nu only for
    h >= 2 dx, hence Wendland C2 with h = 2 dx (support 4 dx = the paper's 4 wall layers).
    Lengths are in m, times in s, the spring constants per unit mass (s^-2).

    Args:
        re: Reynolds number on the mean inlet velocity U and the width.
        length: the vessel's length, inlet to outlet.
        width: the vessel's width.
        injury_start: where the injury starts, from the inlet.
        injury_length: the injury's length along the lower wall.
        dx: particle spacing.
        dt: time step; None takes the largest the stability limits allow.
        nu: kinematic viscosity, m^2/s.
        rho0: reference density, kg/m^3.
        c0: sound speed, m/s; None takes it from the flow and the springs.
        platelet_density: platelets per m^2 of plasma; None gives plain plasma.
        platelet_fraction: the share of fluid particles that are platelets (instead of a
            density).
        platelet_area: a platelet is a rigid body of this area, m^2, k x k particles
            (``Platelets.area``; 0: one particle).
        paper_rules: the paper's model as published (one particle per platelet, contact
            activation, ``Platelets``).
        agonist: the plasma carries the agonist that activated platelets release
            (``Platelets.agonist``, ``sphjax.physics.agonist``).
        activation: ``"contact"`` (the paper's; always under ``paper_rules``) or
            ``"agonist"`` (``Platelets.activation``).
        steric: c > 0, the platelets' steric contact of stiffness c max(K_ad, K_ag)
            (``Platelets.steric``, ``sphjax.physics.steric``), with which the sound speed leaves
            out the springs' tension; 0 (the default): none.
        seed: the platelets' draw (None: ``Platelets``' default).
        persist: how long a platelet stays linked before it counts as thrombus.
        K_ad: adhesion spring constant (the paper's Eq. 6).
        K_ag: aggregation spring constant (Eq. 7).
        d_ad: adhesion cutoff.
        d_ag: aggregation cutoff.
        r0: the springs' rest length.
        smoothing: width of the smooth cutoffs (0: the paper's hard ones).
        tau_act: activation delay.
        pulse_amplitude: a of a pulsed inflow U (1 + a sin(2 pi t / T)) (``drive.pulse``);
            the scales cover its peak (1 + a) U.
        pulse_period: its T.
        wall_layers: dummy-particle layers of each wall (and of the inlet's buffer).
        kernel: the smoothing kernel's name (``kernels``).
        h_ratio: smoothing length over dx.
        reserve_columns: columns of parked particles beyond the outlet, the slack for a
            vessel that holds more particles than at the start (a growing thrombus packs
            them).
        inlet_profile: the developed profile of mean U (``"poiseuille"``) or the paper's
            plug (``"uniform"``, which disorders the particles near the walls).
        density_diffusion: delta of the delta-SPH density diffusion (``fluid.pair_pass``),
            off by default: the vessel needs none, and it lets the density drift from the
            packing (docs/numerics.md).
        stenosis: s > 0 narrows the vessel to (1 - s) of its width (``lumen``); the scales
            cover the throat's speed and pressure drop.
        stenosis_centre: the throat's place, from the inlet (by default mid-injury).
        stenosis_length: the narrowing's length.
        stenosis_eccentricity: e in [-1, 1] shares the narrowing between the walls: 0 both
            alike, 1 the lower (injured) wall alone, a plaque under the injury.
        **numerics: further ``Numerics`` fields (``integrator``, ``pair_backend``, ...).

    Returns:
        The frozen, validated Scene.

    Raises:
        SceneError: a value outside what the model allows (a spacing that does not fit
            the geometry, a fraction outside [0, 1], a dt past the stability limits),
            saying what to change.
    """
    given = dict(locals())
    _platelet_options(platelet_density, platelet_fraction, paper_rules, seed, tau_act, steric)
    u = re * nu / width
    platelets = _platelets(
        platelet_density, platelet_fraction, platelet_area, dx, paper_rules, seed, persist
    )
    if platelets is not None:
        rule = {} if paper_rules else {"activation": activation}
        platelets = dataclasses.replace(platelets, agonist=agonist, steric=steric, **rule)
    constriction = _constriction(stenosis, stenosis_centre, stenosis_length, stenosis_eccentricity)
    walls = lumen.Lumen(0.0, width, *(constriction or (0.0, 0.0, 1.0)))
    scales = _scales(u, drive.peak(pulse_amplitude, pulse_period), walls, length, rho0, nu)
    injury = (injury_start, injury_length)
    return Scene(
        name="vessel",
        geometry=Geometry(
            **_named(given, _GEOMETRY),
            inflow=True,
            buffer_layers=wall_layers,
            injury=injury,
            constriction=constriction,
        ),
        numerics=Numerics(**_named(given, _NUMERICS), **numerics),
        scales=scales,
        fluid=Fluid(rho0=rho0, nu=nu, c0=c0),
        params=Params(inlet_velocity=u, **_named(given, _PLATELET_MODEL + _PULSE)),
        platelets=platelets,
        initial="poiseuille",
    )


def _platelet_options(
    density, fraction, paper_rules: bool, seed, tau_act: float, steric: float
) -> None:
    """Refuse the platelet options of a vessel without platelets (they would do nothing)."""
    if density is not None or fraction is not None:
        return
    options = (("paper_rules", paper_rules), ("seed", seed), ("tau_act", tau_act))
    options += (("steric", steric),)
    given = [name for name, value in options if value not in (None, False, 0)]
    if given:
        verb = "acts" if len(given) == 1 else "act"
        raise SceneError(
            f"{', '.join(given)} {verb} on platelets, but the vessel has none "
            f"(platelet_density=None, --no-platelets): drop {' and '.join(given)}"
        )


def _constriction(severity, centre, length, eccentricity) -> tuple | None:
    """``Geometry.constriction`` of a stenosis (``lumen.constriction``), None without one."""
    if not severity:
        if eccentricity:
            raise SceneError("a stenosis_eccentricity needs a stenosis: set stenosis > 0")
        return None
    return lumen.constriction(severity, centre, length, eccentricity)


def _named(given: dict, names: tuple[str, ...]) -> dict:
    """The entries of ``given`` (``vessel``'s arguments) under ``names``, to pass on by name."""
    return {name: given[name] for name in names}


def _platelets(
    density: float | None,
    fraction: float | None,
    area: float,
    dx: float,
    paper_rules: bool,
    seed: int | None,
    persist: float,
) -> Platelets | None:
    """The vessel's platelets, ``fraction`` of the particles at ``dx`` if given, else
    ``density`` per m^2, bodies of ``area`` (the paper's rules: one particle each); None
    (plain plasma) for neither."""
    if fraction is not None:
        density = fraction / dx**2
    if density is None:
        return None
    rules = {"area": area} | (PAPER_RULES if paper_rules else {})
    return Platelets(density, 0 if seed is None else seed, persist=persist, **rules)


def _scales(u: float, peak: float, walls, length: float, rho0: float, nu: float) -> Scales:
    """The scales of a plane Poiseuille flow of mean ``u`` at its ``peak`` (``drive.peak``)
    through the lumen ``walls``: the centreline speed at the narrowest section, the width and the
    pressure drop over the length, 12 mu Q integral of h^-3 dx (``lumen.pressure_drop``)."""
    width = walls.y_hi - walls.y_lo
    if walls.straight:
        pressure_drop = 12.0 * rho0 * nu * peak * u * length / width**2
        return Scales(velocity=1.5 * peak * u, length=width, pressure=pressure_drop)
    flux = peak * u * width
    narrowest = (1.0 - walls.severity) * width
    pressure_drop = rho0 * float(lumen.pressure_drop(walls, nu, flux, 0.0, length))
    return Scales(velocity=1.5 * flux / narrowest, length=width, pressure=pressure_drop)
