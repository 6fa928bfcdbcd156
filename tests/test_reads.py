"""Every file sphjax reads is checked before anything is compiled: a fault is one line,
exit 2, naming the file and what is wrong, and an echoed input is cut to a readable
length."""

import json
import shutil

import h5py
import pytest

from sphjax import cli
from sphjax.analysis import fit
from sphjax.running import simulation

RUN = ["run", "poiseuille", "--resolution", "10", "--t-end", "0.01", "--every", "0.005"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny run directory (copied by each test that damages it)."""
    out = tmp_path_factory.mktemp("finished") / "run"
    assert cli.main([*RUN, "--out", str(out), "--quiet"]) == 0
    return out


def _refusal(capsys, argv) -> str:
    capsys.readouterr()
    assert cli.main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize(
    "name, text, words",
    [
        ("scene.json", '{"name": "poiseuille", "geom', "cannot be read"),
        ("scene.json", "[1, 2]", "it is not a scene"),
        ("observables.json", '[{"t": 0.0, "step": 0}, {"t"', "cannot be read"),
        ("observables.json", '[{"t": "zero", "step": 0}]', "output rows"),
    ],
)
def test_a_damaged_file_of_a_run_is_refused_on_restart(
    finished, tmp_path, capsys, name, text, words
):
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    (out / name).write_text(text)
    message = _refusal(capsys, [*RUN, "--out", str(out), "--restart", "--t-end", "0.02"])
    assert str(out / name) in message and words in message
    assert (out / name).read_text() == text


@pytest.mark.parametrize(
    "text, words",
    [
        ("run = 5\n", "run must be a table"),
        ("[run]\nt_end = 'soon'\n", "[run] t_end must be a positive finite time"),
        ('name = "poiseuille"\n[geometry\n', "not a valid TOML scene"),
        ("\xff\xfe", "cannot read a scene file"),
        ("name = 5\ngeometry = {}\nnumerics = {}\nscales = {}\nparams = {}\n", "name must be"),
    ],
)
def test_a_bad_scene_file_is_refused_naming_it(tmp_path, capsys, text, words):
    path = tmp_path / "scene.toml"
    path.write_bytes(text.encode("latin-1"))
    message = _refusal(capsys, ["run", "--config", str(path), "--check", "--out", str(tmp_path)])
    assert str(path) in message and words in message


def test_animate_of_a_run_without_snapshots_or_a_file_of_another_kind(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    with h5py.File(empty / "trajectory.h5", "w") as f:
        f.create_group("snapshots")
        f.attrs["scene"] = "{}"
    message = _refusal(capsys, ["animate", str(empty), "--out", str(tmp_path / "a.gif")])
    assert "holds no snapshot" in message
    (tmp_path / "notes.h5").write_text("not HDF5")
    message = _refusal(capsys, ["animate", str(tmp_path / "notes.h5"), "--quiet"])
    assert "is not a sphjax trajectory" in message and "notes.h5" in message
    assert not (tmp_path / "a.gif").exists()


def test_ensemble_refuses_a_file_a_run_without_platelets_and_damaged_observables(
    finished, tmp_path, capsys
):
    out = str(tmp_path / "e.json")
    message = _refusal(capsys, ["ensemble", str(finished / "trajectory.h5"), "--out", out])
    assert "not run directories" in message and "trajectory.h5" in message
    message = _refusal(capsys, ["ensemble", str(finished), "--out", out])
    assert "without platelets" in message
    damaged = tmp_path / "run"
    shutil.copytree(finished, damaged)
    (damaged / "observables.json").write_text('{"t": [0.0]}')
    message = _refusal(capsys, ["ensemble", str(damaged), "--out", out])
    assert "observables.json" in message and "output rows" in message


def test_a_trajectory_given_where_a_run_directory_is_expected_is_refused(finished, capsys):
    target = str(finished / "trajectory.h5")
    message = _refusal(capsys, [*RUN, "--out", target, "--restart", "--check"])
    assert "is a file" in message and target in message


@pytest.mark.parametrize("times", [[2e-3, 1e-3], [1e-3, 1e-3]], ids=["unsorted", "repeated"])
def test_fit_targets_with_unsorted_or_repeated_times_are_refused_before_compiling(
    tmp_path, capsys, monkeypatch, times
):
    def compiles(*args, **kwargs):
        raise AssertionError("a scene was built")

    monkeypatch.setattr(simulation, "build", compiles)
    monkeypatch.setattr(fit, "build", compiles)
    targets = {
        "series": [{"re": 0.01, "times": times, "heights": [1e-6, 2e-6]}],
        "fit": {"K_ad": 9e9},
        "scene": {"dx": 2e-6},
    }
    path = tmp_path / "t.json"
    path.write_text(json.dumps(targets))
    message = _refusal(capsys, ["fit", "--targets", str(path), "--out", str(tmp_path / "f.json")])
    assert str(path) in message and "strictly increasing" in message
    assert not (tmp_path / "f.json").exists()


def test_a_refusal_that_echoes_a_huge_input_stays_a_readable_line(tmp_path, capsys):
    huge = "9" * 10_000_000 + "x"
    argv = ["run", "vessel", "--set", f"K_ad={huge}", "--check", "--out", str(tmp_path / "o")]
    message = _refusal(capsys, argv)
    assert len(message) <= cli.MESSAGE + len("sphjax: ")
    assert message.startswith("sphjax: --set K_ad=999") and "NAME=VALUE" in message
    times = {"re": 0.01, "times": [1.0] * 2_000_000, "heights": [0.0] * 2_000_000}
    path = tmp_path / "t.json"
    path.write_text(json.dumps({"series": [times], "fit": {"K_ad": 9e9}}))
    message = _refusal(capsys, ["fit", "--targets", str(path)])
    assert len(message) <= cli.MESSAGE + len("sphjax: ") and "strictly increasing" in message
