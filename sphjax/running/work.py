"""The size of a run, known before anything is built or compiled, and the limits it must keep.

A mistyped end time, spacing or seed count can mean 10^9 steps or a layout of 10^11
particles: started, such a run computes for days or fills the machine's memory before
it fails. ``size`` tells from the scene alone (no layout built) how many steps, outputs,
particles and members a run has and the memory they need; ``check`` refuses one beyond
its ``Limits`` with the numbers and the option that raises the limit, and an end time or
output interval below one time step.

The memory estimate is an upper estimate of the compiled step's working set: every
particle's state (``BYTES_PER_PARTICLE``, fields and their copies in a step) and its pair
list entries (the particles within the list radius, ``BYTES_PER_PAIR`` each for the
indices and the per-pair terms of a step), times the members.
"""

from __future__ import annotations

import math
import numbers
import os
from dataclasses import dataclass, fields

from sphjax.scene import Scene, SceneError

BYTES_PER_PARTICLE = 2_000  # state fields (~25 numbers of 8 bytes) and a step's copies
BYTES_PER_PAIR = 64  # two indices and the pair terms a step keeps


def _memory() -> float:
    """The machine's physical memory in bytes (inf where it cannot be read)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return math.inf


@dataclass(frozen=True)
class Limits:
    """The largest run accepted (each a number; ``inf`` turns a limit off).

    ``steps``: time steps of a run (1e8: about a day at 1 ms a step); ``outputs``:
    snapshots it writes (1e5); ``particles``: of one member (1e7); ``members``: of a sweep
    (1e4); ``memory``: bytes of the estimate (``size``), default the machine's memory.
    The command line's ``--max-steps``, ``--max-outputs``, ``--max-particles``,
    ``--max-members`` and ``--max-memory`` (GB) set them.
    """

    steps: float = 1e8
    outputs: float = 1e5
    particles: float = 1e7
    members: float = 1e4
    memory: float | None = None  # bytes; None: the machine's physical memory

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name == "memory":
                continue
            real = isinstance(value, numbers.Real) and not isinstance(value, bool)
            if not real or not value > 0:
                raise SceneError(
                    f"Limits.{f.name} must be a number > 0 (inf: no limit), got {value!r}"
                )

    @property
    def max_memory(self) -> float:
        return _memory() if self.memory is None else float(self.memory)


OPTION = {  # the command-line option that raises each limit, and its unit there
    "steps": ("--max-steps", 1.0),
    "outputs": ("--max-outputs", 1.0),
    "particles": ("--max-particles", 1.0),
    "members": ("--max-members", 1.0),
    "memory": ("--max-memory", 1e9),
}


def particles(scene: Scene) -> int:
    """The particles of ``scene``'s layout (``lattice.layout``), counted from its geometry:
    the fluid, the inlet and outlet buffers, the parked reserve and the walls (an upper
    count for a constricted lumen, whose walls take some of the rectangle)."""
    g, dx = scene.geometry, scene.numerics.dx
    nx, ny = round(g.length / dx), round(g.width / dx)
    if g.inflow:
        nx += 2 * g.buffer_layers + g.reserve_columns
    return nx * (ny + 2 * g.wall_layers)


def steps(t_end: float, every: float | None, dt: float) -> tuple[int, int]:
    """The steps to ``t_end`` and between outputs (``every``, default a tenth of them),
    each at least one step (``check`` refuses a time below one step)."""
    n_total = max(round(t_end / dt), 1)
    n_every = max(round(every / dt), 1) if every else max(n_total // 10, 1)
    return n_total, n_every


def size(scene: Scene, t_end: float, every: float | None = None, members: int = 1) -> dict:
    """What a run of ``scene`` to ``t_end`` with outputs every ``every`` s costs: its steps,
    outputs, particles (of one member), members and the memory estimate (bytes)."""
    n_total, n_every = steps(t_end, every, scene.dt)
    n = particles(scene)
    reach = scene.cutoff + scene.numerics.skin * scene.numerics.dx
    pairs = math.pi * (reach / scene.numerics.dx) ** 2  # neighbours in the list radius
    memory = members * n * (BYTES_PER_PARTICLE + pairs * BYTES_PER_PAIR)
    return {
        "steps": n_total,
        "outputs": -(-n_total // n_every) + 1,
        "particles": n,
        "members": members,
        "memory": float(memory),
        "dt": scene.dt,
    }


def check(
    scene: Scene,
    t_end: float,
    every: float | None = None,
    members: int = 1,
    limits: Limits | None = None,
) -> dict:
    """``size`` of the run, refused (SceneError) if ``t_end`` or ``every`` is below one
    time step or any count exceeds ``limits`` (default ``Limits()``)."""
    limits = Limits() if limits is None else limits
    if not isinstance(limits, Limits):
        raise SceneError(
            f"limits must be a sphjax.running.work.Limits, got {type(limits).__name__}"
        )
    members_limit(members, limits)
    dt = scene.dt
    for name, value in (("t_end", t_end), ("every", every)):
        if value is not None and value < dt * (1 - 1e-9):
            raise SceneError(
                f"{name} = {value:g} s is below one time step (dt = {dt:g} s): give "
                f"{name} >= {dt:g} s"
            )
    if every is not None and every > t_end * (1 + 1e-9):
        raise SceneError(
            f"every = {every:g} s is beyond t_end = {t_end:g} s: no output would fall "
            f"within the run: give every <= t_end"
        )
    if not math.isfinite(t_end / dt):  # more steps than a float counts: refused at any limit
        raise SceneError(_beyond("steps", {"steps": t_end / dt, "dt": dt}, limits.steps))
    found = size(scene, t_end, every, members)
    for name in ("steps", "outputs", "particles", "memory"):
        most = limits.max_memory if name == "memory" else getattr(limits, name)
        if found[name] > most:
            raise SceneError(_beyond(name, found, most))
    return found


def members_limit(members: int, limits: Limits) -> None:
    """Refuse a batch of more ``members`` than ``limits.members`` (before any is made)."""
    if members > limits.members:
        raise SceneError(_beyond("members", {"members": members}, limits.members))


def _beyond(name: str, found: dict, most: float) -> str:
    """The refusal of a run whose ``name`` count exceeds ``most``."""
    option, unit = OPTION[name]
    value = found[name]
    what = {
        "steps": f"{value:.3g} time steps (dt = {found.get('dt', 0):.3g} s)",
        "outputs": f"{value:.3g} outputs (snapshots)",
        "particles": f"{value:.3g} particles",
        "members": f"{value:.3g} members",
        "memory": f"about {value / 1e9:.3g} GB of memory",
    }[name]
    return (
        f"this run needs {what}, beyond the limit of {most / unit:.3g}"
        f"{' GB' if name == 'memory' else ''}: check the inputs, or raise the limit with "
        f"{option} (sphjax.running.work.Limits.{name})"
    )
