"""The command line ``sphjax VERB``: ``main`` parses it (``parser``), runs the verb and turns
its errors into one-line messages and exit statuses (2: a bad input; 3: a run that failed,
or a fault of the machine; 130 and 143: stopped by Ctrl-C and SIGTERM). One module per
verb, holding its options and its ``cmd_*``:

- ``running``: ``sphjax run``, a scene (or a TOML file) to its run directory;
- ``validating``: ``sphjax validate``, a case against its analytic solution;
- ``animating``: ``sphjax animate``, a run's snapshots as a GIF or MP4;
- ``fitting``: ``sphjax fit`` (and ``--posterior``);
- ``sweeping``: ``sphjax sweep``, several Re as one batched program;
- ``ensembles``: ``sphjax ensemble`` and ``sphjax ensemble run``.

What they share: ``options`` (argument types, help texts, option groups), ``scene_args``
(the scene built from the options), ``outputs`` (where a verb writes) and ``exits`` (the
errors, messages and signals). JAX is imported only once a verb runs: ``--help`` answers
at once.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import sys

from sphjax.cli.animating import _animate_verb
from sphjax.cli.ensembles import _ensemble_verb, ensemble_run_parser
from sphjax.cli.exits import (
    MESSAGE,
    Terminated,
    UsageError,
    _fault,
    _resumable,
    _terminable,
    one_line,
)
from sphjax.cli.fitting import _fit_verb
from sphjax.cli.options import HelpFormatter, Parser
from sphjax.cli.running import _run_verb
from sphjax.cli.scene_args import QUICK
from sphjax.cli.sweeping import _sweep_verb
from sphjax.cli.validating import _validate_verb

__all__ = [
    "MESSAGE",
    "QUICK",
    "Terminated",
    "UsageError",
    "ensemble_run_parser",
    "main",
    "one_line",
    "parser",
]

DESCRIPTION = (
    "Command line of sphjax: ``sphjax VERB --help`` lists each verb's options with unit and "
    "default."
)


def _version() -> str:
    """The installed distribution's version (read from its metadata: no JAX imported)."""
    try:
        return importlib.metadata.version("sphjax")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


def parser() -> argparse.ArgumentParser:
    """The command line: one sub-parser per verb (``_VERB_verb``)."""
    p = Parser(prog="sphjax", description=DESCRIPTION, formatter_class=HelpFormatter)
    p.add_argument(
        "--version", action="version", version=f"sphjax {_version()}", help="print it and exit"
    )
    sub = p.add_subparsers(dest="verb", required=True)
    for add in (_run_verb, _validate_verb, _animate_verb, _fit_verb, _sweep_verb, _ensemble_verb):
        add(sub, HelpFormatter)
    return p


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    study = argv[:2] == ["ensemble", "run"]  # a run directory named run: write ./run
    # parsed before JAX is imported: --help answers at once
    args = ensemble_run_parser().parse_args(argv[2:]) if study else parser().parse_args(argv)
    from sphjax.analysis.fit import PairOverflowError
    from sphjax.running.simulation import StarvedError
    from sphjax.scene import SceneError

    try:
        with _terminable():
            return args.func(args)
    except (UsageError, SceneError) as err:
        print(f"sphjax: {one_line(err)}", file=sys.stderr)
        return 2
    except (FloatingPointError, StarvedError, PairOverflowError) as err:
        print(f"sphjax: {one_line(err)}", file=sys.stderr)
        return 3
    except OSError as err:  # a fault of the machine: a full disk, a file system gone
        print(f"sphjax: {one_line(_fault(args, err))}", file=sys.stderr)
        return 3
    except MemoryError:  # work past the machine's memory, its limits raised (--max-*)
        print(
            f"sphjax: out of memory: make the work smaller or keep the --max-* limits"
            f"{_resumable(args)}",
            file=sys.stderr,
        )
        return 3
    except KeyboardInterrupt as stop:
        signal_name = "terminated (SIGTERM)" if isinstance(stop, Terminated) else "interrupted"
        print(f"sphjax: {signal_name}{_resumable(args)}", file=sys.stderr)
        return 143 if isinstance(stop, Terminated) else 130
