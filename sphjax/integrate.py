"""The time step, assembled from only the terms a scene needs.

Two integrators, each with one pair pass per step:

- ``euler``, the paper's explicit scheme (Eqs. 3-5):
      v^{n+1} = v^n + a^n dt,  x^{n+1} = x^n + v^{n+1} dt,  rho^{n+1} = rho^n + (D rho/Dt)^n dt
  (the paper writes div v^{n+1} in Eq. 5; evaluating it would need a second pass over all
  pairs, and the difference is O(dt^2));
- ``kdk``, kick-drift-kick leapfrog (velocity Verlet), second order:
      v^{1/2} = v^n + a^n dt/2,  x^{n+1} = x^n + v^{1/2} dt,  rho^{1/2} = rho^n + rho'^n dt/2,
      a^{n+1}, rho'^{n+1} from (x^{n+1}, v^{1/2}, rho^{1/2}),
      v^{n+1} = v^{1/2} + a^{n+1} dt/2,  rho^{n+1} = rho^{1/2} + rho'^{n+1} dt/2.

Only fluid particles are integrated; walls, buffers and parked particles follow their
prescribed motion (``walls``, ``inflow``). The drive (body force, inlet velocity) acts with
its waveform g (``drive.pulse``) at the time of the positions it acts on: g(t^n) in the
Euler step, g(t^{n+1}) for a^{n+1} and the inflow after the drift in kick-drift-kick.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sphjax import draws, drive, events, fluid, inflow, kernels, native, neighbors, platelets, walls
from sphjax.lattice import Layout
from sphjax.scene import Scene, SceneError
from sphjax.state import FLUID, INLET, OUTLET, RESERVE, WALL, Params, State

Array = jnp.ndarray


class Carry(NamedTuple):
    """What the scan carries: the state, its pair lists and sticky error flags."""

    state: State
    pairs: neighbors.Pairs
    platelet_pairs: platelets.PlateletPairs | None
    starved: Array  # () bool: the inflow park ran dry
    events: events.Events | None = None  # the thrombus's event log (None: not recorded)


class Parts(NamedTuple):
    """The assembled pieces of a scene's step, for the runner, the tests and the benchmarks."""

    step: Callable[[Carry, Params], Carry]
    prime: Callable[[State, neighbors.Pairs, neighbors.Pairs | None, Params], State]
    pair_fns: neighbors.PairListFns
    platelet_fns: platelets.PlateletFns | None
    fluid_pass: Callable[[State, neighbors.Pairs, Params], State]  # the pair pass alone
    roles: Callable[[State], Array | None]  # the roles the fluid list is split by, or None


def compiled(scene: Scene) -> bool:
    """Whether the pair pass, the springs and the pair lists run in the compiled kernels
    (``sphjax.native``): float64 in 2D on a CPU, where they compile; ``pair_backend =
    "native"`` insists, ``"xla"`` declines."""
    num = scene.numerics
    if num.pair_backend == "xla":
        return False
    fits = num.dtype == "float64" and scene.dim == 2
    if num.pair_backend == "native" and not (fits and native.available()):
        raise SceneError(
            "pair_backend='native' needs float64 in 2D on a CPU with a C++ compiler "
            "(see the warning above, if any); use pair_backend='auto' or 'xla'"
        )
    return fits and native.available()


def make_step(scene: Scene, lay: Layout, pair_update: Callable | None = None) -> Parts:
    """Build the pure ``step(carry, params) -> carry`` for a scene and its layout.

    ``pair_update(fns, x, pairs, *role) -> pairs`` replaces each pair list's own ``fns.update``
    (rebuild when a particle moved half a skin); a batched step passes one that takes the
    rebuild decision once for the whole batch (``sphjax.sweep``).
    """
    num, g, fl = scene.numerics, scene.geometry, scene.fluid
    dt, h, dx = scene.dt, num.h, num.dx
    dtype = jnp.dtype(num.dtype)
    kern = kernels.get(num.kernel, scene.dim)
    eos = fluid.equation_of_state(fl.rho0, scene.c0, fl.gamma)
    periodic = g.periodic
    extent = jnp.asarray(lay.extent, dtype)
    has_walls = g.wall_layers > 0
    boundaries = has_walls or g.inflow
    m0 = scene.particle_mass
    wall_side = jnp.asarray(lay.wall_side)
    is_wall = jnp.asarray(lay.kind == WALL)
    on_native = compiled(scene)  # the pass, the springs and the lists in sphjax.native
    pair_fns = neighbors.pair_list(
        lay.extent,
        periodic,
        scene.cutoff,
        num.skin * dx,
        exclude=lay.kind == WALL,
        pair_slack=1.05,
        compiled=on_native,
    )
    rates = fluid.pair_pass(
        kern,
        h,
        fl.nu,
        extent,
        periodic,
        boundaries=boundaries,
        corrected_continuity=num.corrected_continuity,
        block=num.pair_block,
        diffusion=num.density_diffusion * h * scene.c0,
        compiled=on_native,
    )
    pl = scene.platelets
    platelet_fns = platelets.platelet_fns(scene, lay, on_native) if pl is not None else None
    open_supply = pl is not None and pl.supply == "open"
    index = jnp.arange(len(lay.x), dtype=jnp.uint32)
    inlet_speed = inflow.profile(g.inlet_profile, lay.y_lo, lay.y_hi)

    def inlet_mean(params: Params, wave: Array) -> Array:
        """The inlet's mean velocity U g at the waveform's value g = ``wave``."""
        return jnp.asarray(params.inlet_velocity, dtype) * wave

    def prescribed(state: State, kind, params: Params, bsum: Array, wave: Array) -> Array:
        """Velocity of the particles that are not integrated (waveform value ``wave``)."""
        v = state.v
        if has_walls:
            v = jnp.where(is_wall[:, None], walls.wall_velocity(wall_side, params.wall_velocity), v)
        if g.inflow:
            u_in = inlet_speed(state.x[:, 1], inlet_mean(params, wave))
            v = jnp.where((kind == INLET)[:, None], jnp.stack([u_in, 0.0 * u_in], -1), v)
            # outlet: own streamwise velocity, transverse velocity of the fluid around (inflow)
            v_out = v.at[:, 1].set(walls.mean_velocity(bsum, state.v)[:, 1])
            v = jnp.where((kind == OUTLET)[:, None], v_out, v)
            v = jnp.where((kind == RESERVE)[:, None], 0.0, v)
        return v

    def pass_input(state: State, params: Params, force: Array) -> fluid.PassInput:
        kind = state.kind
        is_fluid = kind == FLUID
        m = jnp.where(kind == RESERVE, 0.0, m0).astype(dtype)
        p = eos.pressure(state.rho)
        source = is_fluid | (kind == OUTLET)
        wall_dist = wall = None
        if boundaries:
            p_wall = walls.extrapolate(state.bsum, force)
            p = jnp.where(is_fluid, p, jnp.where(kind == OUTLET, 0.0, p_wall))
        if has_walls:
            with jax.named_scope("walls"):
                y = state.x[:, 1]
                height = jnp.minimum(y - lay.y_lo, lay.y_hi - y)
                # no closer than the first lattice row, so that beta (fluid.pair_pass) stays
                # within its lattice values: a particle pressed against the surface would
                # otherwise couple to the wall up to beta_max = 8 times over, and the
                # explicit viscous term goes unstable (Mach > 1 within a step at dt = 8e-7 s)
                wall_dist = jnp.maximum(jnp.abs(height), 0.5 * dx)
                wall = is_wall.astype(dtype)
        rho = jnp.where(is_fluid, state.rho, eos.density(p))
        corr = fluid.correction(state.moment, is_fluid) if num.correction else None
        grad_rho = state.grad_rho  # delta-SPH: renormalised with the same lagged L
        if num.density_diffusion and corr is not None:
            grad_rho = jnp.einsum("nij,nj->ni", corr.L, grad_rho)
        return fluid.PassInput(
            state.x,
            state.v,
            rho,
            p,
            m,
            source.astype(dtype),
            corr,
            wall_dist,
            wall,
            is_fluid.astype(dtype),
            grad_rho,
        )

    def evaluate(state: State, pairs, platelet_pairs, params: Params, t=None) -> State:
        """One pass: rates at the current state; boundary particles take their values.
        The drive acts at time ``t`` (default the state's)."""
        if platelet_fns is None:
            return fluid_pass(state, pairs, params, t=t)
        with jax.named_scope("platelet_pass"):
            a_pl, triggered = platelet_fns.forces(state, platelet_pairs, params)
            activation, contact = platelets.delay(state, triggered, params)
        return fluid_pass(state, pairs, params, a_pl, activation, t)._replace(contact=contact)

    def fluid_pass(state: State, pairs, params: Params, extra_acc=None, activation=None, t=None):
        """The pair pass and the boundary values; ``extra_acc`` (platelet springs) is added.
        The body force and the inflow act with the waveform at ``t`` (default the state's)."""
        wave = waveform(params, state.t if t is None else t)
        force = jnp.asarray(params.body_force, dtype) * wave
        inp = pass_input(state, params, force)
        r = rates(inp, pairs.i, pairs.j, pairs.i_in, pairs.j_in)
        is_fluid = state.kind == FLUID
        acc = r.acc + force
        if has_walls:  # the surface's own pressure on a particle closer than dx / 2 (walls)
            push = walls.repulsion(state.x[:, 1], lay.y_lo, lay.y_hi, dx, scene.c0)
            acc = acc.at[:, 1].add(push)
        if extra_acc is not None:
            acc = acc + extra_acc
        activation = state.activation if activation is None else activation
        acc = jnp.where(is_fluid[:, None], acc, 0.0)
        drho = jnp.where(is_fluid, r.drho, 0.0)
        rho = jnp.where(is_fluid, state.rho, inp.rho)
        v = prescribed(state, state.kind, params, r.bsum, wave)
        v = jnp.where(is_fluid[:, None], state.v, v)
        return state._replace(
            v=v,
            rho=rho,
            acc=acc,
            drho=drho,
            bsum=r.bsum,
            moment=r.moment,
            grad_rho=r.grad_rho,
            activation=activation,
        )

    # x - L floor(x / L) along the periodic axes (cheaper than a remainder), x along the others
    period = jnp.where(jnp.asarray(periodic), extent, 0.0)
    inv_period = jnp.where(jnp.asarray(periodic), 1.0 / extent, 0.0)

    def drift(x, v, is_fluid):
        """x + dt v, wrapped into periodic boxes and kept out of the walls."""
        x = x + dt * v
        x = x - period * jnp.floor(x * inv_period)
        if has_walls:
            x, v = walls.reflect(x, v, is_fluid, lay.y_lo, lay.y_hi)
        return x, v

    def waveform(params: Params, t) -> Array:
        """The drive's waveform g(t) (``drive.pulse``) in the scene's dtype."""
        return drive.pulse(params, t).astype(dtype)

    def transitions(state: State, params: Params, starved, t):
        """The inflow's kind transitions after a drift to time ``t``."""
        if not g.inflow:
            return state, starved
        with jax.named_scope("inflow"):
            rc = inflow.recycle(
                state.x,
                state.v,
                state.rho,
                state.kind,
                state.activation,
                state.platelet,
                lay.x_in,
                lay.x_out,
                g.buffer_layers * dx,
                inlet_speed(state.x[:, 1], inlet_mean(params, waveform(params, t))),
                fl.rho0,
                supply(state),
            )
        contact = jnp.where(rc.kind != state.kind, jnp.inf, state.contact)  # left: reset
        state = state._replace(
            x=rc.x,
            v=rc.v,
            rho=rc.rho,
            kind=rc.kind,
            activation=rc.activation,
            platelet=rc.platelet,
            contact=contact,
        )
        return state, starved | rc.starved

    def supply(state: State) -> Array | None:
        """Which particles would enter as platelets if refilled now (open supply)."""
        if not open_supply:
            return None
        return draws.uniform(state.seed, index, state.step) < pl.fraction(dx)

    def roles(state: State) -> Array | None:
        """Each particle's role in the fluid list (``neighbors``): pairs of two fluid
        particles need no wall or boundary terms, and parked particles act on nothing."""
        if not boundaries:
            return None
        kind = state.kind
        return jnp.where(
            kind == FLUID,
            neighbors.INNER,
            jnp.where(kind == RESERVE, neighbors.SKIP, neighbors.OUTER),
        ).astype(jnp.int32)

    def own_update(fns, x, pairs, *role):
        return fns.update(x, pairs, *role)

    update = own_update if pair_update is None else pair_update

    def update_pairs(state, pairs, platelet_pairs):
        pairs = update(pair_fns, state.x, pairs, roles(state))
        if platelet_fns is not None:
            with jax.named_scope("platelet_pairs"):
                platelet_pairs = update(platelet_fns, state.x, platelet_pairs, state.platelet)
        return pairs, platelet_pairs

    def finish(carry: Carry, s: State, pairs, platelet_pairs, starved, params: Params) -> Carry:
        """The links of the new state and the step's events."""
        log = carry.events
        if platelet_fns is not None:
            s = platelet_fns.link(s, platelet_pairs, params)
            if log is not None:
                log = events.record(log, carry.state, s, pl.persist)
        return Carry(s, pairs, platelet_pairs, starved, log)

    def step_kdk(carry: Carry, params: Params) -> Carry:
        s = carry.state
        t = s.t + dt
        is_fluid = s.kind == FLUID
        v_half = jnp.where(is_fluid[:, None], s.v + 0.5 * dt * s.acc, s.v)
        x, v_half = drift(s.x, v_half, is_fluid)
        rho = s.rho + 0.5 * dt * s.drho
        s = s._replace(x=x, v=v_half, rho=rho)
        s, starved = transitions(s, params, carry.starved, t)
        pairs, platelet_pairs = update_pairs(s, carry.pairs, carry.platelet_pairs)
        s = evaluate(s, pairs, platelet_pairs, params, t)
        s = s._replace(
            v=s.v + 0.5 * dt * s.acc,
            rho=s.rho + 0.5 * dt * s.drho,
            t=t,
            step=s.step + 1,
        )
        return finish(carry, s, pairs, platelet_pairs, starved, params)

    def step_euler(carry: Carry, params: Params) -> Carry:
        s = carry.state
        pairs, platelet_pairs = update_pairs(s, carry.pairs, carry.platelet_pairs)
        s = evaluate(s, pairs, platelet_pairs, params)
        v = s.v + dt * s.acc
        x, v = drift(s.x, v, s.kind == FLUID)
        s = s._replace(x=x, v=v, rho=s.rho + dt * s.drho, t=s.t + dt, step=s.step + 1)
        s, starved = transitions(s, params, carry.starved, s.t)
        return finish(carry, s, pairs, platelet_pairs, starved, params)

    def prime(state: State, pairs, platelet_pairs, params: Params) -> State:
        """Fill the lagged sums and the first rates (two passes at t = 0)."""
        return evaluate(
            evaluate(state, pairs, platelet_pairs, params), pairs, platelet_pairs, params
        )

    step = step_kdk if num.integrator == "kdk" else step_euler
    return Parts(step, prime, pair_fns, platelet_fns, fluid_pass, roles)
