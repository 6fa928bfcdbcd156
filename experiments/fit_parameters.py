"""Twin experiment: fit K_ad, K_ag, d_ad to heights generated with known values.

    PYTHONPATH=. python experiments/fit_parameters.py [--iterations 40]

Scale (chosen to finish in minutes on a laptop CPU): a 20 um x 10 um vessel, dx = 2 um
(249 particles, 30 % platelets), injury 5-15 um, Re = 0.05, dt = 5e-7 s, 2,000 steps (1 ms)
with heights observed every 0.25 ms, smoothing 0.2 um, true K_ad = 9e8, K_ag = 4.5e8 1/s^2
(10x softer than the paper's, see tests/test_fit.py), d_ad = 3 um. Start 40 % / 40 % / 10 %
off (d_ad within 2.25-3.24 um, above r0 + smoothing). Then the Gauss-Newton Hessian J^T J
of the loss at the truth (J = d residuals / d log theta, by forward mode) says which
parameter combinations the heights determine.
Writes results/fit_parameters.json and results/fit_parameters.png.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
import twin
from common import ROOT, panels
from twin import START, TIMES, TRUE

from sphjax.analysis import fit


def gauss_newton(sim, p, extra, heights, tau):
    """J^T J of L = mean(((h - H) / dx)^2) at the truth, in log parameters (forward mode)."""
    names = list(TRUE)
    loss = fit.make_loss(sim, TIMES, heights, tau=tau, extra=extra)
    dx = sim.scene.numerics.dx

    def residuals(u):
        q = p._replace(**{n: getattr(p, n) * jnp.exp(u[i]) for i, n in enumerate(names)})
        return loss(q)[1].values / dx

    jac = np.asarray(jax.jit(jax.jacfwd(residuals))(jnp.zeros(len(names))))
    hess = 2.0 / len(TIMES) * jac.T @ jac
    w, v = np.linalg.eigh(hess)
    return {
        "names": names,
        "jacobian_dh_dlog_over_dx": jac.tolist(),
        "hessian": hess.tolist(),
        "eigenvalues": w.tolist(),
        "eigenvectors": v.T.tolist(),  # rows, in the order of eigenvalues
    }


def plot(history, path):
    with panels(path, 1, 2, figsize=(9, 3.5), dpi=120) as (_, (a, b)):
        a.semilogy([r["loss"] for r in history])
        a.set_xlabel("iteration")
        a.set_ylabel("loss (dx$^2$)")
        for n in TRUE:
            b.plot([r["params"][n] / TRUE[n] for r in history], label=n)
        b.axhline(1.0, color="k", lw=0.5)
        b.set_xlabel("iteration")
        b.set_ylabel("value / true value")
        b.legend()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--lr", type=float, default=0.08)
    args = ap.parse_args()
    t0 = time.perf_counter()
    targets, (sim, p, extra, heights, hard) = twin.targets()
    print("target heights (um):", np.round(heights * 1e6, 4).tolist(), "hard:", hard)
    (ROOT / "results").mkdir(exist_ok=True)
    (ROOT / "results" / "fit_parameters_targets.json").write_text(
        json.dumps(targets.to_dict(), indent=1)
    )
    objective = fit.Objective(targets)
    result = fit.fit(objective, iterations=args.iterations, lr=args.lr, loss_tol=1e-8)
    wall_fit = result.wall_s
    gn = gauss_newton(sim, p, extra, heights, targets.tau)
    print("Gauss-Newton eigenvalues:", gn["eigenvalues"])
    out = {
        "scale": "vessel 20 x 10 um, dx 2 um, 249 particles, Re 0.05, 2000 steps of 5e-7 s",
        "targets": targets.to_dict(),
        "hard_observables_at_end": hard,
        "true": TRUE,
        "start": START,
        "recovered": result.best,
        "relative_error": {n: result.best[n] / TRUE[n] - 1 for n in TRUE},
        "best_loss": result.best_loss,
        "stopped": result.stopped,
        "iterations": len(result.history),
        "wall_s_fit": wall_fit,
        "wall_s_total": time.perf_counter() - t0,
        "gauss_newton": gn,
        "history": result.history,
    }
    (ROOT / "results" / "fit_parameters.json").write_text(json.dumps(out, indent=1))
    plot(result.history, ROOT / "results" / "fit_parameters.png")
    print(json.dumps({k: out[k] for k in ("recovered", "relative_error", "best_loss", "stopped")}))


if __name__ == "__main__":
    main()
