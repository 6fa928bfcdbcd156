"""Command line of sphjax: ``sphjax VERB --help`` lists each verb's options with unit and default."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

QUICK = {"dx": 2e-6, "dt": None, "t_end": 0.03, "re": 0.03}  # a thrombus forms by ~0.02 s
INLET_PROFILE = (
    ("--inlet-profile",),
    {
        "choices": ["poiseuille", "uniform"],
        "default": None,
        "help": "inlet velocity across the width, mean U: the developed profile, or the "
        "paper's plug (default poiseuille; see sphjax.scene.Geometry)",
    },
)


PAPER_RULES_HELP = (
    "the paper's platelet rules, vessel: closed supply, random start, adhesion to every "
    "injured wall particle (default: open supply, quiet start, surface adhesion)"
)


def _vessel_scene(args):
    from sphjax import scenes

    kw = {"re": (QUICK["re"] if args.quick else 0.01) if args.re is None else args.re}
    if args.quick:
        kw.update(dx=QUICK["dx"], dt=QUICK["dt"])
    if args.dx is not None:
        kw["dx"] = args.dx
    if args.dt is not None:
        kw["dt"] = args.dt
    if args.no_platelets:
        kw["platelet_density"] = None
    if args.paper_rules:
        kw["paper_rules"] = True
    if args.seed is not None:
        kw["seed"] = args.seed
    if args.inlet_profile is not None:
        kw["inlet_profile"] = args.inlet_profile
    if args.force:
        kw["force"] = True
    return scenes.vessel(**kw)


def _other_scene(args):
    from sphjax import scenes

    kw = {}
    if args.resolution:
        kw["resolution"] = args.resolution
    if args.dt is not None:
        kw["dt"] = args.dt
    if args.force:
        kw["force"] = True
    return scenes.SCENES[args.scene](**kw)


SHAPING = (
    "re",
    "dx",
    "dt",
    "resolution",
    "quick",
    "no_platelets",
    "paper_rules",
    "seed",
    "inlet_profile",
    "force",
)


def _config_scene(args):
    """The scene and [run] settings of ``--config FILE``; scene options would be ambiguous."""
    from sphjax import config
    from sphjax.scene import SceneError

    given = [f"--{k.replace('_', '-')}" for k in SHAPING if getattr(args, k) not in (None, False)]
    if args.scene is not None or given:
        extra = " ".join(([args.scene] if args.scene else []) + given)
        raise SceneError(
            f"--config gives the whole scene: drop {extra} (edit {args.config} instead)"
        )
    return config.load(args.config), config.run_settings(args.config)


def cmd_run(args) -> int:
    from sphjax import plot, runner
    from sphjax.scene import SceneError

    run = {}
    if args.config:
        scene, run = _config_scene(args)
    elif args.scene is None:
        raise SceneError(
            "name a scene (vessel, poiseuille, couette, taylor-green) or --config FILE"
        )
    else:
        scene = _vessel_scene(args) if args.scene == "vessel" else _other_scene(args)
    t_end = args.t_end or run.get("t_end") or (QUICK["t_end"] if args.quick else 0.2)
    out = Path(args.out)
    result = runner.simulate(
        scene,
        t_end,
        out=out,
        every=args.every or run.get("every") or t_end / 10,
        progress=not args.quiet,
        restart=args.restart,
    )
    plot.snapshot(
        result.state,
        result.sim.layout,
        out / "snapshot_final.png",
        title=f"{scene.name}, t = {float(result.state.t):.4g} s",
    )
    if scene.platelets is not None:
        plot.series(
            result.observables,
            "height",
            out / "thrombus_height.png",
            "thrombus height (µm)",
            scale=1e6,
        )
    last = result.observables[-1]
    print(json.dumps({"out": str(out), "wall_s": round(result.wall_s, 2), **last}))
    return 0


def cmd_validate(args) -> int:
    from sphjax.validate import plot_profiles, validate

    result = validate(args.case, args.resolution, progress=not args.quiet)
    summary = {k: v for k, v in result.items() if k != "profiles"}
    print(json.dumps(summary, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1))
    png = args.png or (Path(args.json).with_suffix(".png") if args.json else None)
    if png:
        plot_profiles(result, png)
    return 0


def cmd_animate(args) -> int:
    from sphjax.animate import AnimationError, animate

    source = Path(args.source)
    out = args.out or (source if source.is_dir() else source.parent) / "animation.gif"
    try:
        path = animate(source, out, fps=args.fps, dpi=args.dpi, progress=not args.quiet)
    except (AnimationError, FileNotFoundError) as err:
        print(f"sphjax animate: {err}", file=sys.stderr)
        return 2
    print(json.dumps({"out": str(path)}))
    return 0


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows ``(default: X)`` except where there is none (None, a flag) or the help gives it."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.default in (None, False, argparse.SUPPRESS) or "default" in text:
            return text
        return super()._get_help_string(action)


def cmd_fit(args) -> int:
    from sphjax import fit

    targets = fit.Targets.load(args.targets)
    objective = fit.Objective(targets, levels=args.levels)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    result = fit.fit(
        objective,
        iterations=args.iterations,
        lr=args.lr,
        loss_tol=args.loss_tol,
        patience=args.patience,
        progress=not args.quiet,
        record=out.with_suffix(".history.json"),
    )
    summary = {
        "targets": targets.to_dict(),
        "start": result.start,
        "fitted": result.best,
        "loss": result.best_loss,
        "iterations": len(result.history),
        "stopped": result.stopped,
        "wall_s": round(result.wall_s, 2),
    }
    out.write_text(json.dumps({**summary, "history": result.history}, indent=1))
    print(json.dumps(summary, indent=1))
    return 0


def cmd_sweep(args) -> int:
    """Members that differ in Re, run as one batched program (sphjax.sweep)."""
    if args.distributed or args.coordinator:
        import jax

        jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    from sphjax import plot
    from sphjax.sweep import re_sweep, sweep

    kw = {}
    if args.quick:
        kw.update(dx=QUICK["dx"], dt=QUICK["dt"])
    for name in ("dx", "dt", "length", "width"):
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    if args.injury is not None:
        kw.update(injury_start=args.injury[0], injury_length=args.injury[1])
    if args.platelet_fraction is not None:
        kw["platelet_fraction"] = args.platelet_fraction
    if args.paper_rules:
        kw["paper_rules"] = True
    if args.inlet_profile is not None:
        kw["inlet_profile"] = args.inlet_profile
    if args.force:
        kw["force"] = True
    scene, params = re_sweep(args.re, **kw)
    t_end = args.t_end if args.t_end is not None else (QUICK["t_end"] if args.quick else 0.2)
    out = Path(args.out)
    result = sweep(scene, params, t_end, every=args.every, out=out, progress=not args.quiet)
    summary = json.loads((out / "observables.json").read_text())
    for entry, re in zip(summary["members"], args.re, strict=True):
        entry["re"] = re
    (out / "observables.json").write_text(json.dumps(summary, indent=1))
    fig, ax = plot.plt.subplots(figsize=(6, 4))
    for rows, re in zip(result.observables, args.re, strict=True):
        plot.series(rows, "height", None, "thrombus height (µm)", 1e6, f"Re = {re:g}", ax)
    fig.tight_layout()
    fig.savefig(out / "thrombus_height.png", dpi=120)
    plot.plt.close(fig)
    last = [{"re": re, **rows[-1]} for rows, re in zip(result.observables, args.re, strict=True)]
    print(json.dumps({"out": str(out), "wall_s": round(result.wall_s, 2), "members": last}))
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sphjax", description=__doc__, formatter_class=HelpFormatter)
    sub = p.add_subparsers(dest="verb", required=True)
    fmt = HelpFormatter

    r = sub.add_parser("run", help="run a scene and write its outputs", formatter_class=fmt)
    r.add_argument(
        "scene",
        nargs="?",
        choices=["vessel", "poiseuille", "couette", "taylor-green"],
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
        type=float,
        default=None,
        help="Reynolds number U D / nu on the mean inlet velocity and width, vessel only "
        "(default 0.01; --quick: 0.03)",
    )
    r.add_argument(
        "--t-end", type=float, default=None, help="simulated time, s (default 0.2; --quick: 0.03)"
    )
    r.add_argument("--out", default="runs/latest", help="output directory")
    r.add_argument(
        "--every", type=float, default=None, help="output interval, s (default t_end/10)"
    )
    r.add_argument(
        "--dx",
        type=float,
        default=None,
        help="particle spacing, m, vessel (default 1e-6; --quick: 2e-6)",
    )
    r.add_argument(
        "--dt",
        type=float,
        default=None,
        help="time step, s (default: vessel 5e-7, --quick and validation scenes the largest "
        "stable one)",
    )
    r.add_argument(
        "--resolution",
        type=int,
        default=None,
        help="particles across the channel, validation scenes (default 20; Taylor-Green 32)",
    )
    r.add_argument(
        "--quick",
        action="store_true",
        help="coarse preset: Re 0.03 unless --re, dx = 2 um, stable dt, t_end = 0.03 s",
    )
    r.add_argument("--no-platelets", action="store_true", help="plasma only, vessel")
    r.add_argument("--paper-rules", action="store_true", help=PAPER_RULES_HELP)
    r.add_argument(
        "--seed", type=int, default=None, help="key of the platelet draws, vessel (default 0)"
    )
    r.add_argument(*INLET_PROFILE[0], **INLET_PROFILE[1])
    r.add_argument("--force", action="store_true", help="run even if dt exceeds a stability limit")
    r.add_argument(
        "--restart", action="store_true", help="continue from the newest snapshot in --out"
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)

    v = sub.add_parser(
        "validate", help="compare a case with its analytic solution", formatter_class=fmt
    )
    v.add_argument(
        "case", choices=["poiseuille", "couette", "taylor-green"], help="the analytic case"
    )
    v.add_argument(
        "--resolution",
        type=int,
        default=None,
        help="particles across the channel (Taylor-Green: along the side); default 20 / 32",
    )
    v.add_argument(
        "--json",
        default=None,
        help="write the result JSON here and the profile PNG beside it (default: print only)",
    )
    v.add_argument(
        "--png", default=None, help="write the profile figure here (default: beside --json)"
    )
    v.add_argument("--quiet", action="store_true", help="no progress bar")
    v.set_defaults(func=cmd_validate)

    a = sub.add_parser(
        "animate",
        help="animate a run, one frame per snapshot (.gif, or .mp4 with ffmpeg)",
        formatter_class=fmt,
    )
    a.add_argument("source", help="a run directory or its trajectory.h5")
    a.add_argument(
        "--out",
        default=None,
        help="the animation to write, .gif or .mp4 (default: SOURCE's directory/animation.gif)",
    )
    a.add_argument("--fps", type=float, default=8.0, help="frames (snapshots) per second")
    a.add_argument("--dpi", type=int, default=100, help="resolution of the frames, dots per inch")
    a.add_argument("--quiet", action="store_true", help="no progress bar")
    a.set_defaults(func=cmd_animate)

    f = sub.add_parser(
        "fit",
        help="fit K_ad, K_ag, d_ad (d_ag, r0) to target thrombus heights",
        formatter_class=fmt,
    )
    f.add_argument(
        "--targets", required=True, help="target file, JSON (see README; required, no default)"
    )
    f.add_argument("--iterations", type=int, default=100, help="most Adam iterations")
    f.add_argument("--lr", type=float, default=0.05, help="Adam step in log-parameter space")
    f.add_argument(
        "--levels", type=int, default=None, help="checkpoint nesting depth (default: automatic)"
    )
    f.add_argument("--loss-tol", type=float, default=1e-6, help="stop below this loss (dx^2)")
    f.add_argument("--patience", type=int, default=15, help="stop after this many flat steps")
    f.add_argument("--out", default="runs/fit.json", help="result JSON (+ .history.json)")
    f.add_argument("--quiet", action="store_true", help="no per-iteration lines")
    f.set_defaults(func=cmd_fit)

    w = sub.add_parser(
        "sweep",
        help="run several Re at once as one batched program",
        formatter_class=fmt,
        description="One compiled program advances every member (jax.vmap), the batch laid "
        "over all devices. Writes DIR/member_KKK/ (one run directory and trajectory.h5 per "
        "member, as `run` writes), DIR/observables.json (every member side by side) and "
        "DIR/thrombus_height.png.",
    )
    w.add_argument("scene", choices=["vessel"], help="the scene (Re sweeps: the vessel)")
    w.add_argument(
        "--re",
        type=float,
        nargs="+",
        required=True,
        help="Reynolds numbers, one per member (required, no default)",
    )
    w.add_argument(
        "--t-end", type=float, default=None, help="simulated time, s (default 0.2; --quick: 0.03)"
    )
    w.add_argument("--out", default="runs/sweep", help="output directory")
    w.add_argument(
        "--every", type=float, default=None, help="output interval, s (default t_end/10)"
    )
    w.add_argument("--dx", type=float, default=None, help="particle spacing, m (default 1e-6)")
    w.add_argument("--dt", type=float, default=None, help="time step, s (default 5e-7)")
    w.add_argument("--length", type=float, default=None, help="vessel length, m (default 130e-6)")
    w.add_argument("--width", type=float, default=None, help="vessel width, m (default 20e-6)")
    w.add_argument(
        "--injury",
        type=float,
        nargs=2,
        default=None,
        metavar=("START", "LENGTH"),
        help="injured segment, m from the inlet (default 40e-6 30e-6)",
    )
    w.add_argument(
        "--platelet-fraction",
        type=float,
        default=None,
        help="platelets as a share of the particles at this dx (default: 0.088 per um^2)",
    )
    w.add_argument("--paper-rules", action="store_true", help=PAPER_RULES_HELP)
    w.add_argument(
        "--quick", action="store_true", help="coarse preset: dx = 2 um, stable dt, t_end = 0.03 s"
    )
    w.add_argument(*INLET_PROFILE[0], **INLET_PROFILE[1])
    w.add_argument("--force", action="store_true", help="run even if dt exceeds a stability limit")
    w.add_argument(
        "--distributed",
        action="store_true",
        help="several hosts: call jax.distributed.initialize() first, detecting the cluster "
        "(SLURM, Open MPI, Kubernetes); run the same command on every host",
    )
    w.add_argument(
        "--coordinator",
        default=None,
        help="host:port of process 0, implies --distributed (default: detected from the cluster)",
    )
    w.add_argument(
        "--num-processes", type=int, default=None, help="number of processes (default: detected)"
    )
    w.add_argument(
        "--process-id", type=int, default=None, help="this process's index (default: detected)"
    )
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.set_defaults(func=cmd_sweep)
    return p


def main(argv=None) -> int:
    from sphjax.scene import SceneError
    from sphjax.simulation import NonFiniteError, StarvedError

    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except SceneError as err:
        print(f"sphjax: {err}", file=sys.stderr)
        return 2
    except (NonFiniteError, StarvedError) as err:
        print(f"sphjax: {err}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
