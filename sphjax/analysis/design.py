"""What a target set can determine, before any fit: its expected information per seed.

At parameters theta, the summaries of one seed, y (``simulator.Simulator``: the observable
at every series' times), have a mean mu(theta) and a per-seed covariance C over seeds. A
target that is the mean of n independent seeds then carries the Fisher information of the
log parameters u = log theta (the Gaussian approximation of the summaries' mean,
Cramér-Rao)

    F(n) = n J^T C^-1 J,    J = d mu / d u,

and sqrt(diag(F(n)^-1)) bounds the standard error of each log parameter (about a relative
error). Both C and J are measured, not assumed: C over an ensemble of seeds at theta, with
the unbiased precision (M - S - 2) / (M - 1) C_hat^-1 of M seeds and S summaries (Hartlap,
Simon & Schneider 2007); J by central differences of the ensemble mean at u +- ``step`` on
the same seeds (common random numbers), which see the jumps (a platelet joining or leaving
the thrombus) that a pathwise derivative misses. The seeds that resolve a change Delta u of
a parameter, z standard errors of it, are n = (z SE(1) / Delta u)^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from sphjax.analysis.fit import standard_errors


class Design(NamedTuple):
    """What a target set determines at ``values`` (``design``), per seed of a target."""

    names: tuple[str, ...]
    values: dict  # the parameters it was measured at
    seeds: tuple[int, ...]  # the ensemble that measured it
    step: float  # the log step of the differences
    mean: np.ndarray  # (S,) the summaries' mean over the seeds
    covariance: np.ndarray  # (S, S) the per-seed covariance (ddof 1)
    jacobian: np.ndarray  # (S, P) d mean / d log theta
    jacobian_error: np.ndarray  # (S, P) its standard error over the seeds
    used: np.ndarray  # (S,) bool: summaries that vary over the seeds (the rest are dropped)

    def fisher(self, n: int = 1) -> np.ndarray:
        """F(n) = n J^T C^-1 J (P, P) of a target that is the mean of ``n`` seeds, over
        the summaries that vary, with the unbiased precision of the measured C."""
        m, k = len(self.seeds), int(self.used.sum())
        if m <= k + 2:
            raise ValueError(
                f"{m} seeds cannot estimate the precision of {k} summaries: give > {k + 2}"
            )
        c = self.covariance[np.ix_(self.used, self.used)]
        j = self.jacobian[self.used]
        precision = (m - k - 2) / (m - 1) * np.linalg.inv(c)
        return n * j.T @ precision @ j

    def standard_errors(self, n: int = 1) -> np.ndarray:
        """Cramér-Rao standard errors of the log parameters with targets of ``n`` seeds
        (``fit.standard_errors``: inf along a direction the summaries do not see)."""
        return standard_errors(self.fisher(n))

    def seeds_to_resolve(self, change: float, z: float = 2.0) -> np.ndarray:
        """Per parameter, the seeds a target needs for a change of ``change`` in its log to
        be ``z`` standard errors (the others free): (z SE(1) / change)^2, rounded up."""
        se = self.standard_errors(1)
        return np.where(np.isfinite(se), np.ceil((z * se / abs(change)) ** 2), np.inf)

    def report(self, n: int) -> dict:
        """The design as plain numbers, with targets of ``n`` seeds."""
        se = self.standard_errors(n)
        return {
            "values": self.values,
            "seeds": len(self.seeds),
            "step_log": self.step,
            "mean": self.mean.tolist(),
            "per_seed_sd": np.sqrt(np.diag(self.covariance)).tolist(),
            "jacobian": self.jacobian.tolist(),
            "jacobian_error": self.jacobian_error.tolist(),
            "target_seeds": n,
            "standard_error_log": dict(zip(self.names, se.tolist(), strict=True)),
            "seeds_to_resolve_10_percent": dict(
                zip(self.names, self.seeds_to_resolve(math.log(1.1)).tolist(), strict=True)
            ),
        }


def design(simulator, values: dict, seeds: Sequence[int], step: float = 0.1) -> Design:
    """The ``Design`` of ``simulator``'s target set at ``values``: the per-seed covariance
    over ``seeds`` (fresh ones: not the targets'), and the Jacobian of the mean by central
    differences at log steps +-``step`` on the same seeds. Costs (2 P + 1) len(seeds) runs
    of each series."""
    seeds = tuple(int(s) for s in seeds)
    if len(seeds) < 2 or not step > 0:
        raise ValueError("a design needs at least 2 seeds and a positive step")
    names = tuple(values)
    y = simulator(values, seeds)
    slopes = []
    for name in names:
        ends = [
            simulator({**values, name: values[name] * math.exp(s * step)}, seeds) for s in (1, -1)
        ]
        slopes.append((ends[0] - ends[1]) / (2 * step))  # (M, S): each seed's difference
    d = np.stack(slopes, axis=-1)  # (M, S, P)
    return Design(
        names,
        dict(values),
        seeds,
        step,
        y.mean(0),
        np.atleast_2d(np.cov(y, rowvar=False, ddof=1)),
        d.mean(0),
        d.std(0, ddof=1) / math.sqrt(len(seeds)),
        y.std(0, ddof=1) > 0,
    )
