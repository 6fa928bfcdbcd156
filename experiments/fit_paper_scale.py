"""The twin experiment at the paper's scale: K_ad, K_ag and d_ad from ensemble-mean heights.

    PYTHONPATH=. python experiments/fit_paper_scale.py [--evaluations 60] [--seeds 4]

Scene: the paper's vessel (130 x 20 um, 30 um injury) at dx = 2 um, 1,344 particles, the
paper's rules (platelets on the injury from t = 0, so a thrombus forms within the horizon),
the thrombus from a platelet's first link, springs smoothed over 0.2 um (which d_ad needs
for a gradient; the truth and the fit share it), Re 0.01, 0.02 and 0.03.
Targets: the mean robust height of 4 seeds (``--seeds``) per Re at 1.04, 2.07, 3.11 and
4.15 ms (the 2,500-10,000 steps of the first searches' dt, here whole steps of the box's
dt), made by the true parameters, the paper's K_ad = 9e9, K_ag = 4.5e9 1/s^2, d_ad =
3 um, on seeds 1000, 1001, ... (``TARGET_SEEDS``) that the fit never runs: the truth does
not fit its own noise away (L(truth) > 0).
Box: centred on the prior, not on the truth or a start: K_ad 6e9 and K_ag 3e9 1/s^2 within
a factor 3 (the truth 37 % of the way to the upper edge, in log), d_ad 3.3 um within a
factor 1.4 (2.36-4.62 um: the truth 28 % of the way to the lower edge, which stays above
r0 + smoothing = 2.2 um, below which no bond holds and ``fit`` refuses to go). The search
starts at the box's centre. The box's upper ends set dt = 2.14e-7 s (the springs' stiffest),
so the 4.15 ms take 19,400 steps.

The fit is derivative-free (``fit.search``, CMA-ES on seeds 0 .. seeds - 1): over 10^4
steps a trajectory's gradient does not predict the ensemble's (``grad_ensemble.py``); a
gradient costs about 5 forward runs at this size (``grad_bench.py --vessel``). The loss is
``fit``'s, L = sum over Re of the mean over times of ((h - H) / dx)^2.

What the targets can tell apart: the truth run on ``NOISE_DRAWS`` further sets of seeds
(2000, ...) against the targets gives the loss a fresh ensemble of the same model makes,
L_noise, here the mean of those draws (each draw is kept: one alone is uncertain by about a
factor 2); the truth on the fit's own seeds is one more such draw. Every evaluated point
whose loss lies below L_noise fits the targets as well as the truth does on other seeds;
the range of each parameter over those points is its interval. A parameter whose interval
is narrower than 10 % either way is determined by these targets. (The searches of
docs/fitting.md were made by the earlier harness: targets and fit on the same seeds, one
noise draw, a box around a start 40 / 40 / 30 % below the truth; their blocks keep what
they were.)

Cost, measured: a forward evaluation is 12 runs of 10^4 steps, about a minute of one
core with the members in turn (``gradients.observed_run``); batched by ``jax.vmap``, as
they first were, it took about 6 min on a shared core. The first two evaluations (d_ad of
1.8 and 1.2 um, below r0 = 2 um) formed no thrombus at all, L = 120.6 dx^2, the targets'
own size: below r0 the search meets a plateau.

Writes block ``paper_scale`` of results/fit_parameters.json and
results/fit_paper_scale.png; the targets and every evaluation are kept in runs/ as they
are made (``--report WHY`` summarises them, e.g. for a search stopped early, and
``--resume`` goes on with them, to ``--evaluations`` in all).

    PYTHONPATH=. python experiments/fit_paper_scale.py --seeds 8 --gauss-newton 0.25

What the targets determine before a fit: the Gauss-Newton matrix of the loss at the
truth, from central differences of the ensemble-mean heights at log steps +-0.25 (the
fit's own seeds at every point), and the region where it puts the loss below L_noise
(``gauss_newton``).

    PYTHONPATH=. python experiments/fit_paper_scale.py --gradient 12

The gradient fit on the same loss, seeds, start and bounds (``fit.fit``, Adam), against the
search's kept history (``results/fit_paper_scale.history.json``): block ``paper_scale`` of
results/fit_vs_cma.json (``--gradient-report`` compares a fit stopped early).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np
from common import PAPER_RE, ROOT, keep, panels, reached, stored

from sphjax.analysis import fit

TRUE = {"K_ad": 9e9, "K_ag": 4.5e9, "d_ad": 3e-6}
START = {"K_ad": 6e9, "K_ag": 3e9, "d_ad": 3.3e-6}  # the prior's centre: the box's centre
SPAN = {"K_ad": 3.0, "K_ag": 3.0, "d_ad": 1.4}
TIMES_S = tuple(n * 4.146e-7 for n in (2500, 5000, 7500, 10000))  # rounded to whole steps
TARGET_SEEDS = 1000  # the targets' seeds: TARGET_SEEDS, TARGET_SEEDS + 1, ...
NOISE_SEEDS, NOISE_DRAWS = 2000, 3  # draws j = 0, 1, 2 from NOISE_SEEDS + j * seeds
SCENE = {"dx": 2e-6, "paper_rules": True, "persist": 0.0, "smoothing": 2e-7}
DETERMINED = 0.1
# the truth within the middle half of the box in log, so that no interval ends on its edge
assert all(abs(math.log(TRUE[n] / START[n])) <= 0.5 * math.log(SPAN[n]) for n in TRUE)


def steps_of(dt: float) -> list[int]:
    """The target times as whole numbers of steps of ``dt``."""
    return [round(t / dt) for t in TIMES_S]


def seed_sets(seeds: int) -> dict:
    """The seeds of the fit, of the targets and of each noise draw: no two sets share one."""
    return {
        "fit": list(range(seeds)),
        "targets": list(range(TARGET_SEEDS, TARGET_SEEDS + seeds)),
        "noise": [
            list(range(NOISE_SEEDS + j * seeds, NOISE_SEEDS + (j + 1) * seeds))
            for j in range(NOISE_DRAWS)
        ],
    }


def targets_for(seeds, times, heights=None) -> fit.Targets:
    """Every Re's series at ``times`` (``heights``, m, one list per Re, or zeros to be
    filled), the ensemble of ``seeds``."""
    heights = heights or [(0.0,) * len(times)] * len(PAPER_RE)
    series = tuple(
        fit.Series(re, tuple(times), tuple(h)) for re, h in zip(PAPER_RE, heights, strict=True)
    )
    return fit.Targets(series, dict(START), dict(SCENE), None, SPAN, seeds=tuple(seeds))


def loss(heights: list, targets: list, dx: float) -> float:
    """``fit``'s loss: the sum over Re of the mean over times of ((h - H) / dx)^2."""
    return sum(
        float(np.mean(((np.asarray(h) - np.asarray(t)) / dx) ** 2))
        for h, t in zip(heights, targets, strict=True)
    )


class Against:
    """``fit.search``'s objective: the loss of an objective's heights against fixed
    targets (each Re's heights, m), so that the program need not be rebuilt for them."""

    def __init__(self, objective: fit.Objective, targets: list, dx: float):
        self.objective, self.heights, self.dx = objective, targets, dx
        self.targets = objective.targets

    def value(self, values: dict):
        _, heights = self.objective.value(values)
        return loss(heights, self.heights, self.dx), heights


def figure(history: list, noise: float, path: Path, seeds: int) -> None:
    with panels(path, 1, 2, figsize=(10, 3.6)) as (fig, (a, b)):
        k = np.arange(len(history))
        loss = np.array([r["loss"] for r in history])
        a.semilogy(k, loss, ".", ms=4, label="evaluation")
        a.semilogy(k, np.minimum.accumulate(loss), "-", label="best so far")
        a.axhline(noise, color="k", ls="--", lw=1, label=f"truth on {seeds} other seeds")
        a.set(xlabel=f"forward evaluation ({3 * seeds} runs each)", ylabel="loss (dx²)")
        a.legend(fontsize=8)
        for name in TRUE:
            ratio = np.array([r["params"][name] / TRUE[name] for r in history])
            b.plot(k, ratio, ".", ms=3, label=name)
        b.axhline(1.0, color="k", lw=1)
        b.set(xlabel="forward evaluation", ylabel="parameter / truth")
        b.legend(fontsize=8)
        fig.suptitle(
            f"Twin at the paper's scale: CMA-ES on {seeds}-seed mean robust heights at Re 0.01-0.03",
            fontsize=9,
        )


class Files(NamedTuple):
    """Where a search with ``seeds`` seeds per Re keeps its setup and evaluations (runs/),
    and the block and figure its report writes; 4 seeds, the first search, has no suffix."""

    setup: Path
    history: Path
    block: str
    figure: Path


def files(seeds: int) -> Files:
    tail = "" if seeds == 4 else f"_{seeds}seeds"
    name = f"fit_paper_scale{tail}"
    return Files(
        ROOT / "runs" / f"{name}.setup.json",
        ROOT / "runs" / f"{name}.history.json",
        f"paper_scale{tail}",
        ROOT / "results" / f"{name}.png",
    )


def run(evaluations: int, seeds: int, resume: bool = False) -> str:
    """Targets (``seed_sets``' ``targets``), the noise draws and the search on the fit's
    seeds; the setup and every evaluation are kept in runs/ as they are made, so
    ``report`` can summarise a search stopped early, and ``resume`` go on with it (from
    the kept setup, replaying the kept evaluations) up to ``evaluations`` in all."""
    where, sets = files(seeds), seed_sets(seeds)
    dt = targets_for(sets["fit"], [0.0]).scene_for(PAPER_RE[0]).dt
    times = [n * dt for n in steps_of(dt)]
    fitted = fit.Objective(targets_for(sets["fit"], times))
    dx = SCENE["dx"]
    kept = []
    if resume:
        setup = json.loads(where.setup.read_text())
        if setup.get("seeds") != sets or setup.get("span") != SPAN:
            raise SystemExit(
                f"{where.setup} was made by the earlier harness (targets on the fit's seeds, "
                "a box around a start): move it aside and start a new search"
            )
        if not np.isclose(setup["dt"], dt, rtol=1e-12):
            raise SystemExit(f"{where.setup} was made with dt {setup['dt']:.6g} s, not {dt:.6g}")
        kept = fit.read_history(where.history) if where.history.exists() else []
        targets, noise = setup["targets"], setup["noise"]
    else:
        _, targets = fit.Objective(targets_for(sets["targets"], times)).value(TRUE)
        draws = [fit.Objective(targets_for(k, times)).value(TRUE)[1] for k in sets["noise"]]
        _, own = fitted.value(TRUE)
        noise = float(np.mean([loss(h, targets, dx) for h in draws]))
        where.setup.parent.mkdir(exist_ok=True)
        setup = {
            "dt": dt,
            "span": SPAN,
            "seeds": sets,
            "targets": targets,
            "fresh": draws,
            "noise_draws": [loss(h, targets, dx) for h in draws],
            "noise": noise,
            "truth_on_fit_seeds": loss(own, targets, dx),
        }
        where.setup.write_text(json.dumps(setup, indent=1))
    print(f"dt {dt:.4g} s; targets {targets}; L_noise {noise:.4g} dx^2", flush=True)
    objective = Against(fitted, targets, dx)
    return fit.search(objective, evaluations=evaluations, record=where.history, resume=kept).stopped


def report(stopped: str, seeds: int) -> None:
    where = files(seeds)
    setup, history = json.loads(where.setup.read_text()), fit.read_history(where.history)
    noise = setup["noise"]
    best = min(history, key=lambda r: r["loss"])
    within = [r for r in history if r["loss"] <= noise]
    intervals = {
        n: [min(r["params"][n] for r in within), max(r["params"][n] for r in within)]
        if within
        else None
        for n in TRUE
    }
    steps = steps_of(setup["dt"])
    out = {
        "scale": f"the paper's vessel 130 x 20 um, dx 2 um, 1344 particles, the paper's rules, "
        f"persist 0, smoothing 0.2 um, dt {setup['dt']:.4g} s, {steps[-1]} steps",
        "re": list(PAPER_RE),
        "steps": steps,
        "seeds": setup["seeds"],
        "true": TRUE,
        "start": START,
        "span": SPAN,
        "targets_m": setup["targets"],
        "truth_on_other_seeds_m": setup["fresh"],
        "loss_noise_draws_dx2": setup["noise_draws"],
        "loss_truth_on_fit_seeds_dx2": setup["truth_on_fit_seeds"],
        "loss_noise_dx2": noise,
        "setup_note": setup.get("note"),
        "evaluations": len(history),
        "stopped": stopped,
        "best": best["params"],
        "best_loss_dx2": best["loss"],
        "best_relative_error": {n: best["params"][n] / TRUE[n] - 1 for n in TRUE},
        "points_below_noise": len(within),
        "interval_below_noise": intervals,
        "determined": {
            n: None
            if iv is None
            else bool(iv[0] >= (1 - DETERMINED) * TRUE[n] and iv[1] <= (1 + DETERMINED) * TRUE[n])
            for n, iv in intervals.items()
        },
        "wall_s": history[-1]["wall_s"],
    }
    path = ROOT / "results" / "fit_parameters.json"
    data = stored(path)
    if "gauss_newton" in data.get(where.block, {}):  # made apart (``gauss_newton``)
        out["gauss_newton"] = data[where.block]["gauss_newton"]
    keep(path, {where.block: out})
    (ROOT / "results" / where.history.name).write_text(json.dumps(history, indent=1) + "\n")
    figure(history, noise, where.figure, seeds)
    shown = ("best", "best_relative_error", "interval_below_noise", "determined")
    print(json.dumps({k: out[k] for k in shown}, indent=1))


def gauss_newton(seeds: int, step: float, points: dict | None = None) -> None:
    """What the targets determine before any fit: the Gauss-Newton matrix of the fit's
    own loss at the truth, M = J^T W J, near which L(u) = u^T M u (u the log parameters
    from the truth, W the loss's weights: the mean over times, summed over Re), with J the
    central differences of the ensemble-mean heights at u = +-``step`` (the fit's own seeds
    at every point: common random numbers). Within u^T M u <= L_noise a
    point fits the targets as well as the truth does on other seeds: each parameter's
    half-width there is sqrt(L_noise (M^-1)_pp) with the others free, sqrt(L_noise / M_pp)
    with them held. The loss at each of the points is kept too, the model's check.
    ``points`` (each parameter's heights at +-step, as kept): summarise those instead of
    running them. Block ``STEP`` of ``gauss_newton`` in the search's results block."""
    where = files(seeds)
    setup = json.loads(where.setup.read_text())
    dx, names, noise = SCENE["dx"], list(TRUE), setup["noise"]
    if points is None:
        times = [n * setup["dt"] for n in steps_of(setup["dt"])]
        objective = fit.Objective(targets_for(seed_sets(seeds)["fit"], times))
        points = {}
        for name in names:
            ends = {}
            for sign, end in ((1, "plus_m"), (-1, "minus_m")):
                values = {**TRUE, name: TRUE[name] * math.exp(sign * step)}
                ends[end] = objective.value(values)[1]
                print(f"{name} x exp({sign * step:+g}): {ends[end]}", flush=True)
            points[name] = ends
    columns = [
        ((np.asarray(points[n]["plus_m"]) - np.asarray(points[n]["minus_m"])) / (2 * step * dx))
        for n in names
    ]
    J = np.stack([c.ravel() for c in columns], axis=1)  # (Re x times, parameters): dx / log
    M = J.T @ (J / len(TIMES_S))
    eig, vec = np.linalg.eigh(M)
    joint = fit.standard_errors(M / noise)  # sqrt(L_noise (M^-1)_pp); inf if undetermined
    alone = np.sqrt(noise / np.diag(M))
    out = {
        "step_log": step,
        "heights_m": points,
        "loss_dx2": {
            n: {end: loss(points[n][end], setup["targets"], dx) for end in ("plus_m", "minus_m")}
            for n in names
        },
        "loss_predicted_dx2": {n: float(M[k, k] * step**2) for k, n in enumerate(names)},
        "jacobian_dx_per_log": J.tolist(),
        "matrix_dx2": M.tolist(),
        "eigenvalues_dx2": eig.tolist(),
        "eigenvectors": vec.T.tolist(),
        "loss_noise_dx2": noise,
        "half_width_log_others_free": dict(zip(names, joint.tolist(), strict=True)),
        "half_width_log_others_held": dict(zip(names, alone.tolist(), strict=True)),
        "determined": {
            n: bool(np.expm1(j) <= DETERMINED) for n, j in zip(names, joint, strict=True)
        },
    }
    path = ROOT / "results" / "fit_parameters.json"
    data = json.loads(path.read_text())
    data[where.block].setdefault("gauss_newton", {})[f"{step:g}"] = out
    path.write_text(json.dumps(data, indent=1) + "\n")
    shown = ("loss_dx2", "loss_predicted_dx2", "eigenvalues_dx2", "half_width_log_others_free")
    print(json.dumps({k: out[k] for k in shown}, indent=1))


GRADIENT = ROOT / "runs" / "fit_paper_scale.gradient.json"
FORWARD_COST = ROOT / "runs" / "fit_paper_scale.forward_s.json"


def paper_objective(seeds: int = 4) -> tuple[fit.Objective, dict]:
    """The search's objective with its targets' heights in it (so that it has a gradient),
    and the search's setup (runs/, ``run``)."""
    setup = json.loads(files(seeds).setup.read_text())
    times = [n * setup["dt"] for n in steps_of(setup["dt"])]
    targets = targets_for(seed_sets(seeds)["fit"], times, setup["targets"])
    return fit.Objective(targets), setup


def gradient_fit(iterations: int, lr: float) -> None:
    """The gradient fit on the search's loss, seeds, start and bounds (``fit.fit``: Adam in
    u = log(theta / theta_start), lr cosine-decayed). A forward evaluation of the same
    objective is timed first; the fit's iterations are kept in runs/ as they are made."""
    objective, _ = paper_objective()
    objective.value(START)  # compiled before it is timed
    t0 = time.perf_counter()
    objective.value(START)
    forward = time.perf_counter() - t0
    FORWARD_COST.write_text(json.dumps({"forward_evaluation_s": forward}))
    print(f"a forward evaluation: {forward:.1f} s", flush=True)
    fit.fit(objective, iterations, lr, loss_tol=0.0, patience=iterations, record=GRADIENT)
    gradient_report(lr)


def gradient_report(lr: float) -> None:
    """The kept gradient fit against the kept search: each method's best, and the
    forward-evaluation equivalents each takes to reach the loss both reach and the targets'
    noise level, a gradient iteration counted as its cost over a forward evaluation's (the
    median time between iterations after the first, which compiles, over the timed forward
    evaluation). Writes block ``paper_scale`` of results/fit_vs_cma.json."""
    block = json.loads((ROOT / "results" / "fit_parameters.json").read_text())["paper_scale"]
    forward = json.loads(FORWARD_COST.read_text())["forward_evaluation_s"]
    rows = {
        "gradient": json.loads(GRADIENT.read_text()),
        "cma": json.loads((ROOT / "results" / "fit_paper_scale.history.json").read_text()),
    }
    per_iteration = float(np.median(np.diff([r["wall_s"] for r in rows["gradient"]])))
    ratio = per_iteration / forward
    noise = block["loss_noise_dx2"]
    best = {m: min(r, key=lambda x: x["loss"]) for m, r in rows.items()}
    common = max(b["loss"] for b in best.values())
    unit = {"gradient": ratio, "cma": 1.0}  # forward evaluations per row
    out = {
        "scale": block["scale"] + ", 3 Re x 4 seeds",
        "true": TRUE,
        "start": START,
        "loss_noise_dx2": noise,
        "forward_evaluation_s": forward,
        "gradient_iteration_s": per_iteration,
        "gradient_over_forward": ratio,
        "lr": lr,
        "common_level": common,
        "gradient_at_start_u": rows["gradient"][0]["grad_u"],  # dL/du, u = log theta
        "methods": {},
    }
    for m, r in rows.items():
        levels = {"common": reached(r, common), "noise": reached(r, noise)}
        out["methods"][m] = {
            "evaluations": len(r),
            "best_loss": best[m]["loss"],
            "best_params": best[m]["params"],
            "relative_error": {n: best[m]["params"][n] / TRUE[n] - 1 for n in TRUE},
            "forward_evaluations_to": {
                k: None if hit is None else hit["runs"] * unit[m] for k, hit in levels.items()
            },
            "history": [{k: x[k] for k in ("loss", "params", "wall_s")} for x in r],
        }
        print(f"{m}: best {best[m]['loss']:.4g} dx^2 in {len(r)}; to {common:.4g}: {levels}")
    path = ROOT / "results" / "fit_vs_cma.json"
    data = json.loads(path.read_text())
    data["paper_scale"] = out
    path.write_text(json.dumps(data, indent=1) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--evaluations", type=int, default=60)
    ap.add_argument("--seeds", type=int, default=4, help="seeds per Re in the targets and the fit")
    ap.add_argument(
        "--report",
        metavar="WHY",
        default=None,
        help="only summarise the kept setup and evaluations, saying why the search ended",
    )
    ap.add_argument(
        "--gradient",
        type=int,
        metavar="ITERATIONS",
        default=None,
        help="instead, the gradient fit of that many iterations against the kept search",
    )
    ap.add_argument("--lr", type=float, default=0.08, help="the gradient fit's step in u")
    ap.add_argument(
        "--gradient-report",
        action="store_true",
        help="only compare the kept gradient fit (e.g. one stopped early) with the search",
    )
    ap.add_argument(
        "--gauss-newton",
        type=float,
        metavar="STEP",
        default=None,
        help="instead, the Gauss-Newton matrix of the loss at the truth, by differences at "
        "log steps +-STEP (results: the search's block, 'gauss_newton')",
    )
    ap.add_argument(
        "--gauss-newton-report",
        type=float,
        metavar="STEP",
        default=None,
        help="only summarise the kept heights of --gauss-newton STEP again",
    )
    ap.add_argument(
        "--resume",
        action="store_true",
        help="go on with the search kept in runs/ (its setup, replaying its evaluations)",
    )
    args = ap.parse_args()
    if args.gradient:
        gradient_fit(args.gradient, args.lr)
        return
    if args.gauss_newton:
        gauss_newton(args.seeds, args.gauss_newton)
        return
    if args.gauss_newton_report:
        kept = json.loads((ROOT / "results" / "fit_parameters.json").read_text())
        step = args.gauss_newton_report
        points = kept[files(args.seeds).block]["gauss_newton"][f"{step:g}"]["heights_m"]
        gauss_newton(args.seeds, step, points)
        return
    if args.gradient_report:
        gradient_report(args.lr)
        return
    stopped = args.report or run(args.evaluations, args.seeds, args.resume)
    report(stopped, args.seeds)


if __name__ == "__main__":
    main()
