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
import math
from dataclasses import dataclass, field

from sphjax import kernels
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


@dataclass(frozen=True)
class Numerics:
    """Discretisation. dt = None uses the largest dt the limits allow (``limits``).

    ``correction`` applies the Bonet-Kulasegaram correction to the pressure and viscous
    terms. ``corrected_continuity`` applies it to the continuity equation too; it is off
    by default because the corrected rate is not the rate of any summation density: while
    a thrombus forms, the density drifts from the particles' packing (by 6 % within
    0.03 s in the vessel), and particles packed closer than their density says get no
    pressure to hold them apart or out of a wall (experiments/density_drift.py).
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
    pair_backend: str = "auto"  # "native" (sphjax.native), "xla", or "auto": native where it runs
    dtype: str = "float64"
    force: bool = False  # run even if dt exceeds a stability limit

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
    """

    length: float
    width: float
    wall_layers: int = 4
    inflow: bool = False
    buffer_layers: int = 4
    reserve_columns: int = 3
    injury: tuple[float, float] | None = None
    inlet_profile: str = "poiseuille"

    @property
    def periodic(self) -> tuple[bool, bool]:
        return (not self.inflow, self.wall_layers == 0)


SUPPLIES, STARTS, ADHESIONS = ("open", "closed"), ("quiet", "random"), ("surface", "particles")
PAPER_RULES = {"supply": "closed", "start": "random", "adhesion": "particles"}  # the paper's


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
    """

    density: float = 8.8e10
    seed: int = 0
    supply: str = "open"
    start: str = "quiet"
    adhesion: str = "surface"
    persist: float = 3e-3

    def fraction(self, dx: float) -> float:
        """The probability that a particle of spacing dx is a platelet."""
        return self.density * dx**2


@dataclass(frozen=True)
class Scales:
    """Reference scales of the flow that set the sound speed and the force limit."""

    velocity: float  # m/s, largest expected speed
    length: float  # m, e.g. the channel width
    pressure: float = 0.0  # Pa, largest pressure difference the flow needs
    acceleration: float = 0.0  # m/s^2, largest body force


@dataclass(frozen=True)
class Scene:
    """A complete, hashable description of a simulation."""

    name: str
    geometry: Geometry
    numerics: Numerics
    scales: Scales
    fluid: Fluid = field(default_factory=Fluid)
    params: Params = field(default_factory=Params)
    platelets: Platelets | None = None
    initial: str = "rest"  # "rest", "taylor_green" or "poiseuille" (developed, mean inlet U)

    def __post_init__(self):
        validate(self)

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


def sound_speed(scene: Scene) -> float:
    """c0 from Morris et al. (1997): c^2 >= max(U^2, nu U / L, F L, dp / rho, K s^2) / delta.

    The first four are Morris's: the flow's speed, viscous, body-force and pressure scales.
    The last is the body-force term F L of the platelet springs (``spring_scale``).
    """
    f, s = scene.fluid, scene.scales
    if f.c0 is not None:
        return f.c0
    c2 = max(
        s.velocity**2,
        f.nu * s.velocity / s.length,
        s.acceleration * s.length,
        s.pressure / f.rho0,
        spring_scale(scene),
    )
    return math.sqrt(c2 / f.delta)


def spring_scale(scene: Scene, params: Params | None = None) -> float:
    """F L = K s^2 (m^2/s^2) of the platelet springs (the scene's, or ``params``), 0
    without platelets.

    A spring bond pulls with at most F = K s per unit mass, s = max |d - r0| over the
    adhesion and aggregation cutoffs d (a bond is cut when stretched past d), and that
    pull is resisted over the stretch itself, L = s: the fluid balances it with a pressure
    rho K s^2 (twice the bond's largest elastic energy per unit mass, as Morris's U^2 is
    twice the kinetic one), i.e. a density variation K s^2 / c^2. K = max(K_ad, K_ag). For
    the paper's K_ad = 9e9 1/s^2, s = 1 um: c0 = 0.95 m/s at delta = 1 %, above the flow's
    own 0.44-0.76 m/s at Re 0.01-0.03, which let the densest fluid particle reach
    |rho / rho0 - 1| = 3.5 % at Re 0.03, dx = 2 um, within 0.08 s
    (experiments/vessel_symptoms.py).
    """
    if scene.platelets is None:
        return 0.0
    p = scene.params if params is None else params
    k = max(float(p.K_ad), float(p.K_ag))
    stretch = max(abs(float(p.d_ad) - float(p.r0)), abs(float(p.d_ag) - float(p.r0)))
    return k * stretch**2


SPRING_OMEGA_DT = 0.16  # the spring limit dt sqrt(K_max) (``limits``)


def limits(scene: Scene) -> dict[str, float]:
    """The explicit time-step limits of weakly compressible SPH, in seconds.

    acoustic 0.25 h / c; viscous 0.125 h^2 / nu; force 0.25 sqrt(h / f_max);
    spring 0.16 / sqrt(K_max) (``SPRING_OMEGA_DT``): measured, not the single-oscillator
    omega dt < 2. The vessel at the paper's resolution, with many bonds per platelet and
    springs that vanish abruptly at d, ran 1,000 steps stably up to omega dt = 0.35 and went
    unstable at 0.5 (experiments/stability.py); at dx = 2 um, omega dt = 0.15 ran 125,000
    steps (0.2 s) stably at Re 0.01 and 0.03. The limit keeps a factor 2 below the short
    sweep's boundary.
    """
    h, nu, c = scene.numerics.h, scene.fluid.nu, sound_speed(scene)
    out = {"acoustic": 0.25 * h / c, "viscous": 0.125 * h**2 / nu}
    p = scene.params
    f_max = scene.scales.acceleration
    if scene.platelets is not None:
        k = max(float(p.K_ad), float(p.K_ag))
        f_max = max(f_max, k * max(abs(float(p.d_ad) - float(p.r0)), float(p.r0)))
        if k > 0:
            out["spring"] = SPRING_OMEGA_DT / math.sqrt(k)
    if f_max > 0:
        out["force"] = 0.25 * math.sqrt(h / f_max)
    return out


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


def validate(scene: Scene) -> None:
    """Raise SceneError for anything that cannot be simulated as given."""
    g, n, f = scene.geometry, scene.numerics, scene.fluid
    _positive("dx", n.dx)
    _positive("h_ratio", n.h_ratio)
    _positive("rho0", f.rho0)
    _positive("nu (kinematic viscosity)", f.nu)
    _positive("gamma", f.gamma)
    _positive("delta", f.delta)
    _positive("skin", n.skin)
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
    _positive("length", g.length)
    _positive("width", g.width)
    if f.c0 is not None:
        _positive("c0 (sound speed)", f.c0)
    if n.dt is not None:
        _positive("dt", n.dt)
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
    if scene.platelets is not None:
        _platelets(scene.platelets, n.dx)
    p = scene.params
    for name in ("K_ad", "K_ag", "d_ad", "d_ag", "r0", "smoothing"):
        value = float(getattr(p, name))
        if value < 0 or not math.isfinite(value):
            raise SceneError(f"{name} must be finite and >= 0, got {value!r}")
    if scene.platelets is not None and max(float(p.d_ad), float(p.d_ag)) <= 0:
        raise SceneError("platelet cutoffs d_ad, d_ag must be positive")
    if n.dt is not None and not n.force:
        for name, limit in limits(scene).items():
            if n.dt > limit * (1 + 1e-9):
                raise SceneError(
                    f"dt = {n.dt:g} s exceeds the {name} stability limit {limit:g} s "
                    f"(sphjax.scene.limits): use dt <= {limit:g} s, leave dt unset to "
                    f"use the largest stable one, or force the run (force=True / --force)"
                )
