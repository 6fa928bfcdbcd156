"""Batched sweeps: B simulations of one scene, differing in ``Params`` and seed, advanced by
one compiled program (``jax.vmap`` of the scene's step), with the batch sharded across
devices.

Shared by the batch (static, compiled once): the layout (particle count, kinds), dt, the
sound speed c0, the pair-list radii and capacities. Per member: every field of ``Params``
(inlet velocity, i.e. Re; K_ad, K_ag, d_ad, d_ag, r0, smoothing, body force, wall
velocity), the seed of its platelet draws, and the state they lead to. dt and c0 come from the scene, so build it
for the most demanding member (``re_sweep`` builds the vessel at the largest Re); a member
outside what the scene's dt, c0 or platelet list radius cover is refused (``check``).

Pair lists. Under ``vmap`` a rebuild ``lax.cond`` becomes a select, i.e. a rebuild at every
step. The batched step takes the decision once for the batch instead:
``cond(any_b needs_rebuild_b, rebuild all, keep all)``, the ``any`` being a ``psum`` over the
named vmap axis, which leaves an unbatched predicate (``batch_update``). Capacities are
allocated once, on the member with the most pairs; an overflow in any member re-runs the
chunk for all with larger lists. A member's trajectory therefore differs from the same run
alone only by the order of round-off (its lists are rebuilt at other steps; pairs beyond the
cutoff contribute exactly zero).

Seeds. The platelet placement and the inflow's draws are keyed on ``State.seed`` (data,
not a static choice), so an ensemble is a batch axis: ``sweep(..., seeds=range(8))`` runs
every member once per seed, each from its own initial state
(``Simulation.initial_state(seed=...)``); without ``seeds`` all members share the scene's
(``Platelets.seed``). The platelet pair list is taken from ``State.platelet`` at each
rebuild, so members with different platelets need no common superset: one capacity, that
of the member with the most pairs, serves all.

In turn on a CPU. Batched, the members of a CPU sweep took 1.54 ms per member-step
against 0.99 ms for the same members run one after another (0.65x at 8 members,
``experiments/sweep_bench.py``, ``results/sweep_bench_seeds.json``): a CPU core has no lanes
for a batch to fill, and the compiled pair pass takes a batch's members in turn anyway.
So ``sweep`` batches on an accelerator (GPU, TPU: ``jax.default_backend()``) and on a CPU
runs its members in turn, each on the same compiled program (Params and seed are data)
with the same outputs, as its run alone; ``batch`` chooses either path.

Devices. The batch axis is laid over a 1-D ``jax.sharding.Mesh`` of the devices
(``NamedSharding(mesh, PartitionSpec("batch"))``); XLA runs each device's members and turns
the ``any`` into an all-reduce. A batch that does not divide the device count is padded
with copies of its last member, dropped from the results. Several hosts: call
``jax.distributed.initialize(coordinator_address, num_processes, process_id)`` (JAX's own
runtime; on SLURM, Open MPI or Kubernetes it detects all three) before anything else, then
run the same sweep on every process: ``jax.devices()`` lists every process's devices, each
process feeds its own shards (``jax.make_array_from_callback``) and results are gathered
with ``multihost_utils.process_allgather``.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from sphjax.analysis import events
from sphjax.numerics.integrate import Carry, Parts, make_step
from sphjax.numerics.neighbors import pair_arrays
from sphjax.running import atomic, config, io, rundir
from sphjax.running.runner import (
    assemble,
    chunks,
    in_pieces,
    observe,
    output_steps,
    plan,
    pressure,
    progress_bar,
    report,
)
from sphjax.running.simulation import (
    NonFiniteError,
    Simulation,
    StarvedError,
    build,
    failure,
    fitted,
    healthy,
    rebuilt,
)
from sphjax.running.study import seeded
from sphjax.running.work import Limits
from sphjax.scene import Scene, SceneError, covers, typed_arguments
from sphjax.state import Params, State

AXIS = "batch"


def stack(members: Sequence[Params], dtype=jnp.float64) -> Params:
    """A batch of Params: every leaf of the members stacked along a new leading axis."""
    if len(members) == 0:
        raise ValueError("a sweep needs at least one member: pass a non-empty list of Params")
    arrays = [Params(*m).asarrays(dtype) for m in members]
    return jax.tree.map(lambda *a: jnp.stack(a), *arrays)


def size(params_b: Params) -> int:
    """The batch size B of a batch of Params (every leaf has a leading axis B)."""
    ndim = {name: (2 if name == "body_force" else 1) for name in Params._fields}
    lead = set()
    for name, value in params_b._asdict().items():
        shape = np.shape(value)
        if len(shape) != ndim[name]:
            raise ValueError(
                f"params_batch.{name} has shape {shape}; a batch needs a leading member axis "
                f"on every field: build it with stack([params, ...]) (from sphjax.running.sweep import stack)"
            )
        lead.add(shape[0])
    if len(lead) != 1:
        raise ValueError(f"params_batch fields have different batch sizes {sorted(lead)}")
    return lead.pop()


def member(tree, k: int):
    """Member k of a batched pytree (Params, State or Carry)."""
    return jax.tree.map(lambda a: a[k], tree)


def host(a) -> np.ndarray:
    """A (possibly sharded, possibly multi-host) array as one numpy array on this process."""
    if isinstance(a, jax.Array) and not a.is_fully_addressable:
        return np.asarray(multihost_utils.process_allgather(a, tiled=True))
    return np.asarray(a)


def member_params(params_b: Params, k: int) -> Params:
    """Member k as plain floats (a Params a Scene may hold)."""
    p = member(jax.tree.map(host, params_b), k)
    return Params(*(tuple(v.tolist()) if np.ndim(v) else float(v) for v in p))


def check(scene: Scene, params_b: Params, sim: Simulation | None = None) -> None:
    """Refuse members that the scene's program does not cover (``scene.covers``: dt, c0,
    list radius, velocity and force scales)."""
    for k in range(size(params_b)):
        covers(scene, member_params(params_b, k), f"sweep member {k}")


def re_sweep(re: Sequence[float], **vessel_kw) -> tuple[Scene, Params]:
    """The paper's vessel built at the largest Re, and the batch of inlet velocities U = Re nu / W."""
    from sphjax.scenes import vessel

    re = [float(r) for r in re]
    if not re or min(re) <= 0:
        raise SceneError(f"Reynolds numbers must be positive, got {re}")
    scene = vessel(re=max(re), **vessel_kw)
    width, nu = scene.geometry.width, scene.fluid.nu
    dtype = jnp.dtype(scene.numerics.dtype)
    members = [scene.params._replace(inlet_velocity=r * nu / width) for r in re]
    return scene, stack(members, dtype)


def batch_update(fns, x, pairs, *role):
    """Rebuild every member's list when any member needs it (call under vmap over AXIS)."""
    need = jax.lax.psum(fns.needs_rebuild(x, pairs, *role).astype(jnp.int32), AXIS) > 0
    return jax.lax.cond(need, lambda x, p: fns.rebuild(x, p, *role), lambda _, p: p, x, pairs)


def _broadcast(tree, b: int):
    return jax.tree.map(lambda a: jnp.broadcast_to(a, (b,) + jnp.shape(a)), tree)


@dataclass(frozen=True)
class Batched:
    """A scene's step over a batch: ``step(carry_b, params_b) -> carry_b`` and its runner."""

    sim: Simulation
    parts: Parts  # the scene's step with the batch-wide rebuild decision (vmap it over AXIS)
    mesh: Mesh | None
    _jit: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def step(self) -> Callable[[Carry, Params], Carry]:
        return jax.vmap(self.parts.step, axis_name=AXIS)

    def place(self, tree):
        """Lay every leaf's batch axis over the mesh (identity without a mesh)."""
        if self.mesh is None:
            return tree
        sharding = NamedSharding(self.mesh, PartitionSpec(AXIS))

        def put(a):
            a = host(a)
            return jax.make_array_from_callback(a.shape, sharding, lambda idx: a[idx])

        return jax.tree.map(put, tree)

    def _jitted(self, name: str, make: Callable) -> Callable:
        if name not in self._jit:
            self._jit[name] = jax.jit(make())
        return self._jit[name]

    def _rebuild_all(self):
        """``(states, pairs_b, pp_b) -> (pairs_b, pp_b)``: every member's lists rebuilt at its
        positions (``simulation.rebuilt`` over the batch)."""
        return self._jitted("rebuild", lambda: jax.vmap(rebuilt(self.parts)))

    def allocate(self, states, extra: int = 0, platelet_extra: int | None = None):
        """Pair lists (and platelet pair lists) for a batch of states, one capacity for all:
        allocated on the member with the most pairs, then rebuilt for every member;
        ``extra`` more slots per particle (the platelet list ``platelet_extra``, if given)."""
        fns, platelet_fns = self.parts.pair_fns, self.parts.platelet_fns
        more = extra if platelet_extra is None else platelet_extra
        xs, flags = host(states.x), host(states.platelet)
        keys = [x.tobytes() + f.tobytes() for x, f in zip(xs, flags, strict=True)]
        distinct = list({key: k for k, key in enumerate(keys)}.values())

        def one(k):
            return jax.tree.map(lambda a: jnp.asarray(host(a)[k]), states)

        while True:
            lists = {
                k: fns.allocate(jnp.asarray(xs[k]), extra, self.parts.roles(one(k)))
                for k in distinct
            }
            pairs = lists[max(lists, key=lambda k: pair_arrays(lists[k])[0].shape[0])]
            platelet_pairs = None
            if platelet_fns is not None:
                plists = {
                    k: platelet_fns.allocate(self.parts.points(one(k)), more, one(k).platelet)
                    for k in distinct
                }
                platelet_pairs = _broadcast(
                    plists[max(plists, key=lambda k: plists[k].i.shape[0])], len(xs)
                )
            pairs, platelet_pairs = self._rebuild_all()(
                states, _broadcast(pairs, len(xs)), platelet_pairs
            )
            over = host(pairs.overflow) | (
                False if platelet_pairs is None else host(platelet_pairs.overflow)
            )
            if not over.any():
                return self.place(pairs), self.place(platelet_pairs)
            extra, more = self.sim.grow(extra), self.sim.grow(more)

    def init(self, params_b: Params, seeds: Sequence[int] | None = None) -> Carry:
        """Batched carry ready to step: initial states, lists allocated, first pass taken.
        ``seeds`` (one per member; default the scene's for all) key each member's platelet
        placement and inflow draws."""
        sim = self.sim
        params_b = self.place(params_b)
        states = self._jitted("initial", lambda: jax.vmap(sim.initial_state))(params_b)
        if seeds is not None and sim.scene.platelets is not None:
            drawn = [sim.initial_state(seed=int(s)) for s in seeds]
            placed = ("platelet", "body", "offset", "seed")
            states = states._replace(
                **{
                    k: self.place(jnp.stack([getattr(d, k) for d in drawn]))
                    for k in placed
                    if getattr(drawn[0], k) is not None
                }
            )
        pairs, platelet_pairs = self.allocate(states)
        prime = self._jitted("prime", lambda: jax.vmap(sim.parts.prime))
        states = prime(self.place(states), pairs, platelet_pairs, params_b)
        starved = self.place(jnp.zeros(size(params_b), bool))
        log = (
            None
            if platelet_pairs is None
            else self.place(_broadcast(events.empty(dtype=sim.dtype), size(params_b)))
        )
        return Carry(states, pairs, platelet_pairs, starved, log)

    def drain(self, carry: Carry) -> tuple[Carry, list[list[dict]]]:
        """The carry with every member's event buffer emptied, and each member's rows."""
        if carry.events is None:
            return carry, [[] for _ in range(carry.starved.shape[0])]
        log = jax.tree.map(host, carry.events)
        rows = [events.rows(member(log, k)) for k in range(len(log.n))]
        emptied = carry.events._replace(n=self.place(jnp.zeros(log.n.shape, jnp.int32)))
        return carry._replace(events=emptied), rows

    def loop(self):
        """The compiled loop of ``advance`` over the batch: ``loop()(carry_b, params_b, n)
        -> carry_b``, n steps with no overflow or health check; for inspecting the program
        (``.lower(...)``, its memory) and for tests."""

        def make():
            step = self.step

            def advance(carry, params, n):
                return jax.lax.fori_loop(0, n, lambda _, c: step(c, params), carry)

            return advance

        return self._jitted("advance", make)

    def advance(self, carry: Carry, params_b: Params, n: int) -> Carry:
        """n steps for all members; an overflow in any member re-runs them with larger lists.

        A member that ends unhealthy (non-finite, faster than sound, or outside the scene's
        density and occupancy guards: ``simulation.healthy``, the check of a run alone) is
        replayed alone from the chunk start to name the step, the particle and the fix.
        """
        advance, limits = self.loop(), self.sim.guard
        checked = self._jitted("healthy", lambda: jax.vmap(lambda s: healthy(s, limits)))

        def check(new):
            over = [host(new.pairs.overflow).any(), False]
            if new.platelet_pairs is not None:
                over[1] = host(new.platelet_pairs.overflow).any()
            full = new.events is not None and host(new.events.n).max() > new.events.rows.shape[1]
            return host(checked(new.state)).all(), over, full, False

        def grown_events(log):
            return self.place(jax.vmap(events.grown)(log))

        new, ok, _, _ = fitted(
            lambda c: advance(c, params_b, n),
            carry,
            check,
            self.allocate,
            self.sim.grow,
            grown_events,
        )
        if not ok:
            bad = int(np.flatnonzero(~host(checked(new.state)))[0])
            raise self._failure(carry, new, params_b, n, bad)
        starved = host(new.starved)
        if starved.any():
            k = int(np.flatnonzero(starved)[0])
            raise StarvedError(
                f"sweep member {k}: the inflow park ran out of reserve particles: increase "
                f"Geometry.reserve_columns (now {self.sim.scene.geometry.reserve_columns})"
            )
        return new

    def _failure(self, carry, new, params_b, n, k) -> NonFiniteError:
        """The error of member k, located by replaying it alone from the chunk start."""
        one = jax.tree.map(lambda a: jnp.asarray(host(a)[k]), carry)
        try:
            self.sim.advance(one, member(jax.tree.map(host, params_b), k), n)
            state, params = (member(jax.tree.map(host, t), k) for t in (new.state, params_b))
            err = failure(state, self.sim.guard, self.sim.scene, params)
        except NonFiniteError as e:
            err = e
        err.add_note(f"in sweep member {k}")
        return err

    def refresh(self, carry: Carry) -> Carry:
        """Rebuild every member's lists at the current positions (done at every output)."""
        pairs, platelet_pairs = self._rebuild_all()(carry.state, carry.pairs, carry.platelet_pairs)
        return carry._replace(pairs=pairs, platelet_pairs=platelet_pairs)


def batched(scene: Scene, devices: Sequence | None = None) -> Batched:
    """The batched step of a scene; ``devices`` (default: all) carry the batch axis."""
    sim = build(scene)
    devices = list(jax.devices() if devices is None else devices)
    mesh = Mesh(np.array(devices), (AXIS,)) if len(devices) > 1 else None
    return Batched(sim, make_step(scene, sim.layout, pair_update=batch_update), mesh)


def batched_rollout(bat: Batched, n_steps: int, checkpoint: bool = True):
    """``run(carry_b, params_b) -> carry_b``: n_steps batched steps as one ``lax.scan``, for
    ``jax.grad`` over params_b (e.g. a fitting loss summed over several Re).

    ``checkpoint`` recomputes each step in the backward pass instead of storing its
    temporaries. Size the lists with a forward ``Batched.advance`` first and check
    ``carry.pairs.overflow`` of the result: a differentiated run cannot re-allocate.
    """
    step = jax.checkpoint(bat.step) if checkpoint else bat.step

    def run(carry_b: Carry, params_b: Params) -> Carry:
        carry_b = carry_b._replace(events=None)  # no event log in a differentiated run
        return jax.lax.scan(lambda c, _: (step(c, params_b), None), carry_b, None, n_steps)[0]

    return run


@dataclass
class SweepResult:
    """What a sweep produced: the final batched carry and each member's observables."""

    batched: Batched
    carry: Carry  # batched over the B members (padding dropped)
    params: Params  # batched
    observables: list  # observables[k]: member k's rows, one per output
    wall_s: float = 0.0
    out: Path | None = None
    seeds: list = field(default_factory=list)  # seeds[k]: member k's platelet seed
    path: str = "batched"  # or "in turn" (``batching``); in turn, ``carry`` holds the states

    @property
    def size(self) -> int:
        return len(self.observables)

    def state(self, k: int):
        """Member k's final state (numpy)."""
        return member(jax.tree.map(host, self.carry.state), k)


def _params_dict(p: Params) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in p._asdict().items()}


def batching(batch: bool | None = None) -> bool:
    """Whether a sweep batches its members (one vmapped program) or runs them in turn:
    ``batch`` where given, else batched on an accelerator and in turn on a CPU, where that
    is faster (the module's docstring)."""
    if batch is not None:
        return bool(batch)
    return jax.default_backend() != "cpu"


CPU_NOTE = (
    "sphjax: on a CPU the sweep runs its members in turn, on one compiled program: faster "
    "here than batched (0.65x at 8 members, experiments/sweep_bench.py); batch=True "
    "(sphjax sweep --batched) batches them"
)


@typed_arguments
def sweep(
    scene: Scene,
    params_batch: Params,
    t_end: float,
    every: float | None = None,
    out: str | os.PathLike | None = None,
    devices: Sequence | None = None,
    progress: bool = True,
    overwrite: bool = False,
    seeds: Sequence[int] | None = None,
    limits: Limits | None = None,
    batch: bool | None = None,
) -> SweepResult:
    """Run B members of ``scene`` (``params_batch``: stacked Params) to ``t_end`` (s) at once;
    with ``seeds``, every member once per seed (B x S members, member-major: member k with
    seed s is ``k * S + s``), an ensemble of each in the same compiled program.

    Outputs every ``every`` s (default t_end / 10, as ``runner.simulate``), where the pair
    lists are rebuilt and the observables of every member recorded. With ``out``: one run
    directory per member, ``out/member_KKK/`` (scene.toml with the member's parameters,
    snapshots/, trajectory.h5, as ``sphjax run`` writes them), and ``out/observables.json`` with every
    member's parameters and observables side by side. ``out`` is claimed as a sweep and each
    member directory as a run (``rundir.claim``): an earlier sweep there is refused unless
    ``overwrite``, which first deletes what it wrote (its members' files included), so no
    snapshot of another run mixes into a member's trajectory. The times, the work's size
    (steps, particles and memory of all members) against ``limits`` and the output
    directory are checked before anything is built (``runner.plan``).

    ``batch``: one vmapped program for all members (True), or the members in turn on one
    compiled program, each as its run alone (False); default (None) batched on a GPU or
    TPU and in turn on a CPU, where it is faster (``batching``; with ``progress``, a line
    on stderr says so). ``SweepResult.path`` says which ran.

    Args:
        scene: the scene every member runs.
        params_batch: Params whose fields have a leading axis of B members (``stack``).
        t_end: simulated time, s.
        every: output interval, s.
        out: the sweep's directory, or None to write nothing.
        devices: the devices the batch is laid over (default all of the backend's).
        progress: show the bar.
        overwrite: replace an earlier sweep in ``out``.
        seeds: platelet seeds, each member run once per seed.
        limits: bounds on the work of all members (``work.Limits``).
        batch: batched (True), in turn (False), or by backend (None).

    Returns:
        ``SweepResult``: the members' final carry, their params, one observables list per
        member, the wall time, ``out``, the seeds and the path that ran.

    Raises:
        SceneError: a bad argument, work past ``limits`` or an ``out`` not this sweep's.
        NonFiniteError: a member left the guard (naming the member, step and particle).
    """
    members = size(params_batch) * (1 if seeds is None else len(seeds))
    plan(scene, t_end, out, every, overwrite=overwrite, limits=limits, members=members)
    bat = batched(scene, devices)
    check(scene, params_batch, bat.sim)
    params_batch, seeds = _ensemble(scene, params_batch, seeds)
    b = size(params_batch)
    n_dev = 1 if bat.mesh is None else bat.mesh.size
    padded = math.ceil(b / n_dev) * n_dev
    n_total, n_every = output_steps(t_end, every, scene.dt)
    out = Path(out) if out is not None else None
    run = {"t_end": t_end, "every": n_every * scene.dt}
    outputs = _Outputs.open(bat.sim, scene, params_batch, seeds, out, overwrite, run)
    together = batching(batch)
    if batch is None and not together and progress:
        print(CPU_NOTE, file=sys.stderr)
    name = f"{scene.name} x{b}"
    if not together:
        bar = progress_bar(n_total * b, 0, progress, name, compiling=True)
        start = time.perf_counter()
        try:
            final = _in_turn(bat.sim, outputs, params_batch, seeds, n_total, n_every, bar)
        finally:
            bar.close()
            for d in outputs.dirs:
                assemble(d)
        wall = time.perf_counter() - start
        return SweepResult(bat, final, params_batch, outputs.rows, wall, out, seeds, "in turn")
    params_b = bat.place(_padded(params_batch, padded))
    carry = bat.init(params_b, seeds + seeds[-1:] * (padded - b))
    outputs.record(carry)
    bar = progress_bar(n_total, 0, progress, name, compiling=True)
    start = time.perf_counter()
    try:
        for n in chunks(0, n_total, n_every):
            carry, new = bat.drain(in_pieces(bat.advance, carry, params_b, n, bar, name))
            carry = bat.refresh(carry)
            for k in range(b):
                outputs.logs[k] += new[k]
            outputs.record(carry)
            report(bar, name, [r[-1] for r in outputs.rows])
    finally:
        bar.close()
        for d in outputs.dirs:
            assemble(d)
    wall = time.perf_counter() - start
    final = jax.tree.map(lambda a: host(a)[:b], carry)
    return SweepResult(bat, final, params_batch, outputs.rows, wall, out, seeds)


def _in_turn(
    sim: Simulation,
    outputs: _Outputs,
    params_batch: Params,
    seeds: list[int],
    n_total: int,
    n_every: int,
    bar,
) -> Carry:
    """Every member alone, one after another, on ``sim`` (compiled once: Params and seed
    are data), with the outputs of the batched path: each member as ``runner.simulate``
    runs its scene. The members' final states (and starved flags) stacked, as a Carry
    without pair lists or event log (each member's lists were its own)."""
    states, starved = [], []
    for k, seed in enumerate(seeds):
        params = jax.tree.map(jnp.asarray, member(params_batch, k))
        carry = sim.init(params, sim.initial_state(params, seed))
        outputs.observe(k, carry.state, carry.events is not None)
        name = f"{sim.scene.name} member {k + 1}/{len(seeds)}"
        for n in chunks(0, n_total, n_every):
            carry, new = sim.drain(in_pieces(sim.advance, carry, params, n, bar, name))
            carry = sim.refresh(carry)
            outputs.logs[k] += new
            outputs.observe(k, carry.state, carry.events is not None)
            report(bar, name, outputs.rows[k][-1:])
        states.append(jax.tree.map(np.asarray, carry.state))
        starved.append(np.asarray(carry.starved))
    stacked = jax.tree.map(lambda *a: np.stack(a), *states)
    return Carry(stacked, None, None, np.stack(starved), None)


def _padded(params_batch: Params, padded: int) -> Params:
    """The batch filled up to ``padded`` members with copies of its last."""
    b = size(params_batch)
    return jax.tree.map(
        lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], padded - b, axis=0)]), params_batch
    )


@dataclass
class _Outputs:
    """Every member's observables and event rows so far, and the directories they go to."""

    sim: Simulation
    scene: Scene  # the sweep's
    scenes: list[Scene]  # each member's (its seed)
    plain: list[Params]  # each member's parameters
    seeds: list[int]
    out: Path | None
    dirs: list[Path]
    rows: list[list[dict]] = field(init=False)  # rows[k]: member k's observables, one per output
    logs: list[list[dict]] = field(init=False)  # logs[k]: member k's event rows

    def __post_init__(self) -> None:
        """No observables or event rows yet for any member."""
        self.rows = [[] for _ in self.plain]
        self.logs = [[] for _ in self.plain]

    @classmethod
    def open(
        cls,
        sim: Simulation,
        scene: Scene,
        params_batch: Params,
        seeds: list[int],
        out: Path | None,
        overwrite: bool,
        run: dict,
    ) -> _Outputs:
        """The members' outputs, their run directories in ``out`` claimed (``rundir.claim``)
        with each member's scene files written; none without ``out``."""
        b = size(params_batch)
        plain = [member_params(params_batch, k) for k in range(b)]
        scenes = [seeded(scene, s) for s in seeds]
        dirs = _claim_members(out, scene, scenes, overwrite) if out is not None else []
        for d, p, one in zip(dirs, plain, scenes, strict=False):
            atomic.write_text(rundir.own(d, d / "scene.json"), rundir.scene_json(one))
            config.save(rundir.own(d, d / "scene.toml"), one, p, run)
        return cls(sim, scene, scenes, plain, seeds, out, dirs)

    def record(self, carry: Carry) -> None:
        """Observe every member at the batched ``carry`` (``observe``)."""
        states = jax.tree.map(host, carry.state)
        for k in range(len(self.plain)):
            self.observe(k, member(states, k), carry.events is not None, summary=False)
        self._write_summary()

    def observe(self, k: int, s: State, with_events: bool, summary: bool = True) -> None:
        """Observe member k at state ``s``; with ``out``, write its output and the summary."""
        self.rows[k].append(observe(self.sim, s, self.plain[k]))
        if self.out is not None:
            self._write_member(k, s, with_events)
        if summary:
            self._write_summary()

    def _write_summary(self) -> None:
        """With ``out``, every member's observables so far side by side (``_summary``)."""
        if self.out is not None:
            summary = self._summary()
            atomic.write_text(
                rundir.own(self.out, self.out / "observables.json"), json.dumps(summary, indent=1)
            )

    def _write_member(self, k: int, s: State, with_events: bool) -> None:
        """Member k's snapshot of state ``s``, its observables and (``with_events``) events."""
        d = self.dirs[k]
        io.write_snapshot(d, s, self.scenes[k], pressure(self.sim, s))
        atomic.write_text(rundir.own(d, d / "observables.json"), json.dumps(self.rows[k], indent=1))
        if with_events:
            log = {"events": events.merged(self.logs[k]), "rows": self.logs[k]}
            atomic.write_text(rundir.own(d, d / "events.json"), json.dumps(log))

    def _summary(self) -> dict:
        """Every member's seed, parameters and observables side by side."""
        members = [
            {"member": k, "seed": seed, "params": _params_dict(p), "observables": rows}
            for k, (seed, p, rows) in enumerate(zip(self.seeds, self.plain, self.rows, strict=True))
        ]
        return {"scene": self.scene.name, "dt": self.scene.dt, "members": members}


def _ensemble(scene: Scene, params_b: Params, seeds) -> tuple[Params, list[int]]:
    """The batch with every member repeated once per seed, and each member's seed (the
    scene's for all without ``seeds``)."""
    if seeds is None:
        own = 0 if scene.platelets is None else scene.platelets.seed
        return params_b, [own] * size(params_b)
    seeds = [int(s) for s in seeds]
    if not seeds or any(not 0 <= s < 2**32 for s in seeds) or len(set(seeds)) < len(seeds):
        raise SceneError(f"seeds must be distinct whole numbers in [0, 2^32), got {seeds}")
    if scene.platelets is None:
        raise SceneError("seeds key the platelet draws: a scene without platelets has none")
    n = len(seeds)
    return jax.tree.map(lambda a: jnp.repeat(a, n, axis=0), params_b), seeds * size(params_b)


def _claim_members(out: Path, scene: Scene, scenes: list[Scene], overwrite: bool) -> list[Path]:
    """Claim ``out`` as a sweep, and in it ``member_KKK/`` as a run per member (listed)."""
    rundir.claim(out, scene, "sweep", overwrite=overwrite)
    dirs = [out / f"member_{k:03d}" for k in range(len(scenes))]
    for d, one in zip(dirs, scenes, strict=True):
        rundir.claim(rundir.own(out, d), one, "run", overwrite=overwrite)
    return dirs
