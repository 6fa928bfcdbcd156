"""Scenes as TOML files: what a run directory's ``scene.toml`` holds and ``--config`` reads.

A file has the scene's top-level fields (``name``, ``initial``), one table per part
(``[geometry]``, ``[numerics]``, ``[scales]``, ``[fluid]``, ``[params]``, ``[platelets]``,
and ``[bounds]`` where the program is sized beyond the params) with the same names and SI units as the dataclasses in ``sphjax.scene``, an optional
``[run]`` table (``t_end``, ``every``, s) and an informational ``[resolved]`` table (the
time step, sound speed and stability limits the scene resolves to), which loading ignores.
Every value must have its field's type (an integer where one is
declared, true/false for a switch); ``[params]`` is required (its defaults have no flow).
A missing key takes the dataclass default; ``None`` (e.g. ``dt`` chosen from the limits)
is written as an absent key. Reading uses the standard library's ``tomllib``; the writer
here handles the plain nested tables a scene needs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np

from sphjax.running import atomic
from sphjax.scene import PARTS, Scene, SceneError, brief, limits
from sphjax.state import Params

RUN_KEYS = ("t_end", "every")
UNITS = {
    "length": "m",
    "width": "m",
    "injury": "m (start, length)",
    "constriction": "(severity, m, m[, eccentricity]): (severity, centre, length[, e])",
    "dx": "m",
    "dt": "s",
    "skin": "dx",
    "velocity": "m/s",
    "pressure": "Pa",
    "acceleration": "m/s^2",
    "rho0": "kg/m^3",
    "nu": "m^2/s",
    "c0": "m/s",
    "body_force": "m/s^2",
    "inlet_velocity": "m/s",
    "wall_velocity": "m/s",
    "K_ad": "1/s^2",
    "K_ag": "1/s^2",
    "d_ad": "m",
    "d_ag": "m",
    "r0": "m",
    "smoothing": "m",
    "tau_act": "s",
    "pulse_amplitude": "dimensionless",
    "pulse_period": "s",
    "t_end": "s",
    "every": "s",
    "h": "m",
    "cutoff": "m",
    "particle_mass": "kg/m (per unit depth)",
    "acoustic": "s",
    "viscous": "s",
    "force": "s",
    "spring": "s",
}


def _plain(value):
    """Numbers, strings, bools, None and tuples of them (arrays become floats / lists)."""
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return np.asarray(value).tolist()


def to_dict(scene: Scene, params: Params | None = None) -> dict:
    """The scene as nested plain values; ``params`` (e.g. the arrays a run used) replace
    the scene's own."""
    out = {"name": scene.name, "initial": scene.initial}
    for key in PARTS:
        part = getattr(scene, key)
        if part is not None:
            out[key] = {f.name: _plain(getattr(part, f.name)) for f in dataclasses.fields(part)}
    p = scene.params if params is None else params
    out["params"] = {k: _plain(v) for k, v in p._asdict().items()}
    if scene.bounds is not None:
        out["bounds"] = {k: _plain(v) for k, v in scene.bounds._asdict().items()}
    return out


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _part(cls, table: dict, where: str):
    if not isinstance(table, dict):
        raise SceneError(f"[{where}] must be a table, got {brief(table)}")
    if dataclasses.is_dataclass(cls):
        known = [f.name for f in dataclasses.fields(cls)]
    else:
        known = list(cls._fields)
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise SceneError(
            f"unknown key(s) {unknown} in [{where}]: the known keys are {', '.join(known)}"
        )
    try:
        return cls(**{k: _tuples(v) for k, v in table.items() if v is not None})
    except TypeError as err:
        raise SceneError(f"[{where}] is incomplete: {err}") from None


def from_dict(data: dict) -> Scene:
    """A validated Scene from ``to_dict``'s form (also the JSON in snapshots and scene.json)."""
    if not isinstance(data, dict):
        raise SceneError(
            f"a scene is a table (JSON object) of its parts, not {type(data).__name__}"
        )
    top = {"name", "initial", "params", "bounds", *PARTS}
    unknown = sorted(set(data) - top - {"run", "resolved"})
    if unknown:
        raise SceneError(f"unknown key(s) {unknown}: a scene file has {sorted(top)}, run, resolved")
    for key in ("name", "initial"):
        if not isinstance(data.get(key, ""), str):
            raise SceneError(f"the scene's {key} must be a string, got {brief(data[key])}")
    kw = {k: _part(cls, data[k], k) for k, cls in PARTS.items() if data.get(k) is not None}
    for key in ("params", "bounds"):
        if data.get(key) is not None:
            kw[key] = _part(Params, data[key], key)
    for key in ("name", "geometry", "numerics", "scales", "params"):
        if key not in data:
            raise SceneError(f"the scene has no {key!r}: add it (see sphjax.running.config)")
    return Scene(name=data["name"], initial=data.get("initial", "rest"), **kw)


def resolved(scene: Scene) -> dict:
    """What the scene resolves to (informational: dt, c0, h, cutoff, mass, limits)."""
    return {
        "dt": scene.dt,
        "c0": scene.c0,
        "h": scene.numerics.h,
        "cutoff": scene.cutoff,
        "particle_mass": scene.particle_mass,
        "limits": limits(scene),
    }


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest repr that round-trips; valid TOML (1e-06, 0.5, 1e+16)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} ({type(value).__name__}) to TOML")


def _toml_lines(table: dict, prefix: str) -> list[str]:
    lines, subtables = [], []
    for key, value in table.items():
        if value is None:
            continue
        if isinstance(value, dict):
            subtables.append((key, value))
            continue
        unit = None if isinstance(value, (bool, str)) else UNITS.get(key)
        lines.append(f"{key} = {_toml_value(value)}" + (f"  # {unit}" if unit else ""))
    for key, value in subtables:
        name = f"{prefix}.{key}" if prefix else key
        lines += ["", f"[{name}]", *_toml_lines(value, name)]
    return lines


def dumps(scene: Scene, params: Params | None = None, run: dict | None = None) -> str:
    """The scene (with ``params`` if given, and the ``run`` settings) as TOML text."""
    data = to_dict(scene, params)
    if run:
        data["run"] = {k: _plain(v) for k, v in run.items()}
    data["resolved"] = resolved(from_dict(data))
    head = [
        "# sphjax scene (SI units). Load: sphjax.running.config.load(path), or sphjax run --config PATH.",
        "# [resolved] is what this scene resolves to, for reference; loading ignores it.",
    ]
    return "\n".join(head + _toml_lines(data, "")) + "\n"


def loads(text: str) -> Scene:
    return from_dict(_parsed(text))


def _parsed(text: str) -> dict:
    """The TOML ``text`` as a table, else SceneError (what does not parse and where)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(f"not a valid TOML scene: {err}") from None


def save(path, scene: Scene, params: Params | None = None, run: dict | None = None) -> Path:
    """Write ``scene`` (and optional ``params`` and ``run`` settings) as TOML to ``path``
    (atomically: a reader sees the old file or the new one)."""
    return atomic.write_text(path, dumps(scene, params, run))


def load(path) -> Scene:
    """The Scene in a TOML file (a run directory's scene.toml, or one written by hand); a
    file that cannot be read, does not parse or is no valid scene is refused (SceneError
    naming it)."""
    return _named(path, lambda data: from_dict(data))


def run_settings(path) -> dict:
    """The ``[run]`` table of a scene file (``t_end``, ``every``, s), or {} if it has none;
    refused (SceneError naming the file) unless a table of those keys with positive finite
    times."""
    return _named(path, _run_table)


def _named(path, read):
    """``read`` of the TOML table in the file at ``path``; a refusal names the file."""
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(f"{path}: cannot read a scene file ({err})") from None
    try:
        return read(_parsed(text))
    except SceneError as err:
        raise SceneError(f"{path}: {err}") from None


def _run_table(data: dict) -> dict:
    """The ``[run]`` table of a parsed scene file, checked."""
    run = data.get("run", {})
    if not isinstance(run, dict):
        raise SceneError(f"run must be a table [run] of {', '.join(RUN_KEYS)}, got {brief(run)}")
    unknown = sorted(set(run) - set(RUN_KEYS))
    if unknown:
        raise SceneError(f"unknown key(s) {unknown} in [run]: the known keys are {RUN_KEYS}")
    for key, value in run.items():
        real = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not real or not math.isfinite(value) or value <= 0:
            raise SceneError(f"[run] {key} must be a positive finite time in s, got {brief(value)}")
    return run
