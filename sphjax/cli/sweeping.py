"""``sphjax sweep``: the vessel at several Re (and seeds) as one batched program."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sphjax.cli.exits import UsageError
from sphjax.cli.options import (
    COUNT,
    PAPER_RULES_HELP,
    SEED,
    TAU_ACT_HELP,
    TIME,
    _add_every,
    _add_overwrite,
    _add_scene_overrides,
    _add_several_re,
    _add_stenosis,
    _add_sweep_vessel,
    _add_time_and_out,
    _add_work,
    _checked,
    _first,
    _flags,
    _limits,
)
from sphjax.cli.outputs import _directory, _stamp
from sphjax.cli.scene_args import QUICK, _vessel_keywords


def _sweep_verb(sub, fmt) -> None:
    """The ``sweep`` verb: the vessel at several Re (and seeds) as one batched program."""
    w = sub.add_parser(
        "sweep",
        help="run several Re at once as one batched program",
        formatter_class=fmt,
        description="One compiled program advances every member (jax.vmap), the batch laid "
        "over all devices; on a CPU, where that is slower, the members run in turn on one "
        "compiled program (--batched: batch them there too). Writes DIR/member_KKK/ (one "
        "run directory and trajectory.h5 per member, as `run` writes), DIR/observables.json "
        "(every member side by side) and "
        "DIR/thrombus_height.png.",
    )
    w.add_argument("scene", choices=["vessel"], help="the scene (Re sweeps: the vessel)")
    _add_several_re(w, "Reynolds numbers, one per member")
    _add_time_and_out(w, "sweep")
    _add_overwrite(w, "sweep")
    _add_every(w)
    _add_sweep_vessel(w)
    w.add_argument("--paper-rules", action="store_true", help=PAPER_RULES_HELP)
    w.add_argument("--tau-act", type=TIME, default=None, help=TAU_ACT_HELP)
    _add_stenosis(w)
    w.add_argument(
        "--quick", action="store_true", help="coarse preset: dx = 2 um, stable dt, t_end = 0.03 s"
    )
    _add_scene_overrides(w)
    _add_sweep_processes(w)
    w.add_argument(
        "--seeds",
        type=COUNT,
        default=None,
        help="run every Re with seeds 0..N-1 (an ensemble: observables.json gets the mean "
        "and 95 %% interval per Re, ensemble.png the bands; default: the scene's seed only)",
    )
    w.add_argument(
        "--batched",
        action="store_true",
        help="one vmapped program for all members on a CPU too (default: batched on a GPU "
        "or TPU, in turn on a CPU, where it is faster)",
    )
    _add_work(w)
    w.set_defaults(func=cmd_sweep)


def _add_sweep_processes(w: argparse.ArgumentParser) -> None:
    """``sweep``'s options of a run over several hosts (``jax.distributed``)."""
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
        "--num-processes", type=COUNT, default=None, help="number of processes (default: detected)"
    )
    w.add_argument(
        "--process-id", type=SEED, default=None, help="this process's index (default: detected)"
    )


def cmd_sweep(args) -> int:
    """Members that differ in Re, run as one batched program, or in turn on a CPU
    (sphjax.running.sweep)."""
    from sphjax.analysis import ensemble, plot
    from sphjax.running import atomic, owned, rundir, runner, work
    from sphjax.running.sweep import re_sweep, sweep

    _processes(args)
    limits = _limits(args)
    members = len(args.re) * (args.seeds or 1)
    work.members_limit(members, limits)  # before a seed list of that length is made
    out = _directory(Path(args.out or _stamp("sweep")))
    kw = _vessel_keywords(args, "sweep")
    if len(set(args.re)) < len(args.re):
        raise UsageError(
            f"--re {' '.join(f'{r:g}' for r in args.re)} names a Reynolds number twice: give "
            f"each once (--seeds N runs several seeds of each)"
        )
    scene, params = re_sweep(args.re, **kw)
    t_end = _first(args.t_end, QUICK["t_end"] if args.quick else 0.2)
    plan = {"overwrite": args.overwrite, "limits": limits, "members": members}
    size = runner.plan(scene, t_end, out, args.every, **plan)
    if args.check:
        return _checked(args, size, out=str(out), t_end=t_end, every=args.every)
    seeds = None if args.seeds is None else list(range(args.seeds))
    if args.distributed or args.coordinator:
        import jax

        jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    args.out = str(out)
    result = sweep(
        scene,
        params,
        t_end,
        every=args.every,
        out=out,
        progress=not args.quiet,
        overwrite=args.overwrite,
        seeds=seeds,
        limits=limits,
        batch=True if args.batched else None,
    )
    res = [re for re in args.re for _ in range(args.seeds or 1)]  # member-major, as the sweep
    summary = json.loads((out / "observables.json").read_text())
    for entry, re in zip(summary["members"], res, strict=True):
        entry["re"] = re
    stats = ensemble.summary([out / f"member_{k:03d}" for k in range(len(res))])
    summary["ensemble"] = stats
    atomic.write_text(out / "observables.json", json.dumps(summary, indent=1))
    ensemble.figure(stats, rundir.own(out, out / "ensemble.png"))
    fig, ax = plot.plt.subplots(figsize=(6, 4))
    for rows, re, seed in zip(result.observables, res, result.seeds, strict=True):
        label = f"Re = {re:g}" + (f", seed {seed}" if seeds else "")
        plot.series(rows, "height", None, "thrombus height (µm)", 1e6, label, ax)
    fig.tight_layout()
    owned.save_figure(fig, rundir.own(out, out / "thrombus_height.png"), dpi=120)
    plot.plt.close(fig)
    last = [
        {"re": re, "seed": seed, **rows[-1]}
        for rows, re, seed in zip(result.observables, res, result.seeds, strict=True)
    ]
    brief = {"out": str(out), "wall_s": round(result.wall_s, 2), "path": result.path}
    print(json.dumps(brief | {"members": last}))
    return 0


def _processes(args) -> None:
    """Refuse the options of several processes without ``--distributed`` (or
    ``--coordinator``, which implies it), and a process id beyond their number."""

    given = _flags(args, ("num_processes", "process_id"))
    if given and not (args.distributed or args.coordinator):
        verb = "describes" if len(given) == 1 else "describe"
        raise UsageError(
            f"{' '.join(given)} {verb} a run over several processes: add --distributed "
            f"(or drop {' and '.join(given)})"
        )
    if args.num_processes is not None and args.process_id is not None:
        if args.process_id >= args.num_processes:
            raise UsageError(
                f"--process-id {args.process_id} is not below --num-processes "
                f"{args.num_processes}: ids run from 0 to {args.num_processes - 1}"
            )
