"""HDF5 snapshots and trajectories of a run directory (``rundir``), written whole (``atomic``).

A run directory holds ``snapshots/NNNNNNNNN.h5``, one complete file per output (written
under a temporary name, flushed to disk, then renamed: a crash or a kill never leaves a
corrupt snapshot), and at the end ``trajectory.h5`` with every readable snapshot as
``/snapshots/NNNNNNNNN``. Each snapshot has the full state (positions, velocities, density,
pressure, kind, platelet flags, activation and the lagged pass sums), its time (s) and step
as attributes, and the scene as a JSON attribute at the root. Every dataset has a ``units``
attribute (SI, ``UNITS``; "1" for a pure number, a flag or a count), and every snapshot (a
snapshot file's root, a group of the trajectory, and the trajectory's root) a
``kind_names`` attribute: the name of each particle kind, indexed by the code that ``kind``
holds (``kind_names[kind]``). Files written before these attributes read the same.
Everything is readable with plain h5py.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import h5py
import numpy as np

from sphjax.physics.platelets import LINK_CAP
from sphjax.running.atomic import atomic_h5
from sphjax.running.rundir import (
    SNAPSHOT,
    manifest,
    own,
    relative,
    save_manifest,
    scene_json,
    stored_scene,
)
from sphjax.scene import SceneError
from sphjax.state import KIND_NAMES, State

FIELDS = State._fields


UNITS = {  # of each dataset of a snapshot; a column list where the columns differ
    "x": "m",
    "v": "m/s",
    "rho": "kg/m^3",
    "acc": "m/s^2",
    "drho": "kg/(m^3 s)",
    # sum W, sum W p, sum W rho x_ab (2), sum W v (2), with the 2-D kernel W in 1/m^2
    "bsum": "1/m^2, Pa/m^2, kg/m^4, kg/m^4, 1/(m s), 1/(m s)",
    "moment": "1",
    "grad_rho": "kg/m^4",
    "kind": "1",
    "platelet": "1",
    "activation": "1",
    "hops": "1",
    "linked_since": "s",
    "contact": "s",
    "p": "Pa",
}


KINDS = np.array([KIND_NAMES[code] for code in range(len(KIND_NAMES))], dtype=object)


def _dataset(group: h5py.Group, name: str, value, **options) -> None:
    """The dataset ``name`` of a snapshot, with its ``units`` (none for a name ``UNITS``
    does not know: a dataset of an older snapshot, copied into a trajectory)."""
    group.create_dataset(name, data=value, **options)
    if name in UNITS:
        group[name].attrs["units"] = UNITS[name]


def _write_state(group: h5py.Group, state: State, pressure=None, capacities=None) -> None:
    for name in FIELDS:
        value = np.asarray(getattr(state, name))
        if value.ndim:
            _dataset(group, name, value)
    if pressure is not None:
        _dataset(group, "p", np.asarray(pressure))
    group.attrs["kind_names"] = KINDS
    group.attrs["t"] = np.asarray(state.t)  # keeps its dtype: a float32 run restarts exactly
    group.attrs["step"] = int(state.step)
    group.attrs["seed"] = np.uint32(state.seed)
    if capacities is not None:  # the pair lists' sizes, which a restart restores
        pairs, platelets = capacities  # ``simulation.Capacities``
        group.attrs["pair_capacity"] = np.asarray(pairs, np.int64)
        if platelets is not None:
            group.attrs["platelet_capacity"] = np.asarray(platelets, np.int64)


def write_snapshot(directory, state: State, scene, pressure=None, capacities=None) -> Path:
    """One complete snapshot file ``snapshots/<step>.h5`` in the run directory (owned);
    ``capacities`` (``Simulation.capacities`` of the run's carry) are stored for a restart."""
    snap_dir = Path(directory) / "snapshots"
    snap_dir.mkdir(parents=True, exist_ok=True)
    path = own(directory, snap_dir / f"{int(state.step):09d}.h5")
    with atomic_h5(path) as f:
        f.attrs["scene"] = scene_json(scene)
        _write_state(f, state, pressure, capacities)
    return path


def snapshot_files(directory) -> list[Path]:
    """The snapshots of a run directory (``snapshots/NNNNNNNNN.h5``), oldest first."""
    found = (Path(directory) / "snapshots").glob("*.h5")
    return sorted(p for p in found if SNAPSHOT.fullmatch(p.name))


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
        # and before the activation delay: none has been triggered
        values.setdefault("contact", jnp.full_like(values["rho"], jnp.inf))
        values["t"] = jnp.asarray(g.attrs["t"])
        values["step"] = jnp.asarray(g.attrs["step"], jnp.int32)
        values["seed"] = jnp.asarray(g.attrs.get("seed", 0), jnp.uint32)
    return State(**values)


def read_capacities(path, group: str = "/") -> tuple | None:
    """The pair-list sizes stored with a snapshot, ((fluid list slots, ...), (platelet
    members, pair slots) or None), or None if it was written without them."""
    with h5py.File(path, "r") as f:
        attrs = f[group].attrs
        if "pair_capacity" not in attrs:
            return None
        platelets = attrs.get("platelet_capacity")
        pairs = tuple(int(v) for v in np.atleast_1d(attrs["pair_capacity"]))
        return pairs, None if platelets is None else tuple(int(v) for v in platelets)


def last_state(directory) -> State | None:
    """The state of the newest readable snapshot in a run directory, or None.

    Snapshots are renamed into place only when complete, so the newest is readable unless
    the disk itself failed; then the one before it is used (with a warning).
    """
    for path in reversed(snapshot_files(directory)):
        try:
            return read_state(path)
        except (OSError, KeyError) as err:
            warnings.warn(f"skipping unreadable snapshot {path}: {err}", stacklevel=2)
    return None


def write_trajectory(directory) -> Path:
    """Gather the snapshots of a run directory into ``trajectory.h5`` (atomically, owned).

    An unreadable snapshot (a disk failure, a file damaged after it was written) is left
    out with a warning and listed under "skipped" in the manifest: the trajectory holds
    every other one.
    """
    directory = Path(directory)
    path = own(directory, directory / "trajectory.h5")
    skipped = []
    with atomic_h5(path) as out:
        for src in snapshot_files(directory):
            try:
                data, attrs = _read_snapshot(src)
                scene = attrs.pop("scene")
            except (OSError, KeyError) as err:
                warnings.warn(f"skipping unreadable snapshot {src}: {err}", stacklevel=2)
                skipped.append(relative(directory, src))
                continue
            if "scene" not in out.attrs:
                out.attrs["scene"] = scene
                out.attrs["kind_names"] = KINDS
            g = out.create_group(f"snapshots/{src.stem}")
            for name, value in data.items():
                _dataset(g, name, value, compression="gzip")
            g.attrs.update(attrs | {"kind_names": KINDS})
    record = manifest(directory)
    if record is not None:
        save_manifest(directory, record | {"skipped": skipped})
    return path


def _read_snapshot(path: Path) -> tuple[dict, dict]:
    """A snapshot file's datasets and attributes, read whole."""
    with h5py.File(path, "r") as f:
        return {name: f[name][...] for name in f}, dict(f.attrs)


def load(path) -> dict:
    """A trajectory (file or run directory) as numpy arrays: {"t", "scene", "snapshots": [...]}.

    A directory without ``trajectory.h5``, or a file that is not a trajectory sphjax wrote
    (not HDF5, no ``snapshots`` group or no scene), is refused (SceneError naming it)."""
    path = Path(path)
    if path.is_dir():
        if not (path / "trajectory.h5").is_file():
            raise SceneError(f"{path}: no trajectory.h5 in that directory (is the run finished?)")
        path = path / "trajectory.h5"
    try:
        with h5py.File(path, "r") as f:
            snaps = [_group(f["snapshots"][name]) for name in sorted(f["snapshots"])]
            scene = json.loads(f.attrs["scene"])
    except (OSError, KeyError, TypeError, ValueError) as err:  # JSONDecodeError: ValueError
        raise SceneError(
            f"{path} is not a sphjax trajectory ({type(err).__name__}: {err})"
        ) from None
    if not isinstance(scene, dict) or any("t" not in s for s in snaps):
        raise SceneError(f"{path} is not a sphjax trajectory (its scene or times are missing)")
    return {
        "scene": stored_scene(scene),
        "t": np.array([s["t"] for s in snaps]),
        "snapshots": snaps,
    }


def _group(g: h5py.Group) -> dict:
    """A snapshot group of a trajectory: its datasets and attributes, read whole."""
    snap = {k: g[k][...] for k in g}
    snap.update({k: v for k, v in g.attrs.items()})
    return snap
