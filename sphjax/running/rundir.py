"""Run directories: owned, never clobbered, and what they record of their scene.

sphjax writes only into a directory that is missing, empty, or holds its manifest
``sphjax-run.json`` (see ``claim``): the sphjax version, the kind ("run"; "sweep" or
"ensemble" for a directory of member runs), a hash of the scene and every path sphjax wrote
there, recorded by ``own`` before the file is written. A non-empty directory without a
manifest is refused, and so is an earlier run unless it is continued (restart) or replaced
(overwrite). Replacing a run, clearing it or cleaning up after a kill deletes only the files
the manifest lists and their temporary files, never another file in the directory (a
user's notes, a file copied into ``snapshots/``). ``scene_json`` is the scene as a run
records it, ``same_scene`` whether a record describes a given scene.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import importlib.metadata
import json
import re
from pathlib import Path

import numpy as np

from sphjax.running.atomic import write_text
from sphjax.scene import SceneError

MANIFEST = "sphjax-run.json"


SNAPSHOT = re.compile(r"\d{9}\.h5")  # the name of a snapshot file in snapshots/


def scene_json(scene) -> str:
    """The scene as JSON (dataclasses and Params as nested dicts), with the sound speed
    and dt it resolves to (``resolved``: what a run was made with)."""

    def encode(obj):
        if dataclasses.is_dataclass(obj):
            return {f.name: encode(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        if hasattr(obj, "_asdict"):
            return {k: encode(v) for k, v in obj._asdict().items()}
        if isinstance(obj, (tuple, list)):
            return [encode(v) for v in obj]
        if isinstance(obj, np.ndarray):
            return obj.tolist()
        return obj

    return json.dumps(encode(scene) | {"resolved": {"c0": scene.c0, "dt": scene.dt}})


def stored_scene(data: dict) -> dict:
    """A scene's dict as sphjax wrote it (scene.json, a snapshot's ``scene``), read under
    today's defaults: platelets written without an ``area`` were one particle each."""
    pl = data.get("platelets")
    if isinstance(pl, dict) and "area" not in pl:
        data = data | {"platelets": pl | {"area": 0.0}}
    return data


# numerics that change how fast a run goes (and its round-off), not what it computes
SPEED_ONLY = ("pair_block", "pair_backend")


def same_scene(stored: Path, scene) -> bool:
    """Whether the scene.json at ``stored`` describes ``scene``, ignoring ``SPEED_ONLY`` and
    the guards (``scene.GUARDS``: they stop a run but change none of its values). A key
    the stored scene lacks (written before that option existed) takes its default. The
    sound speed and dt the run was made with (its ``resolved``, or the ``[resolved]`` table
    of the scene.toml beside it) must be the scene's too: a derived value whose rule has
    changed since makes a different run, continued only by giving the old value
    (``fluid.c0``, ``numerics.dt``)."""
    from sphjax.running import reads
    from sphjax.running.config import from_dict
    from sphjax.scene import GUARDS

    def physics(d: dict) -> dict:
        for key in SPEED_ONLY + GUARDS:
            d["numerics"].pop(key, None)
        made = d.pop("resolved")
        d["fluid"]["c0"], d["numerics"]["dt"] = made["c0"], made["dt"]
        return d

    data = stored_scene(reads.scene_record(stored))
    toml = stored.with_name("scene.toml")
    made = data.get("resolved")
    if made is None and toml.exists():
        made = _resolved(toml)
    if made is not None and not (isinstance(made, dict) and {"c0", "dt"} <= set(made)):
        raise reads.refused(stored, "its resolved c0 and dt are missing")
    if made is not None:  # the values the run was made with, under whatever rule
        data["fluid"]["c0"], data["numerics"]["dt"] = made["c0"], made["dt"]
    try:
        old = json.loads(scene_json(from_dict(data)))
    except SceneError:
        return False
    return physics(old) == physics(json.loads(scene_json(scene)))


def _resolved(toml: Path):
    """The ``[resolved]`` table of a run's scene.toml (None where it has none)."""
    import tomllib

    from sphjax.running import reads

    try:
        return tomllib.loads(toml.read_text()).get("resolved")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise reads.refused(toml, f"cannot be read ({err})") from None


@functools.cache
def version() -> str:
    """The installed sphjax version ("unknown" when it is not installed)."""
    try:
        return importlib.metadata.version("sphjax")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def scene_hash(scene) -> str:
    """SHA-256 of ``scene_json(scene)``."""
    return hashlib.sha256(scene_json(scene).encode()).hexdigest()


def manifest(directory) -> dict | None:
    """The manifest of a directory sphjax claimed, or None; a manifest that does not parse
    or fails ``_checked`` is refused (SceneError naming it), never followed."""
    path = Path(directory) / MANIFEST
    if not path.exists():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SceneError(_bad_manifest(path, f"it does not parse ({err})")) from None
    why = _checked(Path(directory), record)
    if why:
        raise SceneError(_bad_manifest(path, why))
    return record


MANIFEST_FIELDS = {"sphjax": str, "kind": str, "scene": str, "files": list}


# a run; a sweep's directory of member runs; an ensemble's (``sphjax.running.study``), continued
KINDS_CLAIMED = ("run", "sweep", "ensemble")


CONTINUED = ("run", "ensemble")  # the kinds ``restart`` continues


def _checked(directory: Path, record) -> str | None:
    """What is wrong with a manifest's ``record``, or None: it must be an object with
    ``MANIFEST_FIELDS`` of their types, a known kind, and every listed path (``files``,
    ``skipped``) a string naming a file strictly inside ``directory``."""
    if not isinstance(record, dict):
        return f"it is not a JSON object but {type(record).__name__}"
    for name, kind in MANIFEST_FIELDS.items():
        if not isinstance(record.get(name), kind):
            return f"its {name!r} is not a {kind.__name__}"
    if record["kind"] not in KINDS_CLAIMED:
        return f"its kind {record['kind']!r} is none of {', '.join(KINDS_CLAIMED)}"
    skipped = record.get("skipped", [])
    if not isinstance(skipped, list):
        return "its 'skipped' is not a list"
    for name in record["files"] + skipped:
        if not _inside(directory, name):
            return f"it lists {str(name)[:80]!r}, not a path strictly inside {directory}"
    return None


def _inside(directory: Path, name) -> bool:
    """Whether ``name`` is a relative path of plain parts that resolves strictly inside
    ``directory`` (no '..', '.', empty part, absolute path or link leading out)."""
    if not isinstance(name, str) or "\\" in name or "\0" in name:
        return False
    if any(part in ("", ".", "..") for part in name.split("/")):  # also "" and "/abs"
        return False
    target, home = (directory / name).resolve(), directory.resolve()
    return target != home and target.is_relative_to(home)


def _bad_manifest(path: Path, why: str) -> str:
    """The refusal of a damaged manifest: what is wrong and what to do."""
    return (
        f"{path} is not a sphjax manifest sphjax can follow: {why}; nothing in "
        f"{path.parent} was touched: move the directory away or choose another --out"
    )


def save_manifest(directory: Path, record: dict) -> None:
    write_text(directory / MANIFEST, json.dumps(record, indent=1))


def relative(directory: Path, path: Path) -> str:
    """``path`` relative to ``directory``, as the manifest lists it."""
    return Path(path).absolute().relative_to(Path(directory).absolute()).as_posix()


def _holds_files(directory: Path) -> bool:
    """Whether ``directory`` has an entry other than the manifest a killed claim half wrote."""
    return directory.is_dir() and any(p.name != MANIFEST + ".tmp" for p in directory.iterdir())


def claim(
    directory, scene, kind: str = "run", restart: bool = False, overwrite: bool = False
) -> Path:
    """Make ``directory`` sphjax's, for a ``kind`` (``KINDS_CLAIMED``) of ``scene``; return it.

    A missing or empty directory is created and gets a fresh manifest. A non-empty one
    without a manifest is refused (``SceneError``), nothing in it touched. An earlier
    output there is refused too, unless it is a run or an ensemble and ``restart`` (it
    continues; the manifest stays as it is) or ``overwrite`` (what it wrote is deleted
    first, see ``clear_run``).
    """
    directory = Path(directory)
    if claimable(directory, kind, restart, overwrite) == "continue":
        return directory
    clear_run(directory)
    directory.mkdir(parents=True, exist_ok=True)
    fresh = {"sphjax": version(), "kind": kind, "scene": scene_hash(scene), "files": []}
    save_manifest(directory, fresh)
    return directory


def adopt(directory, scene, kind: str, files) -> Path:
    """Make sphjax's a ``directory`` it wrote before manifests existed (``claim`` refuses
    it): a fresh manifest of ``kind`` and ``scene`` listing ``files``, existing paths
    inside it. Nothing else in it is listed, so nothing else is ever deleted; a directory
    that already has a manifest is refused (SceneError), its manifest left as it is."""
    directory = Path(directory)
    if manifest(directory) is not None:
        raise SceneError(f"{directory} is already sphjax's (it has its manifest): nothing to adopt")
    names = sorted(relative(directory, p) for p in files)
    record = {"sphjax": version(), "kind": kind, "scene": scene_hash(scene), "files": names}
    why = _checked(directory, record)
    if why:
        raise SceneError(f"cannot adopt {directory}: {why}")
    save_manifest(directory, record)
    return directory


def claimable(directory, kind: str = "run", restart: bool = False, overwrite: bool = False):
    """What ``claim`` would do with ``directory``, touching nothing: "continue" (a run
    restarted) or "claim" (made fresh); SceneError for what it refuses (see ``claim``).
    A path that exists but is no directory, or ``restart`` with ``overwrite``, is refused."""
    directory = Path(directory)
    if restart and overwrite:
        raise SceneError(
            "restart continues the run in the output directory, overwrite replaces it: "
            "pick one (--restart or --overwrite)"
        )
    if directory.exists() and not directory.is_dir():
        raise SceneError(f"{directory} is a file, not a run directory: name a directory")
    record = manifest(directory)
    if record is None and _holds_files(directory):
        raise SceneError(
            f"{directory} is not empty and was not written by sphjax: choose another --out "
            f"(a new or empty directory)"
        )
    if record is not None and not overwrite:
        if restart and record["kind"] == kind and kind in CONTINUED:
            return "continue"
        raise SceneError(_taken(directory, record["kind"], kind))
    return "claim"


def _taken(directory: Path, found: str, kind: str) -> str:
    """Why an earlier output of kind ``found`` in ``directory`` stops a ``kind``."""
    if found != kind:
        return (
            f"{directory} holds a sphjax {found}, not a {kind}: pass --overwrite to replace "
            f"it or choose another --out"
        )
    if kind == "run":
        return (
            f"{directory} holds an earlier run: pass --restart to continue it or --overwrite "
            f"to replace it"
        )
    return f"{directory} holds an earlier {kind}: pass --overwrite to replace it"


def own(directory, path) -> Path:
    """Record ``path`` in the manifest of ``directory`` as sphjax's; return ``path``.

    Called before the file is written, so the temporary file a kill may leave is sphjax's
    too. A path already listed costs one read of the manifest; in a directory without a
    manifest (not claimed) nothing is recorded.
    """
    record = manifest(directory)
    name = relative(directory, path)
    if record is not None and name not in record["files"]:
        if Path(path).is_file():
            raise SceneError(
                f"{path} exists in the run directory {directory} but sphjax did not write it "
                f"(its manifest does not list it): move it away, then run again"
            )
        record["files"].append(name)
        save_manifest(Path(directory), record)
    return Path(path)


def discard(directory, path) -> None:
    """Delete ``path`` if sphjax wrote it (the manifest of ``directory`` lists it)."""
    record = manifest(directory)
    if record is not None and relative(directory, path) in record["files"]:
        Path(path).unlink(missing_ok=True)


def clear_run(directory) -> None:
    """Delete what sphjax wrote in ``directory``: the files its manifest lists with their
    temporary files, and listed member directories (a sweep's) with what they own.

    The manifest stays, listing nothing; every other file stays; a directory without a
    manifest is left alone.
    """
    directory = Path(directory)
    record = manifest(directory)
    if record is None:
        return
    _followable(directory, record)
    for name in record["files"]:
        _remove(directory / name)
    _prune(directory / "snapshots")
    save_manifest(directory, {k: v for k, v in record.items() if k != "skipped"} | {"files": []})


def _followable(directory: Path, record: dict, depth: int = 0) -> None:
    """Check the manifests of every member directory ``record`` lists, and theirs, before
    anything is deleted: one that fails (``manifest``) stops the deletion before it starts.
    A chain of member directories deeper than a sweep's is refused too."""
    members = [directory / n for n in record["files"] if (directory / n).is_dir()]
    if members and depth >= 2:
        raise SceneError(
            f"{directory / MANIFEST} lists directories {depth + 1} levels deep, deeper than "
            f"any sphjax writes: nothing was touched: move the directory away"
        )
    for member in members:
        found = manifest(member)
        if found is not None:
            _followable(member, found, depth + 1)


def _remove(path: Path) -> None:
    """Delete a listed file; clear a listed member directory, removed if nothing else is in
    it (else it stays claimed, for the next sweep to reuse)."""
    if path.is_dir():
        clear_run(path)
        if all(p.name == MANIFEST for p in path.iterdir()):
            (path / MANIFEST).unlink(missing_ok=True)
            _prune(path)
    else:
        path.unlink(missing_ok=True)
        Path(str(path) + ".tmp").unlink(missing_ok=True)


def _prune(directory: Path) -> None:
    """Remove ``directory`` if it is empty."""
    with contextlib.suppress(OSError):
        directory.rmdir()


def remove_partial(directory) -> list[Path]:
    """Delete the ``.tmp`` files a killed run left in a run directory; return them.

    Only temporary files of names sphjax writes go: of the manifest, of the files it lists
    and of snapshots (``snapshots/NNNNNNNNN.h5.tmp``); any other ``.tmp`` stays.
    """
    directory = Path(directory)
    record = manifest(directory)
    listed = {MANIFEST, *(record["files"] if record else [])}
    top = [p for p in directory.glob("*.tmp") if p.name[:-4] in listed]
    snaps = [
        p
        for p in (directory / "snapshots").glob("*.tmp")
        if SNAPSHOT.fullmatch(p.name[:-4]) or f"snapshots/{p.name[:-4]}" in listed
    ]
    stray = sorted(top) + sorted(snaps)
    for p in stray:
        p.unlink()
    return stray
