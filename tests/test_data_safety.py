"""Run directories are owned, never clobbered: sphjax writes only into a new or empty
directory or one it claimed (``sphjax-run.json``), and deletes only the files it wrote."""

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphjax import scenes
from sphjax.running import io, rundir, runner
from sphjax.running.simulation import build
from sphjax.running.sweep import stack, sweep
from sphjax.scene import SceneError

SCENE = scenes.poiseuille(10)
FOREIGN = {
    "thesis.tmp": b"chapter 3, unsaved",
    "notes.txt": b"run with Re = 0.01",
    "snapshots/mine.h5": b"a file of mine",
}


def run(out, steps=2, **kw):
    """A run of ``steps`` steps with an output at every step."""
    dt = SCENE.dt
    return runner.simulate(SCENE, steps * dt, out=out, every=dt, progress=False, **kw)


def plant(directory: Path, files: dict) -> None:
    for name, data in files.items():
        (directory / name).parent.mkdir(parents=True, exist_ok=True)
        (directory / name).write_bytes(data)


def tree(directory: Path) -> dict:
    """Every file under ``directory``: its path (relative) and its bytes."""
    return {
        p.relative_to(directory).as_posix(): p.read_bytes()
        for p in directory.rglob("*")
        if p.is_file()
    }


def steps_of(directory: Path) -> list[int]:
    with h5py.File(directory / "trajectory.h5", "r") as f:
        return [int(f["snapshots"][name].attrs["step"]) for name in sorted(f["snapshots"])]


def test_a_run_owns_every_file_it_writes(tmp_path):
    run(tmp_path)
    record = rundir.manifest(tmp_path)
    assert record["kind"] == "run" and record["scene"] == rundir.scene_hash(SCENE)
    assert record["sphjax"] and record["skipped"] == []
    assert sorted(record["files"]) == sorted(set(tree(tmp_path)) - {rundir.MANIFEST})


@pytest.mark.parametrize("flags", [{}, {"restart": True}, {"overwrite": True}])
def test_a_foreign_directory_is_refused_untouched(tmp_path, flags):
    plant(tmp_path, FOREIGN)
    before = tree(tmp_path)
    with pytest.raises(SceneError, match="is not empty and was not written by sphjax"):
        run(tmp_path, **flags)
    assert tree(tmp_path) == before


def test_an_earlier_run_is_refused_without_restart_or_overwrite(tmp_path):
    run(tmp_path)
    before = tree(tmp_path)
    with pytest.raises(SceneError, match="holds an earlier run: pass --restart .* --overwrite"):
        run(tmp_path)
    assert tree(tmp_path) == before


def test_overwrite_replaces_the_run_and_keeps_foreign_files(tmp_path):
    run(tmp_path, steps=4)
    plant(tmp_path, FOREIGN)  # added to the run directory after the run
    plant(tmp_path, {"snapshots/000000004.h5.tmp": b"half a file"})
    run(tmp_path, steps=2, overwrite=True)
    files = tree(tmp_path)
    assert all(files[name] == data for name, data in FOREIGN.items())
    assert sorted(p.name for p in io.snapshot_files(tmp_path)) == [f"{s:09d}.h5" for s in (0, 1, 2)]
    assert "snapshots/000000004.h5.tmp" not in files
    assert steps_of(tmp_path) == [0, 1, 2]
    assert not set(FOREIGN) & set(rundir.manifest(tmp_path)["files"])


def test_restart_removes_only_its_own_temporary_files(tmp_path):
    run(tmp_path)
    plant(tmp_path, FOREIGN)
    plant(tmp_path, {"observables.json.tmp": b"{", "snapshots/000000003.h5.tmp": b"half"})
    run(tmp_path, steps=3, restart=True)
    files = tree(tmp_path)
    assert all(files[name] == data for name, data in FOREIGN.items())
    assert "observables.json.tmp" not in files and "snapshots/000000003.h5.tmp" not in files
    assert steps_of(tmp_path) == [0, 1, 2, 3]  # snapshots/mine.h5 is no snapshot of the run


def test_a_corrupt_snapshot_is_skipped_and_reported(tmp_path):
    run(tmp_path, steps=6)
    (tmp_path / "snapshots" / "000000005.h5").write_bytes(b"\x89HDF garbage" * 10)
    with pytest.warns(UserWarning, match="skipping unreadable snapshot .*000000005.h5"):
        run(tmp_path, steps=8, restart=True)
    assert steps_of(tmp_path) == [0, 1, 2, 3, 4, 6, 7, 8]
    assert rundir.manifest(tmp_path)["skipped"] == ["snapshots/000000005.h5"]
    assert (tmp_path / "trajectory.xdmf").exists()


def members(out: Path) -> list[Path]:
    return sorted(out.glob("member_*"))


def test_sweep_into_an_earlier_sweep_needs_overwrite_and_leaves_nothing_stale(tmp_path):
    params = build(SCENE).params()
    dt = SCENE.dt
    sweep(SCENE, stack([params] * 3), 4 * dt, every=dt, out=tmp_path, progress=False)
    assert rundir.manifest(tmp_path)["files"] == [
        "member_000",
        "member_001",
        "member_002",
        "observables.json",
    ]
    plant(tmp_path / "member_000", {"notes.txt": b"mine"})
    before = tree(tmp_path)
    with pytest.raises(SceneError, match="holds an earlier sweep: pass --overwrite"):
        sweep(SCENE, stack([params] * 2), 2 * dt, every=dt, out=tmp_path, progress=False)
    assert tree(tmp_path) == before
    sweep(
        SCENE, stack([params] * 2), 2 * dt, every=dt, out=tmp_path, progress=False, overwrite=True
    )
    assert [d.name for d in members(tmp_path)] == ["member_000", "member_001"]
    assert (tmp_path / "member_000" / "notes.txt").read_bytes() == b"mine"
    for d in members(tmp_path):
        t = io.load(d)["t"]
        assert t[0] == 0 and np.all(np.diff(t) > 0) and len(t) == 3, d
        assert rundir.manifest(d)["kind"] == "run"
    summary = json.loads((tmp_path / "observables.json").read_text())
    assert len(summary["members"]) == 2
