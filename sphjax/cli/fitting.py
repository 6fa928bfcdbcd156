"""``sphjax fit``: the platelet parameters fitted to target thrombus heights, or their
posterior sampled (``--posterior``)."""

from __future__ import annotations

import json
from pathlib import Path

from sphjax.cli.exits import UsageError
from sphjax.cli.options import COUNT, POSITIVE, _add_check, _add_limits, _checked, _limits
from sphjax.cli.outputs import _outputs, _stamp

FIT_OPTIONS = {  # the options of each optimizer that the others ignore (with their defaults)
    "cma": {"evaluations": 200},
    "gradient": {"iterations": 100, "lr": 0.05, "patience": 15},
}


def _fit_verb(sub, fmt) -> None:
    f = sub.add_parser(
        "fit",
        help="fit K_ad, K_ag, d_ad (d_ag, r0) to target thrombus heights",
        formatter_class=fmt,
    )
    f.add_argument(
        "--targets",
        required=True,
        help="target file, JSON (see docs/fitting.md; required, no default)",
    )
    f.add_argument(
        "--optimizer",
        choices=["adam", "lbfgs", "cma"],
        default="adam",
        help="adam: gradient descent through the run; lbfgs: L-BFGS, its steps checked by "
        "a backtracking search of forward runs; cma: CMA-ES by forward runs alone "
        '(pip install -e ".[cma]"), which crosses the plateaus of a piecewise constant loss',
    )
    f.add_argument("--iterations", type=COUNT, default=100, help="most gradient iterations")
    f.add_argument("--evaluations", type=COUNT, default=200, help="most CMA-ES forward runs")
    f.add_argument("--lr", type=POSITIVE, default=0.05, help="Adam step in log-parameter space")
    f.add_argument(
        "--levels", type=COUNT, default=None, help="checkpoint nesting depth (default: automatic)"
    )
    f.add_argument("--loss-tol", type=POSITIVE, default=1e-6, help="stop below this loss (dx^2)")
    f.add_argument("--patience", type=COUNT, default=15, help="stop after this many flat steps")
    f.add_argument(
        "--out",
        default=None,
        help="result JSON (+ .history.json; default runs/fit-DATE-TIME.json, a new one)",
    )
    f.add_argument(
        "--overwrite", action="store_true", help="replace the --out (and history) sphjax wrote"
    )
    f.add_argument(
        "--resume",
        action="store_true",
        help="go on with the CMA-ES search of --out from its .history.json, to --evaluations "
        "in all (its generations replayed, not run)",
    )
    f.add_argument(
        "--posterior",
        action="store_true",
        help="instead of a fit, sample the posterior by MCMC on a synthetic likelihood "
        '(fresh seeds at every evaluation; pip install -e ".[posterior]"): samples and 90 %% '
        "intervals to --out, the chain (.chain.h5, --resume continues it), a corner figure",
    )
    f.add_argument("--walkers", type=COUNT, default=8, help="--posterior: ensemble walkers")
    f.add_argument("--steps", type=COUNT, default=50, help="--posterior: steps in all")
    f.add_argument(
        "--seeds-per-evaluation", type=COUNT, default=8, help="--posterior: seeds a likelihood runs"
    )
    _add_check(f)
    _add_limits(f)
    f.add_argument("--quiet", action="store_true", help="no per-iteration lines")
    f.set_defaults(func=cmd_fit)


def cmd_fit(args) -> int:
    from sphjax.analysis import fit
    from sphjax.running import owned
    from sphjax.scene import SceneError

    try:
        targets = fit.Targets.load(args.targets)
    except SceneError as err:  # it names the file
        raise SceneError(f"--targets {err}") from None
    if args.posterior:
        return _fit_posterior(args, targets)
    if args.resume and (args.optimizer != "cma" or args.out is None):
        raise UsageError(
            "--resume goes on with a CMA-ES search (or a --posterior chain): give "
            "--optimizer cma and the --out of the search it continues"
        )
    _fit_options(args)
    out = Path(args.out or _stamp("fit") + ".json")
    record = owned.beside(out, ".history.json", "--out")
    kept = fit.read_history(record) if args.resume else []  # read: sphjax's, marked or not
    args.overwrite = args.overwrite or args.resume
    _outputs(args, ("--out", out), *([] if args.resume else [("its history", record)]))
    sizes = targets.plan(_limits(args))
    if args.check:
        return _checked(args, {"series": sizes}, out=str(out))
    objective = fit.Objective(targets, levels=args.levels, limits=_limits(args))
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.optimizer == "cma":
        result = fit.search(
            objective,
            evaluations=args.evaluations,
            loss_tol=args.loss_tol,
            progress=not args.quiet,
            record=record,
            resume=kept,
        )
    else:
        import optax

        lbfgs = args.optimizer == "lbfgs"
        result = fit.fit(
            objective,
            iterations=args.iterations,
            lr=args.lr,
            loss_tol=args.loss_tol,
            patience=args.patience,
            progress=not args.quiet,
            record=record,
            optimizer=optax.lbfgs(linesearch=None) if lbfgs else None,
            linesearch=lbfgs,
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
    owned.write_json(out, {**summary, "history": result.history})
    print(json.dumps(summary, indent=1))
    return 0


def _fit_options(args) -> None:
    """Refuse an option of one optimizer given to another (it would do nothing): CMA-ES
    takes --evaluations, Adam and L-BFGS --iterations, --lr (Adam), --patience."""

    other = "gradient" if args.optimizer == "cma" else "cma"
    unused = {**FIT_OPTIONS[other]}
    if args.optimizer == "lbfgs":
        unused["lr"] = FIT_OPTIONS["gradient"]["lr"]
    given = [f"--{k}" for k, default in unused.items() if getattr(args, k) != default]
    if given:
        raise UsageError(
            f"--optimizer {args.optimizer} does not use {' '.join(given)}: drop it, or choose "
            f"the optimizer that does (see sphjax fit --help)"
        )


def _fit_posterior(args, targets) -> int:
    """``sphjax fit --posterior``: MCMC on a synthetic likelihood (``sphjax.analysis.posterior``);
    the samples and 90 % intervals to --out, the chain beside it (.chain.h5, which
    --resume continues), the corner figure (.corner.png)."""
    from sphjax.analysis import posterior
    from sphjax.analysis.simulator import Simulator
    from sphjax.running import owned

    if args.resume and args.out is None:
        raise UsageError("--resume --posterior goes on with the chain of --out: give --out")
    out = Path(args.out or _stamp("posterior") + ".json")
    chain = owned.beside(out, ".chain.h5", "--out")
    figure = owned.beside(out, ".corner.png", "--out")
    if args.resume and not chain.exists():
        raise UsageError(f"--resume: no chain {chain} to go on with")
    args.overwrite = args.overwrite or args.resume
    _outputs(
        args,
        ("--out", out),
        ("its corner figure", figure),
        *([] if args.resume else [("its chain", chain)]),
    )
    sizes = targets.plan(_limits(args))
    if args.check:
        return _checked(args, {"series": sizes}, out=str(out))
    simulator = Simulator(targets, levels=args.levels, limits=_limits(args))
    seeds = targets.seeds or (simulator.sims[0].scene.platelets.seed,)
    observed = [h for s in targets.series for h in s.heights]
    out.parent.mkdir(parents=True, exist_ok=True)
    if not args.resume:
        chain.unlink(missing_ok=True)  # a new chain, not the old one continued
    post = posterior.posterior(
        simulator,
        observed,
        seeds,
        chain,
        walkers=args.walkers,
        steps=args.steps,
        seeds_per_evaluation=args.seeds_per_evaluation,
        progress=not args.quiet,
    )
    posterior.corner(post, figure)
    summary = {"targets": targets.to_dict(), "target_seeds": list(seeds), **post.report()}
    owned.write_json(out, summary)
    shown = ("intervals_90", "acceptance", "evaluations", "runs")
    print(json.dumps({k: summary[k] for k in shown}, indent=1))
    return 0
