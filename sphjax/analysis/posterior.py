"""A posterior of the fitted parameters by MCMC on a synthetic likelihood.

The targets are summaries s_obs (each the mean of n_T placement seeds: ``target_seeds``).
At parameters theta the simulator (``simulator.Simulator``) runs n fresh seeds, never the
targets' and never twice, and their summaries' mean mu and covariance Sigma (ddof 1) give
the synthetic likelihood (Wood 2010; Price, Drovandi, Lee & Nott 2018)

    log L(theta) = log N(s_obs; mu, Sigma (1/n_T + 1/n) + floor^2 I),

the Gaussian of the difference of two independent means, widened by ``floor`` (the
summaries' resolution: a summary that no seed moves would otherwise make Sigma singular).
The prior is log-uniform on the fit's box, centred on the prior's centre (``Targets.start``)
within a factor ``span`` of it per parameter (``Targets.spans``): every stiffness positive,
every cutoff above r0 + smoothing (``fit.check_cutoffs`` refuses a box that reaches it).

The sampler is emcee's affine-invariant ensemble (Goodman & Weare 2010; ``sphjax[posterior]``),
which needs no gradient (the pathwise one does not predict the ensemble's over long
horizons, docs/fitting.md) and no tuning of a proposal. Each walker keeps the likelihood
it was accepted with, as pseudo-marginal MCMC on a synthetic likelihood does. The chain is
kept in an HDF5 file as it grows, and a sampling goes on from it where it stopped: its
evaluations are counted there, so the seeds a resumed sampling runs are fresh too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from sphjax.running import owned

FIRST_SEED = 1_000_000  # the seeds of the likelihood's runs: FIRST_SEED, FIRST_SEED + 1, ...


class Posterior(NamedTuple):
    names: tuple[str, ...]
    samples: np.ndarray  # (N, P) parameters, after the burn-in
    log_likelihood: np.ndarray  # (N,) the synthetic log-likelihood of each sample
    intervals: dict  # name -> (5 %, 50 %, 95 %) quantiles of its marginal
    acceptance: float  # the mean acceptance fraction of the walkers
    evaluations: int  # synthetic likelihoods evaluated, over all sittings
    runs: int  # simulations (seeds x series)

    def report(self) -> dict:
        return {
            "names": list(self.names),
            "intervals_90": {n: list(v) for n, v in self.intervals.items()},
            "acceptance": self.acceptance,
            "evaluations": self.evaluations,
            "runs": self.runs,
            "samples": self.samples.tolist(),
            "log_likelihood": self.log_likelihood.tolist(),
        }


def synthetic_log_likelihood(observed, target_seeds: int, y: np.ndarray, floor) -> float:
    """log N(observed; mean(y), cov(y) (1 / target_seeds + 1 / n) + floor^2 I), y the (n, S)
    summaries of n fresh seeds."""
    n, s = y.shape
    diff = np.asarray(observed, float) - y.mean(0)
    cov = np.atleast_2d(np.cov(y, rowvar=False, ddof=1)) * (1 / target_seeds + 1 / n)
    cov = cov + np.diag(np.broadcast_to(np.asarray(floor, float) ** 2, (s,)))
    sign, logdet = np.linalg.slogdet(cov)
    if sign <= 0:
        return -math.inf
    return float(-0.5 * (diff @ np.linalg.solve(cov, diff) + logdet + s * math.log(2 * math.pi)))


def posterior(
    simulator,
    observed: Sequence[float],
    target_seeds: Sequence[int],
    chain: Path | str,
    walkers: int = 8,
    steps: int = 50,
    seeds_per_evaluation: int = 8,
    floor: float | Sequence[float] | None = None,
    seed: int = 0,
    first_seed: int = FIRST_SEED,
    progress: bool = True,
) -> Posterior:
    """Sample the posterior of ``simulator.targets``' fitted parameters given ``observed``
    (its summaries, each the mean over ``target_seeds``) to ``steps`` steps of ``walkers``
    walkers in all, kept in ``chain`` (HDF5; an existing chain is continued, not restarted).
    The first half of the steps is dropped as burn-in. ``floor`` (default 1 % of dx for a
    length, 0.1 for a count): see the module docstring."""
    try:
        import emcee
    except ImportError:
        raise ImportError(
            'the posterior needs the emcee package: pip install -e ".[posterior]"'
        ) from None
    targets = simulator.targets
    names = tuple(targets.start)
    centre = np.array([targets.start[n] for n in names])
    bound = targets.bounds()
    if any(int(k) >= first_seed for k in target_seeds):
        raise ValueError(f"the targets' seeds must lie below {first_seed}, the likelihood's")
    if walkers < 2 * len(names) or seeds_per_evaluation < 2:
        raise ValueError("give at least 2 walkers per parameter and 2 seeds per evaluation")
    if floor is None:
        floor = 0.1 if targets.observable == "count" else 0.01 * simulator.sims[0].scene.numerics.dx
    backend = emcee.backends.HDFBackend(str(chain))
    done = backend.iteration if Path(chain).exists() else 0
    count = [walkers * (done + 1) if done else 0]  # evaluations so far: the seeds used

    def log_probability(u):
        if np.any(np.abs(u) > bound):
            return -math.inf, -math.inf
        j, count[0] = count[0], count[0] + 1
        seeds = range(
            first_seed + j * seeds_per_evaluation, first_seed + (j + 1) * seeds_per_evaluation
        )
        values = dict(zip(names, (centre * np.exp(u)).tolist(), strict=True))
        ll = synthetic_log_likelihood(observed, len(target_seeds), simulator(values, seeds), floor)
        if progress:
            shown = " ".join(f"{n}={v:.4g}" for n, v in values.items())
            print(f"likelihood {j:5d}  {ll:.4g}  {shown}", flush=True)
        return ll, ll  # the prior is flat inside the box: the posterior's log is the likelihood's

    sampler = emcee.EnsembleSampler(
        walkers, len(names), log_probability, backend=backend, blobs_dtype=float
    )
    if done == 0:
        backend.reset(walkers, len(names))
        sampler.random_state = np.random.RandomState(seed).get_state()  # its moves' draws
        start = np.random.default_rng(seed).uniform(-bound, bound, (walkers, len(names)))
        sampler.run_mcmc(start, steps)
    elif steps > done:
        sampler.run_mcmc(None, steps - done)
    kept = backend.get_chain(discard=backend.iteration // 2, flat=True)
    ll = backend.get_blobs(discard=backend.iteration // 2, flat=True)
    theta = centre * np.exp(kept)
    q = np.quantile(theta, [0.05, 0.5, 0.95], axis=0)
    evaluations = int(walkers * (backend.iteration + 1))
    return Posterior(
        names,
        theta,
        np.asarray(ll, float),
        {n: tuple(map(float, q[:, i])) for i, n in enumerate(names)},
        float(np.mean(backend.accepted / max(backend.iteration, 1))),
        evaluations,
        evaluations * seeds_per_evaluation * len(simulator.sims),
    )


def corner(post: Posterior, path: Path | str, truth: dict | None = None) -> None:
    """Each parameter's marginal (histogram, 90 % interval dashed) and each pair's samples."""
    from sphjax.analysis.plot import plt

    p = len(post.names)
    fig, axes = plt.subplots(p, p, figsize=(2.6 * p, 2.6 * p), squeeze=False)
    for i, a in enumerate(post.names):
        for j, b in enumerate(post.names):
            ax = axes[i, j]
            if j > i:
                ax.axis("off")
            elif i == j:
                ax.hist(post.samples[:, i], bins=30, color="0.4")
                for q in (post.intervals[a][0], post.intervals[a][2]):
                    ax.axvline(q, ls="--", color="k", lw=1)
                if truth:
                    ax.axvline(truth[a], color="C3", lw=1.5)
            else:
                ax.plot(post.samples[:, j], post.samples[:, i], ".", ms=2, alpha=0.3)
                if truth:
                    ax.plot(truth[b], truth[a], "x", color="C3", ms=8)
            if i == p - 1:
                ax.set_xlabel(b)
            if j == 0 and i > 0:
                ax.set_ylabel(a)
    fig.tight_layout()
    owned.save_figure(fig, path, dpi=110)
    plt.close(fig)
