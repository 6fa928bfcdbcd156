"""``sphjax ensemble``: statistics over run directories; ``sphjax ensemble run``: a study
of the vessel, each member a task on Dask."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from sphjax.cli.exits import UsageError, one_line
from sphjax.cli.options import (
    COUNT,
    PAPER_RULES_HELP,
    POSITIVE,
    TAU_ACT_HELP,
    TIME,
    HelpFormatter,
    Parser,
    _add_every,
    _add_scene_overrides,
    _add_several_re,
    _add_stenosis,
    _add_sweep_vessel,
    _add_work,
    _checked,
    _first,
    _limits,
)
from sphjax.cli.outputs import _directory, _outputs
from sphjax.cli.scene_args import QUICK, _vessel_keywords


def _ensemble_verb(sub, fmt) -> None:
    e = sub.add_parser(
        "ensemble",
        help="mean and 95 %% interval of the thrombus observables over run directories",
        formatter_class=fmt,
        description="Pools any run directories (sweep members, runs of other days), groups "
        "them by Re and writes the statistics of sphjax.analysis.ensemble as JSON and a figure. "
        "`sphjax ensemble run vessel ...` runs a study instead, each member a task on Dask "
        "(see sphjax ensemble run --help; a run directory named run: write ./run).",
    )
    e.add_argument("runs", nargs="+", help="run directories (each with observables.json)")
    e.add_argument("--out", default="ensemble.json", help="statistics JSON (+ .png beside it)")
    e.add_argument(
        "--overwrite", action="store_true", help="replace the --out (and figure) sphjax wrote"
    )
    e.add_argument(
        "--window",
        type=TIME,
        nargs="+",
        default=None,
        metavar="T",
        help="time windows T0 T1 [T0 T1 ...], s: window means with block-bootstrap intervals "
        "(default: none)",
    )
    e.add_argument(
        "--block", type=COUNT, default=4, help="outputs per block of the window bootstrap"
    )
    e.set_defaults(func=cmd_ensemble)


def ensemble_run_parser() -> argparse.ArgumentParser:
    """``sphjax ensemble run``: a study of the vessel, each member a task on Dask."""
    e = Parser(
        prog="sphjax ensemble run",
        formatter_class=HelpFormatter,
        description="Runs the vessel at every --re with platelet seeds 0..N-1, each member "
        "one task on Dask (pip install 'sphjax[cluster]'): on this machine's cores, or on "
        "your cluster with --scheduler. Writes ROOT/re<Re>_seed<K>/ (a run directory per "
        "member, as `run` writes), ROOT/ensemble.json (every member's state: running, "
        "done, failed and why, stopped), ROOT/statistics.json and ROOT/ensemble.png (the "
        "statistics of sphjax.analysis.ensemble). The same command again does only the missing "
        "work: a member stopped part way resumes from its newest snapshot.",
    )
    e.add_argument("scene", choices=["vessel"], help="the scene (ensembles: the vessel)")
    _add_several_re(e, "Reynolds numbers")
    e.add_argument(
        "--seeds",
        type=COUNT,
        required=True,
        help="members per Re: seeds 0..N-1 (required, no default)",
    )
    e.add_argument(
        "--t-end",
        type=POSITIVE,
        default=None,
        help="simulated time, s (default 0.2; --quick: 0.03)",
    )
    e.add_argument(
        "--root",
        required=True,
        help="the study's directory, new or an earlier study's (required, no default)",
    )
    _add_every(e)
    e.add_argument(
        "--workers",
        type=COUNT,
        default=None,
        help="worker processes on this machine, one thread each (default: one per core)",
    )
    e.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="your Dask scheduler's address, e.g. tcp://host:8786 (default: none, a cluster "
        "of --workers processes here)",
    )
    e.add_argument(
        "--adopt",
        action="store_true",
        help="claim and continue the member runs in ROOT written without a sphjax manifest "
        "(e.g. re0.01_seed3/ of an earlier sphjax, or copied), each of this study's scene "
        "(default: such a root is refused)",
    )
    _add_sweep_vessel(e)
    e.add_argument("--paper-rules", action="store_true", help=PAPER_RULES_HELP)
    e.add_argument("--tau-act", type=TIME, default=None, help=TAU_ACT_HELP)
    _add_stenosis(e)
    e.add_argument(
        "--quick", action="store_true", help="coarse preset: dx = 2 um, stable dt, t_end = 0.03 s"
    )
    _add_scene_overrides(e)
    _add_work(e)
    e.set_defaults(func=cmd_ensemble_run, verb="ensemble run")
    return e


def cmd_ensemble(args) -> int:
    """Statistics over run directories (sphjax.analysis.ensemble), grouped by Re."""
    from sphjax.analysis import ensemble
    from sphjax.running import owned

    dirs = ensemble.run_directories(args.runs)
    windows = ensemble.windows(args.window or [])
    out = Path(args.out)
    figure = owned.beside(out, ".png", "--out")
    _outputs(args, ("--out", out), ("the figure beside --out", figure))
    stats = ensemble.summary(dirs, windows=windows, block=args.block)
    owned.write_json(out, stats)
    ensemble.figure(stats, figure)
    brief = [
        {
            "key": g["key"],
            "members": len(g["members"]),
            "thrombus": g["observables"]["thrombus"]["mean"][-1],
        }
        for g in stats["groups"]
        if "thrombus" in g["observables"]
    ]
    print(json.dumps({"out": str(out), "groups": brief}))
    return 0


def cmd_ensemble_run(args) -> int:
    """Every (Re, seed) member of the vessel as one Dask task (``sphjax.analysis.ensemble.run``)."""
    import functools

    from sphjax import scenes
    from sphjax.analysis import ensemble
    from sphjax.running import owned, rundir, study, work

    if args.workers is not None and args.scheduler is not None:
        raise UsageError(
            "--workers starts a cluster of processes on this machine, --scheduler uses "
            "yours: give one of them"
        )
    limits = _limits(args)
    work.members_limit(len(args.re) * args.seeds, limits)  # before the members are built
    scene = functools.partial(scenes.vessel, **_vessel_keywords(args, "ensemble run"))
    t_end = _first(args.t_end, QUICK["t_end"] if args.quick else 0.2)
    root = _directory(Path(args.root), "--root")
    found = study.members(scene, args.re, args.seeds)
    sizes = study.plan(found, t_end, root, args.every, limits, args.adopt)
    if args.check:
        largest = {k: max(s[k] for s in sizes) for k in ("steps", "outputs", "particles")}
        largest["memory_per_member"] = max(s["memory"] for s in sizes)
        return _checked(args, largest | {"members": len(found)}, root=str(root), t_end=t_end)
    cluster = {"client": args.scheduler, "workers": args.workers}
    args.out = str(root)  # what an interruption says is kept
    done = ensemble.run(
        scene,
        re=args.re,
        seeds=args.seeds,
        t_end=t_end,
        root=root,
        every=args.every,
        limits=limits,
        progress=not args.quiet,
        adopt=args.adopt,
        **cluster,
    )
    failed = [m for m in done.members if m["state"] != "done"]
    brief = {"root": str(root), "done": len(done.members) - len(failed), "failed": len(failed)}
    if done.statistics is not None:
        owned.write_json(rundir.own(root, root / "statistics.json"), done.statistics)
        ensemble.figure(done.statistics, rundir.own(root, root / "ensemble.png"))
        brief["groups"] = [
            {"key": g["key"], "members": len(g["members"]), "t": g["t"][-1]}
            for g in done.statistics["groups"]
        ]
    print(json.dumps(brief))
    for m in failed:
        print(f"sphjax: {m['name']} failed: {one_line(m.get('why', ''))}", file=sys.stderr)
    return 3 if failed else 0
