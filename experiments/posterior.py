"""Are the posterior's 90 % intervals calibrated? Simulation-based calibration on twins.

    PYTHONPATH=. python experiments/posterior.py [--datasets 10] [--walkers 4] [--steps 20]
        [--seeds-per-evaluation 6]

Case "tiny": the vessel of tests/test_design.py (20 x 10 um, dx = 2 um, 249 particles,
30 % platelets placed on the injury from t = 0, Re 0.05), the thrombus's count at 100 us
(200 steps), d_ad fitted with a log-uniform prior on 2.36-4.62 um (centred on 3.3 um, a
factor 1.4: above r0 + smoothing). For each of ``--datasets`` twins (Talts, Betancourt,
Simpson, Vehtari & Gelman 2018): a true d_ad drawn from the prior, its target the mean count
of ``--target-seeds`` seeds that no likelihood runs (twin i: seeds 500 + i n_T, ...), its
posterior by ``posterior.posterior`` (each twin's likelihood on its own fresh seeds,
1e6 + 1e5 i, ...), and whether its 90 % interval covers the truth, with the truth's rank
among the posterior's samples (uniform over twins if the posterior is calibrated).
Writes the ``coverage`` block of results/posterior.json (the chains are scratch).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np
import twin
from common import keep

from sphjax.analysis import fit, posterior
from sphjax.analysis.simulator import Simulator

ROOT = Path(__file__).resolve().parents[1]
LEVEL = 0.9
CASE = "tiny"
SCENE = {**twin.SCENE, "K_ad": twin.TRUE["K_ad"], "K_ag": twin.TRUE["K_ag"]}  # the twin vessel
CENTRE, SPAN = 3.3e-6, 1.4


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=int, default=10)
    ap.add_argument("--target-seeds", type=int, default=16)
    ap.add_argument("--walkers", type=int, default=4)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--seeds-per-evaluation", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0, help="the draws of the true values")
    args = ap.parse_args()
    targets = fit.Targets.from_dict(
        {
            "scene": SCENE,
            "series": [{"re": 0.05, "times": [1e-4], "heights": [0.0]}],
            "fit": {"d_ad": CENTRE},
            "span": SPAN,
            "observable": "count",
        }
    )
    sim = Simulator(targets)
    truths = CENTRE * np.exp(
        np.random.default_rng(args.seed).uniform(-1, 1, args.datasets) * math.log(SPAN)
    )
    rows, t0 = [], time.time()
    print(
        f"case {CASE}: {args.datasets} twins, d_ad prior log-uniform {CENTRE / SPAN:.3g}-{CENTRE * SPAN:.3g} m"
    )
    with tempfile.TemporaryDirectory() as scratch:
        for i, truth in enumerate(truths):
            seeds = range(500 + i * args.target_seeds, 500 + (i + 1) * args.target_seeds)
            observed = sim({"d_ad": float(truth)}, seeds).mean(0)
            post = posterior.posterior(
                sim,
                observed,
                seeds,
                Path(scratch) / f"twin{i}.h5",
                walkers=args.walkers,
                steps=args.steps,
                seeds_per_evaluation=args.seeds_per_evaluation,
                seed=i,
                first_seed=posterior.FIRST_SEED + 100_000 * i,
                progress=False,
            )
            lo, mid, hi = post.intervals["d_ad"]
            row = {
                "truth": float(truth),
                "observed": observed.tolist(),
                "interval_90": [lo, hi],
                "median": mid,
                "covered": bool(lo <= truth <= hi),
                "rank": float(np.mean(post.samples[:, 0] < truth)),
                "width_log": math.log(hi / lo),
                "acceptance": post.acceptance,
                "runs": post.runs,
            }
            rows.append(row)
            print(
                f"case {CASE} twin {i}: d_ad true {truth:.3e}, 90 % [{lo:.3e}, {hi:.3e}], "
                f"covered {row['covered']}, acceptance {post.acceptance:.2f}, "
                f"{time.time() - t0:.0f} s",
                flush=True,
            )
    covered = sum(r["covered"] for r in rows)
    out = {
        "coverage": {
            "case": CASE,
            "datasets": len(rows),
            "level": LEVEL,
            "covered": {"d_ad": covered},
            "prior_width_log_90": LEVEL * 2 * math.log(SPAN),
            "mean_width_log_90": float(np.mean([r["width_log"] for r in rows])),
            "settings": {k: v for k, v in vars(args).items()},
            "observable": "count at 100 us, Re 0.05",
            "wall_s": round(time.time() - t0, 1),
            "twins": rows,
        }
    }
    path = ROOT / "results" / "posterior.json"
    keep(path, out)
    print(f"case {CASE}: d_ad covered in {covered} of {len(rows)} at {LEVEL:.0%}; wrote {path}")


if __name__ == "__main__":
    main()
