"""Platelets as rigid bodies of a fixed physical size, made of the SPH particles that tile them.

A platelet of area A_p (``Platelets.area``) is the k x k particles of spacing dx that tile
it, k = sqrt(A_p) / dx. Its members stay particles of the fluid pass; the body moves as
one (floating bodies in SPH: Monaghan et al. 2003; Canelas et al. 2015 in DualSPHysics).
With X the members' centroid, r_i = x_i - X and equal masses m,

    V = <v_i>,    Omega = sum_i r_i x v_i / sum_i |r_i|^2      (the body's momenta)
    v_i <- V + Omega x r_i                                        (``project``)

after each kick, so that the body's linear and angular momentum change by exactly the sum
of its members' forces and torques (Newton-Euler for the body), and after each drift

    x_i <- X + R(theta) q_i,    theta = atan2(sum_i q_i x r_i, sum_i q_i . r_i)

(``rigidify``: the members' best-fit rotation of their body-frame offsets q_i,
``State.offset``), so that no drift of a rotating body stretches it. The springs act
between the bodies' centres (``centres``) with the body's acceleration: K keeps its
meaning per unit mass and a bond's force, K (r - r0) rho0 A_p, is the same at every dx.

The members' pairs with one another stay in the fluid pass. Their forces sum to zero, but
not their torques: the viscous term (Morris, Fox & Zhu 1997) acts along v_ab, across x_ab
for a rigid rotation, so it brakes any rigidly turning cluster of particles, a body's
members as much as the fluid's own. Kept, a body turns as a blob of that fluid held
rigid: a free body of 4 x 4 particles in simple shear at the free disc's gamma / 2
(``experiments/platelet_body.py``, ``docs/decisions.md``).

Each member's ``State.body`` is the index of its body's anchor (its first member), which
carries the platelet's state (``platelet``, activation, hops, persistence), so that every
per-platelet rule and observable counts bodies; ``body`` is N for plasma. A platelet that
enters through the inlet is a pending anchor until ``nucleate`` gives it the k^2 - 1
plasma particles nearest to it; a body any of whose members has left the fluid (reached
the outlet buffer) is ``dissolve``\\d into plasma. With k = 1 none of this is compiled:
``State.body`` and ``State.offset`` are None and a platelet is one particle.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sphjax.numerics import neighbors
from sphjax.state import FLUID, State

Array = jnp.ndarray


class Frame(NamedTuple):
    """The bodies' centroids and their members' offsets from them."""

    member: Array  # (N,) bool
    centre: Array  # (N, 2) each member's body centroid (its own position for plasma)
    r: Array  # (N, 2) x - centre, minimum image (zero for plasma)


class BodyFns(NamedTuple):
    """The rigid-body operations of a scene (``body_fns``)."""

    k: int
    frame: Callable  # (x, body) -> Frame
    project: Callable  # (frame, v, body) -> v
    rigidify: Callable  # (x, body, offset) -> x
    nucleate: Callable  # (state) -> state
    dissolve: Callable  # (state) -> state
    spread: Callable  # (acc, body) -> acc


def _sum(values: Array, body: Array, n: int) -> Array:
    return jax.ops.segment_sum(values, body, num_segments=n + 1)


def _at(values: Array, body: Array) -> Array:
    """Each particle's row of a per-anchor array (zeros for plasma)."""
    return values.at[body].get(mode="fill", fill_value=0.0)


def _cross(a: Array, b: Array) -> Array:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _perp(r: Array) -> Array:
    """e_z x r."""
    return jnp.stack([-r[..., 1], r[..., 0]], -1)


def frame(x: Array, body: Array, period: Array, periodic, size: int | None = None) -> Frame:
    """Centroids and offsets, each member measured from its anchor by the minimum image.
    ``size``: the members of every body (k^2: ``tile``, ``nucleate`` and ``dissolve`` keep
    bodies whole), counted from ``body`` when not given."""
    n = x.shape[0]
    member = body < n
    anchor_x = _at(x, body)
    rel = jnp.where(member[:, None], neighbors.wrap(x - anchor_x, period, periodic), 0.0)
    if size is None:
        size = jnp.maximum(_sum(member.astype(x.dtype), body, n), 1.0)[:, None]
    shift = _at(_sum(rel, body, n) / size, body)
    centre = jnp.where(member[:, None], anchor_x + shift, x)
    return Frame(member, centre, jnp.where(member[:, None], rel - shift, 0.0))


def points(state: State, period=0.0, periodic=(False, False)) -> Array:
    """(N, 2) where the platelet rules see a state's particles: a body's centroid at each
    of its members where it has bodies, else the particles' own positions (the thrombus
    observables; a vessel has no periodic axis)."""
    if state.body is None:
        return state.x
    return frame(state.x, state.body, jnp.asarray(period, state.x.dtype), periodic).centre


def shown(state) -> tuple[np.ndarray, np.ndarray]:
    """(platelet, activated) per particle for a picture: a body's members drawn as its
    anchor is (numpy)."""
    plate = np.asarray(state.platelet)
    act = plate & (np.asarray(state.activation) >= 0.5)
    body = getattr(state, "body", None)
    if body is None:
        return plate, act
    body = np.asarray(body)
    member = body < len(body)
    anchor = np.where(member, body, 0)
    return plate | member, act | (member & act[anchor])


def project(f: Frame, v: Array, body: Array, size: int) -> Array:
    """Members' velocities replaced by their body's rigid motion V + Omega x r_i (module
    docstring; ``f`` the frame of the positions, ``size`` = k^2): linear and angular
    momentum of each body are kept."""
    n = v.shape[0]
    moments = jnp.concatenate(
        [
            jnp.where(f.member[:, None], v, 0.0),
            _cross(f.r, v)[:, None],
            jnp.sum(f.r**2, -1)[:, None],
        ],
        -1,
    )
    total = _sum(moments, body, n)
    inertia = total[:, 3]
    omega = total[:, 2] / jnp.where(inertia > 0, inertia, 1.0)
    motion = _at(jnp.concatenate([total[:, :2] / size, omega[:, None]], -1), body)
    rigid = motion[:, :2] + motion[:, 2:] * _perp(f.r)
    return jnp.where(f.member[:, None], rigid, v)


def rigidify(x: Array, body: Array, offset: Array, period: Array, periodic, size: int) -> Array:
    """Members placed at X + R(theta) q_i, theta their best-fit rotation (module docstring);
    positions wrapped into the periodic box."""
    n = x.shape[0]
    f = frame(x, body, period, periodic, size)
    fit = _sum(jnp.stack([_cross(offset, f.r), jnp.sum(offset * f.r, -1)], -1), body, n)
    theta = _at(jnp.arctan2(fit[:, 0], fit[:, 1]), body)
    c, s = jnp.cos(theta), jnp.sin(theta)
    turned = jnp.stack(
        [c * offset[:, 0] - s * offset[:, 1], s * offset[:, 0] + c * offset[:, 1]], -1
    )
    placed = f.centre + turned
    wrapped = placed - period * jnp.floor(placed / jnp.where(period > 0, period, 1.0))
    placed = jnp.where(jnp.asarray(periodic), wrapped, placed)
    return jnp.where(f.member[:, None], placed, x)


def spread(acc: Array, body: Array) -> Array:
    """The anchors' accelerations (the springs, per unit mass) given to all their members."""
    n = acc.shape[0]
    member = body < n
    return jnp.where(member[:, None], acc.at[body].get(mode="fill", fill_value=0.0), acc)


def nucleate(state: State, k: int, dx: float, period: Array, periodic) -> State:
    """One pending anchor (a fluid platelet without a body) takes the k^2 - 1 fluid plasma
    particles nearest to it, within 2 k dx, as its members with their present offsets;
    where too few are there it stays pending for a later step."""
    n = state.x.shape[0]
    body = state.body
    fluid = state.kind == FLUID
    pending = state.platelet & fluid & (body == n)
    a = jnp.argmax(pending).astype(body.dtype)

    def take(s: State) -> State:
        d = neighbors.wrap(s.x - s.x[a], period, periodic)
        d2 = jnp.sum(d**2, -1)
        free = fluid & ~s.platelet & (s.body == n) & (d2 <= (2 * k * dx) ** 2)
        score, near = jax.lax.top_k(jnp.where(free, -d2, -jnp.inf), k * k - 1)
        ok = jnp.all(jnp.isfinite(score))
        picked = jnp.concatenate([near, a[None]])
        shift = jnp.mean(d[picked], 0)
        new_body = s.body.at[picked].set(a)
        new_offset = s.offset.at[picked].set(d[picked] - shift)
        return s._replace(
            body=jnp.where(ok, new_body, s.body), offset=jnp.where(ok, new_offset, s.offset)
        )

    return jax.lax.cond(jnp.any(pending), take, lambda s: s, state)


def dissolve(state: State) -> State:
    """Bodies with a member that left the fluid become plasma: the anchor loses its
    platelet identity and state, the members their body."""
    n = state.x.shape[0]
    body = state.body
    member = body < n
    gone = _sum((member & (state.kind != FLUID)).astype(jnp.int32), body, n)[:n] > 0
    lost = member & gone.at[body].get(mode="fill", fill_value=False)
    was_anchor = gone & (body == jnp.arange(n))
    return state._replace(
        body=jnp.where(lost, n, body),
        offset=jnp.where(lost[:, None], 0.0, state.offset),
        platelet=state.platelet & ~was_anchor,
        activation=jnp.where(was_anchor, 0.0, state.activation),
    )


def tile(x: np.ndarray, kind: np.ndarray, k: int, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """The k x k blocks of the fluid particles' lattice (spacing dx, from its lowest
    corner): (members (B, k^2) sorted, so that the first is the anchor; centroids (B, 2));
    blocks cut by a wall, a buffer or a narrowed lumen are left out."""
    fluid = np.flatnonzero(kind == FLUID)
    origin = x[fluid].min(0) - 0.5 * dx
    cell = np.floor((x[fluid] - origin) / (k * dx)).astype(np.int64)
    _, inverse, counts = np.unique(cell, axis=0, return_inverse=True, return_counts=True)
    order = fluid[np.argsort(inverse.ravel(), kind="stable")]
    starts = np.cumsum(counts) - counts
    members = np.sort(order[starts[counts == k * k][:, None] + np.arange(k * k)], axis=1)
    return members, x[members].mean(axis=1)


def body_fns(k: int, dx: float, period: Array, periodic) -> BodyFns | None:
    """The rigid-body operations for bodies of k x k particles, None for k = 1."""
    if k == 1:
        return None
    size = k * k
    return BodyFns(
        k,
        lambda x, body: frame(x, body, period, periodic, size),
        lambda f, v, body: project(f, v, body, size),
        lambda x, body, offset: rigidify(x, body, offset, period, periodic, size),
        lambda state: nucleate(state, k, dx, period, periodic),
        dissolve,
        spread,
    )
