"""Observables: pure functions of the state (and the static layout).

Hard forms are what a paper reports (numpy, at output times); smooth forms are JAX
functions with gradients, for fitting.

The thrombus is the platelets that have been linked to the injury by an unbroken chain
of bonds for at least ``Platelets.persist`` (3 ms by default): a link is a chain of
bonds between activated platelets within d_ag of each other, ending at an adhered
platelet, one within d_ad of the injured wall surface, tracked from step to step in the
compiled loop (``State.hops``, ``platelets``). A platelet that has only just touched the
thrombus, or a cluster that is passing by, is not part of it; a piece that broke off is
not either. The measures of it (``thrombus``):

- ``height``: the largest height of a thrombus platelet's centre above the wall surface;
- ``robust_height``: the 90th percentile of those heights (a dangling chain moves it little);
- ``thickness``: the thrombus's area spread over the injury, count x A / L, with A =
  (sqrt(3)/2) r0^2 the area per platelet of a hexagonal packing at the bond length r0 and
  L the injury's length: the height of a packed layer of the same platelets;
- ``footprint``: the length of the injury covered by adhered thrombus platelets, each
  covering r0 of it around its centre (the union of those intervals, within the injury);
- ``count`` (``thrombus``), ``adhered`` (activated, within d_ad of the injured surface),
  ``activated``, ``linked`` (linked now, however briefly), ``embolised`` (activated, not
  linked) and ``largest_embolus`` (the largest group of those linked by steps <= d_ag);
- ``packing``: around each thrombus platelet's centre, the share of the fluid particles
  within ``PACKING_RADIUS`` that belong to thrombus platelets (a body's members with it),
  averaged over the thrombus: 1 for a solid block of platelets, the platelets' area share
  for a web that holds plasma between them (None without a thrombus).

``instant_height`` is the earlier measure: the largest height of an activated platelet
linked at that instant to an adhered one by steps <= d_ag, whatever the bonds' history.

Differentiable counterparts (``differentiable``, and ``observable_fn`` for a run): the same
thrombus (membership is the bonds' history, a discrete fact of the state, so it carries
no gradient). ``count`` and ``thickness`` sum the members' activations (1 under the hard
rules, continuous in the smooth model) and ``height`` weights each member by its
activation, their gradient through the members' positions, activations and r0;
``robust_height`` is the unweighted percentile of the members' heights, its gradient
through their positions alone.
``robust_height`` and ``thickness`` equal the hard ones exactly under the hard rules (the
percentile interpolates between sorted heights, as numpy's does: piecewise linear in the
positions); ``height`` is a soft maximum of temperature tau, within tau ln N above the
hard one for N members. Platelets outside the thrombus carry no weight at all, so an
empty vessel gives 0, not the height of a resting platelet near the far wall.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sphjax.analysis.events import in_thrombus
from sphjax.numerics import gradients
from sphjax.physics import bodies
from sphjax.physics.platelets import ACTIVE, LINK_CAP
from sphjax.state import FLUID, WALL

PACKING_RADIUS = 3e-6  # m: one bond length r0 and a half, the same neighbourhood at every dx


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


def thrombus(state, lay, params, persist: float = 3e-3) -> dict:
    """The hard thrombus measures of the module docstring, in m and platelet counts."""
    x = np.asarray(bodies.points(state))
    live = np.asarray(state.platelet) & (np.asarray(state.kind) == FLUID)
    act = live & (np.asarray(state.activation) >= ACTIVE)
    hops = np.asarray(state.hops)
    linked = act & (hops < LINK_CAP)
    held = act & np.asarray(in_thrombus(state, persist))
    d_ad, d_ag, r0 = float(params.d_ad), float(params.d_ag), float(params.r0)
    adhered = np.zeros(len(x), bool)
    span = lay.injury
    if span is not None:
        gap = np.asarray(lay.lumen.to_injury(x, span))
        adhered = act & (np.sum(gap**2, -1) <= d_ad**2)
    above = lay.lumen.height(x, np)
    heights = above[held]
    length = span[1] - span[0] if span is not None else np.nan
    idx = np.flatnonzero(act)
    near = _components(x[idx], adhered[idx], d_ag)
    instant = above[idx[near]]
    loose = x[act & ~linked]
    return {
        "t": float(state.t),
        "height": float(heights.max()) if len(heights) else 0.0,
        "robust_height": float(np.percentile(heights, 90)) if len(heights) else 0.0,
        "thickness": float(held.sum() * 0.5 * np.sqrt(3.0) * r0**2 / length),
        "footprint": _covered(x[held & adhered, 0], r0, span),
        "thrombus": int(held.sum()),
        "adhered": int(adhered.sum()),
        "activated": int(act.sum()),
        "linked": int(linked.sum()),
        "embolised": int(len(loose)),
        "largest_embolus": _largest_group(loose, d_ag),
        "instant_height": float(instant.max()) if len(instant) else 0.0,
        "packing": packing(state, held, x),
    }


def packing(state, held: np.ndarray, centres: np.ndarray) -> float | None:
    """``packing`` of the module docstring: ``held`` marks the thrombus platelets (a body's
    anchor), ``centres`` the platelets' points (``bodies.points``)."""
    if not held.any():
        return None
    filled = held.copy()
    body = getattr(state, "body", None)
    if body is not None:
        body = np.asarray(body)
        member = body < len(body)
        filled |= member & held[np.where(member, body, 0)]
    fluid = np.asarray(state.kind) == FLUID
    x = np.asarray(state.x)[fluid]
    near = np.sum((centres[held][:, None] - x[None]) ** 2, -1) < PACKING_RADIUS**2
    return float(np.mean((near & filled[fluid][None]).sum(1) / np.maximum(near.sum(1), 1)))


def adhesion(sim, heights) -> tuple[float, float]:
    """(rest height, pull-off) of one resting platelet above the middle of the injury of a
    built vessel ``sim``: the spring acceleration sampled at ``heights`` (m above the wall
    surface, increasing), with probes that do not interact (resting platelets pull nothing).
    The rest height is where the spring changes from pushing up to pulling down; the
    pull-off is the largest pull back to the wall, per unit mass (m/s^2)."""
    lay, fns = sim.layout, sim.parts.platelet_fns
    probes = np.flatnonzero(lay.kind != WALL)[: len(heights)]
    if len(probes) < len(heights):
        raise ValueError(f"at most {len(probes)} heights: one probe particle each")
    state = sim.initial_state()
    state = state._replace(kind=state.kind.at[probes].set(FLUID))
    dx = sim.scene.numerics.dx
    at = np.stack([np.full(len(heights), 0.5 * sum(lay.injury) + 0.25 * dx), lay.y_lo + heights])
    x = state.x.at[probes].set(jnp.asarray(at.T, state.x.dtype))
    flags = jnp.zeros(len(lay.x), bool).at[probes].set(True)
    state = state._replace(x=x, platelet=flags)
    a = np.asarray(fns.forces(state, fns.allocate(x, 0, flags), sim.params())[0])[probes, 1]
    k = np.flatnonzero((a[:-1] > 0) & (a[1:] <= 0))[0]
    rest = heights[k] - a[k] * (heights[k + 1] - heights[k]) / (a[k + 1] - a[k])
    return float(rest), float(-a.min())


def _covered(centres: np.ndarray, width: float, span) -> float:
    """Length of the union of intervals of ``width`` around ``centres``, within ``span``."""
    if span is None or len(centres) == 0:
        return 0.0
    lo = np.clip(np.sort(centres) - 0.5 * width, *span)
    hi = np.clip(np.sort(centres) + 0.5 * width, *span)
    total, end = 0.0, -np.inf
    for a, b in zip(lo, hi, strict=True):
        total += max(b - max(a, end), 0.0)
        end = max(end, b)
    return float(total)


SMOOTH = ("height", "robust_height", "thickness", "count")


def differentiable(state, lay, params, persist: float = 3e-3, tau: float = 2.5e-7) -> dict:
    """The thrombus measures of ``thrombus`` as JAX scalars with gradients (module
    docstring): ``height`` (soft maximum, temperature ``tau`` m), ``robust_height``,
    ``thickness`` and ``count`` (sum of the members' activations)."""
    member = in_thrombus(state, persist) & (state.activation >= ACTIVE)
    weight = jnp.where(member, state.activation, 0.0)
    y = lay.lumen.height(bodies.points(state))
    count = jnp.sum(weight)
    span = lay.injury
    length = span[1] - span[0] if span is not None else jnp.nan
    logits = jnp.where(member, jnp.log(jnp.where(member, weight, 1.0)) + y / tau, -jnp.inf)
    soft_max = tau * jax.nn.logsumexp(logits)
    return {
        "height": jnp.where(jnp.any(member), soft_max, 0.0),
        "robust_height": _percentile(y, member, 0.9),
        "thickness": count * 0.5 * jnp.sqrt(3.0) * params.r0**2 / length,
        "count": count,
    }


def _percentile(y, member, q: float):
    """The q-th quantile of y over the members, linear between order statistics (numpy's
    default); 0 without members."""
    n = jnp.sum(member)
    ordered = jnp.sort(jnp.where(member, y, jnp.inf))
    at = q * jnp.maximum(n - 1, 0)
    lo = jnp.floor(at).astype(jnp.int32)
    hi = jnp.minimum(lo + 1, jnp.maximum(n - 1, 0))
    a, b = ordered[lo], ordered[hi]
    value = a + (at - lo) * jnp.where(hi > lo, b - a, 0.0)
    return jnp.where(n > 0, value, 0.0)


def measure(sim, name: str = "robust_height", tau: float | None = None):
    """``observe(state, params)``: the differentiable ``name`` (``SMOOTH``) of a state of
    ``sim``'s scene, its thrombus as ``thrombus`` counts it (``Platelets.persist``); the
    soft maximum of ``height`` at temperature ``tau`` (m, default dx / 4)."""
    if name not in SMOOTH:
        raise ValueError(f"observable {name!r} is unknown: choose one of {SMOOTH}")
    if sim.scene.platelets is None:
        raise ValueError("the thrombus observables need platelets in the scene")
    tau = 0.25 * sim.scene.numerics.dx if tau is None else tau
    persist, lay = sim.scene.platelets.persist, sim.layout

    def observe(state, params):
        return differentiable(state, lay, params, persist, tau)[name]

    return observe


def observable_fn(
    sim,
    times,
    name: str = "robust_height",
    tau: float | None = None,
    levels: int | None = None,
    extra: int = 0,
):
    """``f(params) -> values``: the differentiable ``name`` (``measure``) of a run of ``sim``
    from its initial state at ``params``, at each of ``times`` (s, whole numbers of dt),
    through the whole run (``jax.grad`` it; nested checkpoints, ``gradients``). A value is
    NaN where a pair list overflowed (give more ``extra`` slots per particle) or the run or
    the params are not finite, never a plausible number."""
    run = gradients.observed_run(sim, measure(sim, name, tau), times, levels, extra)

    def f(params):
        out = run(params)
        return jnp.where(out.finite & ~out.overflow, out.values, jnp.nan)

    return f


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
