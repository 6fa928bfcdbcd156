"""``build(scene)``: the initial state, the jitted step and a chunked runner.

The runner advances with a jitted ``lax.fori_loop`` over a chunk of steps. Between chunks
it checks the state and the sticky flags: a state that became non-finite or faster than
sound, or left the flow the scene describes (a fluid density too far from rho0, the vessel
emptying or filling: ``Guard``), stops the run with an error naming the first bad step,
particle and quantity and what to change; a neighbour list that overflowed invalidates the
chunk, which is re-run from its start with a larger list (never a silently dropped pair); a
park that ran dry stops the run with advice.

Restarts. Pair lists are rebuilt at every output, and a run restarted from a snapshot gets
lists of the sizes the run it continues had there (``Capacities``, stored with each
snapshot): the compiled pair pass splits its list among threads by the list's size, padding
included (``sphjax.numerics.native``), so lists sized afresh from the snapshot's positions (11,363
slots against 12,473 in the vessel at dx = 2 um), or grown after an overflow the
uninterrupted run never had, sum the same pairs in another order (a clotting vessel
restarted at step 2,500 thus grew its list at 5,000 and ended x 8e-20 m, rho 1.5e-11
kg/m^3 off at 6,000: tests/test_io.py). With the sizes restored the continued run
repeats the uninterrupted trajectory bit for bit.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sphjax.analysis import events
from sphjax.numerics.integrate import Carry, Parts, make_step
from sphjax.numerics.lattice import Layout, Placed, layout, placement
from sphjax.physics import drive, fluid, inflow, lumen
from sphjax.physics.platelets import LINK_CAP
from sphjax.scene import Scene, SceneError, covers
from sphjax.state import FLUID, INLET, KIND_NAMES, OUTLET, Params, State


class NonFiniteError(FloatingPointError):
    """The state became NaN or Inf, or faster than sound; names step, time, particle, quantity.

    A weakly compressible scheme is meant for Mach numbers well below 1 (0.1 at the Morris
    sound speed): a particle faster than c0 means the run has blown up even while every
    value is still finite (particles flung out of each other's support stay finite for
    ever). ``last_state`` is the last healthy state, one step earlier, when it was found.
    ``UnphysicalError``, a subclass, is a finite state outside the scene's guards.
    """

    last_state: State | None = None

    def __init__(
        self,
        step: int,
        t: float,
        particle: int,
        kind: str,
        quantity: str,
        problem: str = "",
        fix: str = "",
    ):
        self.step, self.t, self.particle, self.kind = step, t, particle, kind
        self.quantity = quantity
        problem = problem or f"non-finite {quantity}"
        fix = fix or (
            "the run is unstable; reduce dt (see sphjax.scene.limits) or check the parameters"
        )
        super().__init__(
            f"{problem} at step {step} (t = {t:.6g} s), particle {particle} ({kind}): {fix}. "
            f"Output written before this point is intact."
        )


class UnphysicalError(NonFiniteError):
    """The state is finite and below sound but no longer the flow the scene describes.

    ``quantity`` "density": a fluid particle's |rho / rho0 - 1| above
    ``Numerics.max_density_deviation`` (the particle named is the one furthest from rho0);
    "occupancy": the fluid particles inside an inflow scene's vessel more or fewer than
    ``Numerics.max_occupancy_change`` of the lattice's at t = 0 (the particle named is a
    fluid particle outside the vessel, e.g. inside a wall, if there is one, else the one
    furthest from rho0). ``value`` and ``limit`` are the fractions found and allowed. A
    ``NonFiniteError``, so whatever handles one handles both (``runner.simulate`` writes
    error.json, the command line exits with status 3).
    """

    value: float = math.nan
    limit: float = math.nan


class StarvedError(RuntimeError):
    pass


class Guard(NamedTuple):
    """What every step's state must keep to (``healthy``); static, one per scene (``guard_of``).

    Every position, velocity and density finite and every speed below ``c_max``; every
    fluid particle's |rho / rho0 - 1| at most ``max_deviation``; with a ``region`` (x_in,
    x_out, y_lo, y_hi: an inflow scene's vessel), the fluid particles inside it within
    ``max_change`` |n / count - 1| of ``count``, the lattice's at t = 0.
    """

    c_max: float  # m/s
    rho0: float = 1.0  # kg/m^3
    max_deviation: float = math.inf
    region: tuple[float, float, float, float] | None = None  # m
    count: int = 0
    max_change: float = math.inf


def guard_of(scene: Scene, lay: Layout) -> Guard:
    """The scene's ``Guard``: the waves' speed c0 / sqrt(s) (s the scaled inertia,
    ``Numerics.inertia``; 1 unscaled), ``Numerics.max_density_deviation`` and,
    with inflow, ``Numerics.max_occupancy_change`` of the vessel's lattice count."""
    num = scene.numerics
    speed = scene.c0 / math.sqrt(num.inertia)  # the waves' speed under a scaled inertia
    out = Guard(float(speed), float(scene.fluid.rho0), float(num.max_density_deviation))
    if not scene.geometry.inflow:
        return out
    region = tuple(float(v) for v in (lay.x_in, lay.x_out, lay.y_lo, lay.y_hi))
    count = int(np.sum(lay.kind == FLUID))
    return out._replace(region=region, count=count, max_change=float(num.max_occupancy_change))


class Capacities(NamedTuple):
    """The sizes of a carry's pair lists (``Simulation.capacities``), which a restart
    restores (``Simulation.allocate``): the same sizes, the same sums bit for bit."""

    pairs: tuple[int, ...]  # slots of the fluid list: (all,), or (outer, inner) of a split
    platelets: tuple[int, int] | None = None  # members and pair slots of the platelet list


def _params(params) -> Params:
    if not isinstance(params, Params):
        raise SceneError(
            f"params must be a sphjax.Params (e.g. sim.params(K_ad=...)), got "
            f"{type(params).__name__}"
        )
    return params


@dataclass(frozen=True)
class Simulation:
    """A built scene: the layout, the step and its runner."""

    scene: Scene
    layout: Layout
    parts: Parts
    _jit: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def dtype(self):
        return jnp.dtype(self.scene.numerics.dtype)

    @property
    def n_particles(self) -> int:
        return len(self.layout.x)

    def params(self, **changes) -> Params:
        """The scene's parameters as arrays, with optional changes."""
        return self.scene.params._replace(**changes).asarrays(self.dtype)

    def check(self, params: Params) -> Params:
        """``params`` if this program covers them (``scene.covers``: finite, within the
        velocity, force, spring and list-radius bounds it was built for), else SceneError."""
        covers(self.scene, Params(*(np.asarray(v).tolist() for v in _params(params))))
        return params

    def initial_state(self, params: Params | None = None, seed: int | None = None) -> State:
        """The state at t = 0 before the first pass (rates and lagged sums are zero);
        ``seed`` (default the scene's) keys the platelet placement and the inflow's draws."""
        params = self.params() if params is None else params
        state = initial_state(self.scene, self.layout, params, self.dtype)
        if seed is None or self.scene.platelets is None:
            return state
        lay = self.layout
        placed = placement(self.scene, lay.x, lay.kind, lay.injury, lay.lumen, seed)
        return state._replace(
            **placed_fields(placed, self.dtype), seed=jnp.asarray(seed, jnp.uint32)
        )

    @property
    def guard(self) -> Guard:
        """What every step's state must keep to (``Guard``)."""
        return guard_of(self.scene, self.layout)

    def capacities(self, carry: Carry) -> Capacities:
        """The sizes of the carry's pair lists (what a snapshot stores for a restart)."""
        p, platelet_pairs = carry.pairs, carry.platelet_pairs
        pairs = (int(p.i.shape[0]),) + (() if p.i_in is None else (int(p.i_in.shape[0]),))
        plate = (
            None
            if platelet_pairs is None
            else (int(platelet_pairs.members.shape[0]), int(platelet_pairs.i.shape[0]))
        )
        return Capacities(pairs, plate)

    def allocate(
        self,
        state: State,
        extra: int = 0,
        platelet_extra: int | None = None,
        capacities: Capacities | None = None,
    ):
        """Both pair lists, ``extra`` more slots per particle (the platelet list
        ``platelet_extra``, if given); with ``capacities`` (``capacities`` of the run a
        restart continues), lists of exactly those sizes, so that the restart sums the same
        pairs in the same order. Sizes that do not fit this program's lists (another
        backend's split) are ignored; lists too small for the state overflow and are grown
        at the first chunk, as the run they come from would have grown them. (The XLA
        backend's jax-md rows are sized afresh, so a restart there may still grow a list
        where the uninterrupted run did not.)"""
        fns, platelet_fns = self.parts.pair_fns, self.parts.platelet_fns
        roles = self.parts.roles(state)
        pairs = fns.allocate(state.x, extra, roles)
        platelet_pairs = None
        if platelet_fns is not None:
            more = extra if platelet_extra is None else platelet_extra
            x = self.parts.points(state)
            platelet_pairs = platelet_fns.allocate(x, more, state.platelet)
        if capacities is None:
            return pairs, platelet_pairs
        sizes, plate = Capacities(*capacities)
        n = self.n_particles
        empty = lambda size: jnp.full(int(size), n, jnp.int32)  # noqa: E731
        if len(sizes) == (1 if pairs.i_in is None else 2):
            template = pairs._replace(i=empty(sizes[0]), j=empty(sizes[0]))
            if pairs.i_in is not None:
                template = template._replace(i_in=empty(sizes[1]), j_in=empty(sizes[1]))
            pairs = jax.jit(fns.rebuild)(state.x, template, roles)._replace(rebuilds=jnp.int32(0))
        if platelet_pairs is not None and plate is not None:
            members = jnp.full(int(plate[0]), n, jnp.int32)
            template = platelet_pairs._replace(
                members=members, i=empty(plate[1]), j=empty(plate[1])
            )
            platelet_pairs = jax.jit(platelet_fns.rebuild)(x, template, state.platelet)
            platelet_pairs = platelet_pairs._replace(rebuilds=jnp.int32(0))
        return pairs, platelet_pairs

    def init(
        self,
        params: Params | None = None,
        state: State | None = None,
        capacities: Capacities | None = None,
    ) -> Carry:
        """A carry ready to step: pair lists allocated (of ``capacities``, if given: a
        restart's, see ``allocate``) and the first pass taken."""
        params = self.params() if params is None else params
        state = self.initial_state(params) if state is None else state
        if state.x.shape[0] != self.n_particles:
            raise SceneError(
                f"the state holds {state.x.shape[0]} particles and this scene "
                f"{self.n_particles}: restart from a state of the same scene (geometry, dx, "
                f"reserve columns)"
            )
        pairs, platelet_pairs = self.allocate(state, capacities=capacities)
        if state.step == 0 and not np.any(np.asarray(state.bsum)):
            state = jax.jit(self.parts.prime)(state, pairs, platelet_pairs, params)
        log = None if platelet_pairs is None else events.empty(dtype=self.dtype)
        return Carry(state, pairs, platelet_pairs, jnp.asarray(False), log)

    def drain(self, carry: Carry) -> tuple[Carry, list[dict]]:
        """The carry with its event buffer emptied, and the rows it held (``events``)."""
        if carry.events is None:
            return carry, []
        rows = events.rows(carry.events)
        return carry._replace(events=carry.events._replace(n=jnp.zeros((), jnp.int32))), rows

    def loop(self):
        """The compiled loop of ``advance``: ``loop()(carry, params, n) -> carry``, n steps
        with no check of the pair lists' overflow and no regrowth (an unhealthy state is not
        stepped further); for inspecting the program (``.lower(...)``) and for tests."""
        if "advance" not in self._jit:
            step, limits = self.parts.step, self.guard

            def advance(carry, params, n):
                def body(_, c):  # an unhealthy state is not stepped further
                    return jax.lax.cond(healthy(c.state, limits), step, lambda c, _: c, c, params)

                return jax.lax.fori_loop(0, n, body, carry)

            self._jit["advance"] = jax.jit(advance)
        return self._jit["advance"]

    def refresh(self, carry: Carry) -> Carry:
        """Rebuild the pair lists at the current positions (done at every output)."""
        if "rebuild" not in self._jit:
            self._jit["rebuild"] = jax.jit(rebuilt(self.parts))
        pairs, platelet_pairs = self._jit["rebuild"](carry.state, carry.pairs, carry.platelet_pairs)
        return carry._replace(pairs=pairs, platelet_pairs=platelet_pairs)

    def advance(self, carry: Carry, params: Params, n: int) -> Carry:
        """n steps, re-run with larger lists on overflow, guarded against an unhealthy state.

        The loop stops stepping at the first unhealthy state (non-finite, a speed above c0, or
        outside the scene's ``Guard``: ``healthy``), so a chunk that ends unhealthy ends at
        its first unhealthy step, which raises ``NonFiniteError`` (``UnphysicalError`` for the
        density and occupancy guards), with the state one step before it re-run from the
        chunk's start (the same compiled loop, so the same arithmetic). The state is checked
        before the overflow flags because an exploding state can overflow any list.
        """
        new, ok, starved = self._chunk(carry, params, n)
        if not ok:
            err = failure(new.state, self.guard, self.scene, params)
            before = int(new.state.step) - 1 - int(carry.state.step)
            err.last_state = self._chunk(carry, params, before)[0].state
            raise err
        if starved:
            raise StarvedError(
                f"the inflow park ran out of reserve particles before t = {float(new.state.t):g} s: "
                f"increase Geometry.reserve_columns (now {self.scene.geometry.reserve_columns})"
            )
        return new

    def _chunk(self, carry: Carry, params: Params, n: int) -> tuple[Carry, bool, bool]:
        """n steps with lists large enough (``fitted``), whether the result is healthy and
        whether the park ran dry; an unhealthy result is returned as it is."""
        limits = self.guard

        def check(new):
            ok, *over, starved = chunk_flags(new, limits)
            return ok, over, new.events is not None and events.overflowed(new.events), starved

        loop = self.loop()
        new, ok, starved, _ = fitted(
            lambda c: loop(c, params, n), carry, check, self.allocate, self.grow
        )
        return new, ok, starved

    def grow(self, extra: int) -> int:
        """The next extra pair capacity per particle after an overflow (doubled, at least
        4); refuse to grow past every particle. The one growth rule of every runner."""
        extra = max(4, 2 * extra)
        if extra > self.n_particles:
            raise RuntimeError(
                f"pair lists keep overflowing (extra capacity {extra} per particle > "
                f"{self.n_particles} particles): particles are piling up; reduce dt"
            )
        return extra


def rebuilt(parts: Parts) -> Callable:
    """``(state, pairs, platelet_pairs) -> (pairs, platelet_pairs)``: both lists rebuilt at
    the state's positions (the platelet list at the points its rules see); a batch maps
    it over its members."""

    def rebuild(state, pairs, platelet_pairs):
        pairs = parts.pair_fns.rebuild(state.x, pairs, parts.roles(state))
        if parts.platelet_fns is not None:
            platelet_pairs = parts.platelet_fns.rebuild(
                parts.points(state), platelet_pairs, state.platelet
            )
        return pairs, platelet_pairs

    return rebuild


def fitted(
    run: Callable,
    carry: Carry,
    check: Callable,
    allocate: Callable,
    grow: Callable,
    grown_events: Callable = events.grown,
):
    """The overflow rule of every runner: ``run(carry)`` again with larger pair lists until
    no list overflows, or the result is unhealthy.

    ``check(new) -> (healthy, (fluid, platelet) list overflowed, event buffer full,
    starved)``, each a bool (over a batch: any member); ``allocate(state, extra,
    platelet_extra) -> (pairs, platelet_pairs)``; ``grow(extra) -> extra`` the next room per
    particle (``Simulation.grow``); ``grown_events(log)`` a larger event buffer. A list
    that overflowed is grown alone, so that a growing thrombus does not widen the fluid
    list; an event buffer that filled is doubled (before the lists: a chunk whose events
    were lost is run again). Returns (new, healthy, starved, [fluid, platelet] extra
    room)."""
    extra = [0, 0]
    while True:
        new = run(carry)
        ok, over, full, starved = check(new)
        if ok and full:
            carry = carry._replace(events=grown_events(carry.events))
            continue
        if not ok or not any(over):
            return new, ok, starved, extra
        extra = [grow(e) if o else e for e, o in zip(extra, over, strict=True)]
        pairs, platelet_pairs = allocate(carry.state, *extra)
        carry = carry._replace(
            pairs=pairs if over[0] else carry.pairs,
            platelet_pairs=platelet_pairs if over[1] else carry.platelet_pairs,
        )


@functools.partial(jax.jit, static_argnums=6)
def _flags(x, v, rho, kind, over, over_platelets, limits, starved):
    return jnp.stack([_within(x, v, rho, kind, limits), over, over_platelets, starved])


def chunk_flags(carry: Carry, limits: Guard) -> tuple[bool, bool, bool, bool]:
    """(healthy, fluid list overflowed, platelet list overflowed, park ran dry) of a chunk's
    result, in one call and one transfer (a run's check between chunks)."""
    s, platelet_pairs = carry.state, carry.platelet_pairs
    over_pl = jnp.asarray(False) if platelet_pairs is None else platelet_pairs.overflow
    flags = _flags(s.x, s.v, s.rho, s.kind, carry.pairs.overflow, over_pl, limits, carry.starved)
    return tuple(bool(f) for f in np.asarray(flags))


def healthy(state: State, limits: Guard | float) -> jax.Array:
    """Whether the state keeps to ``limits`` (a ``Guard``; a number: a speed limit alone):
    every position, velocity and density finite, every speed below c_max, every fluid
    density within max_deviation of rho0 and the vessel's fluid count within max_change."""
    return _within(state.x, state.v, state.rho, state.kind, _as_guard(limits))


def _as_guard(limits: Guard | float) -> Guard:
    return limits if isinstance(limits, Guard) else Guard(float(limits))


def _within(x, v, rho, kind, g: Guard):
    # one reduction over the particles: it runs at every step, so it should cost one kernel
    fluid = kind == FLUID
    ok = (
        jnp.all(jnp.isfinite(x), axis=-1)
        & jnp.isfinite(rho)
        & (jnp.sum(v**2, axis=-1) < g.c_max**2)  # false for NaN and Inf too
        & (~fluid | (jnp.abs(rho / g.rho0 - 1.0) <= g.max_deviation))
    )
    if g.region is None:
        return jnp.all(ok)
    x_in, x_out, y_lo, y_hi = g.region
    inside = fluid & (x[:, 0] >= x_in) & (x[:, 0] < x_out) & (x[:, 1] >= y_lo) & (x[:, 1] < y_hi)
    bad, n = jnp.sum(jnp.stack([~ok, inside], -1), axis=0, dtype=jnp.int32)  # one pass
    return (bad == 0) & (jnp.abs(n - g.count) <= g.max_change * g.count)


def failure(
    state: State, limits: Guard | float, scene: Scene | None = None, params: Params | None = None
) -> NonFiniteError:
    """The error naming the first particle that fails ``healthy`` (non-finite values
    first, then speed, density and occupancy); with ``scene`` (and the run's ``params``),
    what to change for a density or occupancy failure (``unphysical_fix``)."""
    g = _as_guard(limits)
    where = (int(state.step), float(state.t))
    kind = np.asarray(state.kind)
    name_of = lambda k: KIND_NAMES[int(kind[k])]  # noqa: E731
    for name, quantity in (("x", "position"), ("v", "velocity"), ("rho", "density")):
        a = np.asarray(getattr(state, name)).reshape(len(kind), -1)
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        if len(bad):
            k = int(bad[0])
            return NonFiniteError(*where, k, name_of(k), quantity)
    speed = np.sqrt(np.sum(np.asarray(state.v, float) ** 2, axis=-1))
    fastest = int(np.argmax(speed))
    mach = f"speed {speed[fastest]:.3g} m/s above the sound speed {g.c_max:.3g} m/s (Mach > 1)"
    if speed[fastest] >= g.c_max:
        return NonFiniteError(*where, fastest, name_of(fastest), "velocity", mach)
    x, rho, fluid = np.asarray(state.x, float), np.asarray(state.rho, float), kind == FLUID
    deviation = np.where(fluid, np.abs(rho / g.rho0 - 1.0), -1.0)
    k = int(np.argmax(deviation))
    if deviation[k] > g.max_deviation:
        option, value, limit = "max_density_deviation", float(deviation[k]), g.max_deviation
        problem = (
            f"density deviation {100 * value:.3g} % (rho / rho0 = {rho[k] / g.rho0:.4f}) above "
            f"the scene's limit {100 * limit:.3g} % (Numerics.{option})"
        )
    else:
        n, inside = _occupancy(x, fluid, g)
        if n is None or abs(n - g.count) <= g.max_change * g.count:  # not for a guard here
            return NonFiniteError(*where, fastest, name_of(fastest), "velocity", mach)
        option, value, limit = "max_occupancy_change", n / g.count - 1.0, g.max_change
        stray = np.flatnonzero(fluid & ~inside)
        k = int(stray[0]) if len(stray) else k
        problem = (
            f"{n} fluid particles in the vessel, {100 * value:+.3g} % from the {g.count} of "
            f"the lattice at t = 0, beyond the scene's limit {100 * limit:.3g} % "
            f"(Numerics.{option})"
        )
    fix = "" if scene is None else unphysical_fix(scene, params, option)
    quantity = "density" if option == "max_density_deviation" else "occupancy"
    err = UnphysicalError(*where, k, name_of(k), quantity, problem, fix)
    err.value, err.limit = value, limit
    return err


def _occupancy(x, fluid, g: Guard):
    """(fluid particles inside the guard's region, which particles are inside it), or
    (None, None) without a region."""
    if g.region is None:
        return None, None
    x_in, x_out, y_lo, y_hi = g.region
    inside = (x[:, 0] >= x_in) & (x[:, 0] < x_out) & (x[:, 1] >= y_lo) & (x[:, 1] < y_hi)
    return int(np.sum(fluid & inside)), inside


def unphysical_fix(scene: Scene, params: Params | None, option: str) -> str:
    """What to change when the guard ``option`` (a field of ``Numerics``) stopped a run of
    ``scene`` at ``params`` (default the scene's), from what the scene was built for.

    The scene's c0 keeps the density within ``Fluid.delta`` (1 %) of rho0 for the flow its
    scales describe, so a density or occupancy far off means one of: the run's flow is
    faster than those scales (the scene was built for another Re); a ``Fluid.c0`` fixed
    below the sound speed this flow needs; or the run went unstable at the scene's dt
    (the vessel at Re 1, dx = 2 um: c0 = 4.42 m/s from its pressure drop, dt = 2.26e-7 s
    from the acoustic limit, 52 % within 600 steps; at dt = 1.1e-7 s within 1.5 % over
    40,000 steps).
    """
    num, fl, g = scene.numerics, scene.fluid, scene.geometry
    p = scene.params if params is None else params
    flow, speed = "the flow", 0.0
    if g.inflow:
        speed = abs(float(np.asarray(p.inlet_velocity)))
        flow = f"the flow (Re {speed * g.width / fl.nu:.3g}, inlet velocity {speed:.3g} m/s)"
    built = f"c0 = {scene.c0:.3g} m/s and dt = {scene.dt:.3g} s"
    other = (
        f", or raise Numerics.{option} (now {getattr(num, option):g}) if the flow is meant to "
        f"go that far"
    )
    if speed > scene.scales.velocity * (1 + 1e-9):
        return (
            f"{flow} is outside what {built} were built for (velocity scale "
            f"{scene.scales.velocity:.3g} m/s): build the scene at this Re{other}"
        )
    if fl.c0 is not None:
        try:
            free = scene.replace(
                fluid=dataclasses.replace(fl, c0=None),
                numerics=dataclasses.replace(num, force=True),
            )
            needed = free.c0
        except SceneError:
            needed = 0.0
        if fl.c0 < needed * (1 - 1e-9):
            return (
                f"{flow} needs c0 >= {needed:.3g} m/s to keep its density within "
                f"{100 * fl.delta:g} % (Fluid.delta), above the scene's Fluid.c0 = {fl.c0:.3g} "
                f"m/s: raise Fluid.c0 or leave it unset (and dt with it){other}"
            )
    return (
        f"{built} were built for {flow}, so this is the run going unstable at that dt: "
        f"reduce dt (to {scene.dt / 2:.2g} s, say: the acoustic limit 0.25 h / c0 does not "
        f"hold every flow){other}"
    )


def _developed(scene: Scene, lay: Layout, x, moving, u_mean):
    """(v, p) of the developed flow of mean ``u_mean`` through the lumen: the plane
    Poiseuille profile across each section's width h(x) at the flux u_mean W, the pressure
    falling to 0 at the outlet (``lumen.pressure_drop``; exact where the lumen is straight)."""
    fl = scene.fluid
    if lay.lumen.straight:
        profile = inflow.profile("poiseuille", lay.y_lo, lay.y_hi)
        vx = jnp.where(moving, profile(x[:, 1], u_mean), 0.0)
        grad_p = 12.0 * fl.rho0 * fl.nu * u_mean / (lay.y_hi - lay.y_lo) ** 2
        p = jnp.where(moving, grad_p * jnp.maximum(lay.x_out - x[:, 0], 0.0), 0.0)
        return jnp.stack([vx, jnp.zeros_like(vx)], -1), p
    lo, hi, _, _ = lay.lumen.walls(x[:, 0])
    s = (x[:, 1] - lo) / (hi - lo)
    flux = u_mean * (lay.y_hi - lay.y_lo)
    vx = jnp.where(moving, 6.0 * flux / (hi - lo) * s * (1.0 - s), 0.0)
    drop = lumen.pressure_drop(lay.lumen, fl.nu, 1.0, lay.x[:, 0], lay.x_out)
    p = jnp.where(moving, fl.rho0 * flux * jnp.asarray(drop, x.dtype), 0.0)
    return jnp.stack([vx, jnp.zeros_like(vx)], -1), p


def initial_state(scene: Scene, lay: Layout, params: Params, dtype) -> State:
    """Particles at rest, or in the scene's initial flow (Taylor-Green, Poiseuille); the
    inlet's mean velocity is U g(0) (``drive.pulse``)."""
    x = jnp.asarray(lay.x, dtype)
    n = len(lay.x)
    kind = jnp.asarray(lay.kind)
    fl = scene.fluid
    eos = fluid.equation_of_state(fl.rho0, scene.c0, fl.gamma)
    v = jnp.zeros((n, 2), dtype)
    p = jnp.zeros(n, dtype)
    moving = (kind == FLUID) | (kind == OUTLET)
    u_mean = jnp.asarray(params.inlet_velocity, dtype) * drive.pulse(params, 0.0).astype(dtype)
    if scene.initial == "taylor_green":
        u0, side = scene.scales.velocity, scene.geometry.length
        k = 2 * math.pi / side
        vx = -u0 * jnp.cos(k * x[:, 0]) * jnp.sin(k * x[:, 1])
        vy = u0 * jnp.sin(k * x[:, 0]) * jnp.cos(k * x[:, 1])
        v = jnp.stack([vx, vy], -1)
        p = 0.25 * fl.rho0 * u0**2 * (jnp.cos(2 * k * x[:, 0]) + jnp.cos(2 * k * x[:, 1]))
    elif scene.initial == "poiseuille":
        v, p = _developed(scene, lay, x, moving, u_mean)
    if scene.geometry.inflow:
        speed = inflow.profile(scene.geometry.inlet_profile, lay.y_lo, lay.y_hi)
        u_in = speed(x[:, 1], u_mean)
        v = jnp.where((kind == INLET)[:, None], jnp.stack([u_in, 0.0 * u_in], -1), v)
    rho = eos.density(p).astype(dtype)
    zeros = jnp.zeros(n, dtype)
    return State(
        x=x,
        v=v.astype(dtype),
        rho=rho,
        acc=jnp.zeros((n, 2), dtype),
        drho=zeros,
        bsum=jnp.zeros((n, 6), dtype),
        moment=jnp.zeros((n, 3), dtype),
        grad_rho=jnp.zeros((n, 2), dtype),
        kind=kind,
        activation=zeros,
        hops=jnp.full(n, LINK_CAP, jnp.int32),
        linked_since=jnp.full(n, jnp.inf, dtype),
        contact=jnp.full(n, jnp.inf, dtype),
        t=jnp.asarray(0.0, dtype),
        step=jnp.asarray(0, jnp.int32),
        seed=jnp.asarray(0 if scene.platelets is None else scene.platelets.seed, jnp.uint32),
        **placed_fields(Placed(lay.platelet, lay.body, lay.offset), dtype),
        **_agonist_fields(scene, n, dtype),
    )


def _agonist_fields(scene: Scene, n: int, dtype) -> dict:
    """The agonist's State fields at t = 0 (none carried: None; ``agonist``)."""
    if scene.platelets is None or not scene.platelets.agonist:
        return {}
    zeros = jnp.zeros(n, dtype)
    return {"agonist": zeros, "budget": jnp.zeros(3, dtype), "dosed": zeros}


def placed_fields(placed: Placed, dtype) -> dict:
    """The State fields of a platelet placement (``lattice.placement``)."""
    return {
        "platelet": jnp.asarray(placed.platelet),
        "body": None if placed.body is None else jnp.asarray(placed.body, jnp.int32),
        "offset": None if placed.offset is None else jnp.asarray(placed.offset, dtype),
    }


def build(scene: Scene) -> Simulation:
    """The simulation of a scene: layout, step and runner.

    A scene is frozen and hashable, so the last few builds are kept: running the same
    scene again (a restart, a sweep over params) reuses its compiled step. A scene holding
    unhashable values (arrays in its Params) is built afresh.
    """
    try:
        hash(scene)
    except TypeError:
        return _build(scene)
    return _build_cached(scene)


def _build(scene: Scene) -> Simulation:
    lay = layout(scene)
    return Simulation(scene, lay, make_step(scene, lay))


_build_cached = functools.lru_cache(maxsize=8)(_build)
