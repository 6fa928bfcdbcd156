"""``sphjax run``: a scene (or a TOML file) run to its run directory."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sphjax.cli.exits import UsageError
from sphjax.cli.options import (
    AMPLITUDE,
    COUNT,
    PAPER_RULES_HELP,
    POSITIVE,
    SEED,
    TAU_ACT_HELP,
    TIME,
    _add_every,
    _add_overwrite,
    _add_scene_overrides,
    _add_stenosis,
    _add_time_and_out,
    _add_work,
    _checked,
    _first,
    _limits,
)
from sphjax.cli.outputs import _directory, _stamp
from sphjax.cli.scene_args import QUICK, _config_scene, _other_scene, _vessel_scene

PULSE_AMPLITUDE_HELP = (
    "relative amplitude a of a pulsatile inflow U (1 + a sin(2 pi t / T)), at most 1, vessel "
    "(default 0: steady; needs --pulse-period)"
)
PULSE_PERIOD_HELP = "period T of the pulsatile inflow, s, vessel (default 0: steady)"


def _run_verb(sub, fmt) -> None:
    """The ``run`` verb: a scene (or a TOML file), its options and the run directory's."""
    r = sub.add_parser("run", help="run a scene and write its outputs", formatter_class=fmt)
    r.add_argument(
        "scene",
        nargs="?",
        choices=["vessel", "poiseuille", "couette", "taylor-green", "womersley", "constriction"],
        help="the scene to run (or give --config FILE)",
    )
    r.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="run the scene in a TOML file (e.g. a run's scene.toml); its [run] table sets "
        "t_end and every unless given here (default: none; name a scene instead)",
    )
    r.add_argument(
        "--re",
        type=POSITIVE,
        default=None,
        help="Reynolds number U D / nu on the mean inlet velocity and width, vessel only "
        "(default 0.01; --quick: 0.03)",
    )
    _add_time_and_out(r, "SCENE")
    _add_every(r)
    _add_run_resolution(r)
    _add_run_vessel_model(r)
    _add_scene_overrides(r)
    r.add_argument(
        "--restart", action="store_true", help="continue from the newest snapshot in --out"
    )
    _add_overwrite(r, "run")
    _add_work(r)
    r.set_defaults(func=cmd_run)


def _add_run_resolution(r: argparse.ArgumentParser) -> None:
    """``run``'s spacing, time step, channel resolution and ``--quick`` preset."""
    r.add_argument(
        "--dx",
        type=POSITIVE,
        default=None,
        help="particle spacing, m, vessel (default 1e-6; --quick: 2e-6)",
    )
    r.add_argument(
        "--dt",
        type=POSITIVE,
        default=None,
        help="time step, s (default: the largest stable one, sphjax.scene.limits)",
    )
    r.add_argument(
        "--resolution",
        type=COUNT,
        default=None,
        help="particles across the channel, validation scenes (default 20; Taylor-Green 32)",
    )
    r.add_argument(
        "--quick",
        action="store_true",
        help="coarse preset: Re 0.03 unless --re, dx = 2 um, stable dt, t_end = 0.03 s",
    )


def _add_run_vessel_model(r: argparse.ArgumentParser) -> None:
    """``run``'s options of the vessel's platelets and drive."""
    r.add_argument("--no-platelets", action="store_true", help="plasma only, vessel")
    r.add_argument("--paper-rules", action="store_true", help=PAPER_RULES_HELP)
    r.add_argument(
        "--seed", type=SEED, default=None, help="key of the platelet draws, vessel (default 0)"
    )
    r.add_argument("--tau-act", type=TIME, default=None, help=TAU_ACT_HELP)
    _add_stenosis(r)
    r.add_argument("--pulse-amplitude", type=AMPLITUDE, default=None, help=PULSE_AMPLITUDE_HELP)
    r.add_argument("--pulse-period", type=TIME, default=None, help=PULSE_PERIOD_HELP)


def cmd_run(args) -> int:
    from sphjax.analysis import plot
    from sphjax.running import rundir, runner

    run = {}
    if args.config:
        scene, run = _config_scene(args)
    elif args.scene is None:
        raise UsageError(
            "name a scene (vessel, poiseuille, couette, taylor-green, womersley) or --config FILE"
        )
    else:
        scene = _vessel_scene(args) if args.scene == "vessel" else _other_scene(args)
    t_end = _first(args.t_end, run.get("t_end"), QUICK["t_end"] if args.quick else 0.2)
    every = _first(args.every, run.get("every"), t_end / 10)
    out = _directory(Path(args.out or _stamp(scene.name)))
    limits = _limits(args)
    kw = {"restart": args.restart, "overwrite": args.overwrite, "limits": limits}
    size = runner.plan(scene, t_end, out, every, **kw)
    if args.check:
        return _checked(args, size, out=str(out), t_end=t_end, every=every)
    args.out = str(out)
    result = runner.simulate(scene, t_end, out=out, every=every, progress=not args.quiet, **kw)
    plot.snapshot(
        result.state,
        result.sim.layout,
        rundir.own(out, out / "snapshot_final.png"),
        title=f"{scene.name}, t = {float(result.state.t):.4g} s",
    )
    if scene.platelets is not None:
        plot.series(
            result.observables,
            "height",
            rundir.own(out, out / "thrombus_height.png"),
            "thrombus height (µm)",
            scale=1e6,
        )
    last = result.observables[-1]
    print(json.dumps({"out": str(out), "wall_s": round(result.wall_s, 2), **last}))
    return 0
