"""HDF5 output that cannot be left half-written, and restart files.

A run directory holds ``snapshots/NNNNNNNNN.h5``, one complete file per output (written
under a temporary name, then renamed: a crash never leaves a corrupt snapshot), and at the
end ``trajectory.h5`` with every snapshot as ``/snapshots/NNNNNNNNN``. Each snapshot has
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


def _write_state(group: h5py.Group, state: State, pressure=None) -> None:
    for name in FIELDS:
        value = np.asarray(getattr(state, name))
        if value.ndim:
            group.create_dataset(name, data=value)
    if pressure is not None:
        group.create_dataset("p", data=np.asarray(pressure))
    group.attrs["t"] = float(state.t)
    group.attrs["step"] = int(state.step)


def atomic_h5(path: Path):
    """Open ``path`` for writing under a temporary name; rename on success."""

    class _Atomic:
        def __enter__(self):
            self.tmp = Path(str(path) + ".tmp")
            self.f = h5py.File(self.tmp, "w")
            return self.f

        def __exit__(self, exc_type, exc, tb):
            self.f.close()
            if exc_type is None:
                os.replace(self.tmp, path)
            else:
                self.tmp.unlink(missing_ok=True)

    return _Atomic()


def write_snapshot(directory, state: State, scene, pressure=None) -> Path:
    """One complete snapshot file ``snapshots/<step>.h5`` in the run directory."""
    snap_dir = Path(directory) / "snapshots"
    snap_dir.mkdir(parents=True, exist_ok=True)
    path = snap_dir / f"{int(state.step):09d}.h5"
    with atomic_h5(path) as f:
        f.attrs["scene"] = scene_json(scene)
        _write_state(f, state, pressure)
    return path


def snapshot_files(directory) -> list[Path]:
    return sorted((Path(directory) / "snapshots").glob("*.h5"))


def read_state(path, group: str = "/") -> State:
    """A State from a snapshot file (or a group of a trajectory file)."""
    import jax.numpy as jnp

    with h5py.File(path, "r") as f:
        g = f[group]
        values = {name: jnp.asarray(g[name][...]) for name in FIELDS if name in g}
        values["t"] = jnp.asarray(g.attrs["t"])
        values["step"] = jnp.asarray(g.attrs["step"], jnp.int32)
    return State(**values)


def last_state(directory) -> State | None:
    """The state of the newest complete snapshot in a run directory, or None."""
    files = snapshot_files(directory)
    return read_state(files[-1]) if files else None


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
