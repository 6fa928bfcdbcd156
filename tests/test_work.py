"""Work that cannot finish is refused before anything is built, and every option acts or
is refused: the same checks from the command line, a scene file and Python."""

import json
import math

import pytest

from sphjax import cli, scenes
from sphjax.running import runner, work
from sphjax.scene import SceneError

SCENE = scenes.poiseuille(10)


def _refusal(capsys, argv) -> str:
    assert cli.main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_a_run_of_too_many_steps_is_refused_with_the_numbers_and_the_option(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["run", "vessel", "--t-end", "1e3", "--out", str(out), "--check"]
    message = _refusal(capsys, argv)
    steps = round(1e3 / scenes.vessel().dt)
    assert f"{steps:.3g} time steps" in message and "--max-steps" in message
    assert cli.main([*argv, "--max-steps", "inf", "--max-outputs", "inf"]) == 0
    size = json.loads(capsys.readouterr().out)
    assert size["check"] == "ok" and size["steps"] == steps and size["members"] == 1
    assert not out.exists()  # --check writes nothing


@pytest.mark.parametrize(
    "name, limits, words",
    [
        ("particles", work.Limits(particles=100), "particles, beyond the limit of 100"),
        ("memory", work.Limits(memory=1e5), "GB of memory, beyond the limit of 0.0001 GB"),
        ("outputs", work.Limits(outputs=3), "outputs (snapshots), beyond the limit of 3"),
    ],
)
def test_each_limit_is_told_with_its_option(name, limits, words):
    with pytest.raises(SceneError, match=f"--max-{name}") as info:
        work.check(SCENE, 100 * SCENE.dt, 2 * SCENE.dt, limits=limits)
    assert words in str(info.value)


def test_the_estimate_counts_the_layout_it_will_build_from_above():
    from sphjax.running.simulation import build

    assert work.particles(SCENE) == len(build(SCENE).layout.x)
    vessel = scenes.vessel(dx=2e-6, dt=None, stenosis=0.3)
    built = len(build(vessel).layout.x)
    assert built <= work.particles(vessel) <= 1.1 * built


def test_an_end_time_below_one_step_is_refused_not_rounded_up():
    dt = SCENE.dt
    with pytest.raises(SceneError, match="below one time step"):
        runner.plan(SCENE, 0.5 * dt)
    with pytest.raises(SceneError, match="every = .* below one time step"):
        runner.plan(SCENE, 10 * dt, every=0.4 * dt)
    assert runner.plan(SCENE, dt)["steps"] == 1
    with pytest.raises(SceneError, match="beyond t_end"):
        runner.plan(SCENE, 10 * dt, every=1e308)


def test_a_seed_count_beyond_the_limit_is_refused_before_the_seeds_are_made(capsys):
    message = _refusal(capsys, ["sweep", "vessel", "--re", "0.01", "--seeds", "1000000000"])
    assert "1e+09 members" in message and "--max-members" in message


@pytest.mark.parametrize(
    "argv, words",
    [
        (["run", "vessel", "--no-platelets", "--tau-act", "0.01"], "drop tau_act"),
        (["run", "vessel", "--no-platelets", "--paper-rules"], "drop paper_rules"),
        (["sweep", "vessel", "--re", "0.01", "--process-id", "1"], "add --distributed"),
        (["sweep", "vessel", "--re", "0.01", "0.01"], "names a Reynolds number twice"),
        (["fit", "--targets", "{t}", "--optimizer", "cma", "--lr", "0.1"], "does not use --lr"),
        (["ensemble", "{r}", "{r}", "--out", "{d}/e.json"], "the same run"),
        (["ensemble", "{r}", "--window", "2", "1", "--out", "{d}/e.json"], "reversed"),
    ],
)
def test_an_option_that_would_do_nothing_or_contradicts_is_refused(tmp_path, capsys, argv, words):
    targets = {"series": [{"re": 0.01, "times": [1e-3], "heights": [1e-6]}], "fit": {"K_ad": 9e9}}
    (tmp_path / "t.json").write_text(json.dumps(targets))
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "observables.json").write_text("[]")
    where = {"t": tmp_path / "t.json", "r": tmp_path / "r", "d": tmp_path}
    argv = [a.format(**where) for a in argv]
    if argv[0] in ("run", "sweep"):
        argv += ["--check", "--out", str(tmp_path / "out")]
    assert words in _refusal(capsys, argv)


def test_the_python_api_refuses_what_the_command_line_refuses(tmp_path):
    with pytest.raises(SceneError, match="pick one"):
        runner.simulate(SCENE, SCENE.dt, out=tmp_path / "a", restart=True, overwrite=True)
    with pytest.raises(SceneError, match="give out"):
        runner.simulate(SCENE, SCENE.dt, overwrite=True)
    with pytest.raises(SceneError, match="drop tau_act"):
        scenes.vessel(platelet_density=None, tau_act=0.01)
    with pytest.raises(SceneError, match="no platelets"):
        SCENE.replace(params=SCENE.params._replace(tau_act=0.01))
    assert not (tmp_path / "a").exists()


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: scenes.vessel(re="0.03"), "re"),
        (lambda: scenes.vessel(dx=[2e-6]), "dx"),
        (lambda: scenes.vessel(paper_rules=1), "paper_rules"),
        (lambda: scenes.poiseuille(resolution=10.0), "resolution"),
        (lambda: scenes.poiseuille(10, skin=True), "skin"),
        (lambda: runner.simulate(SCENE, "1e-3"), "t_end"),
        (lambda: runner.simulate(SCENE, SCENE.dt, progress="no"), "progress"),
    ],
    ids=["re a string", "dx a list", "a switch 1", "resolution 10.0", "skin a bool", "t_end", "p"],
)
def test_a_python_argument_of_the_wrong_type_is_named_at_the_boundary(call, name):
    with pytest.raises(SceneError) as info:
        call()
    assert f"{name} must be of type" in str(info.value) or f"{name}=" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_an_unknown_scene_option_is_named_with_the_known_ones():
    with pytest.raises(SceneError, match="unknown option.*'sknn'.*skin"):
        scenes.poiseuille(10, sknn=0.5)
    assert math.isfinite(scenes.poiseuille(10, skin=0.5).dt)
