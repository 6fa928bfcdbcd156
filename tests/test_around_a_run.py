"""What a user sees around a run: ``--set``, the progress bar and the snapshot's legend."""

import io
import sys
import types
from typing import NamedTuple

import numpy as np
import pytest

from sphjax import cli, scenes
from sphjax.analysis import plot
from sphjax.cli import scene_args
from sphjax.running import runner
from sphjax.running.simulation import build

QUICK_VESSEL = ["run", "vessel", "--quick", "--t-end", "1e-5", "--quiet"]


def test_set_reaches_the_vessel_before_its_dt():
    """K_ad is a vessel keyword: the run's scene has it, and the dt its spring limit gives
    (the scene ``sphjax run`` builds from its flags; writing it is the plain run's path)."""
    args = cli.parser().parse_args([*QUICK_VESSEL, "--set", "K_ad=5e9"])
    scene = scene_args._vessel_scene(args)
    assert scene.params.K_ad == 5e9
    made = scenes.vessel(re=cli.QUICK["re"], dx=cli.QUICK["dx"], K_ad=5e9)
    assert scene.dt == made.dt != scenes.vessel(re=cli.QUICK["re"], dx=cli.QUICK["dx"]).dt


@pytest.mark.parametrize(
    "setting, why",
    [("K_zz=5e9", "no Params field 'K_zz'"), ("K_ad=inf", "'inf' is not a finite number")],
)
def test_set_refuses_a_bad_name_or_value_listing_the_names(tmp_path, capsys, setting, why):
    out = tmp_path / "run"
    assert cli.main([*QUICK_VESSEL, "--set", setting, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert why in err and "K_ad K_ag d_ad d_ag r0" in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_set_refuses_a_value_given_twice(tmp_path, capsys):
    argv = [*QUICK_VESSEL, "--tau-act", "1e-3", "--set", "tau_act=2e-3", "--out", str(tmp_path)]
    assert cli.main(argv) == 2
    assert "--tau-act and by --set tau_act" in capsys.readouterr().err


def test_set_replaces_a_params_field_the_scene_takes_no_keyword_for():
    args = cli.parser().parse_args(["run", "couette", "--set", "wall_velocity=1e-5"])
    assert scene_args._other_scene(args).params.wall_velocity == 1e-5


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_bar_is_hidden_in_a_pipe_unless_in_jupyter(monkeypatch):
    assert runner.progress_bar(10, 0, True, "run").disable  # pytest's stderr is no terminal
    monkeypatch.setitem(sys.modules, "ipykernel.zmqshell", types.ModuleType("zmqshell"))
    assert not runner.progress_bar(10, 0, True, "run").disable
    assert runner.progress_bar(10, 0, False, "run").disable


def test_bar_says_compiling_then_the_time_and_height(monkeypatch):
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    bar = runner.progress_bar(10, 0, True, "vessel", compiling=True)
    assert "vessel (compiling)" in term.getvalue()
    bar.mininterval = 0  # draw at every update (a chunk of steps takes longer)
    bar.update(5)
    runner.report(bar, "vessel", [{"t": 2e-3, "robust_height": 3e-6}])
    assert "vessel: " in term.getvalue().split("\r")[-1]
    assert "t 2.000 ms, height 3.00 µm" in term.getvalue()
    bar.update(5)
    runner.report(bar, "vessel x2", [{"t": 4e-3, "robust_height": h} for h in (1e-6, 3e-6)])
    bar.close()
    assert "height 1.00-3.00 µm" in term.getvalue()


class Clock(NamedTuple):
    """A stand-in for a carry: its state's time advances 1 µs a step."""

    state: types.SimpleNamespace


def test_a_long_chunk_moves_its_bar_in_pieces(monkeypatch):
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    bar = runner.progress_bar(5000, 0, True, "vessel", compiling=True)
    bar.mininterval = 0  # draw at every update
    taken = []

    def advance(carry, params, m):
        taken.append(m)
        return Clock(types.SimpleNamespace(t=carry.state.t + m * 1e-6))

    start = Clock(types.SimpleNamespace(t=0.0))
    end = runner.in_pieces(advance, start, None, 5000, bar, "vessel")
    assert taken == [1666, 1667, 1667] and runner.PROGRESS_STEPS < 5000 / 2
    assert end.state.t == pytest.approx(5e-3) and bar.n == 5000
    for shown in ("t 1.666 ms", "t 3.333 ms", "t 5.000 ms"):  # after each piece
        assert shown in term.getvalue()
    assert "vessel: " in term.getvalue().split("\r")[-1]  # compiled by the first piece


def test_a_run_shows_each_output_on_its_bar(monkeypatch):
    term = Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    scene = scenes.poiseuille(10)
    runner.simulate(scene, 2 * scene.dt, every=scene.dt)
    text = term.getvalue()
    assert "poiseuille (compiling)" in text
    assert f"t {2e3 * scene.dt:.3f} ms" in text and "height" not in text


def test_snapshot_legend_names_the_kinds_shown():
    sim = build(scenes.vessel(dx=2e-6))
    state = sim.initial_state()
    platelets = np.flatnonzero(np.asarray(state.platelet) & (np.asarray(state.kind) == 0))
    state = state._replace(activation=state.activation.at[platelets[::2]].set(1.0))
    legend = plot.snapshot(state, sim.layout).get_legend()
    labels = [t.get_text() for t in legend.get_texts()]
    assert labels == ["wall", "injury", "plasma", "platelet, resting", "platelet, activated"]
    channel = build(scenes.poiseuille(10))
    legend = plot.snapshot(channel.initial_state(), channel.layout).get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["wall", "plasma"]
