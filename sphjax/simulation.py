"""``build(scene)``: the initial state, the jitted step and a chunked runner.

The runner advances with a jitted ``lax.fori_loop`` over a chunk of steps. Between chunks
it checks the state and the sticky flags: a state that became non-finite or faster than
sound stops the run with an error naming the first bad step, particle and quantity; a
neighbour list that overflowed invalidates the chunk, which is re-run from its start with a
larger list (never a silently dropped pair); a park that ran dry stops the run with advice.
Pair lists are rebuilt at every output, so a run restarted from a snapshot repeats the
uninterrupted trajectory bit for bit.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from sphjax import events, fluid, inflow
from sphjax.integrate import Carry, Parts, make_step
from sphjax.lattice import Layout, layout, placement
from sphjax.platelets import LINK_CAP
from sphjax.scene import Scene, SceneError
from sphjax.state import FLUID, INLET, KIND_NAMES, OUTLET, Params, State


class NonFiniteError(FloatingPointError):
    """The state became NaN or Inf, or faster than sound; names step, time, particle, quantity.

    A weakly compressible scheme is meant for Mach numbers well below 1 (0.1 at the Morris
    sound speed): a particle faster than c0 means the run has blown up even while every
    value is still finite (particles flung out of each other's support stay finite for
    ever). ``last_state`` is the last sound state, one step earlier, when it was found.
    """

    last_state: State | None = None

    def __init__(
        self, step: int, t: float, particle: int, kind: str, quantity: str, problem: str = ""
    ):
        self.step, self.t, self.particle, self.kind = step, t, particle, kind
        self.quantity = quantity
        problem = problem or f"non-finite {quantity}"
        super().__init__(
            f"{problem} at step {step} (t = {t:.6g} s), particle {particle} ({kind}): the run "
            f"is unstable; reduce dt (see sphjax.scene.limits) or check the parameters. "
            f"Output written before this point is intact."
        )


class StarvedError(RuntimeError):
    pass


@dataclass(frozen=True)
class Simulation:
    """A built scene: the layout, the step and its runner."""

    scene: Scene
    layout: Layout
    parts: Parts
    _jit: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def dtype(self):
        return jnp.float64 if self.scene.numerics.dtype == "float64" else jnp.float32

    @property
    def n_particles(self) -> int:
        return len(self.layout.x)

    def params(self, **changes) -> Params:
        """The scene's parameters as arrays, with optional changes."""
        return self.scene.params._replace(**changes).asarrays(self.dtype)

    def initial_state(self, params: Params | None = None, seed: int | None = None) -> State:
        """The state at t = 0 before the first pass (rates and lagged sums are zero);
        ``seed`` (default the scene's) keys the platelet placement and the inflow's draws."""
        params = self.params() if params is None else params
        state = initial_state(self.scene, self.layout, params, self.dtype)
        if seed is None or self.scene.platelets is None:
            return state
        lay = self.layout
        plate = placement(self.scene, lay.x, lay.kind, lay.injury, lay.y_lo, seed)
        return state._replace(platelet=jnp.asarray(plate), seed=jnp.asarray(seed, jnp.uint32))

    def allocate(self, state: State, extra: int = 0, platelet_extra: int | None = None):
        """Both pair lists, ``extra`` more slots per particle (the platelet list
        ``platelet_extra``, if given)."""
        pairs = self.parts.pair_fns.allocate(state.x, extra, self.parts.roles(state))
        pp = None
        if self.parts.platelet_fns is not None:
            more = extra if platelet_extra is None else platelet_extra
            pp = self.parts.platelet_fns.allocate(state.x, more, state.platelet)
        return pairs, pp

    def init(self, params: Params | None = None, state: State | None = None) -> Carry:
        """A carry ready to step: pair lists allocated and the first pass taken."""
        params = self.params() if params is None else params
        state = self.initial_state(params) if state is None else state
        if state.x.shape[0] != self.n_particles:
            raise SceneError(
                f"the state holds {state.x.shape[0]} particles and this scene "
                f"{self.n_particles}: restart from a state of the same scene (geometry, dx, "
                f"reserve columns)"
            )
        pairs, pp = self.allocate(state)
        if state.step == 0 and not np.any(np.asarray(state.bsum)):
            state = jax.jit(self.parts.prime)(state, pairs, pp, params)
        log = None if pp is None else events.empty(dtype=self.dtype)
        return Carry(state, pairs, pp, jnp.asarray(False), log)

    def drain(self, carry: Carry) -> tuple[Carry, list[dict]]:
        """The carry with its event buffer emptied, and the rows it held (``events``)."""
        if carry.events is None:
            return carry, []
        rows = events.rows(carry.events)
        return carry._replace(events=carry.events._replace(n=jnp.zeros((), jnp.int32))), rows

    def _advance(self):
        if "advance" not in self._jit:
            step, c0 = self.parts.step, self.scene.c0

            def advance(carry, params, n):
                def body(_, c):  # an unsound state is not stepped further
                    return jax.lax.cond(sound_flag(c.state, c0), step, lambda c, _: c, c, params)

                return jax.lax.fori_loop(0, n, body, carry)

            self._jit["advance"] = jax.jit(advance)
        return self._jit["advance"]

    def refresh(self, carry: Carry) -> Carry:
        """Rebuild the pair lists at the current positions (done at every output)."""
        parts, s = self.parts, carry.state
        pairs = jax.jit(parts.pair_fns.rebuild)(s.x, carry.pairs, parts.roles(s))
        pp = carry.platelet_pairs
        if parts.platelet_fns is not None:
            pp = jax.jit(parts.platelet_fns.rebuild)(s.x, pp, s.platelet)
        return carry._replace(pairs=pairs, platelet_pairs=pp)

    def advance(self, carry: Carry, params: Params, n: int) -> Carry:
        """n steps, re-run with larger lists on overflow, guarded against an unsound state.

        The loop stops stepping at the first unsound state (non-finite, or a speed above
        c0: ``sound_flag``), so a chunk that ends unsound ends at its first unsound step, which
        raises ``NonFiniteError``, with the state one step before it re-run from the chunk's
        start (the same compiled loop, so the same arithmetic). The state is checked before
        the overflow flags because an exploding state can overflow any list.
        """
        new, ok, starved = self._chunk(carry, params, n)
        if not ok:
            err = unsound_error(new.state, self.scene.c0)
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
        """n steps with lists large enough, whether the result is sound and whether the park
        ran dry; an unsound result is returned as it is. A list that overflowed is grown
        alone, so that a growing thrombus does not widen the fluid list; an event buffer
        that overflowed is doubled."""
        run, extra = self._advance(), [0, 0]  # fluid, platelet
        while True:
            new = run(carry, params, n)
            ok, *over, starved = health(new, self.scene.c0)
            if ok and new.events is not None and events.overflowed(new.events):
                carry = carry._replace(events=events.grown(carry.events))
                continue
            if not ok or not any(over):
                return new, ok, starved
            extra = [self._grow(e) if o else e for e, o in zip(extra, over, strict=True)]
            pairs, pp = self.allocate(carry.state, *extra)
            carry = carry._replace(
                pairs=pairs if over[0] else carry.pairs,
                platelet_pairs=pp if over[1] else carry.platelet_pairs,
            )

    def _grow(self, extra: int) -> int:
        """The next extra pair capacity per particle; refuse to grow past every particle."""
        extra = max(4, 2 * extra)
        if extra > self.n_particles:
            raise RuntimeError(
                f"pair lists keep overflowing (extra capacity {extra} per particle > "
                f"{self.n_particles} particles): particles are piling up; reduce dt"
            )
        return extra


@functools.partial(jax.jit, static_argnums=5)
def _health(x, v, rho, over, over_platelets, c_max, starved):
    return jnp.stack([_sound(x, v, rho, c_max), over, over_platelets, starved])


def health(carry: Carry, c_max: float) -> tuple[bool, bool, bool, bool]:
    """(sound, fluid list overflowed, platelet list overflowed, park ran dry) of a chunk's
    result, in one call and one transfer (a run's check between chunks)."""
    s, pp = carry.state, carry.platelet_pairs
    over_pl = jnp.asarray(False) if pp is None else pp.overflow
    flags = _health(s.x, s.v, s.rho, carry.pairs.overflow, over_pl, c_max, carry.starved)
    return tuple(bool(f) for f in np.asarray(flags))


def sound_flag(state: State, c_max: float) -> jax.Array:
    """Every position, velocity and density finite, and every speed below ``c_max``."""
    return _sound(state.x, state.v, state.rho, c_max)


def _sound(x, v, rho, c_max):
    # one reduction over the particles: it runs at every step, so it should cost one kernel
    ok = (
        jnp.all(jnp.isfinite(x), axis=-1)
        & jnp.isfinite(rho)
        & (jnp.sum(v**2, axis=-1) < c_max**2)  # false for NaN and Inf too
    )
    return jnp.all(ok)


def unsound_error(state: State, c_max: float) -> NonFiniteError:
    """The error naming the first particle that fails ``sound_flag`` (non-finite values first)."""
    where = (int(state.step), float(state.t))
    for name, quantity in (("x", "position"), ("v", "velocity"), ("rho", "density")):
        a = np.asarray(getattr(state, name)).reshape(len(state.kind), -1)
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        if len(bad):
            k = int(bad[0])
            return NonFiniteError(*where, k, KIND_NAMES[int(state.kind[k])], quantity)
    speed = np.sqrt(np.sum(np.asarray(state.v, float) ** 2, axis=-1))
    k = int(np.argmax(speed))
    problem = f"speed {speed[k]:.3g} m/s above the sound speed {c_max:.3g} m/s (Mach > 1)"
    return NonFiniteError(*where, k, KIND_NAMES[int(state.kind[k])], "velocity", problem)


def initial_state(scene: Scene, lay: Layout, params: Params, dtype) -> State:
    """Particles at rest, or in the scene's initial flow (Taylor-Green, Poiseuille)."""
    x = jnp.asarray(lay.x, dtype)
    n = len(lay.x)
    kind = jnp.asarray(lay.kind)
    fl = scene.fluid
    eos = fluid.equation_of_state(fl.rho0, scene.c0, fl.gamma)
    v = jnp.zeros((n, 2), dtype)
    p = jnp.zeros(n, dtype)
    moving = (kind == FLUID) | (kind == OUTLET)
    if scene.initial == "taylor_green":
        u0, side = scene.scales.velocity, scene.geometry.length
        k = 2 * math.pi / side
        vx = -u0 * jnp.cos(k * x[:, 0]) * jnp.sin(k * x[:, 1])
        vy = u0 * jnp.sin(k * x[:, 0]) * jnp.cos(k * x[:, 1])
        v = jnp.stack([vx, vy], -1)
        p = 0.25 * fl.rho0 * u0**2 * (jnp.cos(2 * k * x[:, 0]) + jnp.cos(2 * k * x[:, 1]))
    elif scene.initial == "poiseuille":
        u = jnp.asarray(params.inlet_velocity, dtype)
        vx = jnp.where(moving, inflow.profile("poiseuille", lay.y_lo, lay.y_hi)(x[:, 1], u), 0.0)
        v = jnp.stack([vx, jnp.zeros_like(vx)], -1)
        grad_p = 12.0 * fl.rho0 * fl.nu * u / (lay.y_hi - lay.y_lo) ** 2
        p = jnp.where(moving, grad_p * jnp.maximum(lay.x_out - x[:, 0], 0.0), 0.0)
    if scene.geometry.inflow:
        speed = inflow.profile(scene.geometry.inlet_profile, lay.y_lo, lay.y_hi)
        u_in = speed(x[:, 1], jnp.asarray(params.inlet_velocity, dtype))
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
        platelet=jnp.asarray(lay.platelet),
        activation=zeros,
        hops=jnp.full(n, LINK_CAP, jnp.int32),
        linked_since=jnp.full(n, jnp.inf, dtype),
        t=jnp.asarray(0.0, dtype),
        step=jnp.asarray(0, jnp.int32),
        seed=jnp.asarray(0 if scene.platelets is None else scene.platelets.seed, jnp.uint32),
    )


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
