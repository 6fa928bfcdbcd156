"""Command line of sphjax: ``sphjax VERB --help`` lists each verb's options with unit and default."""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import json
import math
import sys
import time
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


STENOSIS_HELP = (
    "narrow the vessel by a smooth stenosis to (1 - S) of its width, its throat at the "
    "injury's middle and 30 um long (sphjax.lumen), vessel (default 0, straight)"
)
ECCENTRICITY_HELP = (
    "share the stenosis between the walls: 0 both alike (default), 1 the lower (injured) "
    "wall alone, -1 the upper alone, vessel with --stenosis"
)
TAU_ACT_HELP = (
    "activation delay, s: a triggered platelet activates (and adheres) this long after its "
    "first contact, vessel (default 0, the paper's instantaneous activation)"
)


PULSE_AMPLITUDE_HELP = (
    "relative amplitude a of a pulsatile inflow U (1 + a sin(2 pi t / T)), at most 1, vessel "
    "(default 0: steady; needs --pulse-period)"
)
PULSE_PERIOD_HELP = "period T of the pulsatile inflow, s, vessel (default 0: steady)"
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
TIME = _number(float, lambda v: math.isfinite(v) and v >= 0, "a time >= 0 (s)")
AMPLITUDE = _number(float, lambda v: math.isfinite(v) and v >= 0, "a finite number >= 0")


def _version() -> str:
    """The installed distribution's version (read from its metadata: no JAX imported)."""
    try:
        return importlib.metadata.version("sphjax")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


class Parser(argparse.ArgumentParser):
    """Refuses a bad command line with one line and exit status 2 (no usage block)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: {one_line(message)} (see {self.prog} --help)\n")


MESSAGE = 1000  # the most characters of a message (a guard's runs to ~600; an echoed input is cut)


def one_line(text: str, most: int = MESSAGE) -> str:
    """``text`` on one line, at most ``most`` characters (a longer one is cut in its middle,
    where an echoed input sits, keeping how it starts and what to do at its end)."""
    text = " ".join(str(text).split())
    if len(text) <= most:
        return text
    half = (most - 5) // 2
    return f"{text[:half]} ... {text[-half:]}"


def _flags(args, names) -> list[str]:
    return [
        f"--{k.replace('_', '-')}" for k in names if getattr(args, k, None) not in (None, False)
    ]


VESSEL_OPTIONS = (
    "re",
    "dx",
    "quick",
    "no_platelets",
    "paper_rules",
    "seed",
    "tau_act",
    "pulse_amplitude",
    "pulse_period",
    "inlet_profile",
    "stenosis",
    "eccentricity",
)
CHANNEL_OPTIONS = ("resolution",)


def _uses_only(args, scene: str) -> None:
    """Refuse options the scene does not use, naming the ones it does."""

    vessel = scene == "vessel"
    unused = _flags(args, CHANNEL_OPTIONS if vessel else VESSEL_OPTIONS)
    if unused:
        own = VESSEL_OPTIONS if vessel else CHANNEL_OPTIONS
        raise UsageError(
            f"{scene} does not use {' '.join(unused)}: its scene options are "
            f"{' '.join(f'--{k.replace(chr(95), chr(45))}' for k in own)}, --dt and --force"
        )


def _directory(path: Path, option: str = "--out") -> Path:
    """A directory that can be created or written, else SceneError (before any work)."""
    from sphjax import owned

    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path} is a file: name a directory")
    owned.writable(path, option)
    return path


def _outputs(args, *named: tuple[str, Path]) -> list[Path]:
    """The files a verb writes, each (what names it, path) checked by the ownership rule
    (``owned.check``, with the verb's ``--overwrite``) before any work."""
    from sphjax import owned

    return [owned.check(path, option, args.overwrite) for option, path in named]


def _stamp(prefix: str) -> str:
    """The default output: runs/PREFIX-YYYYmmdd-HHMMSS, a new one for every command."""
    return f"runs/{prefix}-{time.strftime('%Y%m%d-%H%M%S')}"


PAPER_RULES_HELP = (
    "the paper's platelet rules, vessel: closed supply, random start, adhesion to every "
    "injured wall particle (default: open supply, quiet start, surface adhesion)"
)


def _settings(args) -> dict[str, float]:
    """The ``--set NAME=VALUE`` of the command line as {NAME: VALUE}, the last value of a
    name counting; a NAME that is not a number field of ``Params`` (``body_force``, a pair,
    is not one), or a VALUE that is not a finite number, is refused."""
    from sphjax.state import Params

    names = [k for k, v in Params._field_defaults.items() if isinstance(v, float)]
    return dict(_setting(item, names) for item in args.set or ())


def _setting(item: str, names: list[str]) -> tuple[str, float]:
    """(NAME, VALUE) of one ``--set NAME=VALUE``, NAME one of ``names``, else SceneError."""

    name, _, text = item.partition("=")
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if name in names and math.isfinite(value):
        return name, value
    why = f"{text!r} is not a finite number" if name in names else f"no Params field {name!r}"
    raise UsageError(
        f"--set {item}: {why}; give NAME=VALUE, VALUE in SI units, NAME one of {' '.join(names)}"
    )


def _vessel_settings(kw: dict, settings: dict) -> dict:
    """Put the settings that are keywords of ``scenes.vessel`` into its ``kw``, so that the
    vessel is built with them (its velocity scale, c0 and dt follow from them); return the
    others. A value given by its own option too is refused."""
    import inspect

    from sphjax import scenes

    own = inspect.signature(scenes.vessel).parameters
    rest = {}
    for name, value in settings.items():
        if name not in own:
            rest[name] = value
        elif name in kw:
            option = f"--{name.replace('_', '-')}"
            raise UsageError(f"{name} is given by {option} and by --set {name}: keep one")
        else:
            kw[name] = value
    return rest


def _with_params(scene, settings: dict):
    """``scene`` with the ``settings`` replacing fields of its params (validated again)."""
    if not settings:
        return scene
    return scene.replace(params=scene.params._replace(**settings))


def _vessel_scene(args):
    from sphjax import scenes

    _uses_only(args, "vessel")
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
    if args.tau_act is not None:
        kw["tau_act"] = args.tau_act
    kw.update(_stenosis(args))
    if (args.pulse_amplitude is None) != (args.pulse_period is None):
        raise UsageError("a pulsatile inflow needs both --pulse-amplitude and --pulse-period")
    if args.pulse_period is not None:
        kw.update(pulse_amplitude=args.pulse_amplitude, pulse_period=args.pulse_period)
    if args.inlet_profile is not None:
        kw["inlet_profile"] = args.inlet_profile
    if args.force:
        kw["force"] = True
    rest = _vessel_settings(kw, _settings(args))
    return _with_params(scenes.vessel(**kw), rest)


def _other_scene(args):
    from sphjax import scenes

    _uses_only(args, args.scene)
    kw = {}
    if args.resolution:
        kw["resolution"] = args.resolution
    if args.dt is not None:
        kw["dt"] = args.dt
    if args.force:
        kw["force"] = True
    return _with_params(scenes.SCENES[args.scene](**kw), _settings(args))


SHAPING = VESSEL_OPTIONS + CHANNEL_OPTIONS + ("dt", "force")  # every scene option


def _config_scene(args):
    """The scene and [run] settings of ``--config FILE``; scene options would be ambiguous."""
    from sphjax import config

    given = [f"--{k.replace('_', '-')}" for k in SHAPING if getattr(args, k) not in (None, False)]
    if args.scene is not None or given:
        extra = " ".join(([args.scene] if args.scene else []) + given)
        raise UsageError(
            f"--config gives the whole scene: drop {extra} (edit {args.config} instead)"
        )
    run = config.run_settings(args.config)  # its [run] first: a file with only a bad one
    return _with_params(config.load(args.config), _settings(args)), run


def cmd_run(args) -> int:
    from sphjax import io, plot, runner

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
        io.own(out, out / "snapshot_final.png"),
        title=f"{scene.name}, t = {float(result.state.t):.4g} s",
    )
    if scene.platelets is not None:
        plot.series(
            result.observables,
            "height",
            io.own(out, out / "thrombus_height.png"),
            "thrombus height (µm)",
            scale=1e6,
        )
    last = result.observables[-1]
    print(json.dumps({"out": str(out), "wall_s": round(result.wall_s, 2), **last}))
    return 0


def _checked(args, size: dict, **given) -> int:
    """``--check``: print what was checked (the work's size and the settings) and stop."""
    print(json.dumps({"check": "ok", "verb": args.verb, **given, **size}))
    return 0


def _limits(args):
    """The ``Limits`` of the ``--max-*`` options (``sphjax.work``; --max-memory in GB)."""
    from sphjax.work import Limits

    given = {
        name: getattr(args, f"max_{name}") * (1e9 if name == "memory" else 1)
        for name in ("steps", "outputs", "particles", "members", "memory")
        if getattr(args, f"max_{name}", None) is not None
    }
    return Limits(**given)


def _first(*values):
    """The first value that is given (not None): an option, then the file, then the default."""
    return next(v for v in values if v is not None)


def cmd_validate(args) -> int:
    from sphjax import owned
    from sphjax.validate import plan, plot_profiles, validate

    json_out = None if args.json is None else Path(args.json)
    png = Path(args.png) if args.png else json_out and owned.beside(json_out, ".png", "--json")
    figure = "--png" if args.png else "the figure beside --json"
    _outputs(args, *[(o, p) for o, p in (("--json", json_out), (figure, png)) if p is not None])
    planned = plan(args.case, args.resolution, limits=_limits(args))
    if args.check:
        return _checked(args, planned["size"], json=args.json, png=png and str(png))
    result = validate(args.case, args.resolution, progress=not args.quiet, limits=_limits(args))
    summary = {k: v for k, v in result.items() if k != "profiles"}
    print(json.dumps(summary, indent=1))
    if json_out:
        owned.write_json(json_out, summary)
    if png:
        plot_profiles(result, png)
    return 0


def cmd_animate(args) -> int:
    from sphjax.animate import AnimationError, animate

    source = Path(args.source)
    out = Path(args.out or (source if source.is_dir() else source.parent) / "animation.gif")
    _outputs(args, ("--out", out))
    try:
        path = animate(source, out, fps=args.fps, dpi=args.dpi, progress=not args.quiet)
    except AnimationError as err:
        print(f"sphjax animate: {one_line(err)}", file=sys.stderr)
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
    from sphjax import fit, owned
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


FIT_OPTIONS = {  # the options of each optimizer that the others ignore (with their defaults)
    "cma": {"evaluations": 200},
    "gradient": {"iterations": 100, "lr": 0.05, "patience": 15},
}


def _fit_posterior(args, targets) -> int:
    """``sphjax fit --posterior``: MCMC on a synthetic likelihood (``sphjax.posterior``);
    the samples and 90 % intervals to --out, the chain beside it (.chain.h5, which
    --resume continues), the corner figure (.corner.png)."""
    from sphjax import owned, posterior
    from sphjax.simulator import Simulator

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


def cmd_sweep(args) -> int:
    """Members that differ in Re, run as one batched program, or in turn on a CPU
    (sphjax.sweep)."""
    from sphjax import ensemble, io, owned, plot, runner, work
    from sphjax.sweep import re_sweep, sweep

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
    io.write_text(out / "observables.json", json.dumps(summary, indent=1))
    ensemble.figure(stats, io.own(out, out / "ensemble.png"))
    fig, ax = plot.plt.subplots(figsize=(6, 4))
    for rows, re, seed in zip(result.observables, res, result.seeds, strict=True):
        label = f"Re = {re:g}" + (f", seed {seed}" if seeds else "")
        plot.series(rows, "height", None, "thrombus height (µm)", 1e6, label, ax)
    fig.tight_layout()
    owned.save_figure(fig, io.own(out, out / "thrombus_height.png"), dpi=120)
    plot.plt.close(fig)
    last = [
        {"re": re, "seed": seed, **rows[-1]}
        for rows, re, seed in zip(result.observables, res, result.seeds, strict=True)
    ]
    brief = {"out": str(out), "wall_s": round(result.wall_s, 2), "path": result.path}
    print(json.dumps(brief | {"members": last}))
    return 0


def _vessel_keywords(args, verb: str) -> dict:
    """The keywords of ``scenes.vessel`` that ``sweep`` and ``ensemble run`` take from the
    command line (every member is built with them; its Re comes from --re)."""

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
    if args.platelet_area is not None:
        kw["platelet_area"] = args.platelet_area
    if args.paper_rules:
        kw["paper_rules"] = True
    if args.tau_act is not None:
        kw["tau_act"] = args.tau_act
    kw.update(_stenosis(args))
    if args.inlet_profile is not None:
        kw["inlet_profile"] = args.inlet_profile
    if args.force:
        kw["force"] = True
    rest = _vessel_settings(kw, _settings(args))
    if rest:
        raise UsageError(
            f"{verb}: --set {' '.join(rest)} is not a keyword of sphjax.scenes.vessel, which "
            f"builds every member (inlet_velocity comes from --re): drop it"
        )
    return kw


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


def cmd_ensemble(args) -> int:
    """Statistics over run directories (sphjax.ensemble), grouped by Re."""
    from sphjax import ensemble, owned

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
    """Every (Re, seed) member of the vessel as one Dask task (``sphjax.ensemble.run``)."""
    import functools

    from sphjax import ensemble, io, owned, scenes, study, work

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
        owned.write_json(io.own(root, root / "statistics.json"), done.statistics)
        ensemble.figure(done.statistics, io.own(root, root / "ensemble.png"))
        brief["groups"] = [
            {"key": g["key"], "members": len(g["members"]), "t": g["t"][-1]}
            for g in done.statistics["groups"]
        ]
    print(json.dumps(brief))
    for m in failed:
        print(f"sphjax: {m['name']} failed: {one_line(m.get('why', ''))}", file=sys.stderr)
    return 3 if failed else 0


def parser() -> argparse.ArgumentParser:
    """The command line: one sub-parser per verb (``_VERB_verb``)."""
    p = Parser(prog="sphjax", description=__doc__, formatter_class=HelpFormatter)
    p.add_argument(
        "--version", action="version", version=f"sphjax {_version()}", help="print it and exit"
    )
    sub = p.add_subparsers(dest="verb", required=True)
    for add in (_run_verb, _validate_verb, _animate_verb, _fit_verb, _sweep_verb, _ensemble_verb):
        add(sub, HelpFormatter)
    return p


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
    _add_check(r)
    _add_limits(r)
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=cmd_run)


def _add_check(p: argparse.ArgumentParser) -> None:
    """``--check``: validate everything, report the work's size, stop before compiling."""
    p.add_argument(
        "--check",
        action="store_true",
        help="check every input and output path, print the work's size (steps, outputs, "
        "particles, members, memory estimate) as JSON and stop before compiling or writing",
    )


def _add_limits(p: argparse.ArgumentParser) -> None:
    """The ``--max-*`` options of ``sphjax.work.Limits``: the largest run accepted."""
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
    """``--inlet-profile``, ``--force`` and ``--set``: changes to the scene as built."""
    p.add_argument(*INLET_PROFILE[0], **INLET_PROFILE[1])
    p.add_argument("--force", action="store_true", help="run even if dt exceeds a stability limit")
    p.add_argument("--set", action="append", default=None, metavar="NAME=VALUE", help=SET_HELP)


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


def _add_stenosis(p: argparse.ArgumentParser) -> None:
    """The vessel's stenosis options (``_stenosis`` reads them)."""
    p.add_argument("--stenosis", type=SEVERITY, default=None, metavar="S", help=STENOSIS_HELP)
    p.add_argument(
        "--eccentricity", type=ECCENTRICITY, default=None, metavar="E", help=ECCENTRICITY_HELP
    )


def _stenosis(args) -> dict:
    """``vessel``'s keyword arguments of ``--stenosis`` and ``--eccentricity``."""

    if args.eccentricity is not None and not args.stenosis:
        raise UsageError(
            "--eccentricity shares a stenosis between the walls: give --stenosis S > 0"
        )
    kw = {} if args.stenosis is None else {"stenosis": args.stenosis}
    if args.eccentricity is not None:
        kw["stenosis_eccentricity"] = args.eccentricity
    return kw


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


def _validate_verb(sub, fmt) -> None:
    v = sub.add_parser(
        "validate", help="compare a case with its analytic solution", formatter_class=fmt
    )
    v.add_argument(
        "case",
        choices=["poiseuille", "couette", "taylor-green", "womersley"],
        help="the analytic case (womersley: alpha 3, amplitude 1, sphjax.validate.womersley)",
    )
    v.add_argument(
        "--resolution",
        type=COUNT,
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
    v.add_argument(
        "--overwrite", action="store_true", help="replace the --json and --png sphjax wrote"
    )
    _add_check(v)
    _add_limits(v)
    v.add_argument("--quiet", action="store_true", help="no progress bar")
    v.set_defaults(func=cmd_validate)


def _animate_verb(sub, fmt) -> None:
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
    a.add_argument("--fps", type=FPS, default=8.0, help="frames (snapshots) per second")
    a.add_argument("--dpi", type=DPI, default=100, help="resolution of the frames, dots per inch")
    a.add_argument("--overwrite", action="store_true", help="replace an --out sphjax wrote")
    a.add_argument("--quiet", action="store_true", help="no progress bar")
    a.set_defaults(func=cmd_animate)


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


def _add_several_re(p, what: str) -> None:
    """``--re`` of a verb that runs several Reynolds numbers (required)."""
    p.add_argument(
        "--re", type=POSITIVE, nargs="+", required=True, help=f"{what} (required, no default)"
    )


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
    _add_check(w)
    _add_limits(w)
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.set_defaults(func=cmd_sweep)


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


def _ensemble_verb(sub, fmt) -> None:
    e = sub.add_parser(
        "ensemble",
        help="mean and 95 %% interval of the thrombus observables over run directories",
        formatter_class=fmt,
        description="Pools any run directories (sweep members, runs of other days), groups "
        "them by Re and writes the statistics of sphjax.ensemble as JSON and a figure. "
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
        "statistics of sphjax.ensemble). The same command again does only the missing "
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
    _add_check(e)
    _add_limits(e)
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=cmd_ensemble_run, verb="ensemble run")
    return e


class UsageError(ValueError):
    """Options of a command line that do not go together (a flag without its partner, two
    that exclude each other, one the verb or scene does not use): exit 2, as argparse's own
    errors. A scene's values that are refused are ``SceneError``, raised by the library."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (a scheduler's stop, ``kill``), raised where the program is, as Ctrl-C is."""


def _terminate(signum, frame):
    raise Terminated


@contextlib.contextmanager
def _terminable():
    """SIGTERM raises ``Terminated`` while the block runs (in the main thread only, where
    Python delivers signals; elsewhere nothing is changed).

    Python ignores an exception raised inside a finaliser or a weakref callback (it only
    prints "Exception ignored"), so a stop that lands in one would be lost and the run would
    go on: such a ``Terminated`` or Ctrl-C's ``KeyboardInterrupt`` is signalled again a
    moment later, from a timer thread so that it is not handled inside the hook itself.
    """
    import os
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    hook = sys.unraisablehook

    def redeliver(unraisable):
        stop = unraisable.exc_value
        if isinstance(stop, KeyboardInterrupt):  # Ctrl-C is lost there the same way
            again = signal.SIGTERM if isinstance(stop, Terminated) else signal.SIGINT
            threading.Timer(0.05, os.kill, (os.getpid(), again)).start()
        else:
            hook(unraisable)

    handler = signal.signal(signal.SIGTERM, _terminate)
    sys.unraisablehook = redeliver
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, handler)
        sys.unraisablehook = hook


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    study = argv[:2] == ["ensemble", "run"]  # a run directory named run: write ./run
    # parsed before JAX is imported: --help answers at once
    args = ensemble_run_parser().parse_args(argv[2:]) if study else parser().parse_args(argv)
    from sphjax.fit import PairOverflowError
    from sphjax.scene import SceneError
    from sphjax.simulation import StarvedError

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


def _resumable(args) -> str:
    """What a stopped command kept, and how a run goes on."""
    where = getattr(args, "out", None)
    kept = f"; what was written in {where} is kept" if where else ""
    again = {
        "run": " (sphjax run: continue it with --restart)",
        "ensemble run": " (the same command continues it)",
    }.get(args.verb, "")
    return kept + again


def _fault(args, err: OSError) -> str:
    """The message of a write or read the machine failed: the path, the cause, what next."""
    import errno

    path = err.filename or "a file"
    why = err.strerror or str(err)
    mend = "free some space" if err.errno in (errno.ENOSPC, errno.EDQUOT) else "mend the fault"
    return f"cannot write or read {path}: {why}: {mend}, then run again{_resumable(args)}"


if __name__ == "__main__":
    sys.exit(main())
