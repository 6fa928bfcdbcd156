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
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sphjax import scenes
from sphjax.running import config, runner
from sphjax.running.simulation import NonFiniteError, UnphysicalError, build, failure, healthy
from sphjax.running.sweep import batched, re_sweep
from sphjax.scene import SceneError, limits
from sphjax.state import FLUID, WALL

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


def test_a_long_chunk_stops_at_its_first_failed_step():
    # the compiled loop stops stepping once the state is unhealthy, so a chunk of 400 steps
    # ends at the failing step (not 400 steps of garbage), and advance names that step
    scene = unstable_poiseuille()
    sim = build(scene)
    carry, params = sim.init(), sim.params()
    with pytest.raises(NonFiniteError) as info:
        sim.advance(carry, params, 400)
    err = info.value
    assert 4 < err.step < 400 and int(err.last_state.step) == err.step - 1
    ended = sim.loop()(carry, params, 400).state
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


def test_vessel_going_unstable_stops_on_its_density(tmp_path):
    """The vessel at Re 1, dx = 2 um, goes unstable at the dt its c0 gives (c0 = 4.42 m/s
    from its pressure drop, dt = 2.26e-7 s from the acoustic limit): its densest particle
    passes 10 % at step ~480 (t = 0.11 ms), while every speed stays below a tenth of c0;
    left running it lost 44 % of its fluid. The density guard stops it there, names the
    cure, and a restart with the limit raised continues the run (the guards change no value).
    """
    scene = scenes.vessel(re=1, dx=2e-6, dt=None)
    dt, rho0 = scene.dt, scene.fluid.rho0
    with pytest.raises(UnphysicalError) as info:
        runner.simulate(scene, 600 * dt, out=tmp_path, every=300 * dt, progress=False)
    err = info.value
    assert isinstance(err, NonFiniteError)
    assert err.quantity == "density" and err.kind == "fluid" and 300 < err.step < 600
    assert err.limit == 0.1 < err.value
    text = str(err)
    assert f"step {err.step}" in text and f"particle {err.particle} (fluid)" in text
    assert "density deviation" in text and "Re 1," in text and "c0 = 4.42 m/s" in text
    assert "reduce dt" in text and "Numerics.max_density_deviation" in text
    last = err.last_state  # one step earlier, within the limit
    assert int(last.step) == err.step - 1
    fluid = np.asarray(last.kind) == FLUID
    assert np.max(np.abs(np.asarray(last.rho)[fluid] / rho0 - 1)) <= 0.1
    assert np.max(np.linalg.norm(np.asarray(last.v), axis=1)) < 0.1 * scene.c0
    record = json.loads((tmp_path / "error.json").read_text())
    assert record["quantity"] == "density" and record["step"] == err.step
    looser = scenes.vessel(re=1, dx=2e-6, dt=None, max_density_deviation=2.0)
    resumed = runner.simulate(
        looser, 600 * dt, out=tmp_path, every=300 * dt, progress=False, restart=True
    )
    assert int(resumed.state.step) == 600 and not (tmp_path / "error.json").exists()


def test_the_guard_flags_a_hand_made_state():
    sim = build(scenes.vessel(re=0.03, dx=2e-6, dt=None))
    state, limits, lay = sim.initial_state(), sim.guard, sim.layout
    rho0 = sim.scene.fluid.rho0
    assert limits.max_deviation == 0.1 and limits.count == 650 and limits.max_change == 0.05
    assert bool(healthy(state, limits))
    fluid = np.flatnonzero(np.asarray(state.kind) == FLUID)
    k = int(fluid[17])
    for ratio in (1.12, 0.88):  # denser or rarer than rho0 by 12 %
        bad = state._replace(rho=state.rho.at[k].set(ratio * rho0))
        assert not bool(healthy(bad, limits))
        assert bool(healthy(bad, limits._replace(max_deviation=0.2)))
        err = failure(bad, limits, sim.scene)
        assert isinstance(err, UnphysicalError) and err.quantity == "density"
        assert err.particle == k and err.value == pytest.approx(0.12)
        assert "density deviation 12 %" in str(err) and "Re 0.03" in str(err)
    wall = int(np.flatnonzero(np.asarray(state.kind) == WALL)[0])  # not a fluid density
    assert bool(healthy(state._replace(rho=state.rho.at[wall].set(1.5 * rho0)), limits))
    # the vessel's fluid: 40 particles (6 %) pushed into the lower wall, or 30 (4.6 %)
    below = lay.y_lo - 0.5 * sim.scene.numerics.dx
    for lost, sound in ((40, False), (30, True)):
        moved = state._replace(x=state.x.at[fluid[:lost], 1].set(below))
        assert bool(healthy(moved, limits)) is sound
    moved = state._replace(x=state.x.at[fluid[:40], 1].set(below))
    err = failure(moved, limits)
    assert isinstance(err, UnphysicalError) and err.quantity == "occupancy"
    assert err.particle == int(fluid[0]) and err.value == pytest.approx(-40 / 650)
    assert "610 fluid particles in the vessel" in str(err)
    # the batched check is the same function over the members
    states = jax.tree.map(lambda a, b: jnp.stack([a, b]), state, moved)
    assert jax.vmap(lambda s: healthy(s, limits))(states).tolist() == [True, False]


def test_a_sweep_member_going_unstable_stops_on_its_density():
    scene, params_b = re_sweep([1.0], dx=2e-6, dt=None)
    bat = batched(scene)
    with pytest.raises(UnphysicalError) as info:
        bat.advance(bat.init(params_b), params_b, 600)
    err = info.value
    assert err.quantity == "density" and 300 < err.step < 600 and "Re 1," in str(err)
    assert any("sweep member 0" in note for note in err.__notes__)


@pytest.mark.parametrize("value", [0.0, -0.1, math.nan])
def test_a_guard_limit_must_be_positive(value):
    with pytest.raises(SceneError, match="max_density_deviation must be a fraction > 0"):
        scenes.vessel(dx=2e-6, dt=None, max_density_deviation=value)
    with pytest.raises(SceneError, match="max_occupancy_change must be a fraction > 0"):
        scenes.vessel(dx=2e-6, dt=None, max_occupancy_change=value)


def test_guard_limits_round_trip_through_the_scene_file():
    scene = scenes.vessel(
        dx=2e-6, dt=None, max_density_deviation=0.2, max_occupancy_change=math.inf
    )
    back = config.loads(config.dumps(scene))
    assert back == scene and back.numerics.max_occupancy_change == math.inf
