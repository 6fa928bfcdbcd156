"""Which target sets determine K_ad, K_ag and d_ad: the information of each, per seed.

    PYTHONPATH=. python experiments/identifiability.py [--res 0.02 0.05 0.1] [--seeds 24]

Scene: the twin experiment's vessel (``experiments/twin.py``: 20 x 10 um,
dx = 2 um, 30 % platelets, dt = 5e-7 s, platelets on the injury from t = 0, the thrombus
counted from a platelet's first link), at its true parameters (K_ad = 9e8, K_ag = 4.5e8
1/s^2, d_ad = 3 um), observed at 0.25, 0.5, 0.75 and 1 ms. For each measure of the
thrombus (robust height, thickness, count), ``design.design`` over ``--seeds`` fresh seeds
(the same seeds at every Re: the series' covariance across Re is measured, not assumed
away) gives the per-seed covariance of the series of every Re and the Jacobian of their
mean in log parameters (central differences at +-0.1, common seeds). For one Re or all of
them: the Cramér-Rao standard error of each log parameter with targets of ``--targets``
seeds (about a relative error), a parameter "determined" where it is below 10 %, and the
seeds a target needs to resolve 10 %. Writes results/identifiability.json (its earlier
version, made with an assumed error of dx / 10 per height and the pathwise Jacobian, is
in git's history).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from common import ROOT
from twin import SCENE, TIMES, TRUE

from sphjax.analysis import fit
from sphjax.analysis.design import design
from sphjax.analysis.simulator import Simulator

MEASURES = ("robust_height", "thickness", "count")
DETERMINED = 0.1  # a standard error of a log parameter below 10 %
SPAN = 1.2  # the box of the differences: d_ad 2.5-3.6 um, above r0 + smoothing


def columns(d, keep: np.ndarray):
    """The design of the summaries ``keep`` alone (one Re of several)."""
    return d._replace(
        mean=d.mean[keep],
        covariance=d.covariance[np.ix_(keep, keep)],
        jacobian=d.jacobian[keep],
        jacobian_error=d.jacobian_error[keep],
        used=d.used[keep],
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=float, nargs="+", default=[0.02, 0.05, 0.1])
    ap.add_argument("--seeds", type=int, default=24, help="fresh seeds of each design")
    ap.add_argument("--targets", type=int, default=8, help="seeds of a target's mean")
    args = ap.parse_args()
    t0 = time.perf_counter()
    zeros = [0.0] * len(TIMES)
    series = [{"re": re, "times": TIMES, "heights": zeros} for re in args.res]
    out = {
        "scene": "vessel 20 x 10 um, dx 2 um, 30 % platelets, dt 5e-7 s, persist 0",
        "true": TRUE,
        "times_s": TIMES,
        "design_seeds": list(range(500, 500 + args.seeds)),
        "target_seeds": args.targets,
        "determined_below": DETERMINED,
        "sets": {},
    }
    for name in MEASURES:
        targets = fit.Targets.from_dict(
            {"scene": SCENE, "series": series, "fit": TRUE, "span": SPAN, "observable": name}
        )
        d = design(Simulator(targets), TRUE, out["design_seeds"])
        re_of = np.array([re for re, _ in Simulator.columns_of(targets)])
        for label, keep in [
            *((f"Re {re:g}", re_of == re) for re in args.res),
            ("every Re", re_of > 0),
        ]:
            part = columns(d, keep)
            report = part.report(args.targets)
            report["determined"] = [
                n for n, e in report["standard_error_log"].items() if e < DETERMINED
            ]
            out["sets"][f"{name} at {label}"] = report
            print(f"{name} at {label}: {report['standard_error_log']}", flush=True)
    out["wall_s"] = time.perf_counter() - t0
    (ROOT / "results" / "identifiability.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
