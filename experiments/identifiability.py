"""Which target sets determine K_ad, K_ag and d_ad: the Fisher information of each.

    PYTHONPATH=. python experiments/identifiability.py [--res 0.02 0.05 0.1]

Scene: the twin experiment's vessel (``experiments/fit_parameters.py``: 20 x 10 um,
dx = 2 um, 30 % platelets, dt = 5e-7 s, platelets on the injury from t = 0, the thrombus
counted from a platelet's first link), at its true parameters (K_ad = 9e8, K_ag = 4.5e8
1/s^2, d_ad = 3 um), observed at 0.25, 0.5, 0.75 and 1 ms. For each Re and each measure
of the thrombus (robust height, thickness, count), ``fit.sensitivity`` gives the Jacobian
of the series in log parameters by forward mode and its Fisher information for errors of
dx / 10 on a length and one platelet on a count; Fisher matrices of independent series
add. For each target set (one measure at one Re, one measure at every Re, every measure
at every Re): the eigenvalues of F and the Cramer-Rao standard error of each log
parameter (``fit.standard_errors``; about a relative error), a parameter "determined"
where that error is below 10 %. Writes results/identifiability.json.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np
from fit_parameters import RE, SCENE, TIMES, TRUE

from sphjax import build, fit, gradients, scenes

ROOT = Path(__file__).resolve().parents[1]
MEASURES = ("robust_height", "thickness", "count")
DETERMINED = 0.1  # a standard error of a log parameter below 10 %


def series(re: float) -> dict:
    """Each measure's sensitivity at one Re (one scene, its pair lists sized by a dry run)."""
    sim = build(scenes.vessel(re=re, **{**SCENE, **TRUE}))
    p = sim.params()
    extra = fit.capacity(sim, p, gradients.target_steps(TIMES, sim.scene.dt)[-1])
    out = {}
    for name in MEASURES:
        t0 = time.perf_counter()
        s = fit.sensitivity(sim, TIMES, p, list(TRUE), name, extra=extra)
        out[name] = s
        print(
            f"Re {re:g} {name:14s} |J| {np.linalg.norm(s.jacobian):.3g}  "
            f"{time.perf_counter() - t0:.0f} s",
            flush=True,
        )
    return out


def judge(fisher: np.ndarray) -> dict:
    err = fit.standard_errors(fisher)
    return {
        "eigenvalues": np.linalg.eigvalsh(fisher).tolist(),
        "standard_error_log": dict(zip(TRUE, map(float, err), strict=True)),
        "determined": [n for n, e in zip(TRUE, err, strict=True) if e < DETERMINED],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--res", type=float, nargs="+", default=[0.02, RE, 0.1])
    args = ap.parse_args()
    t0 = time.perf_counter()
    by_re = {re: series(re) for re in args.res}
    sets = {}
    for name, re in itertools.product(MEASURES, args.res):
        sets[f"{name} at Re {re:g}"] = by_re[re][name].fisher
    for name in MEASURES:
        sets[f"{name} at every Re"] = sum(by_re[re][name].fisher for re in args.res)
    sets["every measure at every Re"] = sum(s.fisher for r in by_re.values() for s in r.values())
    verdicts = {k: judge(f) for k, f in sets.items()}
    for k, v in verdicts.items():
        errs = " ".join(f"{n} {e:.2g}" for n, e in v["standard_error_log"].items())
        print(f"{k:32s} determined {v['determined']}  errors {errs}")
    out = {
        "scene": "vessel 20 x 10 um, dx 2 um, 30 % platelets, dt 5e-7 s, persist 0",
        "true": TRUE,
        "times_s": TIMES,
        "sigma": {"length": "dx / 10", "count": "1 platelet"},
        "determined_below": DETERMINED,
        "jacobians": {
            f"{name} at Re {re:g}": by_re[re][name].jacobian.tolist()
            for name, re in itertools.product(MEASURES, args.res)
        },
        "sets": verdicts,
        "wall_s": time.perf_counter() - t0,
    }
    (ROOT / "results" / "identifiability.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
