"""Batched sweeps: B simulations of one scene, differing only in ``Params``, advanced by one
compiled program (``jax.vmap`` of the scene's step), with the batch sharded across devices.

Shared by the batch (static, compiled once): the layout (particle count, kinds, platelet
placement), dt, the sound speed c0, the pair-list radii and capacities. Per member: every
field of ``Params`` (inlet velocity, i.e. Re; K_ad, K_ag, d_ad, d_ag, r0, smoothing, body
force, wall velocity) and the state it leads to. dt and c0 come from the scene, so build it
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

Platelet placement comes from the scene's seed (``Platelets.seed``), so all members share
one placement and one stream of inflow draws. The platelet pair list is taken from
``State.platelet`` at each rebuild and the draws from ``State.seed``, so members with their
own seeds need only their own initial states (``Simulation.initial_state(seed=...)``).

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

import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from sphjax import config, io, xdmf
from sphjax.integrate import Carry, Parts, make_step
from sphjax.neighbors import pair_arrays
from sphjax.platelets import list_cutoff
from sphjax.runner import observe, pressure, progress_bar
from sphjax.scene import Scene, SceneError, limits, spring_scale
from sphjax.simulation import NonFiniteError, Simulation, StarvedError, build, unsound_error
from sphjax.state import Params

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
                f"on every field: build it with sphjax.sweep.stack([params, ...])"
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
    """Refuse members that the scene's static choices do not cover (dt, c0, list radius)."""
    sim = build(scene) if sim is None else sim
    pfns = sim.parts.platelet_fns
    for k in range(size(params_b)):
        p = member_params(params_b, k)
        try:  # the member runs at the scene's c0 (the springs' term is refused below)
            fixed = dataclasses.replace(scene.fluid, c0=scene.c0)
            lim = limits(scene.replace(params=p, fluid=fixed))
        except SceneError as err:
            raise SceneError(f"sweep member {k}: {err}") from None
        worst = min(lim, key=lim.get)
        if scene.dt > lim[worst] * (1 + 1e-9) and not scene.numerics.force:
            raise SceneError(
                f"sweep member {k}: the scene's dt = {scene.dt:g} s exceeds this member's "
                f"{worst} limit {lim[worst]:g} s: build the scene with the stiffest parameters "
                f"of the batch (or a smaller dt)"
            )
        if scene.geometry.inflow and abs(p.inlet_velocity) > scene.scales.velocity * (1 + 1e-9):
            raise SceneError(
                f"sweep member {k}: inlet velocity {p.inlet_velocity:g} m/s exceeds the scene's "
                f"velocity scale {scene.scales.velocity:g} m/s that sets c0 and dt: build the "
                f"scene at the largest velocity of the batch (re_sweep does this for the vessel)"
            )
        if pfns is not None and list_cutoff(p) > pfns.cutoff * (1 + 1e-12):
            raise SceneError(
                f"sweep member {k}: d_ad, d_ag and smoothing need a platelet pair list of "
                f"radius {list_cutoff(p):g} m, beyond the scene's {pfns.cutoff:g} m: build the "
                f"scene with the largest d_ad, d_ag and smoothing of the batch"
            )
        need = math.sqrt(spring_scale(scene, p) / scene.fluid.delta)
        if scene.fluid.c0 is None and need > scene.c0 * (1 + 1e-9):
            raise SceneError(
                f"sweep member {k}: its springs need c0 = {need:g} m/s (scene.spring_scale), "
                f"above the scene's {scene.c0:g} m/s: build the scene with the largest "
                f"K_ad, K_ag and |d - r0| of the batch"
            )


def re_sweep(re: Sequence[float], **vessel_kw) -> tuple[Scene, Params]:
    """The paper's vessel built at the largest Re, and the batch of inlet velocities U = Re nu / W."""
    from sphjax.scenes import vessel

    re = [float(r) for r in re]
    if not re or min(re) <= 0:
        raise SceneError(f"Reynolds numbers must be positive, got {re}")
    scene = vessel(re=max(re), **vessel_kw)
    width, nu = scene.geometry.width, scene.fluid.nu
    dtype = jnp.float64 if scene.numerics.dtype == "float64" else jnp.float32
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
        """``(x_b, pairs_b, pp_b) -> (pairs_b, pp_b)``: every member's lists rebuilt at x_b."""
        parts = self.parts

        def make():
            def rebuild(states, pairs, pp):
                roles = jax.vmap(parts.roles)(states)
                pairs = jax.vmap(parts.pair_fns.rebuild)(states.x, pairs, roles)
                if parts.platelet_fns is not None:
                    pp = jax.vmap(parts.platelet_fns.rebuild)(states.x, pp, states.platelet)
                return pairs, pp

            return rebuild

        return self._jitted("rebuild", make)

    def allocate(self, states, extra: int = 0):
        """Pair lists (and platelet pair lists) for a batch of states, one capacity for all:
        allocated on the member with the most pairs, then rebuilt for every member."""
        fns, pfns = self.parts.pair_fns, self.parts.platelet_fns
        xs = host(states.x)
        distinct = list({x.tobytes(): k for k, x in enumerate(xs)}.values())

        def one(k):
            return jax.tree.map(lambda a: jnp.asarray(host(a)[k]), states)

        while True:
            lists = {
                k: fns.allocate(jnp.asarray(xs[k]), extra, self.parts.roles(one(k)))
                for k in distinct
            }
            pairs = lists[max(lists, key=lambda k: pair_arrays(lists[k])[0].shape[0])]
            pp = None
            if pfns is not None:
                plists = {
                    k: pfns.allocate(jnp.asarray(xs[k]), extra, one(k).platelet) for k in distinct
                }
                pp = _broadcast(plists[max(plists, key=lambda k: plists[k].i.shape[0])], len(xs))
            pairs, pp = self._rebuild_all()(states, _broadcast(pairs, len(xs)), pp)
            over = host(pairs.overflow) | (False if pp is None else host(pp.overflow))
            if not over.any():
                return self.place(pairs), self.place(pp)
            extra += 4

    def init(self, params_b: Params) -> Carry:
        """Batched carry ready to step: initial states, lists allocated, first pass taken."""
        sim = self.sim
        params_b = self.place(params_b)
        states = self._jitted("initial", lambda: jax.vmap(sim.initial_state))(params_b)
        pairs, pp = self.allocate(states)
        prime = self._jitted("prime", lambda: jax.vmap(sim.parts.prime))
        states = prime(self.place(states), pairs, pp, params_b)
        starved = self.place(jnp.zeros(size(params_b), bool))
        return Carry(states, pairs, pp, starved)

    def _advance(self):
        def make():
            step = self.step

            def advance(carry, params, n):
                return jax.lax.fori_loop(0, n, lambda _, c: step(c, params), carry)

            return advance

        return self._jitted("advance", make)

    def advance(self, carry: Carry, params_b: Params, n: int) -> Carry:
        """n steps for all members; an overflow in any member re-runs them with larger lists.

        A member that ends unsound (non-finite, or faster than sound: ``simulation.sound``)
        is replayed alone from the chunk start to name the step and particle.
        """
        advance, extra, c0 = self._advance(), 0, self.sim.scene.c0
        while True:
            new = advance(carry, params_b, n)
            s = new.state
            ok = host(
                jnp.all(jnp.isfinite(s.x), (1, 2))
                & jnp.all(jnp.isfinite(s.rho), 1)
                & jnp.all(jnp.sum(s.v**2, -1) < c0**2, 1)
            )
            if not ok.all():
                raise self._unsound(carry, new, params_b, n, int(np.flatnonzero(~ok)[0]))
            over = host(new.pairs.overflow)
            if new.platelet_pairs is not None:
                over = over | host(new.platelet_pairs.overflow)
            if not over.any():
                break
            extra = max(4, 2 * extra)
            if extra > self.sim.n_particles:
                raise RuntimeError(
                    f"pair lists keep overflowing (extra capacity {extra} per particle): "
                    "particles are piling up in some member; reduce dt"
                )
            pairs, pp = self.allocate(carry.state, extra)
            carry = carry._replace(pairs=pairs, platelet_pairs=pp)
        starved = host(new.starved)
        if starved.any():
            k = int(np.flatnonzero(starved)[0])
            raise StarvedError(
                f"sweep member {k}: the inflow park ran out of reserve particles: increase "
                f"Geometry.reserve_columns (now {self.sim.scene.geometry.reserve_columns})"
            )
        return new

    def _unsound(self, carry, new, params_b, n, k) -> NonFiniteError:
        """The error of member k, located by replaying it alone from the chunk start."""
        one = jax.tree.map(lambda a: jnp.asarray(host(a)[k]), carry)
        try:
            self.sim.advance(one, member(jax.tree.map(host, params_b), k), n)
            err = unsound_error(member(jax.tree.map(host, new.state), k), self.sim.scene.c0)
        except NonFiniteError as e:
            err = e
        err.add_note(f"in sweep member {k}")
        return err

    def refresh(self, carry: Carry) -> Carry:
        """Rebuild every member's lists at the current positions (done at every output)."""
        pairs, pp = self._rebuild_all()(carry.state, carry.pairs, carry.platelet_pairs)
        return carry._replace(pairs=pairs, platelet_pairs=pp)


def batched(scene: Scene, devices: Sequence | None = None) -> Batched:
    """The batched step of a scene; ``devices`` (default: all) carry the batch axis."""
    sim = build(scene)
    devices = list(jax.devices() if devices is None else devices)
    mesh = Mesh(np.array(devices), (AXIS,)) if len(devices) > 1 else None
    return Batched(sim, make_step(scene, sim.layout, pair_update=batch_update), mesh)


def rollout(bat: Batched, n_steps: int, checkpoint: bool = True):
    """``run(carry_b, params_b) -> carry_b``: n_steps batched steps as one ``lax.scan``, for
    ``jax.grad`` over params_b (e.g. a fitting loss summed over several Re).

    ``checkpoint`` recomputes each step in the backward pass instead of storing its
    temporaries. Size the lists with a forward ``Batched.advance`` first and check
    ``carry.pairs.overflow`` of the result: a differentiated run cannot re-allocate.
    """
    step = jax.checkpoint(bat.step) if checkpoint else bat.step

    def run(carry_b: Carry, params_b: Params) -> Carry:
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

    @property
    def size(self) -> int:
        return len(self.observables)

    def state(self, k: int):
        """Member k's final state (numpy)."""
        return member(jax.tree.map(host, self.carry.state), k)


def _params_dict(p: Params) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in p._asdict().items()}


def sweep(
    scene: Scene,
    params_batch: Params,
    t_end: float,
    every: float | None = None,
    out=None,
    devices: Sequence | None = None,
    progress: bool = True,
) -> SweepResult:
    """Run B members of ``scene`` (``params_batch``: stacked Params) to ``t_end`` (s) at once.

    Outputs every ``every`` s (default t_end / 10, as ``runner.simulate``), where the pair
    lists are rebuilt and the observables of every member recorded. With ``out``: one run
    directory per member, ``out/member_KKK/`` (scene.toml with the member's parameters,
    snapshots/, trajectory.h5, as ``sphjax run`` writes them), and ``out/observables.json`` with every
    member's parameters and observables side by side.
    """
    bat = batched(scene, devices)
    sim = bat.sim
    b = size(params_batch)
    check(scene, params_batch, sim)
    n_dev = 1 if bat.mesh is None else bat.mesh.size
    padded = math.ceil(b / n_dev) * n_dev
    params_b = jax.tree.map(
        lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], padded - b, axis=0)]), params_batch
    )
    plain = [member_params(params_batch, k) for k in range(b)]
    n_total = max(round(t_end / scene.dt), 1)
    n_every = max(round(every / scene.dt), 1) if every else max(n_total // 10, 1)
    out = Path(out) if out is not None else None
    dirs = [out / f"member_{k:03d}" for k in range(b)] if out is not None else []
    for d, p in zip(dirs, plain, strict=False):
        d.mkdir(parents=True, exist_ok=True)
        (d / "scene.json").write_text(io.scene_json(scene))
        config.save(d / "scene.toml", scene, p, {"t_end": t_end, "every": n_every * scene.dt})

    rows = [[] for _ in range(b)]

    def record(carry):
        states = jax.tree.map(host, carry.state)
        for k in range(b):
            s = member(states, k)
            rows[k].append(observe(sim, s, plain[k]))
            if out is not None:
                io.write_snapshot(dirs[k], s, scene, pressure(sim, s))
        if out is not None:
            summary = {
                "scene": scene.name,
                "dt": scene.dt,
                "members": [
                    {"member": k, "params": _params_dict(plain[k]), "observables": rows[k]}
                    for k in range(b)
                ],
            }
            (out / "observables.json").write_text(json.dumps(summary, indent=1))

    params_b = bat.place(params_b)
    carry = bat.init(params_b)
    record(carry)
    bar = progress_bar(n_total, 0, progress, f"{scene.name} x{b}")
    start = time.perf_counter()
    try:
        step = 0
        while step < n_total:
            n = min(n_every - step % n_every, n_total - step)
            carry = bat.refresh(bat.advance(carry, params_b, n))
            step += n
            record(carry)
            bar.update(n)
    finally:
        bar.close()
        for d in dirs:
            if io.snapshot_files(d):
                xdmf.write(io.write_trajectory(d))
    wall = time.perf_counter() - start
    final = jax.tree.map(lambda a: host(a)[:b], carry)
    return SweepResult(bat, final, params_batch, rows, wall, out)
