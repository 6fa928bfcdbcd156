"""Output cannot be left corrupt, and a restart repeats the uninterrupted run bit for bit.

Bitwise equality is the right tolerance: the restarted run executes the same compiled
step on the same numbers (pair lists are rebuilt at every output in both runs), so any
difference at all means state was lost or rounded on the way through the file.
"""

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphjax import scenes
from sphjax.running import io, rundir, runner
from sphjax.running.simulation import build
from sphjax.state import KIND_NAMES, State

ROOT = Path(__file__).resolve().parents[1]
EVERY = 20  # steps between outputs
# what chooses the backend (``sphjax.numerics.backend``), passed on to a run in another process
BACKEND = {k: os.environ[k] for k in ("CXX", "SPHJAX_CACHE", "HOME") if k in os.environ}


def poiseuille():
    return scenes.poiseuille(10)


def assert_same_state(a: State, b: State):
    for name in State._fields:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert x.dtype == y.dtype and np.array_equal(x, y), name


def assert_same_snapshots(dir_a: Path, dir_b: Path, steps):
    for step in steps:
        name = f"{step:09d}.h5"
        assert_same_state(
            io.read_state(dir_a / "snapshots" / name), io.read_state(dir_b / "snapshots" / name)
        )


def test_restart_reproduces_uninterrupted_run(tmp_path):
    scene = poiseuille()
    dt = scene.dt
    full = runner.simulate(scene, 60 * dt, out=tmp_path / "a", every=EVERY * dt, progress=False)
    runner.simulate(scene, 40 * dt, out=tmp_path / "b", every=EVERY * dt, progress=False)
    (tmp_path / "b" / "snapshots" / "000000050.h5.tmp").write_bytes(b"half a file")
    resumed = runner.simulate(
        scene, 60 * dt, out=tmp_path / "b", every=EVERY * dt, progress=False, restart=True
    )
    assert_same_state(full.state, resumed.state)
    assert_same_snapshots(tmp_path / "a", tmp_path / "b", [0, 20, 40, 60])
    assert not list((tmp_path / "b").rglob("*.tmp"))
    assert [r["step"] for r in resumed.observables] == [0, 20, 40, 60]
    with h5py.File(tmp_path / "b" / "trajectory.h5", "r") as f:
        assert sorted(f["snapshots"]) == [f"{s:09d}" for s in (0, 20, 40, 60)]


def test_restart_refuses_another_scene(tmp_path):
    scene = poiseuille()
    runner.simulate(scene, 2 * scene.dt, out=tmp_path, every=scene.dt, progress=False)
    with pytest.raises(ValueError, match="different scene"):
        runner.simulate(scenes.poiseuille(12), 1.0, out=tmp_path, progress=False, restart=True)


def test_restart_accepts_a_setting_that_changes_only_the_speed(tmp_path):
    """A run continues with another pair-block size (same pairs, other blocking: the same
    results to round-off), e.g. a run started before a new default."""
    scene = poiseuille()
    runner.simulate(scene, 2 * scene.dt, out=tmp_path, every=scene.dt, progress=False)
    other = dataclasses.replace(scene, numerics=dataclasses.replace(scene.numerics, pair_block=64))
    out = runner.simulate(
        other, 4 * scene.dt, out=tmp_path, every=scene.dt, progress=False, restart=True
    )
    assert [r["step"] for r in out.observables] == [0, 1, 2, 3, 4]


def test_restart_refuses_a_run_made_with_another_sound_speed(tmp_path):
    """A run whose stored c0 (a derived value) differs from what the scene now resolves to,
    as after a change of the rule that derives it, is another run; naming the old c0
    continues it. Older run directories hold it only in scene.toml's [resolved]."""
    scene = poiseuille()
    runner.simulate(scene, 2 * scene.dt, out=tmp_path, every=scene.dt, progress=False)
    stored = tmp_path / "scene.json"
    assert rundir.same_scene(stored, scene)
    data = io.json.loads(stored.read_text())
    made = 0.9 * scene.c0  # as if the rule of the time had given less
    data["resolved"]["c0"] = made
    stored.write_text(io.json.dumps(data))
    assert not rundir.same_scene(stored, scene)
    with pytest.raises(ValueError, match="another sound speed"):
        runner.simulate(scene, 4 * scene.dt, out=tmp_path, progress=False, restart=True)
    fluid = dataclasses.replace(scene.fluid, c0=made)
    numerics = dataclasses.replace(scene.numerics, dt=scene.dt)
    old = dataclasses.replace(scene, fluid=fluid, numerics=numerics)
    data["resolved"]["dt"] = old.dt
    stored.write_text(io.json.dumps(data))
    assert rundir.same_scene(stored, old)
    del data["resolved"]  # written before scene.json held it: scene.toml's [resolved]
    stored.write_text(io.json.dumps(data))
    assert rundir.same_scene(stored, scene) and not rundir.same_scene(stored, old)


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_snapshot_round_trip_keeps_values_and_dtypes(tmp_path, dtype):
    scene = scenes.vessel(dx=2e-6, dt=None, dtype=dtype)
    sim = build(scene)
    state = sim.initial_state()
    state = state._replace(t=state.t + np.asarray(1.0 / 3.0, state.t.dtype))
    path = io.write_snapshot(tmp_path, state, scene)
    assert_same_state(state, io.read_state(path))


def test_unreadable_newest_snapshot_falls_back(tmp_path):
    scene = poiseuille()
    state = build(scene).initial_state()
    io.write_snapshot(tmp_path, state, scene)
    (tmp_path / "snapshots" / "000000100.h5").write_bytes(b"not hdf5")
    with pytest.warns(UserWarning, match="skipping unreadable snapshot"):
        assert int(io.last_state(tmp_path).step) == 0


KILLED_RUN = """
import sys
from sphjax import scenes
from sphjax.running import runner
scene = scenes.poiseuille(10)
runner.simulate(scene, 1e6 * scene.dt, out=sys.argv[1], every={every} * scene.dt, progress=False)
"""


def test_restart_after_kill_9(tmp_path):
    """A run killed with SIGKILL mid-flight resumes from its newest snapshot exactly."""
    scene = poiseuille()
    dt = scene.dt
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_RUN.format(every=EVERY), str(killed)],
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "JAX_PLATFORMS": "cpu", **BACKEND},
    )
    try:
        deadline = time.monotonic() + 120
        while len(io.snapshot_files(killed)) < 4:
            assert proc.poll() is None, "the run to be killed ended by itself"
            assert time.monotonic() < deadline, "no snapshots within 120 s"
            time.sleep(0.05)
    finally:
        proc.kill()  # SIGKILL: no cleanup, no trajectory.h5, possibly a half-written .tmp
        proc.wait()
    assert not (killed / "trajectory.h5").exists()
    last = int(io.last_state(killed).step)
    t_end = (last + 2 * EVERY) * dt
    resumed = runner.simulate(
        scene, t_end, out=killed, every=EVERY * dt, progress=False, restart=True
    )
    reference = runner.simulate(
        scene, t_end, out=tmp_path / "ref", every=EVERY * dt, progress=False
    )
    assert int(resumed.state.step) == last + 2 * EVERY
    assert_same_state(reference.state, resumed.state)
    assert_same_snapshots(killed, tmp_path / "ref", range(0, last + 2 * EVERY + 1, EVERY))
    steps = [r["step"] for r in resumed.observables]
    assert steps == list(range(0, last + 2 * EVERY + 1, EVERY))


def clotting_vessel():
    """The vessel at dx = 2 um with every particle a platelet under the paper's rules: the
    platelets at the injury adhere at t = 0+ (random start) and the whole fluid is activated
    within 500 steps. Its fluid pair count falls from the lattice's 11,864 to ~10,300 by
    step 2,500 and rises to ~10,900 by 5,000, so lists sized afresh at step 2,500 overflow
    where the uninterrupted run's did not, and the grown list is summed in two thread
    chunks instead of one (``sphjax.numerics.native``): x 8e-20 m, v 1e-15 m/s, rho 1.5e-11 kg/m^3
    apart at step 6,000 before the sizes were stored with the snapshots."""
    return scenes.vessel(re=0.03, dx=2e-6, dt=None, platelet_fraction=1.0, paper_rules=True)


def test_vessel_restart_with_a_thrombus_is_bit_exact(tmp_path):
    """Killed at step 4,000 and, later, at 2,500 (a thrombus of 650 linked platelets), the
    run continues to the same final state and snapshots as the uninterrupted one."""
    scene = clotting_vessel()
    dt, every, end = scene.dt, 500, 6000
    out = tmp_path / "run"
    full = runner.simulate(scene, end * dt, out=out, every=every * dt, progress=False)
    sim = full.sim
    assert int(np.sum(np.asarray(full.state.hops) < 32)) > 300  # a thrombus, linked
    reference = {p.name: io.read_state(p) for p in io.snapshot_files(out)}
    stored = io.read_capacities(out / "snapshots" / "000002500.h5")
    assert stored == tuple(sim.capacities(full.carry))
    fresh = sim.capacities(sim.init(state=reference["000002500.h5"]))
    assert fresh.pairs != stored[0]  # what a restart sized afresh would have used
    observed = list(full.observables)
    for killed_at in (4000, 2500):
        for p in io.snapshot_files(out):
            if int(p.stem) > killed_at:
                p.unlink()
        resumed = runner.simulate(
            scene, end * dt, out=out, every=every * dt, progress=False, restart=True
        )
        assert_same_state(full.state, resumed.state)
        assert sim.capacities(resumed.carry) == sim.capacities(full.carry)
        for name, state in reference.items():
            assert_same_state(state, io.read_state(out / "snapshots" / name))
        assert resumed.observables == observed
        assert resumed.events == full.events


def test_reobserve_gives_a_run_the_measures_it_lacked_and_refuses_foreign_snapshots(tmp_path):
    """A run's rows with one measure taken away get it back from the snapshots, the same as
    the run measured it; a row that disagrees with its snapshot stops it, writing nothing."""
    scene = clotting_vessel()  # counted at once (persist 0), so that 400 steps hold a thrombus
    scene = scene.replace(platelets=dataclasses.replace(scene.platelets, persist=0.0))
    out = tmp_path / "run"
    full = runner.simulate(scene, 400 * scene.dt, out=out, every=100 * scene.dt, progress=False)
    assert full.observables[-1]["thrombus"] > 0 and full.observables[-1]["packing"] is not None
    series = out / "observables.json"
    lacking = [{k: v for k, v in r.items() if k != "packing"} for r in full.observables]
    series.write_text(json.dumps(lacking))
    assert runner.reobserve(out) == full.observables
    assert json.loads(series.read_text()) == full.observables
    lacking[2]["thrombus"] += 1
    series.write_text(json.dumps(lacking))
    with pytest.raises(ValueError, match="thrombus = .* step 200"):
        runner.reobserve(out)
    assert json.loads(series.read_text()) == lacking


def test_grown_lists_survive_the_snapshot(tmp_path):
    """A run whose lists grew restarts with the grown sizes (and the same pairs)."""
    scene = clotting_vessel()
    sim = build(scene)
    carry = sim.init()
    pairs, pp = sim.allocate(carry.state, 4, 8)  # as after an overflow of each list
    grown = carry._replace(pairs=pairs, platelet_pairs=pp)
    sizes = sim.capacities(grown)
    assert sizes != sim.capacities(carry)
    path = io.write_snapshot(tmp_path, grown.state, scene, capacities=sizes)
    restored = sim.init(state=io.read_state(path), capacities=io.read_capacities(path))
    assert sim.capacities(restored) == sizes
    for name in ("i", "j", "i_in", "j_in"):
        assert np.array_equal(getattr(restored.pairs, name), getattr(grown.pairs, name)), name
    for name in ("members", "i", "j"):
        a, b = getattr(restored.platelet_pairs, name), getattr(grown.platelet_pairs, name)
        assert np.array_equal(a, b), name
    assert not restored.pairs.overflow and not restored.platelet_pairs.overflow
    # a snapshot written without sizes (an older run) restarts with lists sized afresh
    old = io.write_snapshot(tmp_path / "old", grown.state, scene)
    assert io.read_capacities(old) is None


def test_snapshots_and_trajectories_carry_units_and_kind_names(tmp_path):
    """Every dataset says its units, every snapshot what its kind codes mean; a file
    written before these attributes reads the same."""
    scene = poiseuille()
    runner.simulate(scene, 2 * scene.dt, out=tmp_path, every=scene.dt, progress=False)
    names = [KIND_NAMES[code] for code in range(len(KIND_NAMES))]
    snapshot = tmp_path / "snapshots" / "000000002.h5"
    with h5py.File(tmp_path / "trajectory.h5", "r") as traj, h5py.File(snapshot, "r") as snap:
        assert list(traj.attrs["kind_names"]) == names
        groups = [snap, *traj["snapshots"].values()]
        for g in groups:
            assert list(g.attrs["kind_names"]) == names
            assert {name: g[name].attrs["units"] for name in ("x", "v", "rho", "p")} == {
                "x": "m",
                "v": "m/s",
                "rho": "kg/m^3",
                "p": "Pa",
            }
            assert all("units" in g[name].attrs for name in g), sorted(g)
        assert len(groups) == 4
    state = io.read_state(snapshot)
    with h5py.File(snapshot, "r+") as f:  # as written before the attributes
        del f.attrs["kind_names"]
        for name in f:
            del f[name].attrs["units"]
    assert_same_state(state, io.read_state(snapshot))
    assert io.write_trajectory(tmp_path).exists()


def test_a_run_killed_after_its_last_snapshot_gets_its_last_row_on_restart(tmp_path):
    """Killed between the last snapshot and the observables written after it, a restart
    has no step left to run and still writes the missing row."""
    import json

    scene = poiseuille()
    kw = {"out": tmp_path, "every": 2 * scene.dt, "progress": False}
    runner.simulate(scene, 4 * scene.dt, **kw)
    series = tmp_path / "observables.json"
    rows = json.loads(series.read_text())
    series.write_text(json.dumps(rows[:-1]))  # as the kill left it
    runner.simulate(scene, 4 * scene.dt, restart=True, **kw)
    assert json.loads(series.read_text()) == rows
