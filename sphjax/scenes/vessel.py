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

from sphjax import drive, lumen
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
    **numerics,
) -> Scene:
    """The thrombus scene; ``platelet_density=None`` gives plain plasma.

    The paper's dt = 5e-7 s at dx = 1 um meets the viscous limit 0.125 h^2 / nu only for
    h >= 2 dx, hence Wendland C2 with h = 2 dx (support 4 dx = the paper's 4 wall layers).
    ``persist`` (s): how long a platelet stays linked before it counts as thrombus
    (``Platelets``). ``platelet_area`` (m^2): a platelet is a rigid body of this area,
    k x k particles (``Platelets.area``; 0: one particle). ``c0`` (m/s) fixes the sound speed; None takes it from the flow and the springs.
    ``agonist``: the plasma carries the agonist that activated platelets release
    (``Platelets.agonist``, ``sphjax.agonist``); ``activation``: ``"contact"`` (the
    paper's; always under ``paper_rules``) or ``"agonist"`` (``Platelets.activation``).
    ``steric`` c > 0: the platelets' steric contact, of stiffness c max(K_ad, K_ag)
    (``Platelets.steric``, ``sphjax.steric``); the sound speed then leaves out the
    springs' tension. 0 (the default): none.
    ``reserve_columns``: columns of parked particles beyond the outlet, the slack for a
    vessel that holds more particles than at the start (a growing thrombus packs them).
    ``inlet_profile``: the developed profile of mean U (default) or the paper's plug
    ``"uniform"``, which disorders the particles near the walls (``Geometry``).
    ``density_diffusion``: delta of the delta-SPH density diffusion (``fluid.pair_pass``),
    off by default: the vessel needs none (its wall reflection keeps a plasma particle on
    the surface from losing density, ``walls``), and the term lets the density drift from
    the packing (summation over continuity density up to 1.029 within 0.02 s with
    platelets at delta = 0.01, 1.040 at 0.1, against 1.001 without; tests/test_walls.py
    allows 1.021), and the flux falls slightly behind the inlet's: 0.9986 of it at
    delta = 0.01, 0.992 at 0.1, against 1.003 without (dx = 2 um, the plasma check of
    tests/test_inflow.py).
    ``pulse_amplitude`` a and ``pulse_period`` T (s) pulse the inflow, U (1 + a sin(2 pi t / T))
    (``drive.pulse``); the scales cover its peak (1 + a) U.
    ``stenosis`` s > 0 narrows the vessel to (1 - s) of its width at ``stenosis_centre``
    (from the inlet) over ``stenosis_length`` (``lumen``; by default the throat lies at the
    middle of the injury); the scales cover the throat's speed and pressure drop.
    ``stenosis_eccentricity`` e in [-1, 1] shares the narrowing between the walls: 0 both
    alike, 1 the lower (injured) wall alone, a plaque under the injury (``lumen``).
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
