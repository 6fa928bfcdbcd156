"""A study: the members of an ensemble, one per Reynolds number and platelet seed, each a
task that owns its run directory under a root, and the record of where each one stands.

Member ``re<Re>_seed<seed>`` of ``root`` is run by ``runner.simulate`` with ``restart``: a
new directory is claimed and run from the start, an earlier run of the same scene is
continued from its newest snapshot (bit for bit the run that never stopped,
``sphjax.running.simulation``), and a run that already reaches ``t_end`` is not run at all
(``finished``). A task may therefore run twice (its worker lost, the study submitted again)
and only the missing work is done; one process at a time runs a member (the lock
file ``locks/<name>.lock`` in the root, ``exclusive``), so a task an interrupted
submission left running on a worker and the same member of the next submission do not
write together.

The root is claimed as an ``ensemble`` (``rundir.claim``): a directory of member runs that a
later submission continues. Its ``ensemble.json`` (``RECORD``) lists every member with its
state: ``running`` (submitted and not finished: on a worker or waiting for one), ``done``,
``failed`` with ``why`` (``guard``: stopped by a guard, ``NonFiniteError`` or
``StarvedError``; a rerun of the same scene stops the same way, so a later submission does
not run it again; any other failure, such as a full disk or a lost worker, is tried again)
or ``stopped`` (the submission was interrupted; the next one continues it).

A root of member runs written before manifests existed (or copied without them) is refused
as any directory sphjax did not write, unless adopted (``adopt``): every member directory
of the study that holds a run (its ``scene.json``) of that member's scene gets a manifest
listing the files a run writes there, and the root one listing those members; then the
study continues them as its own. Nothing else in the root or in a member is listed, so
nothing else is ever deleted.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import math
import numbers
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

from sphjax.analysis import ensemble
from sphjax.running import atomic, io, reads, rundir, runner, work
from sphjax.running.simulation import NonFiniteError, StarvedError
from sphjax.running.work import Limits
from sphjax.scene import Scene, SceneError

KIND = "ensemble"  # the root's manifest kind
RECORD = "ensemble.json"


class Member(NamedTuple):
    """One member of a study: its run directory's name in the root, its Re, seed and scene."""

    name: str
    re: float
    seed: int
    scene: Scene


def members(scene: Scene | Callable[..., Scene], re=None, seeds=1) -> list[Member]:
    """The members of a study: for every Reynolds number of ``re`` and seed of ``seeds``,
    ``scene(re=Re)`` (a function such as ``sphjax.scenes.vessel`` or a
    ``functools.partial`` of it: each Re gets its own dt and sound speed) with that platelet
    seed; or, with a Scene and no ``re``, that scene with each seed. ``seeds``: a count N
    (seeds 0..N-1) or distinct seeds."""
    seeds = _seeds(seeds)
    if isinstance(scene, Scene):
        if re is not None:
            raise SceneError(
                "re builds a scene per Reynolds number: give a function of re (e.g. "
                "functools.partial(sphjax.scenes.vessel, dx=2e-6)) instead of a Scene"
            )
        built = [(ensemble.reynolds(scene), scene)]
    elif callable(scene):
        if re is None:
            raise SceneError("give re=[Re, ...]: the Reynolds numbers to build the scene at")
        built = [(r, scene(re=r)) for r in _reynolds(re)]
    else:
        raise SceneError(f"scene must be a sphjax Scene or a function re -> Scene, got {scene!r}")
    out = []
    for r, one in built:
        if not isinstance(one, Scene):
            raise SceneError(f"scene(re={r:g}) must return a sphjax Scene, got {one!r}")
        if one.platelets is None:
            raise SceneError(
                "the seeds of a study key the platelet draws: a scene without platelets has "
                "one outcome, run it once (sphjax run)"
            )
        for seed in seeds:
            out.append(Member(f"re{r:g}_seed{seed}", r, seed, seeded(one, seed)))
    names = [m.name for m in out]
    if len(set(names)) < len(names):
        raise SceneError(f"Reynolds numbers equal to 6 digits name one member twice: {names}")
    return out


def seeded(scene: Scene, seed: int) -> Scene:
    """``scene`` with the platelet seed ``seed`` (what its run directory records)."""
    if scene.platelets is None or scene.platelets.seed == seed:
        return scene
    return scene.replace(platelets=dataclasses.replace(scene.platelets, seed=seed))


def _seeds(seeds) -> list[int]:
    """A count N as seeds 0..N-1, or the given seeds, distinct whole numbers in [0, 2^32)."""
    if isinstance(seeds, numbers.Integral) and not isinstance(seeds, bool):
        if seeds < 1:
            raise SceneError(f"seeds must be at least 1 (members per Re), got {seeds}")
        return list(range(int(seeds)))
    try:
        given = list(seeds)
    except TypeError:
        given = None
    whole = given is not None and all(
        isinstance(s, numbers.Integral) and not isinstance(s, bool) for s in given
    )
    if not given or not whole or any(not 0 <= s < 2**32 for s in given):
        raise SceneError(
            f"seeds must be a count N >= 1 or distinct whole numbers in [0, 2^32), got {seeds!r}"
        )
    if len(set(given)) < len(given):
        raise SceneError(f"seeds {given} name a seed twice: give each once")
    return [int(s) for s in given]


def _reynolds(re) -> list[float]:
    """``re`` (one number or several) as distinct positive finite Reynolds numbers."""
    values = [re] if isinstance(re, numbers.Real) else list(re)
    if not values or any(
        not isinstance(r, numbers.Real) or isinstance(r, bool) or not math.isfinite(r) or r <= 0
        for r in values
    ):
        raise SceneError(f"Reynolds numbers must be positive finite numbers, got {re!r}")
    if len(set(values)) < len(values):
        raise SceneError(f"re {values} names a Reynolds number twice: give each once")
    return [float(r) for r in values]


def plan(
    found: list[Member],
    t_end: float,
    root,
    every: float | None = None,
    limits: Limits | None = None,
    adopt: bool = False,
) -> list[dict]:
    """Check a study before anything is built or written: the members' count against
    ``limits``, every member's run (``runner.plan`` with restart: times, work, its
    directory), the root (a new or empty directory, or an earlier ensemble to continue;
    with ``adopt``, also one holding member runs written without a manifest, ``runs``) and that
    a member directory there holds a run of that member's scene; the size of each
    member's run."""
    limits = Limits() if limits is None else limits
    work.members_limit(len(found), limits)
    root = Path(root)
    held = runs(root, found)
    legacy = [m for m in held if rundir.manifest(root / m.name) is None]
    bare = {m.name for m in legacy}
    if not (adopt and held and rundir.manifest(root) is None):
        if legacy and not adopt:
            names = ", ".join(m.name for m in legacy[:3]) + (", ..." if len(legacy) > 3 else "")
            raise SceneError(
                f"{root} holds runs of this study's members written without a manifest "
                f"({names}): pass --adopt (adopt=True) to claim them and continue them, or "
                f"choose another --root"
            )
        rundir.claimable(root, KIND, restart=True)
    sizes = [  # a run to adopt has no manifest yet: its directory is checked by ``runs``
        runner.plan(m.scene, t_end, None, every, limits=limits)
        if m.name in bare
        else runner.plan(m.scene, t_end, root / m.name, every, restart=True, limits=limits)
        for m in found
    ]
    for m in found:
        stored = root / m.name / "scene.json"
        if stored.is_file() and not rundir.same_scene(stored, m.scene):
            raise SceneError(
                f"{root / m.name} holds a run of another scene than this study's member: "
                f"give the options the study was made with, or another root"
            )
    return sizes


# what a run writes in its directory besides its snapshots (``runner.simulate``)
RUN_FILES = (
    "scene.json",
    "scene.toml",
    "observables.json",
    "events.json",
    "error.json",
    "trajectory.h5",
    "trajectory.xdmf",
)


def runs(root, found: list[Member]) -> list[Member]:
    """The members of ``found`` whose directory in ``root`` holds a run (its
    ``scene.json``), with a manifest or without one (written before manifests existed,
    or copied without it: ``ensembles.py keep``); SceneError for a member directory that
    holds files but neither, which is no run to continue."""
    out = []
    for m in found:
        d = Path(root) / m.name
        if (d / "scene.json").is_file():
            out.append(m)
        elif d.is_dir() and any(d.iterdir()) and rundir.manifest(d) is None:
            raise SceneError(
                f"{d} holds files but no run (no scene.json, no sphjax manifest): move it "
                f"away or choose another root"
            )
    return out


def adopt(root, found: list[Member]) -> list[Member]:
    """Claim the runs of ``found`` in ``root`` written without a manifest (``runs``), and
    the root, where it has no manifest, as an ensemble of them; return those adopted.
    Each member's manifest lists the files of ``RUN_FILES`` and the snapshots it holds,
    no other file (a record of its own stays its own); the members are claimed before the
    root, so that a kill between leaves what the same call finishes. Check with
    ``plan(..., adopt=True)`` first: its scene must be each member's."""
    root = Path(root)
    held = runs(root, found)
    legacy = [m for m in held if rundir.manifest(root / m.name) is None]
    for m in legacy:
        d = root / m.name
        files = [d / n for n in RUN_FILES if (d / n).is_file()] + io.snapshot_files(d)
        rundir.adopt(d, m.scene, "run", files)
    if held and rundir.manifest(root) is None:
        rundir.adopt(root, found[0].scene, KIND, [root / m.name for m in held])
    return legacy


def claim(root, found: list[Member]) -> Path:
    """Claim ``root`` as an ensemble (or continue the earlier one) and list in its manifest
    every member's directory (each claimed as a run by the task that runs it) and lock
    file (``exclusive``), before any task runs: the tasks never write the root's manifest."""
    root = rundir.claim(root, found[0].scene, KIND, restart=True)
    (root / "locks").mkdir(exist_ok=True)
    for m in found:
        rundir.own(root, root / m.name)
        rundir.own(root, lock(root, m))
    return root


def lock(root, member: Member) -> Path:
    """The lock file of a member: ``locks/<name>.lock`` in the root (apart, so that
    ``ROOT/re*`` names the member directories alone)."""
    return Path(root) / "locks" / f"{member.name}.lock"


@contextlib.contextmanager
def exclusive(path: Path):
    """Hold an exclusive lock on the file ``path`` (``fcntl.flock``, waiting for another
    holder), so that one process at a time runs a member: a task still running on a
    worker after its submission was interrupted, and the same member of a submission
    made since. The kernel releases the lock when its process dies."""
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        yield


def finished(out: Path, scene: Scene, t_end: float, every: float | None) -> bool:
    """Whether the run directory ``out`` holds a run that reached ``t_end``: observables up
    to its last step and the trajectory assembled."""
    series = out / "observables.json"
    if not (series.is_file() and (out / "trajectory.h5").is_file()):
        return False
    n_total, _ = work.steps(t_end, every, scene.dt)
    return reads.observables(series)[-1]["step"] >= n_total


def newest_step(out: Path) -> int:
    """The step of the newest snapshot in ``out`` (0: none), where a resumed run starts."""
    found = io.snapshot_files(out)
    return int(found[-1].stem) if found else 0


def task(
    t_end: float, every: float | None = None, limits: Limits | None = None
) -> Callable[[Path, Member], dict]:
    """The function that runs one member in ``root`` to ``t_end`` and says how it ended:
    {"state": "done" or "failed", "from_step" (where it began: 0, or the newest
    snapshot it resumed from), "t" (reached), and for a failure "why" and "guard"}. A
    finished member is not run again; a guard's error is an outcome, returned; any other
    error is raised (to be tried again). The member's lock (``exclusive``) is held
    throughout."""

    def run(root: Path, member: Member) -> dict:
        with exclusive(lock(root, member)):
            return alone(Path(root) / member.name, member)

    def alone(out: Path, member: Member) -> dict:
        start = newest_step(out)
        if finished(out, member.scene, t_end, every):
            return {"state": "done", "from_step": start, "t": reached(out)}
        try:
            result = runner.simulate(
                member.scene, t_end, out, every, progress=False, restart=True, limits=limits
            )
        except (NonFiniteError, StarvedError) as err:
            why = {"why": str(err), "guard": True}
            return {"state": "failed", "from_step": start, "t": reached(out), **why}
        return {"state": "done", "from_step": start, "t": result.observables[-1]["t"]}

    return run


def reached(out: Path) -> float | None:
    """The time of the last output in ``out`` (None: none yet)."""
    series = out / "observables.json"
    return reads.observables(series)[-1]["t"] if series.is_file() else None


def read(root) -> dict[str, dict]:
    """The members ``ensemble.json`` in ``root`` records, by name (none: an empty dict)."""
    path = Path(root) / RECORD
    if not path.is_file():
        return {}
    data = reads.json_file(path)
    entries = data.get("members") if isinstance(data, dict) else None
    if not isinstance(entries, list) or not all(
        isinstance(e, dict) and isinstance(e.get("name"), str) for e in entries
    ):
        raise reads.refused(path, "it is not a record of an ensemble's members")
    return {e["name"]: e for e in entries}


def write(root, entries: dict[str, dict], t_end: float) -> Path:
    """``ensemble.json`` in ``root`` (owned, replaced atomically): every member's entry,
    those of earlier submissions kept, sorted by name."""
    root = Path(root)
    record = {"t_end": t_end, "members": [entries[k] for k in sorted(entries)]}
    return atomic.write_text(rundir.own(root, root / RECORD), json.dumps(record, indent=1))


def entry(member: Member, state: str, **more) -> dict:
    """A member's line of the record: name, Re, seed, state and what more is known."""
    return {"name": member.name, "re": member.re, "seed": member.seed, "state": state, **more}


def pending(found: list[Member], root, t_end: float, every: float | None) -> list[Member]:
    """The members of ``found`` a submission runs: not finished, and not stopped by a guard
    (as the record says)."""
    earlier = read(root)
    return [
        m
        for m in found
        if not finished(Path(root) / m.name, m.scene, t_end, every)
        and not earlier.get(m.name, {}).get("guard", False)
    ]
