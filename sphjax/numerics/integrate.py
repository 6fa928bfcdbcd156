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

A scaled inertia s (``Numerics.inertia``, mass scaling) kicks with a^n dt / s in place of
a^n dt; the forces and the rates of density are those of the physical fluid.

Only fluid particles are integrated; walls, buffers and parked particles follow their
prescribed motion (``walls``, ``inflow``). The drive (body force, inlet velocity) acts with
its waveform g (``drive.pulse``) at the time of the positions it acts on: g(t^n) in the
Euler step, g(t^{n+1}) for a^{n+1} and the inflow after the drift in kick-drift-kick.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sphjax.analysis import events
from sphjax.numerics import backend, draws, neighbors
from sphjax.numerics.lattice import Layout
from sphjax.physics import agonist, bodies, drive, fluid, inflow, kernels, platelets, walls
from sphjax.scene import Scene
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
    points: Callable[[State], Array]  # where the platelet code sees each particle (``points``)


class Context(NamedTuple):
    """What a scene's step reads that stays the same over a run: its constants, its layout's
    arrays, its switches and its pair functions (``context``; the first argument of the
    step's functions below)."""

    dt: float
    kick: float  # dt / s: the velocity step per unit acceleration (``Numerics.inertia`` s)
    dx: float
    c0: float
    rho0: float
    m0: float  # particle mass
    dtype: jnp.dtype
    eos: fluid.EOS
    rates: Callable  # the pair pass (``fluid.pair_pass``)
    pair_fns: neighbors.PairListFns
    platelet_fns: platelets.PlateletFns | None
    update: Callable  # ``update(fns, x, pairs, *role) -> pairs``, a pair list's rebuild rule
    has_walls: bool
    inflow: bool
    boundaries: bool  # walls or inflow: boundary particles take extrapolated values
    correction: bool  # Bonet-Kulasegaram correction (``fluid.correction``)
    diffusion: bool  # delta-SPH density diffusion
    lay: Layout
    buffer: float  # depth of the inflow buffers (m)
    wall_side: Array  # (N,) int8 (``Layout``)
    is_wall: Array  # (N,) bool
    index: Array  # (N,) uint32 particle numbers, keying the inflow's draws
    period: Array  # (2,) the period along the periodic axes, 0 along the others
    inv_period: Array  # (2,) its inverse, 0 along the others
    inlet_speed: Callable[[Array, Array], Array]  # ``inflow.profile``
    share: float | None  # platelet share of the particles entering (open supply), or None
    persist: float  # s, a thrombus link's persistence (``events``)
    bodies: bodies.BodyFns | None  # platelet bodies of several particles, or None
    agonist: agonist.AgonistFns | None  # the agonist the plasma carries, or None


def _own_update(fns, x, pairs, *role):
    """Each list's own rebuild rule (``fns.update``)."""
    return fns.update(x, pairs, *role)


def context(scene: Scene, lay: Layout, pair_update: Callable | None = None) -> Context:
    """The step's ``Context`` for a scene and its layout (``make_step``)."""
    num, g, fl = scene.numerics, scene.geometry, scene.fluid
    h, dx = num.h, num.dx
    dtype = jnp.dtype(num.dtype)
    extent = jnp.asarray(lay.extent, dtype)
    boundaries = g.wall_layers > 0 or g.inflow
    pair_backend = backend.choose(scene)  # where the lists, the pass and the springs run
    pair_fns = neighbors.pair_list(
        lay.extent,
        g.periodic,
        scene.cutoff,
        num.skin * dx,
        exclude=lay.kind == WALL,
        pair_slack=1.05,
        backend=pair_backend,
    )
    rates = fluid.pair_pass(
        kernels.get(num.kernel, scene.dim),
        h,
        fl.nu,
        extent,
        g.periodic,
        boundaries=boundaries,
        corrected_continuity=num.corrected_continuity,
        block=num.pair_block,
        diffusion=num.density_diffusion * h * scene.c0,
        backend=pair_backend,
    )
    pl = scene.platelets
    platelet_fns = platelets.platelet_fns(scene, lay, pair_backend) if pl is not None else None
    open_supply = pl is not None and pl.supply == "open"
    periodic = jnp.asarray(g.periodic)
    return Context(
        dt=scene.dt,
        kick=scene.dt / num.inertia,
        dx=dx,
        c0=scene.c0,
        rho0=fl.rho0,
        m0=scene.particle_mass,
        dtype=dtype,
        eos=fluid.equation_of_state(fl.rho0, scene.c0, fl.gamma),
        rates=rates,
        pair_fns=pair_fns,
        platelet_fns=platelet_fns,
        update=_own_update if pair_update is None else pair_update,
        has_walls=g.wall_layers > 0,
        inflow=g.inflow,
        boundaries=boundaries,
        correction=num.correction,
        diffusion=bool(num.density_diffusion),
        lay=lay,
        buffer=g.buffer_layers * dx,
        wall_side=jnp.asarray(lay.wall_side),
        is_wall=jnp.asarray(lay.kind == WALL),
        index=jnp.arange(len(lay.x), dtype=jnp.uint32),
        # x - L floor(x / L) along the periodic axes (cheaper than a remainder), x elsewhere
        period=jnp.where(periodic, extent, 0.0),
        inv_period=jnp.where(periodic, 1.0 / extent, 0.0),
        inlet_speed=inflow.profile(g.inlet_profile, lay.y_lo, lay.y_hi),
        share=pl.fraction(dx) if open_supply else None,
        persist=pl.persist if pl is not None else 0.0,
        bodies=None
        if pl is None
        else bodies.body_fns(pl.side(dx), dx, jnp.where(periodic, extent, 0.0), g.periodic),
        agonist=agonist.agonist_fns(scene, lay),
    )


def make_step(scene: Scene, lay: Layout, pair_update: Callable | None = None) -> Parts:
    """Build the pure ``step(carry, params) -> carry`` for a scene and its layout.

    ``pair_update(fns, x, pairs, *role) -> pairs`` replaces each pair list's own ``fns.update``
    (rebuild when a particle moved half a skin); a batched step passes one that takes the
    rebuild decision once for the whole batch (``sphjax.running.sweep``).
    """
    ctx = context(scene, lay, pair_update)
    step = _step_kdk if scene.numerics.integrator == "kdk" else _step_euler
    return Parts(
        functools.partial(step, ctx),
        functools.partial(_prime, ctx),
        ctx.pair_fns,
        ctx.platelet_fns,
        functools.partial(_fluid_pass, ctx),
        functools.partial(_roles, ctx),
        functools.partial(points, ctx),
    )


def _frame(ctx: Context, state: State) -> bodies.Frame | None:
    """The bodies' frame at the state's positions (``bodies.frame``), None without bodies;
    a step computes it once for each set of positions and hands it on."""
    return None if ctx.bodies is None else ctx.bodies.frame(state.x, state.body)


def points(ctx: Context, state: State, frame: bodies.Frame | None = None) -> Array:
    """(N, 2) the positions the platelet springs, lists and links see: a body's centroid
    at each of its members (``bodies``; ``frame`` that of the state, when already known),
    else the particles' own."""
    if ctx.bodies is None:
        return state.x
    return (_frame(ctx, state) if frame is None else frame).centre


def _platelet_view(ctx: Context, state: State, frame: bodies.Frame | None) -> State:
    """The state as the platelet code sees it (``points``)."""
    return state if ctx.bodies is None else state._replace(x=points(ctx, state, frame))


def _rigid(ctx: Context, state: State, frame: bodies.Frame | None, v: Array) -> Array:
    """Velocities with the bodies' members moving rigidly (``bodies.project``; ``frame``
    that of the state's positions)."""
    return v if ctx.bodies is None else ctx.bodies.project(frame, v, state.body)


def _kick(ctx: Context, state: State, v: Array) -> tuple[bodies.Frame | None, Array]:
    """(the bodies' frame of the state's positions, ``_rigid`` of ``v`` in it) from one
    sum (``bodies.kick``); (None, v) without bodies."""
    if ctx.bodies is None:
        return None, v
    return ctx.bodies.kick(state.x, v, state.body)


def _waveform(ctx: Context, params: Params, t) -> Array:
    """The drive's waveform g(t) (``drive.pulse``) in the scene's dtype."""
    return drive.pulse(params, t).astype(ctx.dtype)


def _inlet_mean(ctx: Context, params: Params, wave: Array) -> Array:
    """The inlet's mean velocity U g at the waveform's value g = ``wave``."""
    return jnp.asarray(params.inlet_velocity, ctx.dtype) * wave


def _prescribed(ctx: Context, state: State, params: Params, bsum: Array, wave: Array) -> Array:
    """Velocity of the particles that are not integrated (waveform value ``wave``)."""
    v, kind = state.v, state.kind
    if ctx.has_walls:
        v_wall = walls.wall_velocity(ctx.wall_side, params.wall_velocity)
        v = jnp.where(ctx.is_wall[:, None], v_wall, v)
    if ctx.inflow:
        u_in = ctx.inlet_speed(state.x[:, 1], _inlet_mean(ctx, params, wave))
        v = jnp.where((kind == INLET)[:, None], jnp.stack([u_in, 0.0 * u_in], -1), v)
        # outlet: own streamwise velocity, transverse velocity of the fluid around (inflow)
        v_out = v.at[:, 1].set(walls.mean_velocity(bsum, state.v)[:, 1])
        v = jnp.where((kind == OUTLET)[:, None], v_out, v)
        v = jnp.where((kind == RESERVE)[:, None], 0.0, v)
    return v


def _wall_fields(ctx: Context, state: State) -> tuple[Array, Array]:
    """Each particle's distance to the nearest wall surface, and 1 for wall particles."""
    lay = ctx.lay
    with jax.named_scope("walls"):
        height = lay.lumen.clearance(state.x)
        # no closer than the first lattice row, so that beta (fluid.pair_pass) stays
        # within its lattice values: a particle pressed against the surface would
        # otherwise couple to the wall up to beta_max = 8 times over, and the
        # explicit viscous term goes unstable (Mach > 1 within a step at dt = 8e-7 s)
        wall_dist = jnp.maximum(jnp.abs(height), 0.5 * ctx.dx)
        return wall_dist, ctx.is_wall.astype(ctx.dtype)


def _pass_input(ctx: Context, state: State, params: Params, force: Array) -> fluid.PassInput:
    """The pair pass's fields: boundary particles take the pressure extrapolated from the
    fluid around (``walls.extrapolate``) and its density, parked particles no mass."""
    kind, dtype = state.kind, ctx.dtype
    is_fluid = kind == FLUID
    m = jnp.where(kind == RESERVE, 0.0, ctx.m0).astype(dtype)
    p = ctx.eos.pressure(state.rho)
    source = is_fluid | (kind == OUTLET)
    wall_dist = wall = None
    if ctx.boundaries:
        p_wall = walls.extrapolate(state.bsum, force)
        p = jnp.where(is_fluid, p, jnp.where(kind == OUTLET, 0.0, p_wall))
    if ctx.has_walls:
        wall_dist, wall = _wall_fields(ctx, state)
    rho = jnp.where(is_fluid, state.rho, ctx.eos.density(p))
    corr = fluid.correction(state.moment, is_fluid) if ctx.correction else None
    grad_rho = state.grad_rho  # delta-SPH: renormalised with the same lagged L
    if ctx.diffusion and corr is not None:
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


def _evaluate(
    ctx: Context, state: State, pairs, platelet_pairs, params: Params, t=None, frame=None
) -> State:
    """One pass: rates at the current state; boundary particles take their values.
    The drive acts at time ``t`` (default the state's); ``frame``: the bodies' frame of the
    state, when already known."""
    fns = ctx.platelet_fns
    if fns is None:
        return _fluid_pass(ctx, state, pairs, params, t=t)
    with jax.named_scope("platelet_pass"):
        view = _platelet_view(ctx, state, frame)
        a_pl, triggered = fns.forces(view, platelet_pairs, params)
        rule = None if ctx.agonist is None else ctx.agonist.trigger
        if rule is None:
            activation, contact = platelets.delay(state, triggered, params)
        else:  # the agonist rule: the injury's contact or the agonist, held for tau_act
            triggered = jnp.maximum(triggered, rule(state, params))
            activation, contact = agonist.hold(state, triggered, params)
        if ctx.bodies is not None:
            a_pl = ctx.bodies.spread(a_pl, state.body)
    s = _fluid_pass(ctx, state, pairs, params, a_pl, activation, t)
    return s._replace(contact=contact)


def _fluid_pass(
    ctx: Context, state: State, pairs, params: Params, extra_acc=None, activation=None, t=None
) -> State:
    """The pair pass and the boundary values; ``extra_acc`` (platelet springs) is added.
    The body force and the inflow act with the waveform at ``t`` (default the state's)."""
    wave = _waveform(ctx, params, state.t if t is None else t)
    force = jnp.asarray(params.body_force, ctx.dtype) * wave
    inp = _pass_input(ctx, state, params, force)
    r = ctx.rates(inp, pairs.i, pairs.j, pairs.i_in, pairs.j_in)
    is_fluid = state.kind == FLUID
    acc = r.acc + force
    if ctx.has_walls:  # the surface's own pressure on a particle closer than dx / 2 (walls)
        acc = walls.repel(acc, state.x, ctx.lay.lumen, ctx.dx, ctx.c0)
    if extra_acc is not None:
        acc = acc + extra_acc
    activation = state.activation if activation is None else activation
    acc = jnp.where(is_fluid[:, None], acc, 0.0)
    drho = jnp.where(is_fluid, r.drho, 0.0)
    rho = jnp.where(is_fluid, state.rho, inp.rho)
    v = _prescribed(ctx, state, params, r.bsum, wave)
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


def _drift(
    ctx: Context, s: State, v: Array, is_fluid: Array, frame: bodies.Frame | None
) -> tuple[Array, Array, bodies.Frame | None]:
    """x + dt v, wrapped into periodic boxes and kept out of the walls; the bodies'
    members placed rigidly again (``bodies.rigidify``; ``frame`` that of ``s``), with the
    bodies' frame of the new positions (None without bodies)."""
    x = s.x + ctx.dt * v
    x = x - ctx.period * jnp.floor(x * ctx.inv_period)
    if ctx.has_walls:
        x, v = walls.reflect(x, v, is_fluid, ctx.lay.lumen)
    if ctx.bodies is not None:
        x, frame = ctx.bodies.rigidify(x, s.body, s.offset, frame)
    return x, v, frame


def _supply(ctx: Context, state: State) -> Array | None:
    """Which particles would enter as platelets if refilled now (open supply)."""
    if ctx.share is None:
        return None
    return draws.uniform(state.seed, ctx.index, state.step) < ctx.share


def _transitions(ctx: Context, state: State, params: Params, starved, t, frame):
    """The inflow's kind transitions after a drift to time ``t``; ``frame``, the bodies'
    frame of the state, is returned with the bodies dissolved and formed in them."""
    if not ctx.inflow:
        return state, starved, frame
    with jax.named_scope("inflow"):
        u_in = ctx.inlet_speed(state.x[:, 1], _inlet_mean(ctx, params, _waveform(ctx, params, t)))
        rc = inflow.recycle(
            state.x,
            state.v,
            state.rho,
            state.kind,
            state.activation,
            state.platelet,
            ctx.lay.x_in,
            ctx.lay.x_out,
            ctx.buffer,
            u_in,
            ctx.rho0,
            _supply(ctx, state),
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
    if ctx.bodies is not None:
        with jax.named_scope("bodies"):
            state, frame = ctx.bodies.nucleate(*ctx.bodies.dissolve(state, frame))
    return state, starved | rc.starved, frame


def _roles(ctx: Context, state: State) -> Array | None:
    """Each particle's role in the fluid list (``neighbors``): pairs of two fluid
    particles need no wall or boundary terms, and parked particles act on nothing."""
    if not ctx.boundaries:
        return None
    kind = state.kind
    return jnp.where(
        kind == FLUID,
        neighbors.INNER,
        jnp.where(kind == RESERVE, neighbors.SKIP, neighbors.OUTER),
    ).astype(jnp.int32)


def _update_pairs(ctx: Context, state: State, pairs, platelet_pairs, frame=None):
    """Both pair lists at the state's positions (``Context.update``; ``frame`` as in
    ``points``)."""
    pairs = ctx.update(ctx.pair_fns, state.x, pairs, _roles(ctx, state))
    if ctx.platelet_fns is not None:
        with jax.named_scope("platelet_pairs"):
            x = points(ctx, state, frame)
            platelet_pairs = ctx.update(ctx.platelet_fns, x, platelet_pairs, state.platelet)
    return pairs, platelet_pairs


def _finish(
    ctx: Context, carry: Carry, s: State, pairs, platelet_pairs, starved, params: Params, frames
) -> Carry:
    """The agonist and the links of the new state and the step's events (``frames``: the
    bodies' frames of the step's first and new state)."""
    if ctx.agonist is not None:
        with jax.named_scope("agonist"):
            s = ctx.agonist.advance(carry.state, s, pairs, params)
    log = carry.events
    if ctx.platelet_fns is not None:
        view = ctx.platelet_fns.link(_platelet_view(ctx, s, frames[1]), platelet_pairs, params)
        s = s._replace(hops=view.hops, linked_since=view.linked_since)
        if log is not None:
            before = _platelet_view(ctx, carry.state, frames[0])
            log = events.record(log, before, view, ctx.persist)
    return Carry(s, pairs, platelet_pairs, starved, log)


def _step_kdk(ctx: Context, carry: Carry, params: Params) -> Carry:
    """Kick-drift-kick: the half kick with the last rates, the drift, the pass at t^{n+1}
    and the second half kick."""
    s, dt = carry.state, ctx.dt
    t = s.t + dt
    is_fluid = s.kind == FLUID
    first, v_half = _kick(ctx, s, jnp.where(is_fluid[:, None], s.v + 0.5 * ctx.kick * s.acc, s.v))
    x, v_half, new = _drift(ctx, s, v_half, is_fluid, first)
    rho = s.rho + 0.5 * dt * s.drho
    s = s._replace(x=x, v=v_half, rho=rho)
    s, starved, new = _transitions(ctx, s, params, carry.starved, t, new)
    pairs, platelet_pairs = _update_pairs(ctx, s, carry.pairs, carry.platelet_pairs, new)
    s = _evaluate(ctx, s, pairs, platelet_pairs, params, t, new)
    s = s._replace(
        v=_rigid(ctx, s, new, s.v + 0.5 * ctx.kick * s.acc),
        rho=s.rho + 0.5 * dt * s.drho,
        t=t,
        step=s.step + 1,
    )
    return _finish(ctx, carry, s, pairs, platelet_pairs, starved, params, (first, new))


def _step_euler(ctx: Context, carry: Carry, params: Params) -> Carry:
    """The paper's explicit step (Eqs. 3-5): the pass at t^n, then the kick and the drift."""
    s, dt = carry.state, ctx.dt
    first = _frame(ctx, s)
    pairs, platelet_pairs = _update_pairs(ctx, s, carry.pairs, carry.platelet_pairs, first)
    s = _evaluate(ctx, s, pairs, platelet_pairs, params, frame=first)
    v = _rigid(ctx, s, first, s.v + ctx.kick * s.acc)
    x, v, new = _drift(ctx, s, v, s.kind == FLUID, first)
    s = s._replace(x=x, v=v, rho=s.rho + dt * s.drho, t=s.t + dt, step=s.step + 1)
    s, starved, new = _transitions(ctx, s, params, carry.starved, s.t, new)
    return _finish(ctx, carry, s, pairs, platelet_pairs, starved, params, (first, new))


def _prime(ctx: Context, state: State, pairs, platelet_pairs, params: Params) -> State:
    """Fill the lagged sums and the first rates (two passes at t = 0)."""
    first = _evaluate(ctx, state, pairs, platelet_pairs, params)
    return _evaluate(ctx, first, pairs, platelet_pairs, params)
