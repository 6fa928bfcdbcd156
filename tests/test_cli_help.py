"""Every verb's help gives each option a description and its default."""

import argparse
import importlib.metadata
import subprocess
import sys

import pytest

from sphjax import cli

VERBS = cli.parser()._subparsers._group_actions[0].choices
PARSERS = {**VERBS, "ensemble run": cli.ensemble_run_parser()}


@pytest.mark.parametrize("verb", sorted(PARSERS))
def test_every_option_says_its_default(verb):
    sub = PARSERS[verb]
    formatter = sub._get_formatter()
    for action in sub._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"sphjax {verb} {action.dest}: no help text"
        text = formatter._get_help_string(action) % {"default": action.default}
        flag = isinstance(action, argparse._StoreTrueAction)
        positional = not action.option_strings
        assert flag or positional or "default" in text, f"sphjax {verb} {action.dest}: {text}"


def test_main_help_lists_verbs(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert all(verb in out for verb in VERBS)


def test_version_prints_the_installed_version_without_jax():
    code = (
        "import sys; from sphjax import cli\n"
        "try: cli.main(['--version'])\n"
        "except SystemExit as e: print(e.code, 'jax' in sys.modules, file=sys.stderr)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout == f"sphjax {importlib.metadata.version('sphjax')}\n"
    assert out.stderr.strip() == "0 False", out.stderr[-2000:]
