"""The options that several verbs share: argument types that refuse a bad value in one
line, help texts, the parser and its help formatter, the ``_add_*`` helpers that add an
option group (``--check``, ``--max-*``, ``--t-end`` and ``--out``, the stenosis, the vessel
of ``sweep`` and ``ensemble run``, ...) and the readers of the shared ones (``_limits``)."""

from __future__ import annotations

import argparse
import json
import math

from sphjax.cli.exits import one_line

INLET_PROFILE = (
    ("--inlet-profile",),
    {
        "choices": ["poiseuille", "uniform"],
        "default": None,
        "help": "inlet velocity across the width, mean U: the developed profile, or the "
        "paper's plug (default poiseuille; see sphjax.scene.Geometry)",
    },
)
STENOSIS_HELP = (
    "narrow the vessel by a smooth stenosis to (1 - S) of its width, its throat at the "
    "injury's middle and 30 um long (sphjax.physics.lumen), vessel (default 0, straight)"
)
ECCENTRICITY_HELP = (
    "share the stenosis between the walls: 0 both alike (default), 1 the lower (injured) "
    "wall alone, -1 the upper alone, vessel with --stenosis"
)
TAU_ACT_HELP = (
    "activation delay, s: a triggered platelet activates (and adheres) this long after its "
    "first contact, vessel (default 0, the paper's instantaneous activation)"
)
PAPER_RULES_HELP = (
    "the paper's platelet rules, vessel: closed supply, random start, adhesion to every "
    "injured wall particle (default: open supply, quiet start, surface adhesion)"
)
INERTIA_HELP = (
    "scale the particles' inertia by S (mass scaling, sphjax.scene.Numerics.inertia): dt "
    "grows by up to sqrt(S) while S Re stays below 0.15 (default 1: none)"
)
SET_HELP = (
    "set a number field of the scene's Params (sphjax.state.Params: K_ad, K_ag, d_ad, d_ag, "
    "r0, smoothing, tau_act, ...) for this run, VALUE in SI units; repeatable, the last "
    "value of a name counts (default: the scene's params)"
)


def _number(kind, test, what: str):
    """An argparse type: ``kind(text)`` that passes ``test``, else a one-line refusal."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        if value is None or not test(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not {what}")
        return value

    parse.__name__ = what
    return parse


POSITIVE = _number(float, lambda v: math.isfinite(v) and v > 0, "a positive finite number")
POSITIVE_OR_INF = _number(float, lambda v: v > 0, "a number > 0 (inf: no limit)")
COUNT = _number(int, lambda v: v > 0, "a positive whole number")
SEED = _number(int, lambda v: 0 <= v < 2**32, "a whole number in [0, 2^32)")
FRACTION = _number(float, lambda v: 0 <= v <= 1, "a fraction in [0, 1]")
FPS = _number(float, lambda v: 0.01 <= v <= 100, "a rate in [0.01, 100] frames per second")
DPI = _number(int, lambda v: 10 <= v <= 1000, "a whole number of dots per inch in [10, 1000]")
SEVERITY = _number(float, lambda v: 0 <= v < 1, "a severity in [0, 1)")
ECCENTRICITY = _number(float, lambda v: -1 <= v <= 1, "an eccentricity in [-1, 1]")
SCALING = _number(float, lambda v: 1 <= v < math.inf, "a mass scaling >= 1")
TIME = _number(float, lambda v: math.isfinite(v) and v >= 0, "a time >= 0 (s)")
AMPLITUDE = _number(float, lambda v: math.isfinite(v) and v >= 0, "a finite number >= 0")


class Parser(argparse.ArgumentParser):
    """Refuses a bad command line with one line and exit status 2 (no usage block)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: {one_line(message)} (see {self.prog} --help)\n")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)`` except where there is none (None, a flag) or the help gives it."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or "default" in text:
            return text
        return super()._get_help_string(action)


def _flags(args, names) -> list[str]:
    return [
        f"--{k.replace('_', '-')}" for k in names if getattr(args, k, None) not in (None, False)
    ]


def _first(*values):
    """The first value that is given (not None): an option, then the file, then the default."""
    return next(v for v in values if v is not None)


def _checked(args, size: dict, **given) -> int:
    """``--check``: print what was checked (the work's size and the settings) and stop."""
    print(json.dumps({"check": "ok", "verb": args.verb, **given, **size}))
    return 0


def _limits(args):
    """The ``Limits`` of the ``--max-*`` options (``sphjax.running.work``; --max-memory in GB)."""
    from sphjax.running.work import Limits

    given = {
        name: getattr(args, f"max_{name}") * (1e9 if name == "memory" else 1)
        for name in ("steps", "outputs", "particles", "members", "memory")
        if getattr(args, f"max_{name}", None) is not None
    }
    return Limits(**given)


def _add_work(p: argparse.ArgumentParser) -> None:
    """The options of a verb that runs work: ``--check``, the limits and ``--quiet``."""
    _add_check(p)
    _add_limits(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_check(p: argparse.ArgumentParser) -> None:
    """``--check``: validate everything, report the work's size, stop before compiling."""
    p.add_argument(
        "--check",
        action="store_true",
        help="check every input and output path, print the work's size (steps, outputs, "
        "particles, members, memory estimate) as JSON and stop before compiling or writing",
    )


def _add_limits(p: argparse.ArgumentParser) -> None:
    """The ``--max-*`` options of ``sphjax.running.work.Limits``: the largest run accepted."""
    for name, default, what in (
        ("steps", "1e8", "time steps of a run"),
        ("outputs", "1e5", "snapshots a run writes"),
        ("particles", "1e7", "particles of one run (member)"),
        ("members", "1e4", "members of a sweep (Re x seeds)"),
        ("memory", "the machine's memory", "GB of the memory estimate"),
    ):
        p.add_argument(
            f"--max-{name}",
            type=POSITIVE_OR_INF,
            default=None,
            help=f"refuse a run of more {what} (default {default}; inf: no limit)",
        )


def _add_time_and_out(p: argparse.ArgumentParser, name: str) -> None:
    """``--t-end`` and ``--out``, whose default is a new ``runs/NAME-DATE-TIME``."""
    p.add_argument(
        "--t-end",
        type=POSITIVE,
        default=None,
        help="simulated time, s (default 0.2; --quick: 0.03)",
    )
    p.add_argument(
        "--out",
        default=None,
        help=f"output directory, new or empty (default: runs/{name}-DATE-TIME, a new one)",
    )


def _add_every(p: argparse.ArgumentParser) -> None:
    """``--every``, the output interval."""
    p.add_argument(
        "--every", type=POSITIVE, default=None, help="output interval, s (default t_end/10)"
    )


def _add_overwrite(p: argparse.ArgumentParser, what: str) -> None:
    """``--overwrite``: replace the earlier ``what`` (run, sweep) in ``--out``."""
    p.add_argument(
        "--overwrite",
        action="store_true",
        help=f"replace the earlier {what} in --out (only the files it wrote are deleted)",
    )


def _add_scene_overrides(p: argparse.ArgumentParser) -> None:
    """``--inlet-profile``, ``--inertia``, ``--density-diffusion``, ``--force`` and ``--set``:
    changes to the scene as built."""
    p.add_argument(*INLET_PROFILE[0], **INLET_PROFILE[1])
    p.add_argument("--inertia", type=SCALING, default=None, metavar="S", help=INERTIA_HELP)
    p.add_argument(
        "--density-diffusion",
        type=AMPLITUDE,
        default=None,
        metavar="D",
        help="delta of delta-SPH's density diffusion (default 0: none; 0.1 is usual)",
    )
    p.add_argument("--force", action="store_true", help="run even if dt exceeds a stability limit")
    p.add_argument("--set", action="append", default=None, metavar="NAME=VALUE", help=SET_HELP)


def _add_stenosis(p: argparse.ArgumentParser) -> None:
    """The vessel's stenosis options (``scene_args._stenosis`` reads them)."""
    p.add_argument("--stenosis", type=SEVERITY, default=None, metavar="S", help=STENOSIS_HELP)
    p.add_argument(
        "--eccentricity", type=ECCENTRICITY, default=None, metavar="E", help=ECCENTRICITY_HELP
    )


def _add_several_re(p, what: str) -> None:
    """``--re`` of a verb that runs several Reynolds numbers (required)."""
    p.add_argument(
        "--re", type=POSITIVE, nargs="+", required=True, help=f"{what} (required, no default)"
    )


def _add_sweep_vessel(w: argparse.ArgumentParser) -> None:
    """The spacing, time step, vessel size, injury and platelets of ``sweep`` and ``ensemble
    run``."""
    w.add_argument("--dx", type=POSITIVE, default=None, help="particle spacing, m (default 1e-6)")
    w.add_argument(
        "--dt", type=POSITIVE, default=None, help="time step, s (default: the largest stable one)"
    )
    w.add_argument(
        "--length", type=POSITIVE, default=None, help="vessel length, m (default 130e-6)"
    )
    w.add_argument("--width", type=POSITIVE, default=None, help="vessel width, m (default 20e-6)")
    w.add_argument(
        "--injury",
        type=POSITIVE,
        nargs=2,
        default=None,
        metavar=("START", "LENGTH"),
        help="injured segment, m from the inlet (default 40e-6 30e-6)",
    )
    w.add_argument(
        "--platelet-fraction",
        type=FRACTION,
        default=None,
        help="platelets as a share of the particles at this dx (default: 0.088 per um^2)",
    )
    w.add_argument(
        "--platelet-area",
        type=AMPLITUDE,
        default=None,
        help="area of a platelet's rigid body, m^2; 0: one particle each (default 4e-12)",
    )
