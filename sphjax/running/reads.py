"""The files of a run directory read back, each checked before it is used.

A run's ``observables.json``, ``events.json`` and ``scene.json`` may be truncated by a
full disk, edited by hand or be another program's: every reader here parses the file,
checks the shape its user needs and refuses what fails with a ``SceneError`` that names
the file and the fault (one line, the echoed part cut to a readable length), so that no
verb goes on with a half-read run or ends in a traceback.
"""

from __future__ import annotations

import json
import numbers
from pathlib import Path

from sphjax.scene import SceneError, brief


def refused(path, why: str) -> SceneError:
    """The refusal of a run directory's file that cannot be used."""
    path = Path(path)
    return SceneError(f"{path}: {why}: is {path.parent} a sphjax run directory?")


def json_file(path):
    """The JSON value in the file at ``path``, else a refusal naming it."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise refused(path, f"cannot be read ({err})") from None


def _number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def observables(path, names=()) -> list[dict]:
    """A run's observables: a non-empty list of rows, each with a number ``t``, a whole
    ``step`` and, for every one of ``names`` it holds, a number or null."""
    rows = json_file(path)
    ok = isinstance(rows, list) and rows and all(_row(r, names) for r in rows)
    if not ok:
        raise refused(path, "it is not a list of output rows with their time t and step")
    return rows


def _row(row, names) -> bool:
    return (
        isinstance(row, dict)
        and _number(row.get("t"))
        and _whole(row.get("step"))
        and all(row.get(n) is None or _number(row[n]) for n in names)
    )


def events(path) -> dict:
    """A run's event log (``events.json``): ``events``, the merged rows with a kind and a
    time, and ``rows``, the logged ones with their step."""
    record = json_file(path)
    merged = record.get("events") if isinstance(record, dict) else None
    rows = record.get("rows") if isinstance(record, dict) else None
    ok = isinstance(merged, list) and isinstance(rows, list)
    if not ok or not all(_event(e) for e in merged + rows):
        raise refused(path, 'it holds no lists "events" and "rows" of events (kind, step, t)')
    return record


def _event(row) -> bool:
    """Whether ``row`` is an event: its kind, step, time, count and place."""
    return (
        isinstance(row, dict)
        and isinstance(row.get("kind"), str)
        and _whole(row.get("step"))
        and _whole(row.get("count"))
        and all(_number(row.get(k)) for k in ("t", "x", "y"))
    )


def scene_record(path) -> dict:
    """A run's ``scene.json``: a JSON object with the scene's parts as objects."""
    record = json_file(path)
    parts = ("geometry", "numerics", "fluid", "params")
    if not isinstance(record, dict) or not all(isinstance(record.get(p), dict) for p in parts):
        raise refused(path, f"it is not a scene (an object of {', '.join(parts)}): {brief(record)}")
    return record
