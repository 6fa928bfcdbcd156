"""Observables: pure functions of the state (and the static layout).

Hard forms are what a paper reports (numpy, at output times); smooth forms are JAX
functions with gradients, for fitting.

Thrombus: the activated platelets linked to the injured wall through a chain of springs
(platelet-platelet within d_ag, ending at a platelet within d_ad of the injured wall).
Its height is the largest height of such a platelet above the wall surface. Activated
platelets not linked to the wall have separated (emboli).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sphjax.state import FLUID

ACTIVE = 0.5  # activation above which a platelet counts as activated


def _components(points: np.ndarray, seeds: np.ndarray, d: float) -> np.ndarray:
    """Points linked to a seed by chains of steps <= d (breadth-first over a distance matrix)."""
    if len(points) == 0:
        return np.zeros(0, bool)
    near = np.sum((points[:, None] - points[None]) ** 2, -1) <= d**2
    reached = seeds.copy()
    frontier = seeds.copy()
    while frontier.any():
        frontier = near[frontier].any(0) & ~reached
        reached |= frontier
    return reached


def _largest_group(points: np.ndarray, d: float) -> int:
    """Size of the largest set of points linked by chains of steps <= d."""
    left = np.ones(len(points), bool)
    best = 0
    while left.any():
        seed = np.zeros(len(points), bool)
        seed[np.flatnonzero(left)[0]] = True
        group = _components(points, seed, d) & left
        best = max(best, int(group.sum()))
        left &= ~group
    return best


def thrombus(state, lay, params) -> dict:
    """Hard thrombus observables: height (m), adhered, activated, embolised counts.

    height: the largest height of a thrombus platelet's centre above the wall surface;
    adhered: activated platelets within d_ad of an injured-wall particle; thrombus: the
    activated platelets linked to an adhered one through steps <= d_ag; embolised: the
    other activated platelets in the vessel; largest_embolus: the size of the largest
    linked group among them.
    """
    x = np.asarray(state.x)
    act = (
        np.asarray(state.platelet)
        & (np.asarray(state.activation) >= ACTIVE)
        & (np.asarray(state.kind) == FLUID)
    )
    idx = np.flatnonzero(act)
    wall = x[np.asarray(lay.injured)]
    pts = x[idx]
    d_ad, d_ag = float(params.d_ad), float(params.d_ag)
    if len(idx) and len(wall):
        dist = np.sqrt(np.min(np.sum((pts[:, None] - wall[None]) ** 2, -1), 1))
        adhered = dist <= d_ad
    else:
        adhered = np.zeros(len(idx), bool)
    linked = _components(pts, adhered, d_ag)
    heights = pts[linked, 1] - lay.y_lo
    return {
        "t": float(state.t),
        "height": float(heights.max()) if len(heights) else 0.0,
        "adhered": int(adhered.sum()),
        "activated": int(len(idx)),
        "thrombus": int(linked.sum()),
        "embolised": int((~linked).sum()),
        "largest_embolus": _largest_group(pts[~linked], d_ag),
    }


def smooth_height(state, lay, params, tau: float) -> jnp.ndarray:
    """Differentiable thrombus height: a soft maximum (temperature ``tau``, m) of the height
    of platelets, weighted by activation and by a soft window over the injured span."""
    injured = np.asarray(lay.injured)
    x0 = float(np.min(np.asarray(lay.x)[injured, 0]))
    x1 = float(np.max(np.asarray(lay.x)[injured, 0]))
    x, y = state.x[:, 0], state.x[:, 1] - lay.y_lo
    reach = params.d_ag
    window = jax.nn.sigmoid((x - x0 + reach) / tau) * jax.nn.sigmoid((x1 + reach - x) / tau)
    weight = state.activation * state.platelet * (state.kind == FLUID) * window
    live = weight > 0  # plasma and resting platelets carry no weight at all
    logits = jnp.where(live, jnp.log(jnp.where(live, weight, 1.0)) + y / tau, -jnp.inf)
    return tau * jax.nn.logsumexp(jnp.concatenate([logits, jnp.zeros(1, logits.dtype)]))


def velocity_profile(state, lay, x_range, bins: int):
    """Mean x velocity of fluid particles with x in ``x_range``, in ``bins`` rows across."""
    x = np.asarray(state.x)
    v = np.asarray(state.v)
    sel = (np.asarray(state.kind) == FLUID) & (x[:, 0] >= x_range[0]) & (x[:, 0] < x_range[1])
    edges = np.linspace(lay.y_lo, lay.y_hi, bins + 1)
    which = np.clip(np.digitize(x[sel, 1], edges) - 1, 0, bins - 1)
    u = np.bincount(which, weights=v[sel, 0], minlength=bins) / np.maximum(
        np.bincount(which, minlength=bins), 1
    )
    return 0.5 * (edges[1:] + edges[:-1]) - lay.y_lo, u


def volume_flux(state, lay, dx: float, slabs: int):
    """Volume flux per unit depth (m^2/s) through ``slabs`` slabs along the vessel."""
    x = np.asarray(state.x)
    v = np.asarray(state.v)
    fluid = np.asarray(state.kind) == FLUID
    edges = np.linspace(lay.x_in, lay.x_out, slabs + 1)
    which = np.digitize(x[fluid, 0], edges) - 1
    ok = (which >= 0) & (which < slabs)
    area = dx**2  # particle volume per unit depth
    q = np.bincount(which[ok], weights=v[fluid, 0][ok] * area, minlength=slabs)
    return 0.5 * (edges[1:] + edges[:-1]) - lay.x_in, q / np.diff(edges)
