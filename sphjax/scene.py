"""Frozen, hashable scene descriptions, validated on construction.

A ``Scene`` says what is simulated (geometry, fluid, platelets, numerics and the default
``Params``); ``sphjax.build`` turns it into a state and a step. Every check here raises a
``SceneError`` that names the offending value and says what to change.

Coordinates: the lower-left corner of the whole particle set is the origin. In a channel
the lower wall occupies 0 <= y < W (W = wall_layers dx), the fluid W <= y < W + width, and
with inflow the inlet buffer occupies 0 <= x < B, the vessel B <= x < B + length, the
outlet buffer beyond it (B = buffer_layers dx).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import numbers
import types
import typing
from dataclasses import dataclass, field

from sphjax.physics import drive, kernels
from sphjax.state import Params


class SceneError(ValueError):
    """A scene that cannot be simulated as given; the message says what to change."""


@dataclass(frozen=True)
class Fluid:
    """Fluid properties and the weakly compressible equation of state.

    p = rho0 c0^2 / gamma [(rho / rho0)^gamma - 1] (Tait; gamma = 1 is linear).
    c0 = None picks the sound speed from the flow scales so that the density varies by
    about ``delta`` (Morris, Fox & Zhu 1997): see ``sound_speed``.
    """

    rho0: float = 1000.0  # kg/m^3
    nu: float = 1.0e-6  # m^2/s
    c0: float | None = None  # m/s
    gamma: float = 1.0
    delta: float = 0.01


PAIR_BACKENDS = ("auto", "native", "xla")
GUARDS = ("max_density_deviation", "max_occupancy_change")  # Numerics: stop, change nothing


@dataclass(frozen=True)
class Numerics:
    """Discretisation. dt = None uses the largest dt the limits allow (``limits``).

    ``correction`` applies the Bonet-Kulasegaram correction to the pressure and viscous
    terms. ``corrected_continuity`` applies it to the continuity equation too; it is off
    by default because the corrected rate is not the rate of any summation density: while
    a thrombus forms, the density drifts from the particles' packing (by 6 % within
    0.03 s in the vessel), and particles packed closer than their density says get no
    pressure to hold them apart or out of a wall (experiments/density_drift.py).

    Two guards stop a run whose state is finite and below sound but no longer the flow the
    scene describes (``simulation.UnphysicalError``), checked at every step:
    ``max_density_deviation``, the most any fluid particle's |rho / rho0 - 1| may reach
    (Morris's c0 aims at 1 %, ``Fluid.delta``; at c0 = 0.95 m/s (the springs' K s^2) the vessel
    with platelets at dx = 2 um reached 4.8-5.4 % over 0.6 s and up to 6.3 % over 0.2 s in
    24 runs of other seeds, at dx = 1 um 0.8 % over 0.035 s, while the vessel at
    Re 1, unstable at its dt, passed 10 % at step 481 and 50 % by step 600); and, with
    inflow, ``max_occupancy_change``, the most the number of fluid particles inside the
    vessel may differ from the lattice's at t = 0, as a fraction of it (-1.7 % to +0.8 %
    over 0.6 s at dx = 2 um, where 5 % is 32 particles, three columns of the inflow;
    the unstable run lost 44 %). ``inf`` turns a guard off. Neither changes what a run
    computes, so a run stopped by one may be continued with it raised (restart).

    ``inertia`` = s > 1 scales the inertia of the fluid and the platelets by s (mass
    scaling): every particle responds to its forces as if s times heavier, while the
    forces, the pressure and the viscous stress stay those of the physical fluid. The
    step then takes s rho Dv/Dt = F, so the Reynolds number becomes s Re, and every
    explicit limit that inertia sets grows: spring and force by sqrt(s), acoustic by
    0.8 sqrt(s), viscous by s (``limits``). A flow whose s Re stays small keeps its Stokes
    balance; the scaling is refused past s Re = ``MAX_SCALED_REYNOLDS`` (``inertia_scaling``)
    and, without density diffusion, past ``MAX_CELL_REYNOLDS`` (``cell_reynolds``).
    """

    dx: float  # m, initial particle spacing
    h_ratio: float = 1.3  # smoothing length h / dx; kernel support is 2h
    kernel: str = "cubic"
    integrator: str = "kdk"  # "kdk" (symplectic, 2nd order) or "euler" (the paper's Eqs. 3-5)
    dt: float | None = None  # s
    correction: bool = True  # Bonet-Kulasegaram gradient (and Laplacian) correction
    corrected_continuity: bool = False  # the correction in the continuity equation as well
    skin: float = 0.5  # neighbour-list skin, in units of dx
    density_diffusion: float = 0.0  # delta of delta-SPH (Antuono et al. 2010); 0 = none
    pair_block: int = 32768  # most pairs per block of the XLA pair pass (fluid.pair_pass); 0 = all
    pair_backend: str = (
        "auto"  # "native" (sphjax.numerics.native), "xla", or "auto": native where it runs
    )
    dtype: str = "float64"
    force: bool = False  # run even if dt exceeds a stability limit
    max_density_deviation: float = 0.1  # most |rho / rho0 - 1| of a fluid particle
    max_occupancy_change: float = 0.05  # most |n / n0 - 1| of the fluid in the vessel (inflow)
    inertia: float = 1.0  # mass scaling s >= 1 of a Stokes flow (``inertia_scaling``); 1 = none

    @property
    def h(self) -> float:
        return self.h_ratio * self.dx


@dataclass(frozen=True)
class Geometry:
    """A rectangle of fluid ``length`` x ``width`` with optional walls above and below.

    ``wall_layers`` = 0 means no walls (periodic in y); ``inflow`` replaces periodicity in x
    by an inlet of mean velocity U and a zero-pressure outlet with buffers ``buffer_layers``
    deep. ``inlet_profile`` is the velocity the inlet buffer prescribes: ``"poiseuille"``,
    the developed profile 6 U s (1 - s) across the width, or ``"uniform"``, U everywhere
    (a plug, as the paper words it). A plug meets the no-slip wall in a corner of infinite
    shear: the row next to a wall carries 3.5 (dx = 2 um) to 6.8 (dx = 1 um) times its
    developed flux and must shed particles sideways, which disorders the lattice within one channel width of the inlet and, over
    0.1 s at dx = 2 um, lets fluid particles through the walls (``inflow``). ``injury`` =
    (start, length) of the injured segment of the lower wall, measured from the inlet.
    ``constriction`` = (severity, centre, length[, eccentricity]) narrows the lumen by a
    smooth stenosis (``lumen``): the width falls to (1 - severity) of ``width`` at ``centre``
    (measured from the inlet), over ``length``, both walls alike or, with an eccentricity
    in [-1, 1], more (1: only) the lower; its walls are at rest.
    """

    length: float
    width: float
    wall_layers: int = 4
    inflow: bool = False
    buffer_layers: int = 4
    reserve_columns: int = 3
    injury: tuple[float, float] | None = None
    inlet_profile: str = "poiseuille"
    constriction: tuple[float, float, float] | tuple[float, float, float, float] | None = None

    @property
    def periodic(self) -> tuple[bool, bool]:
        return (not self.inflow, self.wall_layers == 0)


SUPPLIES, STARTS, ADHESIONS = ("open", "closed"), ("quiet", "random"), ("surface", "particles")
ACTIVATIONS = ("contact", "agonist")
PAPER_RULES = {  # the paper's: one particle per platelet at every dx, activation by contact
    "supply": "closed",
    "start": "random",
    "adhesion": "particles",
    "area": 0.0,
    "activation": "contact",
}


@dataclass(frozen=True)
class Platelets:
    """Platelets among the fluid particles (paper Sec. 3) and the rules of the model.

    ``density``: platelets per unit area (1/m^2), a physical concentration: a particle is
    a platelet with probability density dx^2, so a finer dx resolves the same suspension.
    The default 8.8e10 / m^2 (0.088 per um^2) is the paper's 8.8 % of the particles at
    dx = 1 um. ``seed`` keys every draw of the run (``draws``).

    - ``supply``: ``"open"``, each particle entering through the inlet is a platelet with
      that probability, drawn anew (the blood upstream is an unlimited reservoir); or the
      paper's ``"closed"``, a particle keeps its identity through the outlet and the park,
      so platelets held in the thrombus are lost to the inflow.
    - ``start``: ``"quiet"``, no platelet lies within d_ad + d_ag of the injured surface at
      t = 0 (one adhesion and one aggregation reach), so that what is captured is what the
      flow brings, not random clusters that the injury swallows at t = 0+; or ``"random"``,
      the whole vessel filled at random.
    - ``adhesion``: ``"surface"``, a platelet within d_ad of the injured wall surface feels
      one spring towards the nearest point of the injured segment (``platelets``); or the
      paper's ``"particles"``, a spring to every injured wall particle within d_ad, whose
      number grows as dx^-2.
    - ``persist`` (s): how long a platelet must have been linked to the injury by an
      unbroken chain of bonds to count as part of the thrombus (``observables``).
    - ``area`` (m^2): a platelet is a rigid body of this area, whatever dx (``bodies``):
      the k x k particles that tile it, k = sqrt(area) / dx (1 at dx = 2 um, 2 x 2 at
      1 um, 4 x 4 at 0.5 um), so that its size, its mass rho0 area and a bond's force
      K (r - r0) rho0 area are the same at every resolution. A spacing at or above
      sqrt(area) gives one-particle platelets; below it, sqrt(area) must be a whole
      number of spacings. 0: one particle per platelet at every dx (the paper's).
    - ``agonist``: the plasma carries a soluble agonist that activated platelets release
      (``sphjax.physics.agonist``; its constants are ``Params``' ``diffusivity``, ``release_rate``,
      ``release_dose``, ``decay`` and ``c_act``); False (the default) compiles none of it.
    - ``activation``: what activates a resting platelet. ``"contact"`` (the paper's): the
      injury within d_ad or an activated platelet within d_ag. ``"agonist"``: the injury
      within d_ad, or the agonist at the platelet at or above c_act held for tau_act
      (``agonist.hold``); an activated platelet still bonds a resting one within d_ag but
      no longer activates it. Needs ``agonist`` and ``"surface"`` adhesion.
    - ``depth`` (m): the depth of the slab that the 2D section stands for, over which a
      released amount spreads: a particle holds the agonist of dx^2 depth. The default is
      the vessel's width, a lumen as deep as it is wide.
    - ``steric``: c > 0 gives the platelets a steric contact of their own
      (``sphjax.physics.steric``): two platelets whose centres are closer than r0, or a platelet
      whose centre is closer than r0 / 2 to a wall surface, are pushed apart by a linear repulsion of stiffness
      c max(K_ad, K_ag) per unit mass, so that a bonded cluster's pull is carried by its
      platelets and the sound speed need not hold the springs' tension (``spring_scale``
      is then 0). Needs platelets at least r0 across (a body's side k dx, or dx for one
      particle), so that none overlap on the lattice at t = 0. 0 (the default): no
      contact; the fluid's pressure holds the cluster.
    """

    density: float = 8.8e10
    seed: int = 0
    supply: str = "open"
    start: str = "quiet"
    adhesion: str = "surface"
    persist: float = 3e-3
    area: float = 4e-12
    agonist: bool = False
    activation: str = "contact"
    depth: float = 20e-6
    steric: float = 0.0

    def fraction(self, dx: float) -> float:
        """The probability that a particle of spacing dx is a platelet (a body's anchor)."""
        return self.density * dx**2

    def side(self, dx: float) -> int:
        """k: a platelet body is k x k particles of spacing dx (1: one particle)."""
        if not self.area or dx * (1 + 1e-9) >= math.sqrt(self.area):
            return 1
        return round(math.sqrt(self.area) / dx)


@dataclass(frozen=True)
class Scales:
    """Reference scales of the flow that set the sound speed and the force limit."""

    velocity: float  # m/s, largest expected speed
    length: float  # m, e.g. the channel width
    pressure: float = 0.0  # Pa, largest pressure difference the flow needs
    acceleration: float = 0.0  # m/s^2, largest body force


@dataclass(frozen=True)
class Scene:
    """A complete, hashable description of a simulation.

    ``params`` are the default parameters of a run; a run may take any others that the
    compiled program covers (``covers``). The program is sized by the scene and by
    ``bounds``, the largest parameters it must cover (default: ``params`` themselves), so
    that a fit or a sweep can range over values below them in one compiled program.
    """

    name: str
    geometry: Geometry
    numerics: Numerics
    scales: Scales
    fluid: Fluid = field(default_factory=Fluid)
    params: Params = field(default_factory=Params)
    platelets: Platelets | None = None
    initial: str = "rest"  # "rest", "taylor_green" or "poiseuille" (developed, mean inlet U)
    bounds: Params | None = None  # the largest Params the program covers (None: ``params``)

    def __post_init__(self):
        check_scene(self)

    def replace(self, **changes) -> Scene:
        """A copy with top-level fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    @property
    def dim(self) -> int:
        return 2

    @property
    def c0(self) -> float:
        return sound_speed(self)

    @property
    def dt(self) -> float:
        return self.numerics.dt if self.numerics.dt is not None else min(limits(self).values())

    @property
    def cutoff(self) -> float:
        return kernels.get(self.numerics.kernel).support * self.numerics.h

    @property
    def particle_mass(self) -> float:
        return self.fluid.rho0 * self.numerics.dx**self.dim

    @property
    def sizing(self) -> Params:
        """The Params the compiled program is sized for: the sound speed, the spring and
        force limits of dt and the platelet list radius cover them and everything below
        (``covers``). ``bounds`` if given, else the scene's own ``params``."""
        return self.params if self.bounds is None else self.bounds


def sound_speed(scene: Scene) -> float:
    """c0 from Morris et al. (1997): c^2 >= max(s U^2, nu U / L, F L, dp / rho, K s d) / delta.

    The first four are Morris's: the flow's speed, viscous, body-force and pressure scales
    (the dynamic pressure s rho U^2 of the scaled inertia s, ``Numerics.inertia``).
    The last is the tension of the platelet springs (``spring_scale``), which the fluid
    holds only where the platelets have no contact of their own (``Platelets.steric``).
    """
    f, s = scene.fluid, scene.scales
    if f.c0 is not None:
        return f.c0
    c2 = max(
        scene.numerics.inertia * s.velocity**2,
        f.nu * s.velocity / s.length,
        s.acceleration * s.length,
        s.pressure / f.rho0,
        spring_scale(scene),
    )
    return math.sqrt(c2 / f.delta)


def spring_scale(scene: Scene, params: Params | None = None) -> float:
    """The tension per unit mass K s d (m^2/s^2) that the fluid must hold against the
    platelet springs (the scene's, or ``params``), 0 without platelets.

    A bond pulls with at most K s per unit mass, s = |d - r0| (it is cut when stretched
    past d), over a length of at most d. A bonded cluster pulls itself together with the
    virial pressure of its bonds, rho K s r summed over the bonds of a particle (Irving &
    Kirkwood); the fluid holds it with a density variation p / (rho c^2). One bond per
    particle at its full stretch gives K s d, the largest over adhesion and aggregation
    (3 x the bond's K s^2 for the paper's d = 1.5 r0). For the paper's K_ad = 9e9 1/s^2,
    s = 1 um, d = 3 um: c0 = 1.64 m/s at delta = 1 %.

    Measured on the vessel at dx = 2 um (24 runs, 8 seeds per Re, to 0.2 s): with K s^2
    (c0 = 0.95 m/s) the densest fluid particle, a platelet pulled into the thrombus,
    reached |rho / rho0 - 1| = 4.1, 6.3 and 5.8 % at Re 0.01, 0.02, 0.03, plasma 2.0-3.4 %;
    with K s d (3 seeds per Re) 1.9, 2.4 and 2.6 %, plasma 1.0-1.6 % (``docs/stability.md``).

    0 where the platelets hold their own size (``Platelets.steric`` > 0): the cluster's
    pull is then balanced by the contacts between its platelets, not by the pressure.
    """
    if scene.platelets is None or scene.platelets.steric > 0:
        return 0.0
    p = scene.sizing if params is None else params
    return max(
        float(k) * abs(float(d) - float(p.r0)) * float(d)
        for k, d in ((p.K_ad, p.d_ad), (p.K_ag, p.d_ag))
    )


def steric_stiffness(scene: Scene, params: Params | None = None) -> float:
    """K_c = c max(K_ad, K_ag) (1/s^2, per unit mass) of the platelets' steric contact
    (``Platelets.steric`` = c; ``sphjax.physics.steric``) at the scene's springs or ``params``'
    (a Python float: the time-step rule's), 0 without it."""
    if scene.platelets is None or not scene.platelets.steric > 0:
        return 0.0
    p = scene.sizing if params is None else params
    return scene.platelets.steric * max(float(p.K_ad), float(p.K_ag))


def list_cutoff(params: Params) -> float:
    """Platelet pair-list radius: every spring that can be non-zero, with room to fit d and
    the smoothing width w."""
    d = max(float(params.d_ad), float(params.d_ag))
    return 1.5 * d + 8.0 * float(params.smoothing)


PARTS = {
    "geometry": Geometry,
    "numerics": Numerics,
    "scales": Scales,
    "fluid": Fluid,
    "platelets": Platelets,
}
SPRING_OMEGA_DT = 0.16  # the spring limit dt sqrt(K_max) (``limits``)
SCALED_ACOUSTIC = 0.8  # the share of sqrt(s) the acoustic limit gains under inertia s


def limits(scene: Scene, params: Params | None = None) -> dict[str, float]:
    """The explicit time-step limits of weakly compressible SPH, in seconds, at the
    scene's sound speed and the springs of ``params`` (default: the scene's ``sizing``).

    acoustic 0.25 h / c; viscous 0.125 h^2 / nu; force 0.25 sqrt(h / f_max); with an
    agonist, diffusion 0.125 h^2 / D (the explicit step of its Laplacian, as the viscous);
    spring 0.16 / sqrt(K_max) (``SPRING_OMEGA_DT``): measured, not the single-oscillator
    omega dt < 2. The vessel at the paper's resolution, with many bonds per platelet and
    springs that vanish abruptly at d, ran 1,000 steps stably up to omega dt = 0.35 and went
    unstable at 0.5 (experiments/stability.py); at dx = 2 um, omega dt = 0.15 ran 125,000
    steps (0.2 s) stably at Re 0.01 and 0.03. The limit keeps a factor 2 below the short
    sweep's boundary. With the platelets' steric contact (``Platelets.steric`` = c),
    steric 0.16 / sqrt(K_c), K_c = c max(K_ad, K_ag) (``steric_stiffness``): the springs'
    rule for a force that has no jump (c <= 1 sets no tighter dt than the springs), and
    the contact's largest force K_c r0 joins f_max.

    With the inertia scaled by s (``Numerics.inertia``) a particle's acceleration is its
    force per s times its mass: the waves travel at c / sqrt(s), momentum diffuses at
    nu / s and a spring of K oscillates at sqrt(K / s), so spring, steric and force grow
    by sqrt(s) and viscous by s; the agonist's diffusion is not inertial and keeps its
    limit. The acoustic limit grows by max(1, 0.8 sqrt(s)) (``SCALED_ACOUSTIC``): the
    viscous stress damps the waves less the larger s (``cell_reynolds``), and the vessel
    with platelets at s = 10 and density diffusion 0.1 (dx = 2 um, Re 0.03) was stable over
    6,000 steps only up to 1.0-1.1 times 0.25 h sqrt(s) / c, where unscaled it is stable
    to 1.22 times 0.25 h / c (``experiments/stability.py inertia``); one of its runs at
    the full sqrt(s) left the vessel's occupancy after 88,665 steps (0.17 s, Re 0.01).
    0.8 keeps the unscaled scheme's margin.
    """
    h, nu, c = scene.numerics.h, scene.fluid.nu, sound_speed(scene)
    s = scene.numerics.inertia
    waves = max(1.0, SCALED_ACOUSTIC * math.sqrt(s))  # sqrt(s) within the scaled margin
    out = {"acoustic": 0.25 * h * waves / c, "viscous": 0.125 * h**2 * s / nu}
    p = scene.sizing if params is None else params
    f_max = scene.scales.acceleration
    if scene.platelets is not None and scene.platelets.agonist and float(p.diffusivity) > 0:
        out["diffusion"] = 0.125 * h**2 / float(p.diffusivity)
    if scene.platelets is not None:
        k = max(float(p.K_ad), float(p.K_ag))
        f_max = max(f_max, k * max(abs(float(p.d_ad) - float(p.r0)), float(p.r0)))
        if k > 0:
            out["spring"] = SPRING_OMEGA_DT * math.sqrt(s) / math.sqrt(k)
        k_c = steric_stiffness(scene, p)
        if k_c > 0:
            out["steric"] = SPRING_OMEGA_DT * math.sqrt(s) / math.sqrt(k_c)
            f_max = max(f_max, k_c * float(p.r0))
    if f_max > 0:
        out["force"] = 0.25 * math.sqrt(h * s / f_max)
    return out


MAX_SCALED_REYNOLDS = 0.15  # the largest s Re a scaled inertia may reach (``inertia_scaling``)
MAX_CELL_REYNOLDS = 6.6  # the largest sqrt(s) c0 h / nu undiffused (``cell_reynolds``)


def cell_reynolds(scene: Scene) -> float:
    """sqrt(s) c0 h / nu: the Reynolds number of the sound waves on the scale of a kernel,
    at the wave speed c0 / sqrt(s) and viscosity nu / s of a scaled inertia s.

    The viscous stress damps the acoustic noise of weakly compressible SPH in proportion
    to 1 / this number. Without density diffusion (``Numerics.density_diffusion``) a scaled
    inertia is refused, unless forced, past ``MAX_CELL_REYNOLDS`` = 6.6, the value of the
    vessel with platelets at dx = 2 um (c0 = 1.64 m/s, h = 4 um), stable over 0.6 s unscaled:
    the vessel without platelets at Re 0.03 (c0 = 0.765 m/s) ran 0.03 s stably at s = 4
    (6.1), and at s = 10 (9.7) its density passed 10 % within 0.01 s at dt = 0.25 h
    sqrt(s) / c0 (stable at 0.75 of that dt, and at the full dt with density diffusion
    0.1).
    """
    n = scene.numerics
    return math.sqrt(n.inertia) * sound_speed(scene) * n.h / scene.fluid.nu


def inertia_scaling(scene: Scene) -> float:
    """The Reynolds number s U L / nu of the scene's scales with its inertia scaled by s
    (``Numerics.inertia``).

    Mass scaling holds a Stokes flow's balance of pressure, viscous stress and the
    platelets' forces while the inertia it adds stays small against the viscous stress,
    that is while s Re << 1: the relative error of the velocity is then of order s Re (a
    straight channel's Poiseuille profile is exact at any Re; what changes is the flow
    around the thrombus and how fast the flow and the springs settle). It is refused
    beyond ``MAX_SCALED_REYNOLDS`` = 0.15, the largest value measured safe: the vessel with
    platelets at dx = 2 um and density diffusion 0.1, 8 seeds to 0.2 s, ran every seed at
    Re 0.01 with s = 10 (0.15 on the scales, whose velocity is the profile's peak), while
    at Re 0.03 3 of 8 stopped with s = 4 (0.18) and 6 of 8 with s = 10 (0.45), each with a
    fluid particle 10 % over rho0, as an embolus neared the outlet where it was looked at
    (at half the dt that state ran on; ``docs/stability.md``).
    """
    sc = scene.scales
    return scene.numerics.inertia * sc.velocity * sc.length / scene.fluid.nu


def _positive(name: str, value) -> None:
    if value is None or not (value > 0) or not math.isfinite(value):
        raise SceneError(f"{name} must be a positive finite number, got {value!r}")


def _tiles(name: str, extent: float, dx: float) -> None:
    n = extent / dx
    if abs(n - round(n)) > 1e-6 * max(n, 1.0) or round(n) < 1:
        raise SceneError(
            f"{name} = {extent:g} m is not a whole number of spacings dx = {dx:g} m "
            f"({n:.4f}); choose dx = {extent / max(round(n), 1):g} m or a {name} that is "
            f"a multiple of dx"
        )


def _platelets(pl: Platelets, dx: float) -> None:
    for name, value, choices in (
        ("supply", pl.supply, SUPPLIES),
        ("start", pl.start, STARTS),
        ("adhesion", pl.adhesion, ADHESIONS),
        ("activation", pl.activation, ACTIVATIONS),
    ):
        if value not in choices:
            raise SceneError(f"platelet {name} {value!r} is unknown: choose one of {choices}")
    pf = pl.fraction(dx)
    if not (0.0 <= pf <= 1.0 + 1e-12):
        raise SceneError(
            f"platelet fraction must lie in [0, 1], got {pf!r} (density {pl.density:g} / m^2 "
            f"at dx = {dx:g} m): lower the density to at most {1 / dx**2:g} / m^2"
        )
    if not (math.isfinite(pl.persist) and pl.persist >= 0):
        raise SceneError(f"platelet persist must be a time >= 0 (s), got {pl.persist!r}")
    if not isinstance(pl.seed, int) or not 0 <= pl.seed < 2**32:
        raise SceneError(f"platelet seed must be a whole number in [0, 2^32), got {pl.seed!r}")
    _platelet_body(pl, dx)
    _agonist_rule(pl)
    if isinstance(pl.steric, bool) or not (math.isfinite(pl.steric) and pl.steric >= 0):
        raise SceneError(
            f"platelet steric must be a number >= 0, the contact's stiffness as a multiple "
            f"of max(K_ad, K_ag) (0: none), got {pl.steric!r}"
        )


def _contact_room(scene: Scene, p: Params, where: str) -> None:
    """With the platelets' steric contact, platelets at least r0 across: on the lattice at
    t = 0 no two platelet centres are then closer than r0, nor a centre closer than r0 / 2
    to a wall (``Platelets.steric``)."""
    pl, dx = scene.platelets, scene.numerics.dx
    if pl is None or not pl.steric > 0:
        return
    side = pl.side(dx) * dx
    if side < float(p.r0) * (1 - 1e-9):
        raise SceneError(
            f"{where}: the platelets' steric contact holds platelet centres r0 = {float(p.r0):g} m "
            f"apart, but a platelet is {side:g} m across at dx = {dx:g} m, so neighbours on "
            f"the lattice would overlap at t = 0: use platelets at least r0 across "
            f"(Platelets.area = r0^2, or dx >= r0 for one-particle platelets), or steric=0"
        )


def _agonist_rule(pl: Platelets) -> None:
    """The agonist's slab depth, and what the agonist rule needs."""
    if not (math.isfinite(pl.depth) and pl.depth > 0):
        raise SceneError(
            f"platelet depth must be a positive length (m), the slab the 2D section stands "
            f"for, got {pl.depth!r}"
        )
    if pl.activation == "agonist" and not pl.agonist:
        raise SceneError(
            "activation='agonist' needs the agonist carried: give Platelets(agonist=True)"
        )
    if pl.activation == "agonist" and pl.adhesion != "surface":
        raise SceneError(
            "activation='agonist' takes the injury's contact from the surface adhesion: "
            "give adhesion='surface' (or activation='contact' for the paper's rules)"
        )


MAX_BODY_SIDE = 8  # particles along a platelet body's side (64 members: dx = 0.25 um)


def _platelet_body(pl: Platelets, dx: float) -> None:
    """A platelet body of ``pl.area`` must be tiled by whole particles of spacing dx."""
    area = pl.area
    if isinstance(area, bool) or not isinstance(area, int | float) or not area >= 0:
        raise SceneError(f"platelet area must be an area >= 0 (m^2), got {area!r}")
    if not math.isfinite(area):
        raise SceneError(f"platelet area must be finite, got {area!r}")
    side, k = math.sqrt(area), pl.side(dx)
    if k > MAX_BODY_SIDE:
        raise SceneError(
            f"a platelet of area {area:g} m^2 at dx = {dx:g} m would be {k} x {k} particles, "
            f"more than {MAX_BODY_SIDE} x {MAX_BODY_SIDE}: choose dx >= "
            f"{side / MAX_BODY_SIDE:g} m or a smaller area"
        )
    if k > 1 and abs(side / dx - k) > 1e-6 * k:
        raise SceneError(
            f"a platelet of area {area:g} m^2 (side {side:g} m) is not a whole number of "
            f"spacings dx = {dx:g} m: choose dx = {side / k:g} m or {side / (k + 1):g} m, or "
            f"Platelets(area=0) for one-particle platelets"
        )
    if k > 1 and pl.supply != "open":
        raise SceneError(
            "platelet bodies of several particles need the open supply (a body is drawn "
            "whole at the inlet): give supply='open', or area=0 for one-particle platelets"
        )


def _conforms(value, hint) -> bool:
    """Whether ``value`` is of the declared type ``hint`` (no coercion: an int field refuses
    4.5 and True, a bool field "no", a float field "2e-06")."""
    if typing.get_origin(hint) in (types.UnionType, typing.Union):
        return any(_conforms(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, numbers.Real) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        return (
            isinstance(value, tuple)
            and len(value) == len(args)
            and all(_conforms(v, h) for v, h in zip(value, args, strict=True))
        )
    if isinstance(hint, type):  # a class (Scene, Params, os.PathLike): an instance of it
        return isinstance(value, hint)
    return True


def typed_arguments(fn):
    """``fn`` whose arguments are checked against its annotations as it is called: an
    argument not of its declared type (``_conforms``: no coercion, bools are no numbers)
    raises a SceneError naming it, at the boundary rather than from deep inside. For a
    function that builds a Scene, a value that divides by zero or overflows is refused
    with the arguments given."""
    signature = inspect.signature(fn)

    @functools.wraps(fn)
    def checked(*args, **kwargs):
        hints = typing.get_type_hints(fn)
        try:
            bound = signature.bind(*args, **kwargs)
        except TypeError as err:
            raise SceneError(f"{fn.__name__}: {err}") from None
        for name, value in bound.arguments.items():
            hint = hints.get(name)
            if name == "numerics" and signature.parameters[name].kind is VAR_KEYWORD:
                _numerics_options(fn.__name__, value)
            elif hint is not None and not _conforms(value, hint):
                raise SceneError(
                    f"{fn.__name__}({name}=...): {name} must be of type {_type_name(hint)}, "
                    f"got {brief(value)} ({type(value).__name__})"
                )
        if hints.get("return") is not Scene:
            return fn(*args, **kwargs)
        try:  # a scene function: a value of the right type but out of range
            return fn(*args, **kwargs)
        except (ZeroDivisionError, OverflowError) as err:
            given = ", ".join(f"{k}={brief(v, 24)}" for k, v in bound.arguments.items())
            raise SceneError(
                f"{fn.__name__}({given}) gives no scene: {type(err).__name__} ({err}): check "
                f"that sizes, speeds and the viscosity are positive and in range"
            ) from None

    return checked


VAR_KEYWORD = inspect.Parameter.VAR_KEYWORD


def _numerics_options(where: str, options: dict) -> None:
    """Refuse a scene function's ``**numerics`` entry that is no field of ``Numerics`` (or
    is ``dx``, which the function sets itself)."""
    known = [f.name for f in dataclasses.fields(Numerics) if f.name != "dx"]
    unknown = sorted(set(options) - set(known), key=str)
    if unknown:
        raise SceneError(
            f"{where}: unknown option(s) {', '.join(map(brief, unknown))}: its numerics "
            f"options are {', '.join(known)}"
        )
    hints = typing.get_type_hints(Numerics)
    for name, value in options.items():
        if not _conforms(value, hints[name]):
            raise SceneError(
                f"{where}({name}=...): {name} must be of type {_type_name(hints[name])}, "
                f"got {brief(value)} ({type(value).__name__})"
            )


def _type_name(hint) -> str:
    """A type hint as the refusal says it (``float | None``)."""
    return hint.__name__ if isinstance(hint, type) else str(hint).replace("NoneType", "None")


def brief(value, most: int = 80) -> str:
    """``repr(value)``, cut to ``most`` characters (an echoed input stays readable)."""
    text = repr(value)
    return text if len(text) <= most else text[: most - 3] + "..."


def _typed(part, where: str) -> None:
    """Every field of a scene's part holds a value of its declared type."""
    hints = typing.get_type_hints(type(part))
    for f in dataclasses.fields(part):
        value, hint = getattr(part, f.name), hints[f.name]
        if not _conforms(value, hint):
            raise SceneError(
                f"{where}.{f.name} must be of type {_type_name(hint)}, got {brief(value)} "
                f"({type(value).__name__})"
            )


def check_scene(scene: Scene) -> None:
    """Raise SceneError for anything that cannot be simulated as given."""
    _typed_parts(scene)
    _numbers(scene)
    _choices(scene)
    _fits(scene)
    if scene.platelets is not None:
        _platelets(scene.platelets, scene.numerics.dx)
    if scene.bounds is not None:
        _param_values(scene.bounds, "bounds")
    p = scene.sizing
    _param_values(p, "params" if scene.bounds is None else "bounds")
    if scene.platelets is None and float(scene.params.tau_act) != 0:
        raise SceneError(
            f"tau_act = {float(scene.params.tau_act):g} s delays platelet activation, but the "
            f"scene has no platelets: drop tau_act or add platelets"
        )
    if scene.platelets is not None and max(float(p.d_ad), float(p.d_ag)) <= 0:
        raise SceneError("platelet cutoffs d_ad, d_ag must be positive")
    _contact_room(scene, p, "params" if scene.bounds is None else "bounds")
    try:
        _stable(scene)
        covers(scene, scene.params)
    except ArithmeticError as err:  # a derived scale beyond a float
        sc = scene.scales
        raise SceneError(
            f"the scene's time-step limits cannot be computed ({err}): its scales (velocity "
            f"{sc.velocity:g} m/s, length {sc.length:g} m, dx {scene.numerics.dx:g} m) are "
            f"out of range: check re, the spacing and the scales"
        ) from None


def _typed_parts(scene: Scene) -> None:
    """Every part of the scene of its class and its fields of their types; name and initial
    strings."""
    for name in ("geometry", "numerics", "scales", "fluid", "platelets"):
        part = getattr(scene, name)
        if name == "platelets" and part is None:
            continue
        if not isinstance(part, PARTS[name]):
            raise SceneError(f"scene.{name} must be a {PARTS[name].__name__}, got {part!r}")
        _typed(part, name)
    for name in ("name", "initial"):
        if not isinstance(getattr(scene, name), str):
            raise SceneError(f"scene.{name} must be a string, got {getattr(scene, name)!r}")


def _numbers(scene: Scene) -> None:
    """Layer counts, sizes, fluid constants, guards and the pair pass's block in range."""
    g, n, f = scene.geometry, scene.numerics, scene.fluid
    for name, least in (
        ("wall_layers", 0),
        ("buffer_layers", 0),
        ("reserve_columns", int(g.inflow)),
    ):
        if getattr(g, name) < least:
            raise SceneError(f"{name} must be a whole number >= {least}, got {getattr(g, name)}")
    _positive("dx", n.dx)
    _positive("h_ratio", n.h_ratio)
    _positive("rho0", f.rho0)
    _positive("nu (kinematic viscosity)", f.nu)
    _positive("gamma", f.gamma)
    _positive("delta", f.delta)
    _positive("skin", n.skin)
    if not (n.inertia >= 1 and math.isfinite(n.inertia)):
        raise SceneError(
            f"inertia must be a finite mass scaling >= 1 (1 = none; below 1 it would only "
            f"shrink dt), got {n.inertia!r}"
        )
    if not n.density_diffusion >= 0:
        raise SceneError(
            f"density_diffusion must be >= 0 (0 = none, the default), got {n.density_diffusion}"
        )
    if not isinstance(n.pair_block, int) or n.pair_block < 0:
        raise SceneError(
            f"pair_block must be a whole number >= 0 (0 = all pairs at once), got {n.pair_block!r}"
        )
    if n.pair_backend not in PAIR_BACKENDS:
        raise SceneError(
            f"pair_backend {n.pair_backend!r} is unknown: choose one of {PAIR_BACKENDS}"
        )
    for name in GUARDS:
        value = getattr(n, name)
        if not value > 0:  # false for NaN too; inf turns the guard off
            raise SceneError(f"{name} must be a fraction > 0 (inf: no limit), got {value!r}")
    _positive("length", g.length)
    _positive("width", g.width)
    if f.c0 is not None:
        _positive("c0 (sound speed)", f.c0)
    if n.dt is not None:
        _positive("dt", n.dt)


def _choices(scene: Scene) -> None:
    """The kernel, integrator, dtype and initial state each one of those known."""
    n = scene.numerics
    if n.kernel not in kernels.KERNELS:
        raise SceneError(f"kernel {n.kernel!r} is unknown: choose one of {sorted(kernels.KERNELS)}")
    if n.integrator not in ("kdk", "euler"):
        raise SceneError(f"integrator {n.integrator!r} is unknown: choose 'kdk' or 'euler'")
    if n.dtype not in ("float64", "float32"):
        raise SceneError(f"dtype {n.dtype!r} is unknown: choose 'float64' or 'float32'")
    if scene.initial not in ("rest", "taylor_green", "poiseuille"):
        raise SceneError(
            f"initial {scene.initial!r} is unknown: choose 'rest', 'taylor_green' or 'poiseuille'"
        )


def _fits(scene: Scene) -> None:
    """The geometry tiled by dx, its walls and buffers as thick as the kernel's support, a
    known inlet profile, and walls where inflow and the injury need them."""
    g, n = scene.geometry, scene.numerics
    _tiles("length", g.length, n.dx)
    _tiles("width", g.width, n.dx)
    layers_needed = math.ceil(scene.cutoff / n.dx - 1e-9)
    if g.wall_layers and g.wall_layers < layers_needed:
        raise SceneError(
            f"wall_layers = {g.wall_layers} is thinner than the kernel support "
            f"({scene.cutoff / n.dx:g} dx): use wall_layers >= {layers_needed} or a smaller h_ratio"
        )
    if g.inflow and g.buffer_layers < layers_needed:
        raise SceneError(
            f"buffer_layers = {g.buffer_layers} is thinner than the kernel support: "
            f"use buffer_layers >= {layers_needed}"
        )
    if g.inlet_profile not in ("poiseuille", "uniform"):
        raise SceneError(
            f"inlet_profile {g.inlet_profile!r} is unknown: choose 'poiseuille' or 'uniform'"
        )
    if g.inflow and g.wall_layers == 0:
        raise SceneError("an inflow channel needs walls: set wall_layers > 0")
    if g.injury is not None:
        start, length = g.injury
        if not (0.0 <= start and length > 0 and start + length <= g.length + 1e-12):
            raise SceneError(
                f"injury (start={start:g}, length={length:g}) must lie on the wall, "
                f"inside 0..{g.length:g} m"
            )
        if g.wall_layers == 0:
            raise SceneError("an injury needs a wall: set wall_layers > 0")
    if g.constriction is not None:
        _constriction(g, n.dx)


THROAT_PARTICLES = 4  # the fewest particles across a constriction's throat


def _constriction(g: Geometry, dx: float) -> None:
    """A constriction on walls, inside the channel's length, with room at its throat."""
    severity, centre, length, *rest = g.constriction
    if rest and not (-1.0 <= rest[0] <= 1.0):
        raise SceneError(
            f"constriction eccentricity {rest[0]:g} must lie in [-1, 1]: 0 narrows both "
            f"walls alike, 1 the lower wall alone, -1 the upper"
        )
    if g.wall_layers == 0:
        raise SceneError("a constriction needs walls: set wall_layers > 0")
    if not (0.0 <= severity < 1.0):
        raise SceneError(
            f"constriction severity {severity:g} must lie in [0, 1): the throat is "
            f"(1 - severity) of the width"
        )
    if not (
        length > 0 and centre - 0.5 * length >= -1e-12 and centre + 0.5 * length <= g.length + 1e-12
    ):
        raise SceneError(
            f"constriction (centre={centre:g}, length={length:g}) must lie inside the channel, "
            f"0..{g.length:g} m from the inlet: centre - length / 2 >= 0 and "
            f"centre + length / 2 <= {g.length:g}"
        )
    throat = (1.0 - severity) * g.width
    if throat < THROAT_PARTICLES * dx * (1 - 1e-9):
        most = 1.0 - THROAT_PARTICLES * dx / g.width
        raise SceneError(
            f"the throat ({throat:g} m) holds fewer than {THROAT_PARTICLES} particles of "
            f"dx = {dx:g} m: use severity <= {most:g} or a smaller dx"
        )


def _stable(scene: Scene) -> None:
    """A given dt within every stability limit (``limits``), unless forced; a scaled inertia
    that keeps the flow a Stokes flow (``inertia_scaling``)."""
    n = scene.numerics
    if n.inertia > 1 and inertia_scaling(scene) > MAX_SCALED_REYNOLDS * (1 + 1e-9):
        most = MAX_SCALED_REYNOLDS * n.inertia / inertia_scaling(scene)
        raise SceneError(
            f"inertia = {n.inertia:g} makes the flow's Reynolds number "
            f"{inertia_scaling(scene):.3g} (s U L / nu of the scene's scales), past the "
            f"{MAX_SCALED_REYNOLDS:g} up to which a scaled inertia was measured to hold "
            f"(sphjax.scene.inertia_scaling): use inertia <= {most:.3g}"
        )
    cell = cell_reynolds(scene)
    undamped = cell > MAX_CELL_REYNOLDS * (1 + 1e-9) and not n.density_diffusion
    if n.inertia > 1 and undamped and not n.force:
        most = max(1.0, n.inertia * (MAX_CELL_REYNOLDS / cell) ** 2)
        raise SceneError(
            f"inertia = {n.inertia:g} leaves the sound waves too little viscous damping "
            f"(sqrt(s) c0 h / nu = {cell:.3g}, past the {MAX_CELL_REYNOLDS:g} measured stable "
            f"without density diffusion, sphjax.scene.cell_reynolds): add density_diffusion "
            f"(delta-SPH: 0.1, --density-diffusion 0.1), use inertia <= {most:.3g} or force the "
            f"run (force=True / --force)"
        )
    if n.dt is not None and not n.force:
        for name, limit in limits(scene).items():
            if n.dt > limit * (1 + 1e-9):
                raise SceneError(
                    f"dt = {n.dt:g} s exceeds the {name} stability limit {limit:g} s "
                    f"(sphjax.scene.limits): use dt <= {limit:g} s, leave dt unset to "
                    f"use the largest stable one, or force the run (force=True / --force)"
                )


def _param_values(p, where: str) -> None:
    """Every field of a Params a finite number (body_force: two), the platelet constants
    >= 0."""
    if not isinstance(p, Params):
        raise SceneError(
            f"{where} must be a sphjax.Params (e.g. scene.params._replace(K_ad=...)), "
            f"got {type(p).__name__}"
        )
    for name, value in p._asdict().items():
        parts = value if name == "body_force" else [value]
        try:  # a number or an array of one (no text, no switch: float("0") would pass)
            words = isinstance(parts, (str, bytes)) or any(
                isinstance(v, (str, bytes, bool)) for v in parts
            )
            values = [] if words else [float(v) for v in parts]
        except (TypeError, ValueError, OverflowError):
            values = []
        if len(values) != (2 if name == "body_force" else 1) or not all(
            math.isfinite(v) for v in values
        ):
            what = "two finite numbers (x, y)" if name == "body_force" else "a finite number"
            raise SceneError(f"{where}.{name} must be {what}, got {brief(value)}")
        if name in NON_NEGATIVE and values[0] < 0:
            raise SceneError(f"{where}.{name} must be >= 0, got {values[0]!r}")


NON_NEGATIVE = (
    "K_ad",
    "K_ag",
    "d_ad",
    "d_ag",
    "r0",
    "smoothing",
    "tau_act",
    "pulse_amplitude",
    "pulse_period",
    "diffusivity",
    "release_rate",
    "release_dose",
    "decay",
    "c_act",
    "c_width",
)


def _threshold(scene: Scene, p: Params, where: str) -> None:
    """Under the agonist rule, a threshold c_act > 0 (0 would activate every platelet)."""
    pl = scene.platelets
    if pl is not None and pl.activation == "agonist" and not float(p.c_act) > 0:
        raise SceneError(
            f"{where}.c_act = {float(p.c_act)!r} mol/m^3: the agonist rule needs a threshold "
            f"c_act > 0 (at 0 every platelet would be activated at once), e.g. 2e-3 (2 uM)"
        )


def covers(scene: Scene, p: Params, where: str = "params") -> None:
    """Refuse parameters that the program built for ``scene`` does not cover.

    The program's static choices come from the scene and its ``sizing``: the sound speed
    c0 (from the velocity scale and the springs' K s d, ``spring_scale``), dt (within the
    ``limits`` of those springs) and the platelet pair-list radius (``list_cutoff``). A run
    at ``p`` is refused, with what to rebuild, if any field is not finite, a platelet
    constant is negative, the peak inflow speed (1 + a) |U| of a pulsatile drive
    (``drive.peak``) or the wall speed exceeds the velocity scale, the peak body force
    (1 + a) |F| exceeds the acceleration scale, a pulse would reverse the inflow (a > 1),
    the springs need a shorter dt or a larger c0, or a cutoff lies beyond the list radius.
    Concrete values only (call it outside ``jit``).
    """
    _param_values(p, where)
    rebuild = (
        "build the scene for it (a scene with these params, or with bounds that cover them: "
        "scene.replace(bounds=...))"
    )
    s, size = scene.scales, scene.sizing
    a = float(p.pulse_amplitude)
    peak = drive.peak(a, float(p.pulse_period))
    pulsing = float(p.pulse_period) > 0
    if scene.geometry.inflow and pulsing and a > 1 and float(p.inlet_velocity) != 0:
        raise SceneError(
            f"{where}: pulse_amplitude {a:g} > 1 would run the inflow backwards part of each "
            f"period, which the inlet cannot take: use pulse_amplitude <= 1"
        )
    speed = peak * abs(float(p.inlet_velocity)) if scene.geometry.inflow else 0.0
    speed = max(speed, abs(float(p.wall_velocity)))
    if speed > s.velocity * (1 + 1e-9):
        raise SceneError(
            f"{where}: a speed of {speed:g} m/s (peak inlet or wall velocity) exceeds the "
            f"scene's velocity scale {s.velocity:g} m/s that sets c0 and dt: {rebuild}"
        )
    force = peak * math.hypot(*(float(v) for v in p.body_force))
    if force > s.acceleration * (1 + 1e-9):
        raise SceneError(
            f"{where}: peak body force {force:g} m/s^2 exceeds the scene's acceleration scale "
            f"{s.acceleration:g} m/s^2 that sets c0 and dt: {rebuild}"
        )
    if scene.platelets is None:
        return
    _threshold(scene, p, where)
    _contact_room(scene, p, where)
    if list_cutoff(p) > list_cutoff(size) * (1 + 1e-12):
        raise SceneError(
            f"{where}: d_ad, d_ag and smoothing need a platelet pair list of radius "
            f"{list_cutoff(p):g} m, beyond the scene's {list_cutoff(size):g} m: {rebuild}"
        )
    if scene.fluid.c0 is None and spring_scale(scene, p) > spring_scale(scene) * (1 + 1e-9):
        need = math.sqrt(spring_scale(scene, p) / scene.fluid.delta)
        raise SceneError(
            f"{where}: the springs (K, |d - r0|) need c0 = {need:g} m/s "
            f"(scene.spring_scale), above the scene's {scene.c0:g} m/s: {rebuild}"
        )
    lim = limits(scene, p)
    worst = min(lim, key=lim.get)
    if scene.dt > lim[worst] * (1 + 1e-9) and not scene.numerics.force:
        raise SceneError(
            f"{where}: the scene's dt = {scene.dt:g} s exceeds the {worst} limit "
            f"{lim[worst]:g} s of these springs: {rebuild}"
        )
