"""The gradient fit against CMA-ES on the same twin loss, both timed in one process.

    pip install -e ".[cma]"
    python experiments/fit_vs_cma.py [--iterations 30 --evaluations 240]

The twin experiment of ``fit_parameters.py`` (its vessel, parameters, start 40 / 40 / 10 %
off and targets made by the true model): the loss is ``fit.Objective``'s, the robust
height a run reports, in squared spacings. The gradient fit is ``fit.fit`` (Adam in
u = log(theta / theta_start), one forward and backward run per iteration); CMA-ES (Hansen's
``cma``, an optional extra; ``fit.search``) searches the same u within the same bounds,
from the same start, with forward runs only (the same compiled loss, without its
gradient). For each:
the best loss, the parameters there, and the wall time and runs to reach the loss both
reach (the larger of their best losses); a gradient run is also counted in forward-run
units by the ratio of its cost to a forward run's, measured here. Writes
results/fit_vs_cma.json.

    python experiments/fit_vs_cma.py --cost 3

Only the cost: a forward run and a gradient of the same objective, in turn, the least of
3 each (block ``cost`` of results/fit_vs_cma.json, the file's other blocks kept).
"""

from __future__ import annotations

import argparse
import json
import time

import twin
from common import ROOT, keep, reached
from twin import START, TRUE

from sphjax.analysis import fit


def cost(objective: fit.Objective, repeat: int) -> None:
    """The least of ``repeat`` forward runs and gradients of ``objective`` at its start,
    timed in turn after both are compiled: block ``cost`` of results/fit_vs_cma.json."""
    start = dict(objective.targets.start)
    for f in (objective.value, objective.value_and_grad):  # compiled before timing
        f(start)
    times = {"forward_s": [], "gradient_s": []}
    for _ in range(repeat):
        for key, f in (("forward_s", objective.value), ("gradient_s", objective.value_and_grad)):
            t0 = time.perf_counter()
            f(start)
            times[key].append(time.perf_counter() - t0)
    out = {
        "scale": "the twin of fit_parameters.py: vessel 20 x 10 um, dx 2 um, Re 0.05, 1 ms",
        "start": start,
        "span": objective.targets.span,
        **{k: min(v) for k, v in times.items()},
        "all_s": times,
        "gradient_over_forward": min(times["gradient_s"]) / min(times["forward_s"]),
    }
    keep(ROOT / "results" / "fit_vs_cma.json", {"cost": out})
    print(json.dumps({k: out[k] for k in ("forward_s", "gradient_s", "gradient_over_forward")}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--lr", type=float, default=0.08)
    ap.add_argument("--evaluations", type=int, default=240)
    ap.add_argument("--sigma", type=float, default=0.3, help="CMA-ES step in u")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--cost", type=int, metavar="REPEAT", default=None, help="only time the two, REPEAT x"
    )
    args = ap.parse_args()
    targets = twin.targets()[0]
    objective = fit.Objective(targets)
    if args.cost:
        cost(objective, args.cost)
        return
    start = dict(targets.start)
    for f in (objective.value, objective.value_and_grad):  # compile both before timing
        f(start)
    t0 = time.perf_counter()
    objective.value(start)
    t_forward = time.perf_counter() - t0
    t0 = time.perf_counter()
    objective.value_and_grad(start)
    t_gradient = time.perf_counter() - t0
    result = fit.fit(objective, iterations=args.iterations, lr=args.lr, loss_tol=1e-8)
    grad_rows = [
        {"loss": r["loss"], "params": r["params"], "wall_s": r["wall_s"]} for r in result.history
    ]
    search = fit.search(objective, args.evaluations, args.sigma, args.seed, loss_tol=0.0)
    cma_rows = [
        {"loss": r["loss"], "params": r["params"], "wall_s": r["wall_s"]} for r in search.history
    ]
    best = {
        name: min(rows, key=lambda r: r["loss"])
        for name, rows in (("gradient", grad_rows), ("cma", cma_rows))
    }
    level = max(b["loss"] for b in best.values())
    ratio = t_gradient / t_forward
    out = {
        "scale": "the twin of fit_parameters.py: vessel 20 x 10 um, dx 2 um, Re 0.05, 1 ms",
        "true": TRUE,
        "start": START,
        "loss_at_start": grad_rows[0]["loss"],
        "forward_s": t_forward,
        "gradient_s": t_gradient,
        "gradient_over_forward": ratio,
        "common_level": level,
        "methods": {},
    }
    for name, rows in (("gradient", grad_rows), ("cma", cma_rows)):
        hit = reached(rows, level)
        runs = None if hit is None else hit["runs"] * (ratio if name == "gradient" else 1.0)
        out["methods"][name] = {
            "runs": len(rows),
            "best_loss": best[name]["loss"],
            "best_params": best[name]["params"],
            "relative_error": {n: best[name]["params"][n] / TRUE[n] - 1 for n in TRUE},
            "to_common_level": hit,
            "forward_run_equivalents_to_common_level": runs,
            "wall_s": rows[-1]["wall_s"],
            "history": rows,
        }
        print(
            f"{name}: best loss {best[name]['loss']:.4g} after {len(rows)} runs "
            f"({rows[-1]['wall_s']:.0f} s); reaches {level:.4g} at {hit}"
        )
    out["gradient_stopped"] = result.stopped
    (ROOT / "results" / "fit_vs_cma.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
