"""The twin experiment's vessel: the small scene, the known parameters and the observation
times that the fitting and gradient experiments share (``fit_parameters.py`` fits them),
and the robust height at a horizon with its per-seed pathwise gradients (``height_fn``,
``pathwise``) that ``grad_ensemble.py`` and ``grad_window.py`` both measure.

A 20 um x 10 um vessel, dx = 2 um (249 particles, 30 % platelets), injury 5-15 um,
Re = 0.05, dt = 5e-7 s, platelets on the injury from t = 0, heights observed every
0.25 ms to 1 ms, true K_ad = 9e8, K_ag = 4.5e8 1/s^2 (10x softer than the paper's
``PAPER``), d_ad = 3 um.
"""

from __future__ import annotations

import jax
import numpy as np

from sphjax import build
from sphjax.analysis import fit, observables
from sphjax.numerics import gradients

NAMES = ("K_ad", "K_ag", "d_ad")  # the parameters fitted
PAPER = {"K_ad": 9e9, "K_ag": 4.5e9, "d_ad": 3e-6}  # the paper's values of them
SCENE = {
    "length": 20e-6,
    "width": 10e-6,
    "injury_start": 5e-6,
    "injury_length": 10e-6,
    "dx": 2e-6,
    "dt": 5e-7,
    "platelet_fraction": 0.3,
    "paper_rules": True,  # platelets on the injury from t = 0 (a random start)
    "smoothing": 2e-7,
    "d_ag": 3e-6,
    "r0": 2e-6,
    "persist": 0.0,  # the thrombus from a platelet's first link: 1 ms is under the default 3 ms
}
RE = 0.05
TRUE = {"K_ad": 9e8, "K_ag": 4.5e8, "d_ad": 3e-6}
# d_ad 10 % below the truth within a factor 1.2 (2.25-3.24 um): the box keeps d_ad above
# r0 + smoothing = 2.2 um, below which no bond holds (``fit.check_cutoffs``); the runs of
# docs/fitting.md started at 0.7 x with a factor 2, which the fit now refuses
START = {"K_ad": 9e8 * 1.4, "K_ag": 4.5e8 * 0.6, "d_ad": 3e-6 * 0.9}
SPAN = {"K_ad": 2.0, "K_ag": 2.0, "d_ad": 1.2}
TIMES = [2.5e-4, 5e-4, 7.5e-4, 1e-3]


def twin_heights(targets: fit.Targets):
    """Heights of the true model on the fit's own scene (same lists, same step)."""
    sim = build(targets.scene_for(RE))
    p = sim.params(**TRUE)
    extra = fit.capacity(sim, p, gradients.target_steps(TIMES, sim.scene.dt)[-1])
    loss = fit.make_loss(sim, TIMES, [0.0] * len(TIMES), tau=targets.tau, extra=extra)
    _, aux = jax.jit(loss)(p)
    assert not bool(aux.overflow)
    hard = observables.thrombus(aux.final, sim.layout, p, sim.scene.platelets.persist)
    return sim, p, extra, np.asarray(aux.values), hard


def targets() -> tuple[fit.Targets, tuple]:
    """The twin fit's targets (its scene, one series at ``RE`` holding the true model's
    heights at ``TIMES``, the fit's start and span) and ``twin_heights``'s (sim, p, extra,
    heights, hard) that made them."""
    draft = fit.Targets.from_dict(
        {
            "scene": SCENE,
            "series": [{"re": RE, "times": TIMES, "heights": TIMES}],  # placeholders
            "fit": START,
            "span": SPAN,
        }
    )
    twin = twin_heights(draft)
    series = [{"re": RE, "times": TIMES, "heights": twin[3].tolist()}]
    return fit.Targets.from_dict({**draft.to_dict(), "series": series}), twin


def height_fn(sim, n: int, window: int | None = None):
    """``height(params, *inputs) -> (h(T), bad)``: the robust height after ``n`` steps from
    a seed's inputs, and whether its run overflowed or went non-finite."""
    observed = gradients.observed_fn(
        sim, observables.measure(sim), [n * sim.scene.dt], window=window
    )

    def height(params, drawn, pairs, platelet_pairs):
        out = observed(params, drawn, pairs, platelet_pairs)
        return out.values[-1], out.overflow | ~out.finite

    return height


def pathwise(height, p, inputs) -> tuple[list, list, int]:
    """Each seed's height (um) and gradient theta dh/dtheta (um) by reverse mode, and how
    many of the runs were bad."""
    value_and_grad = jax.jit(jax.value_and_grad(height, has_aux=True))
    h, g, bad = [], [], 0
    for args in inputs:
        (value, flag), grad = value_and_grad(p, *args)
        bad += int(flag)
        h.append(float(value) * 1e6)
        g.append({k: float(getattr(grad, k)) * float(getattr(p, k)) * 1e6 for k in NAMES})
    return h, g, bad
