"""``simulate``: run a scene to ``t_end`` with outputs, observables, progress and restart."""

from __future__ import annotations

import json
import math
import numbers
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sphjax.analysis import events, observables
from sphjax.numerics.integrate import Carry
from sphjax.physics import fluid
from sphjax.running import atomic, config, io, reads, rundir, work, xdmf
from sphjax.running.simulation import NonFiniteError, Simulation, build
from sphjax.running.work import Limits
from sphjax.scene import Scene, SceneError, typed_arguments
from sphjax.state import Params

PROGRESS_STEPS = 2048  # the most steps between two updates of a run's progress bar


@dataclass
class Result:
    """What a run produced: the final carry, the observables at each output, timings."""

    sim: Simulation
    carry: Carry
    params: Params
    observables: list = field(default_factory=list)
    events: list = field(default_factory=list)  # the event log's rows (``sphjax.analysis.events``)
    wall_s: float = 0.0
    out: Path | None = None

    @property
    def state(self):
        return self.carry.state


def pressure(sim: Simulation, state):
    """Pressure of the fluid by the equation of state (buffers and walls: extrapolated)."""
    fl = sim.scene.fluid
    return fluid.equation_of_state(fl.rho0, sim.scene.c0, fl.gamma).pressure(state.rho)


def observe(sim: Simulation, state, params) -> dict:
    row = {"t": float(state.t), "step": int(state.step)}
    if sim.scene.platelets is not None:
        row.update(observables.thrombus(state, sim.layout, params, sim.scene.platelets.persist))
    return row


def reobserve(out: str | os.PathLike) -> list[dict]:
    """Measure every snapshot of the run directory ``out`` again (``observe``) and write its
    ``observables.json`` with the measures it lacked: a run made before a measure was added
    gains it without being re-run (a row whose snapshot is gone stays as it was). A measure
    the file holds must come out the same from the snapshot (to 1e-12 relative), else the
    snapshot is not what the run measured and nothing is written.

    Args:
        out: a run directory (``simulate``'s ``out``) with its snapshots.

    Returns:
        The rows written, one per output, in step order.

    Raises:
        ValueError: a measure in the file differs from its snapshot's (naming the step).
        SceneError: ``out`` holds no scene or observables this package can read.
    """
    out = Path(out)
    scene = config.load(out / "scene.toml")
    sim = build(scene)
    held = {r["step"]: r for r in reads.observables(out / "observables.json")}
    rows = dict(held)
    for path in io.snapshot_files(out):
        state = io.read_state(path)
        new = observe(sim, state, scene.params)
        old = held.get(new["step"], {})
        for k, v in old.items():
            fresh = new.get(k)
            same = v == fresh or (
                isinstance(v, float) and fresh is not None and math.isclose(v, fresh, rel_tol=1e-12)
            )
            if not same:
                raise ValueError(
                    f"{path}: {k} = {v} in observables.json but {fresh} from the snapshot at "
                    f"step {new['step']}: the snapshots are not the states this run measured"
                )
        rows[new["step"]] = new | old
    rows = [rows[k] for k in sorted(rows)]
    atomic.write_text(rundir.own(out, out / "observables.json"), json.dumps(rows, indent=1))
    return rows


@typed_arguments
def simulate(
    scene: Scene,
    t_end: float,
    out: str | os.PathLike | None = None,
    every: float | None = None,
    params: Params | None = None,
    progress: bool = True,
    restart: bool = False,
    overwrite: bool = False,
    limits: Limits | None = None,
) -> Result:
    """Run ``scene`` to ``t_end`` (s), writing a snapshot every ``every`` s to ``out``.

    Everything is checked first (``plan``: the arguments, the work's size against
    ``limits``, the output directory), before anything is built or compiled.
    ``out`` is claimed as a run directory (``rundir.claim``): a new or empty directory, else
    refused with a ``SceneError``, unless it holds an earlier run and ``restart`` or
    ``overwrite`` is given; every file written there is owned (listed in its manifest).
    With ``overwrite``, the earlier run's files are deleted first (no other file). With
    ``restart``, continue from the newest snapshot in ``out`` (after a crash or a
    kill; stray temporary files are removed). Pair lists are rebuilt at every output, so
    with the same ``every`` the continued run repeats the uninterrupted one bit for bit. A
    run that becomes non-finite raises ``NonFiniteError``; what was written stays readable,
    ``trajectory.h5`` is assembled and the error is recorded in ``error.json``. A write
    that fails (``OSError``: a full disk) leaves the files written before it complete and
    no temporary file, and the run continues with ``restart`` once the fault is mended.
    With ``progress``, a bar (``progress_bar``) shows the steps done, their rate and the
    time left, the simulated time and, with platelets, the thrombus's robust height.

    Args:
        scene: what is simulated (``sphjax.scenes``, or ``sphjax.running.config.load``).
        t_end: simulated time to reach, s; a whole number of steps of ``scene.dt``.
        out: the run directory, or None to write nothing.
        every: output interval, s (a whole number of steps); default ``t_end``.
        params: the differentiable inputs; default ``scene.params``.
        progress: show the bar.
        restart: continue from the newest snapshot in ``out``.
        overwrite: replace the earlier run in ``out``.
        limits: bounds on the work's steps, particles and memory (``work.Limits``).

    Returns:
        ``Result``: the simulation, the final carry and state, the params, one observables
        row per output (``observe``), the event log, the wall time and ``out``.

    Raises:
        SceneError: a bad argument, work past ``limits``, or an ``out`` that is not this
            run's to write.
        NonFiniteError: the state left the guard (``UnphysicalError``: its density or
            occupancy), with the step, the time and the particle where it did.
        StarvedError: the inflow park ran dry.
        OSError: a write failed; what was written before stays readable.
    """
    plan(scene, t_end, out, every, restart, overwrite, limits)
    sim = build(scene)
    params = sim.params() if params is None else sim.check(params)
    n_total, n_every = work.steps(t_end, every, scene.dt)
    out = Path(out) if out is not None else None
    if out is not None:
        rundir.claim(out, scene, "run", restart=restart, overwrite=overwrite)
    state, capacities = _restart_state(out, scene) if (restart and out is not None) else (None,) * 2
    carry = sim.init(params, state, capacities)  # a restart's lists: the sizes it had there
    rows, log = [], []
    if out is not None:
        run = {"t_end": t_end, "every": n_every * scene.dt}
        rows, log = _open_run(out, scene, sim, carry, params, run, resumed=state is not None)
    rows.append(observe(sim, carry.state, params))
    if out is not None and state is not None:  # a kill after the snapshot, before its row
        _write_records(out, carry, rows, log)
    bar = progress_bar(n_total, int(carry.state.step), progress, scene.name, compiling=True)
    start = time.perf_counter()
    written = True  # whether the run directory can take its trajectory at the end
    try:
        for n in chunks(int(carry.state.step), n_total, n_every):
            carry, new = sim.drain(in_pieces(sim.advance, carry, params, n, bar, scene.name))
            log += new
            carry = sim.refresh(carry)
            rows.append(observe(sim, carry.state, params))
            if out is not None:
                _write_output(out, scene, sim, carry, rows, log)
            report(bar, scene.name, rows[-1:])
    except NonFiniteError as err:
        if out is not None:
            _write_error(out, err)
        raise
    except OSError:
        written = False  # a failed write: the next one would fail too; restart assembles
        raise
    finally:
        bar.close()
        if out is not None and written:
            assemble(out)
    return Result(sim, carry, params, rows, log, time.perf_counter() - start, out)


@typed_arguments
def plan(
    scene: Scene,
    t_end: float,
    out: str | os.PathLike | None = None,
    every: float | None = None,
    restart: bool = False,
    overwrite: bool = False,
    limits: Limits | None = None,
    members: int = 1,
) -> dict:
    """Check a run before anything is built, compiled or written, and return its size
    (``work.check``: steps, outputs, particles, members, memory): the scene, the times,
    the flags, the work against ``limits`` and, with ``out``, that the directory can be
    claimed (``rundir.claimable``). What ``simulate`` checks first, and what ``sphjax run
    --check`` reports."""
    _scene(scene)
    _times(t_end, every)
    found = work.check(scene, t_end, every, members, limits)
    if out is not None:
        rundir.claimable(Path(out), "run" if members == 1 else "sweep", restart, overwrite)
    elif restart or overwrite:
        raise SceneError("restart and overwrite act on an output directory: give out")
    return found


output_steps = work.steps  # the steps to t_end and between outputs (``work.steps``)


def chunks(done: int, n_total: int, n_every: int) -> Iterator[int]:
    """The steps of each chunk from step ``done`` to ``n_total``, each ending at the next
    output (a multiple of ``n_every``, or ``n_total``)."""
    while done < n_total:
        n = min(n_every - done % n_every, n_total - done)
        yield n
        done += n


def in_pieces(advance: Callable, carry, params, n: int, bar, name: str):
    """``advance(carry, params, m)`` (``Simulation.advance``) for n steps, in pieces of at most ``PROGRESS_STEPS`` (equal to
    within a step), moving ``bar`` and showing the simulated time after each. The pieces
    depend on n alone, so a run computes the same whether or not its bar is shown."""
    count, done = -(-n // PROGRESS_STEPS), 0
    for k in range(1, count + 1):
        m = n * k // count - done
        carry = advance(carry, params, m)
        done += m
        t = float(np.asarray(carry.state.t).ravel()[0])
        bar.set_description_str(name, refresh=False)
        bar.set_postfix_str(f"t {t * 1e3:.3f} ms", refresh=False)
        bar.update(m)
    return carry


def _open_run(
    out: Path, scene: Scene, sim: Simulation, carry: Carry, params: Params, run: dict, resumed: bool
) -> tuple[list[dict], list[dict]]:
    """Write the run's scene files to ``out`` and the first snapshot, or, ``resumed``, keep
    the earlier run's; the observables and event rows before ``carry``'s step."""
    if not resumed:  # a fresh start, or a restart with no snapshot to continue from
        rundir.clear_run(out)
    rundir.discard(out, out / "error.json")
    atomic.write_text(rundir.own(out, out / "scene.json"), rundir.scene_json(scene))
    config.save(rundir.own(out, out / "scene.toml"), scene, params, run)
    if not resumed:
        _write_snapshot(out, scene, sim, carry)
        return [], []
    return _earlier_rows(out, int(carry.state.step))


def _earlier_rows(out: Path, done: int) -> tuple[list[dict], list[dict]]:
    """The observables before step ``done`` and the event rows up to it, as ``out`` holds
    them (none where a file is missing)."""
    rows, log = [], []
    series, stored = out / "observables.json", out / "events.json"
    if series.exists():
        rows = [r for r in reads.observables(series) if r["step"] < done]
    if stored.exists():
        log = [r for r in reads.events(stored)["rows"] if r["step"] <= done]
    return rows, log


def _write_snapshot(out: Path, scene: Scene, sim: Simulation, carry: Carry) -> None:
    """The carry's state, pressure and pair-list sizes as ``out``'s snapshot at its step."""
    io.write_snapshot(out, carry.state, scene, pressure(sim, carry.state), sim.capacities(carry))


def _write_output(
    out: Path, scene: Scene, sim: Simulation, carry: Carry, rows: list[dict], log: list[dict]
) -> None:
    """An output to ``out``: the snapshot and the records so far (``_write_records``)."""
    _write_snapshot(out, scene, sim, carry)
    _write_records(out, carry, rows, log)


def _write_records(out: Path, carry: Carry, rows: list[dict], log: list[dict]) -> None:
    """The observables so far and, with platelets, the event log so far, to ``out``."""
    atomic.write_text(rundir.own(out, out / "observables.json"), json.dumps(rows, indent=1))
    if carry.events is not None:
        record = {"events": events.merged(log), "rows": log}
        atomic.write_text(rundir.own(out, out / "events.json"), json.dumps(record, indent=1))


def _write_error(out: Path, err: NonFiniteError) -> None:
    """``out/error.json``: the error's message, step, time, particle, kind and quantity."""
    record = {"error": str(err), "step": err.step, "t": err.t, "particle": err.particle}
    record.update(kind=err.kind, quantity=err.quantity)
    atomic.write_text(rundir.own(out, out / "error.json"), json.dumps(record, indent=1))


def assemble(out: Path) -> None:
    """``trajectory.h5`` and ``trajectory.xdmf`` of a run directory's snapshots (owned)."""
    if io.snapshot_files(out):
        trajectory = io.write_trajectory(out)
        xdmf.write(trajectory, rundir.own(out, trajectory.with_suffix(".xdmf")))


def _scene(scene) -> Scene:
    if not isinstance(scene, Scene):
        raise SceneError(
            f"scene must be a sphjax Scene (e.g. sphjax.scenes.vessel()), got {scene!r}"
        )
    return scene


def _times(t_end, every) -> None:
    """Refuse a t_end or output interval that is not a positive finite time."""
    for name, value in (("t_end", t_end), ("every", every)):
        if value is None and name == "every":
            continue
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if not ok or not math.isfinite(value) or value <= 0:
            raise SceneError(f"{name} must be a positive finite time in s, got {value!r}")


def _restart_state(out: Path, scene: Scene):
    """The newest snapshot of ``out`` if it was written by this scene (else SceneError),
    and the sizes of the run's pair lists there (None for a snapshot stored without them:
    the lists are then sized afresh, and the continued run may differ by round-off)."""
    if not out.exists():
        return None, None
    rundir.remove_partial(out)
    stored = out / "scene.json"
    if stored.exists() and not rundir.same_scene(stored, scene):
        raise SceneError(
            f"{out} holds a run of a different scene, or one made with another sound speed "
            f"or dt (its scene.toml's [resolved]): restart with the same scene (give "
            f"fluid.c0 and numerics.dt to continue one made under an earlier rule), or write "
            f"to another output directory"
        )
    state = io.last_state(out)
    if state is None:
        return None, None
    path = out / "snapshots" / f"{int(state.step):09d}.h5"
    return state, io.read_capacities(path) if path.exists() else None


def progress_bar(
    total: int, initial: int, enabled: bool, name: str, compiling: bool = False, unit="step"
):
    """A ``tqdm.auto`` bar in steps (or another ``unit``), named ``name``: a widget in a Jupyter notebook (with
    ipywidgets; else tqdm's text bar there), a text bar on a terminal's stderr. Hidden
    unless ``enabled``, and where stderr is no terminal outside Jupyter (a pipe, a CI log:
    no bar lines in it). With ``compiling``, the description says so until the first
    ``report`` (the first chunk of steps compiles the program)."""
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        initial=initial,
        unit=unit,
        desc=f"{name} (compiling)" if compiling else name,
        disable=not enabled or not (sys.stderr.isatty() or _jupyter()),
        smoothing=0.1,
    )


def _jupyter() -> bool:
    """Whether this process is a Jupyter kernel (the test ``tqdm.auto`` makes)."""
    return "ipykernel.zmqshell" in sys.modules


def report(bar, name: str, rows: list[dict]) -> None:
    """Put ``bar`` at an output: the description ``name`` (compiled by now), and as postfix
    the simulated time (ms) and, where the rows (``observe``'s, one per member of a run)
    have a thrombus, its robust height (µm; the members' range for several)."""
    text = f"t {rows[0]['t'] * 1e3:.3f} ms"
    heights = [r["robust_height"] * 1e6 for r in rows if "robust_height" in r]
    if heights:
        low, high = min(heights), max(heights)
        text += f", height {high:.2f} µm" if low == high else f", height {low:.2f}-{high:.2f} µm"
    bar.set_description_str(name, refresh=False)
    bar.set_postfix_str(text)
