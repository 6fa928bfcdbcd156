"""HDF5 output that cannot be left half-written, and restart files.

A run directory holds ``snapshots/NNNNNNNNN.h5``, one complete file per output (written
under a temporary name, flushed to disk, then renamed: a crash or a kill never leaves a
corrupt snapshot, at worst a stray ``.tmp`` that restart removes), and at the end
``trajectory.h5`` with every snapshot as ``/snapshots/NNNNNNNNN``. The small JSON files
(scene, observables, error) are replaced the same way. Each snapshot has
the full state (positions, velocities, density, pressure, kind, platelet flags, activation
and the lagged pass sums), its time and step as attributes, and the scene as a JSON
attribute at the root. Everything is readable with plain h5py.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import h5py
import numpy as np

from sphjax.platelets import LINK_CAP
from sphjax.state import State

FIELDS = State._fields


def scene_json(scene) -> str:
    """The resolved scene as JSON (dataclasses and Params as nested dicts)."""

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

    return json.dumps(encode(scene))


# numerics that change how fast a run goes (and its round-off), not what it computes
SPEED_ONLY = ("pair_block", "pair_backend")


def same_scene(stored: Path, scene) -> bool:
    """Whether the scene.json at ``stored`` describes ``scene``, ignoring ``SPEED_ONLY``."""

    def physics(text: str) -> dict:
        d = json.loads(text)
        for key in SPEED_ONLY:
            d.get("numerics", {}).pop(key, None)
        return d

    return physics(stored.read_text()) == physics(scene_json(scene))


def _write_state(group: h5py.Group, state: State, pressure=None) -> None:
    for name in FIELDS:
        value = np.asarray(getattr(state, name))
        if value.ndim:
            group.create_dataset(name, data=value)
    if pressure is not None:
        group.create_dataset("p", data=np.asarray(pressure))
    group.attrs["t"] = np.asarray(state.t)  # keeps its dtype: a float32 run restarts exactly
    group.attrs["step"] = int(state.step)
    group.attrs["seed"] = np.uint32(state.seed)


def _durable_replace(tmp: Path, path: Path) -> None:
    """fsync ``tmp``, rename it onto ``path`` and fsync the directory (POSIX atomic rename)."""
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_h5(path: Path):
    """Open ``path`` for writing under a temporary name; close, sync and rename on success."""

    class _Atomic:
        def __enter__(self):
            self.tmp = Path(str(path) + ".tmp")
            self.f = h5py.File(self.tmp, "w")
            return self.f

        def __exit__(self, exc_type, exc, tb):
            self.f.close()
            if exc_type is None:
                _durable_replace(self.tmp, Path(path))
            else:
                self.tmp.unlink(missing_ok=True)

    return _Atomic()


def write_text(path, text: str) -> Path:
    """Replace a text file atomically (a reader sees the old or the new file, never a part)."""
    path = Path(path)
    tmp = Path(str(path) + ".tmp")
    tmp.write_text(text)
    _durable_replace(tmp, path)
    return path


def remove_partial(directory) -> list[Path]:
    """Delete the ``.tmp`` files a killed run left in a run directory; return them."""
    directory = Path(directory)
    stray = sorted(directory.glob("*.tmp")) + sorted((directory / "snapshots").glob("*.tmp"))
    for p in stray:
        p.unlink()
    return stray


def write_snapshot(directory, state: State, scene, pressure=None) -> Path:
    """One complete snapshot file ``snapshots/<step>.h5`` in the run directory."""
    snap_dir = Path(directory) / "snapshots"
    snap_dir.mkdir(parents=True, exist_ok=True)
    path = snap_dir / f"{int(state.step):09d}.h5"
    with atomic_h5(path) as f:
        f.attrs["scene"] = scene_json(scene)
        _write_state(f, state, pressure)
    return path


def clear_run(directory) -> None:
    """Remove the snapshots and trajectory of an earlier run (a fresh run replaces them)."""
    directory = Path(directory)
    for p in snapshot_files(directory) + [directory / "trajectory.h5", directory / "events.json"]:
        p.unlink(missing_ok=True)
    remove_partial(directory)


def snapshot_files(directory) -> list[Path]:
    return sorted((Path(directory) / "snapshots").glob("*.h5"))


def read_state(path, group: str = "/") -> State:
    """A State from a snapshot file (or a group of a trajectory file)."""
    import jax.numpy as jnp

    with h5py.File(path, "r") as f:
        g = f[group]
        values = {name: jnp.asarray(g[name][...]) for name in FIELDS if name in g}
        # snapshots written before density diffusion kept its gradient: it starts at zero
        values.setdefault("grad_rho", jnp.zeros_like(values["x"]))
        # and before the links were tracked: none is linked
        values.setdefault("hops", jnp.full(values["kind"].shape, LINK_CAP, jnp.int32))
        values.setdefault("linked_since", jnp.full_like(values["rho"], jnp.inf))
        values["t"] = jnp.asarray(g.attrs["t"])
        values["step"] = jnp.asarray(g.attrs["step"], jnp.int32)
        values["seed"] = jnp.asarray(g.attrs.get("seed", 0), jnp.uint32)
    return State(**values)


def last_state(directory) -> State | None:
    """The state of the newest readable snapshot in a run directory, or None.

    Snapshots are renamed into place only when complete, so the newest is readable unless
    the disk itself failed; then the one before it is used (with a warning).
    """
    import warnings

    for path in reversed(snapshot_files(directory)):
        try:
            return read_state(path)
        except (OSError, KeyError) as err:
            warnings.warn(f"skipping unreadable snapshot {path}: {err}", stacklevel=2)
    return None


def write_trajectory(directory) -> Path:
    """Gather every snapshot of a run directory into ``trajectory.h5`` (atomically)."""
    files = snapshot_files(directory)
    path = Path(directory) / "trajectory.h5"
    with atomic_h5(path) as out:
        for k, src in enumerate(files):
            with h5py.File(src, "r") as f:
                if k == 0:
                    out.attrs["scene"] = f.attrs["scene"]
                g = out.create_group(f"snapshots/{src.stem}")
                for name in f:
                    g.create_dataset(name, data=f[name][...], compression="gzip")
                for key, value in f.attrs.items():
                    if key != "scene":
                        g.attrs[key] = value
    return path


def load(path) -> dict:
    """A trajectory (file or run directory) as numpy arrays: {"t", "scene", "snapshots": [...]}."""
    path = Path(path)
    if path.is_dir():
        path = path / "trajectory.h5" if (path / "trajectory.h5").exists() else None
        if path is None:
            raise FileNotFoundError("no trajectory.h5 in that directory (is the run finished?)")
    with h5py.File(path, "r") as f:
        snaps = []
        for name in sorted(f["snapshots"]):
            g = f["snapshots"][name]
            snap = {k: g[k][...] for k in g}
            snap.update({k: v for k, v in g.attrs.items()})
            snaps.append(snap)
        scene = json.loads(f.attrs["scene"])
    return {"scene": scene, "t": np.array([s["t"] for s in snaps]), "snapshots": snaps}
