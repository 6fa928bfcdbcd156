"""The stochastic simulator behind a target set: each seed's summaries at given parameters.

A target set (``fit.Targets``) names series (a flow rate, times) and an observable; the
simulator runs one placement seed per row and returns, for each, the observable at every
series' times, concatenated over the series: y(theta, seed), a row of S summaries. What
inference needs of it is the distribution of y over seeds at fixed theta (its mean and
covariance, ``design`` and ``posterior``), so any seed may be asked for, fresh ones at
every call: each series has one compiled program that takes a seed's initial state and
pair lists as arguments (``gradients.observed_fn``), and every seed's lists are allocated
at one fixed size, so a new seed reuses the program. A run whose lists overflow is repeated
with more room (the program is compiled once more for the new sizes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import numpy as np

from sphjax.analysis import fit, observables
from sphjax.numerics import gradients
from sphjax.numerics.integrate import Carry
from sphjax.running.simulation import build
from sphjax.running.work import Limits


class Simulator:
    """``simulator(values, seeds) -> (len(seeds), S)`` array: each seed's summaries at the
    fitted parameters ``values`` (a dict of ``targets.start``'s names), the series' values
    one after the other. ``size`` is S; ``columns`` names each summary (Re, time)."""

    def __init__(
        self, targets: fit.Targets, levels: int | None = None, limits: Limits | None = None
    ):
        targets.plan(limits)
        self.targets = targets
        self.sims = [build(targets.scene_for(s.re)) for s in targets.series]
        self.params0 = [
            sim.check(targets.base_params(sim.scene)).asarrays(sim.dtype) for sim in self.sims
        ]
        self.extra = [
            fit.capacity(sim, p, max(gradients.target_steps(s.times, sim.scene.dt)))
            for sim, p, s in zip(self.sims, self.params0, targets.series, strict=True)
        ]
        self.programs = [
            jax.jit(
                gradients.observed_fn(
                    sim, observables.measure(sim, targets.observable, targets.tau), s.times, levels
                )
            )
            for sim, s in zip(self.sims, targets.series, strict=True)
        ]
        self.sizes = [self._sizes(k) for k in range(len(self.sims))]
        self.columns = self.columns_of(targets)
        self.size = len(self.columns)

    @staticmethod
    def columns_of(targets: fit.Targets) -> list[tuple[float, float]]:
        """(Re, time) of each summary of a row, in order."""
        return [(s.re, t) for s in targets.series for t in s.times]

    def _sizes(self, k: int, seed: int | None = None):
        """The fixed list sizes of series k: those a seed's state needs with ``extra`` room."""
        sim = self.sims[k]
        drawn = sim.initial_state(seed=seed)
        return sim.capacities(Carry(drawn, *sim.allocate(drawn, self.extra[k]), None))

    def params(self, k: int, values: dict):
        """Series k's parameters with ``values``; a cutoff at or below r0 + smoothing is
        refused (``fit.check_cutoffs``)."""
        p = self.params0[k]
        fit.check_cutoffs(p._replace(**values))
        return self.sims[k].check(p._replace(**{n: float(v) for n, v in values.items()}))

    def _run(self, k: int, params, seed: int, retries: int = 4) -> np.ndarray:
        sim = self.sims[k]
        for _ in range(retries + 1):
            drawn = sim.initial_state(seed=int(seed))
            lists = sim.allocate(drawn, capacities=self.sizes[k])
            out = self.programs[k](params.asarrays(sim.dtype), drawn, *lists)
            if not bool(out.overflow):
                break
            self.extra[k] = sim.grow(self.extra[k])
            self.sizes[k] = self._sizes(k, seed)
        else:
            raise fit.PairOverflowError(
                f"series {k}, seed {seed}: pair lists overflowed even with {self.extra[k]} "
                "extra slots per particle (check the parameters for an unstable run)"
            )
        if bool(out.final.starved):
            raise RuntimeError("the inflow park ran dry: increase Geometry.reserve_columns")
        values = np.asarray(out.values, float)
        if not (bool(out.finite) and all(map(math.isfinite, values))):
            raise FloatingPointError(
                f"series {k}, seed {seed}: the run is not finite at {params}: it is unstable "
                "there (narrow the box)"
            )
        return values

    def __call__(self, values: dict, seeds: Sequence[int]) -> np.ndarray:
        if not len(seeds):
            raise ValueError("give at least one seed")
        rows = []
        for k in range(len(self.sims)):
            p = self.params(k, values)
            rows.append(np.stack([self._run(k, p, s) for s in seeds]))
        return np.concatenate(rows, axis=1)
