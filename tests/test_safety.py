"""Failures are loud and lossless: the guard names where the run broke, output stays readable.

The unstable case is Poiseuille at 10 particles across with dt = 5x the viscous limit
0.125 h^2 / nu: explicit diffusion at that step amplifies the shortest lattice mode every
step (measured boundary ~2.5x, results/stability.json), so the run blows up within ~20 steps.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphjax import runner, scenes
from sphjax.scene import SceneError, limits
from sphjax.simulation import NonFiniteError, build

ROOT = Path(__file__).resolve().parents[1]


def unstable_poiseuille():
    limit = limits(scenes.poiseuille(10))["viscous"]
    return scenes.poiseuille(10, dt=5 * limit, force=True)


def test_unstable_dt_stops_with_where_and_what(tmp_path):
    scene = unstable_poiseuille()
    with pytest.raises(NonFiniteError) as info:
        runner.simulate(scene, 400 * scene.dt, out=tmp_path, every=4 * scene.dt, progress=False)
    err = info.value
    text = str(err)
    assert f"step {err.step}" in text and "particle" in text and "(fluid)" in text
    assert err.kind == "fluid" and err.quantity == "velocity" and 0 <= err.particle
    assert err.t == pytest.approx(err.step * scene.dt, rel=1e-12)
    assert 4 < err.step < 400
    # the last sound state is one step earlier and really is below the sound speed
    last = err.last_state
    assert int(last.step) == err.step - 1
    assert np.max(np.linalg.norm(np.asarray(last.v), axis=1)) < scene.c0
    # everything written before is complete and readable with plain h5py; no stray files
    snaps = sorted((tmp_path / "snapshots").glob("*"))
    assert snaps and all(p.suffix == ".h5" for p in snaps)
    for p in snaps:
        with h5py.File(p, "r") as f:
            assert np.all(np.isfinite(f["x"][...])) and int(f.attrs["step"]) < err.step
    with h5py.File(tmp_path / "trajectory.h5", "r") as f:
        assert sorted(f["snapshots"]) == [p.stem for p in snaps]
        assert "scene" in f.attrs
    record = json.loads((tmp_path / "error.json").read_text())
    assert record["step"] == err.step and record["quantity"] == "velocity"
    rows = json.loads((tmp_path / "observables.json").read_text())
    assert rows[-1]["step"] == int(Path(snaps[-1]).stem)


def test_a_long_chunk_stops_at_its_first_unsound_step():
    # the compiled loop stops stepping once the state is unsound, so a chunk of 400 steps
    # ends at the failing step (not 400 steps of garbage), and advance names that step
    scene = unstable_poiseuille()
    sim = build(scene)
    carry, params = sim.init(), sim.params()
    with pytest.raises(NonFiniteError) as info:
        sim.advance(carry, params, 400)
    err = info.value
    assert 4 < err.step < 400 and int(err.last_state.step) == err.step - 1
    ended = sim._advance()(carry, params, 400).state
    assert int(ended.step) == err.step
    assert np.max(np.linalg.norm(np.asarray(err.last_state.v), axis=1)) < scene.c0


def test_nan_parameter_names_the_non_finite_quantity():
    sim = build(scenes.poiseuille(10))
    carry = sim.init()
    with pytest.raises(NonFiniteError, match="non-finite velocity at step 1 ") as info:
        sim.advance(carry, sim.params(body_force=(math.nan, 0.0)), 50)
    assert info.value.kind == "fluid" and info.value.step == 1


def _cli(*args, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "sphjax.cli", "run", "poiseuille", "--resolution", "10"]
    cmd += [*args, "--out", str(tmp_path / "run"), "--quiet"]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)


def test_cli_refuses_unstable_dt(tmp_path):
    res = _cli("--dt", "1", tmp_path=tmp_path)
    assert res.returncode == 2
    assert "exceeds the" in res.stderr and "stability limit" in res.stderr
    assert "--force" in res.stderr and "Traceback" not in res.stderr


def test_cli_force_runs_then_fails_cleanly(tmp_path):
    res = _cli("--dt", "1", "--force", "--t-end", "200", tmp_path=tmp_path)
    assert res.returncode == 3, res.stderr[-2000:]
    assert "at step" in res.stderr and "particle" in res.stderr
    assert "Traceback" not in res.stderr
    with h5py.File(tmp_path / "run" / "trajectory.h5", "r") as f:
        assert "000000000" in f["snapshots"]


def test_a_state_of_another_scene_is_refused():
    small, large = build(scenes.poiseuille(10)), build(scenes.poiseuille(20))
    with pytest.raises(SceneError, match="same scene"):
        large.init(state=small.initial_state())
