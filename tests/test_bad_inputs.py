"""Every bad input of ``experiments/red_team.py`` is refused before anything runs.

The table is the experiment's (one list of cases); here each case runs in this process:
the command line through ``cli.main``, the Python snippets against the same small
vessel. A case passes when the exit code is the expected one, the last line of the
message names the field, and every foreign file in its directory survives. The cases
that simulate before they are stopped (``runs``) are left to the experiment and to
tests/test_safety.py.
"""

import importlib.util
import sys
import textwrap
from pathlib import Path

import pytest

from sphjax import cli
from sphjax.cli import scene_args
from sphjax.scene import SceneError

SPEC = importlib.util.spec_from_file_location(
    "red_team", Path(__file__).parent.parent / "experiments" / "red_team.py"
)
red_team = importlib.util.module_from_spec(SPEC)
sys.modules["red_team"] = red_team
SPEC.loader.exec_module(red_team)

CASES = [c for c in red_team.CASES if not c.runs]


def _run(case, where: dict) -> int:
    if case.python:
        code = textwrap.dedent(red_team.API).format(code=case.python)
        try:
            exec(compile(code, case.name, "exec"), {"__name__": "case"})
        except SystemExit as stop:
            return stop.code
        return 0
    try:
        return cli.main([a.format(**where) for a in case.argv])
    except SystemExit as stop:  # argparse's refusal
        return stop.code


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_is_refused_with_the_field_named(case, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    where = red_team.prepare(tmp_path, case)
    before = red_team.files(tmp_path)
    rc = _run(case, where)
    lines = capsys.readouterr().err.strip().splitlines()
    assert rc == case.rc, lines
    assert lines and case.words in lines[-1], lines
    assert before <= red_team.files(tmp_path)


def test_the_scene_options_reach_the_scene():
    args = cli.parser().parse_args(
        ["run", "vessel", "--quick", "--tau-act", "0.002", "--seed", "3"]
    )
    scene = scene_args._vessel_scene(args)
    assert float(scene.params.tau_act) == 0.002 and scene.platelets.seed == 3
    assert scene.numerics.dx == cli.QUICK["dx"]
    args = cli.parser().parse_args(
        ["run", "vessel", "--quick", "--stenosis", "0.5", "--eccentricity", "1"]
    )
    assert scene_args._vessel_scene(args).geometry.constriction == (0.5, 55e-6, 30e-6, 1.0)


@pytest.mark.parametrize(
    "argv, why",
    [
        (["run", "vessel", "--pulse-period", "0.1"], "needs both --pulse-amplitude and"),
        (["run", "vessel", "--eccentricity", "0.5"], "give --stenosis S > 0"),
        (["run", "poiseuille", "--re", "0.02"], "poiseuille does not use --re"),
    ],
)
def test_options_that_do_not_go_together_are_a_usage_error_not_a_scene_error(argv, why, capsys):
    """The command line's own faults are ``cli.UsageError`` (exit 2, one line), told apart
    from a scene's refused values (``SceneError``) for whoever calls the verbs' functions."""
    args = cli.parser().parse_args(argv)
    with pytest.raises(cli.UsageError, match=why) as caught:
        args.func(args)
    assert not isinstance(caught.value, SceneError)
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and why in err[0]
