"""Scenes survive TOML exactly, and a run directory's scene.toml re-makes the run."""

import tomllib

import h5py
import numpy as np
import pytest

from sphjax import cli, scenes
from sphjax.running import config, io, rundir, runner
from sphjax.running.runner import simulate
from sphjax.scene import SceneError

SCENES = [
    scenes.vessel(),
    scenes.vessel(re=0.1, dx=2e-6, dt=None, platelet_density=None, kernel="cubic", h_ratio=1.3),
    scenes.vessel(smoothing=2e-7, seed=3, integrator="euler", dtype="float32"),
    scenes.vessel(dx=2e-6, stenosis=0.5, stenosis_eccentricity=1.0),
    scenes.poiseuille(10),
    scenes.couette(16, velocity=2e-5),
    scenes.taylor_green(16),
]


@pytest.mark.parametrize("scene", SCENES, ids=lambda s: s.name)
def test_round_trip_is_exact(scene, tmp_path):
    path = config.save(tmp_path / "scene.toml", scene)
    assert config.load(path) == scene
    # the JSON stored in every snapshot reads back through the same path
    assert config.from_dict(io.json.loads(rundir.scene_json(scene))) == scene


def test_resolved_table_and_units():
    scene = scenes.vessel(dx=2e-6, dt=None)
    text = config.dumps(scene, run={"t_end": 0.01})
    data = tomllib.loads(text)
    assert data["resolved"]["dt"] == scene.dt and data["resolved"]["c0"] == scene.c0
    assert data["run"] == {"t_end": 0.01}
    assert "dx = 2e-06  # m" in text and "K_ad = 9000000000.0  # 1/s^2" in text
    assert "dt" not in data["numerics"]  # None: chosen from the limits when loaded


def test_params_override_arrays():
    scene = scenes.vessel()
    params = scene.params._replace(K_ad=np.float64(1e9)).asarrays()
    loaded = config.loads(config.dumps(scene, params))
    assert loaded.params.K_ad == 1e9 and loaded.params.body_force == (0.0, 0.0)


@pytest.mark.parametrize(
    "text, match",
    [
        (
            'name = "x"\n[geometry]\nlenght = 1.0\n',
            r"unknown key\(s\) \['lenght'\] in \[geometry\]",
        ),
        ('name = "x"\n[geometry]\nlength = 1e-3\nwidth = 1e-3\n', "the scene has no 'numerics'"),
        ("name = ", "not a valid TOML scene"),
        ('name = "x"\ncolour = 1\n', "unknown key"),
    ],
)
def test_bad_files_say_what_to_change(text, match):
    with pytest.raises(SceneError, match=match):
        config.loads(text)


def _short_run(directory):
    scene = scenes.poiseuille(10)
    dt = scene.dt
    return scene, simulate(scene, 4 * dt, out=directory, every=2 * dt, progress=False)


def test_run_directory_holds_its_scene(tmp_path, monkeypatch):
    scene, first = _short_run(tmp_path / "a")
    toml = tmp_path / "a" / "scene.toml"
    assert config.load(toml) == scene
    assert config.run_settings(toml) == {"t_end": 4 * scene.dt, "every": 2 * scene.dt}
    assert (tmp_path / "a" / "trajectory.xdmf").exists()
    calls = []

    def fake(scene, t_end, **kw):
        calls.append((scene, t_end, kw))
        kw["out"].mkdir()
        return first

    monkeypatch.setattr(runner, "simulate", fake)
    assert cli.main(["run", "--config", str(toml), "--out", str(tmp_path / "b"), "--quiet"]) == 0
    ((again, t_end, kw),) = calls
    assert again == scene and t_end == 4 * scene.dt and kw["every"] == 2 * scene.dt


@pytest.mark.slow
def test_run_directory_remakes_the_run(tmp_path):
    scene, first = _short_run(tmp_path / "a")
    toml = str(tmp_path / "a" / "scene.toml")
    assert cli.main(["run", "--config", toml, "--out", str(tmp_path / "b"), "--quiet"]) == 0
    with h5py.File(tmp_path / "b" / "trajectory.h5") as f:
        last = f["snapshots"][sorted(f["snapshots"])[-1]]
        # same scene, same steps, same program: the rerun repeats the run bit for bit
        np.testing.assert_array_equal(last["x"][...], np.asarray(first.state.x))
        assert len(f["snapshots"]) == 3


def test_config_refuses_scene_options(tmp_path, capsys):
    toml = config.save(tmp_path / "s.toml", scenes.poiseuille(10))
    assert cli.main(["run", "--config", str(toml), "--re", "0.1", "--out", str(tmp_path)]) == 2
    assert "drop --re" in capsys.readouterr().err
