"""Platelets as rigid bodies of a fixed physical size, made of the SPH particles that tile them.

A platelet of area A_p (``Platelets.area``) is the k x k particles of spacing dx that tile
it, k = sqrt(A_p) / dx. Its members stay particles of the fluid pass; the body moves as
one (floating bodies in SPH: Monaghan et al. 2003; Canelas et al. 2015 in DualSPHysics).
With X the members' centroid, r_i = x_i - X and equal masses m,

    V = <v_i>,    Omega = sum_i r_i x v_i / sum_i |r_i|^2      (the body's momenta)
    v_i <- V + Omega x r_i                                        (``project``)

after each kick, so that the body's linear and angular momentum change by exactly the sum
of its members' forces and torques (Newton-Euler for the body), and after each drift

    x_i <- X + R(theta) q_i,    (cos theta, sin theta) = (C, S) / sqrt(C^2 + S^2),
    C = sum_i q_i . r_i,    S = sum_i q_i x r_i

(``rigidify``: the members' best-fit rotation of their body-frame offsets q_i,
``State.offset``), so that no drift of a rotating body stretches it. Each is one segment
sum over ``State.body`` and one gather back to the members: the sums hold with offsets s_i
from any point the body's members share in place of r_i (with <s_i> = X - that point,
sum_i r_i x v_i = sum_i s_i x v_i - <s_i> x sum_i v_i, sum_i |r_i|^2 = sum_i |s_i|^2 -
k^2 |<s_i>|^2, and sum_i q_i x r_i = sum_i q_i x s_i as sum_i q_i = 0), so that a kick's
centroid and momenta come from one sum (``kick``), a drift's centroid and rotation from
one, which also gives the frame (X, R(theta) q_i) of the positions it places for the rest
of the step (``rigidify``, kept through ``dissolve`` and ``nucleate``). The springs act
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
    kick: Callable  # (x, v, body) -> (frame, v): ``frame`` and ``project`` in one sum
    rigidify: Callable  # (x, body, offset, frame) -> (x, frame of the new x)
    nucleate: Callable  # (state, frame) -> (state, frame)
    dissolve: Callable  # (state, frame) -> (state, frame)
    spread: Callable  # (acc, body) -> acc


def _sum(values: Array, body: Array, n: int) -> Array:
    """Per-anchor sums over the members (row a: the body of anchor a); plasma (``body`` =
    n) falls outside the n rows and is dropped, which the scatter does faster than adding
    it all into one more row."""
    return jax.ops.segment_sum(values, body, num_segments=n)


def _at(values: Array, body: Array) -> Array:
    """Each member's row of a per-anchor array; plasma (``body`` = n) gets the last row,
    which every caller masks out (cheaper than a gather that fills)."""
    return values.at[body].get(mode="clip")


def _put(values: Array, member: Array, new: Array) -> Array:
    """``values`` with the members' rows replaced by ``new``'s: a scatter, whose result XLA
    computes once, where a select would be computed again inside each of its consumers."""
    n = values.shape[0]
    return values.at[jnp.where(member, jnp.arange(n), n)].set(new, mode="drop")


def _image(d: Array, period: Array, periodic) -> Array:
    """Minimum-image displacement (``neighbors.wrap``; nothing to do without a periodic
    axis)."""
    return neighbors.wrap(d, period, periodic) if any(periodic) else d


def _anchored(x: Array, body: Array, period: Array, periodic) -> tuple[Array, Array, Array]:
    """(member, each member's anchor's position, its offset from it by the minimum image;
    zero for plasma)."""
    member = body < x.shape[0]
    anchor_x = _at(x, body)
    rel = jnp.where(member[:, None], _image(x - anchor_x, period, periodic), 0.0)
    return member, anchor_x, rel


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
    member, anchor_x, rel = _anchored(x, body, period, periodic)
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
    moments = jnp.concatenate([v, _cross(f.r, v)[:, None], jnp.sum(f.r**2, -1)[:, None]], -1)
    total = _sum(moments, body, n)
    inertia = total[:, 3]
    omega = total[:, 2] / jnp.where(inertia > 0, inertia, 1.0)
    motion = _at(jnp.concatenate([total[:, :2] / size, omega[:, None]], -1), body)
    rigid = motion[:, :2] + motion[:, 2:] * _perp(f.r)
    return jnp.where(f.member[:, None], rigid, v)


def kick(
    x: Array, v: Array, body: Array, period: Array, periodic, size: int
) -> tuple[Frame, Array]:
    """(``frame(x)``, ``project`` of ``v`` in it) from one sum over the members: with
    s_i = x_i - x_anchor, S = <s_i> and r_i = s_i - S, sum_i r_i x v_i = sum_i s_i x v_i -
    S x sum_i v_i and sum_i |r_i|^2 = sum_i |s_i|^2 - k^2 |S|^2."""
    n = x.shape[0]
    member = body < n
    rel = _image(x - _at(x, body), period, periodic)  # plasma's rows fall out of the sum
    moments = jnp.concatenate([rel, v, _cross(rel, v)[:, None], jnp.sum(rel**2, -1)[:, None]], -1)
    total = _sum(moments, body, n)
    # row a: the body of anchor a, whose own position is row a of x
    shift = total[:, :2] / size
    spin = total[:, 4] - _cross(shift, total[:, 2:4])
    inertia = total[:, 5] - size * jnp.sum(shift**2, -1)
    omega = spin / jnp.where(inertia > 0, inertia, 1.0)
    motion = _at(jnp.concatenate([x + shift, total[:, 2:4] / size, omega[:, None]], -1), body)
    r = jnp.where(member[:, None], _image(x - motion[:, :2], period, periodic), 0.0)
    f = Frame(member, jnp.where(member[:, None], motion[:, :2], x), r)
    rigid = motion[:, 2:4] + motion[:, 4:] * _perp(r)
    return f, _put(v, member, rigid)


def _wrap(x: Array, period: Array, periodic) -> Array:
    """Positions wrapped into the periodic box (along the periodic axes)."""
    if not any(periodic):
        return x
    wrapped = x - period * jnp.floor(x / jnp.where(period > 0, period, 1.0))
    return jnp.where(jnp.asarray(periodic), wrapped, x)


def _turn(c: Array, s: Array, q: Array) -> Array:
    """R(theta) q for (cos theta, sin theta) = (c, s)."""
    return jnp.stack([c * q[..., 0] - s * q[..., 1], s * q[..., 0] + c * q[..., 1]], -1)


def rigidify(
    x: Array, body: Array, offset: Array, ref: Frame, period: Array, periodic, size: int
) -> tuple[Array, Frame]:
    """Members placed at X + R(theta) q_i, theta their best-fit rotation (module docstring),
    positions wrapped into the periodic box, and the frame of the placed positions
    (X, R(theta) q_i; X moved by a period where the anchor was wrapped, as ``frame`` of
    them measures it). ``ref``: a frame of the bodies near ``x`` (the drift's start), whose
    centres the members are measured from."""
    n = x.shape[0]
    member = body < n
    rel = _image(x - ref.centre, period, periodic)  # plasma's rows fall out of the sum
    fit = _sum(
        jnp.concatenate(
            [rel, _cross(offset, rel)[:, None], jnp.sum(offset * rel, -1)[:, None]], -1
        ),
        body,
        n,
    )
    # row a: the body of anchor a (its own centre and offset are its body's and its own)
    centre = ref.centre + fit[:, :2] / size
    norm2 = fit[:, 2] ** 2 + fit[:, 3] ** 2
    turns = norm2 > 0
    inv = jax.lax.rsqrt(jnp.where(turns, norm2, 1.0))
    c, s = jnp.where(turns, fit[:, 3] * inv, 1.0), jnp.where(turns, fit[:, 2] * inv, 0.0)
    if any(periodic):
        anchor = centre + _turn(c, s, offset)
        centre = centre - (anchor - _wrap(anchor, period, periodic))
    motion = _at(jnp.concatenate([centre, c[:, None], s[:, None]], -1), body)
    turned = _turn(motion[:, 2], motion[:, 3], offset)
    placed = jnp.where(member[:, None], _wrap(motion[:, :2] + turned, period, periodic), x)
    f = Frame(
        member,
        jnp.where(member[:, None], motion[:, :2], placed),
        jnp.where(member[:, None], turned, 0.0),
    )
    return placed, f


def spread(acc: Array, body: Array) -> Array:
    """The anchors' accelerations (the springs, per unit mass) given to all their members."""
    return jnp.where((body < acc.shape[0])[:, None], _at(acc, body), acc)


def nucleate(
    state: State, f: Frame, k: int, dx: float, period: Array, periodic
) -> tuple[State, Frame]:
    """One pending anchor (a fluid platelet without a body) takes the k^2 - 1 fluid plasma
    particles nearest to it, within 2 k dx, as its members with their present offsets;
    where too few are there it stays pending for a later step. ``f``: the bodies' frame of
    the state, returned with the new body in it."""
    n = state.x.shape[0]
    body = state.body
    fluid = state.kind == FLUID
    pending = state.platelet & fluid & (body == n)
    a = jnp.argmax(pending).astype(body.dtype)

    dtype = state.x.dtype

    def nearest(_) -> tuple[Array, Array, Array]:
        """(the new members, all N where too few are free; their offsets q; their centroid)."""
        d = neighbors.wrap(state.x - state.x[a], period, periodic)
        d2 = jnp.sum(d**2, -1)
        free = fluid & ~state.platelet & (body == n) & (d2 <= (2 * k * dx) ** 2)
        score, near = jax.lax.top_k(jnp.where(free, -d2, -jnp.inf), k * k - 1)
        picked = jnp.concatenate([near.astype(body.dtype), a[None]])
        shift = jnp.mean(d[picked], 0)
        ok = jnp.all(jnp.isfinite(score))
        return jnp.where(ok, picked, n), d[picked] - shift, state.x[a] + shift

    def none(_) -> tuple[Array, Array, Array]:
        return jnp.full(k * k, n, body.dtype), jnp.zeros((k * k, 2), dtype), jnp.zeros(2, dtype)

    # only the k^2 rows travel through the branch; they are written outside it
    picked, q, centre = jax.lax.cond(jnp.any(pending), nearest, none, None)

    def put(values: Array, new) -> Array:
        return values.at[picked].set(new, mode="drop")

    state = state._replace(body=put(body, a), offset=put(state.offset, q))
    return state, Frame(put(f.member, True), put(f.centre, centre), put(f.r, q))


def dissolve(state: State, f: Frame) -> tuple[State, Frame]:
    """Bodies with a member that left the fluid become plasma: the anchor loses its
    platelet identity and state, the members their body. ``f``: the bodies' frame of the
    members' positions, returned without those bodies and with plasma at the state's own
    positions (the inflow's transitions move some)."""
    n = state.x.shape[0]
    body = state.body
    member = body < n
    left = member & (state.kind != FLUID)

    def find(_):
        gone = _sum(left.astype(jnp.int32), body, n) > 0
        return gone, member & _at(gone, body)

    def none(_):
        return jnp.zeros(n, bool), jnp.zeros(n, bool)

    gone, lost = jax.lax.cond(jnp.any(left), find, none, None)
    was_anchor = gone & (body == jnp.arange(n))
    state = state._replace(
        body=jnp.where(lost, n, body),
        offset=jnp.where(lost[:, None], 0.0, state.offset),
        platelet=state.platelet & ~was_anchor,
        activation=jnp.where(was_anchor, 0.0, state.activation),
    )
    member = member & ~lost
    kept = Frame(
        member,
        jnp.where(member[:, None], f.centre, state.x),
        jnp.where(member[:, None], f.r, 0.0),
    )
    return state, kept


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
        lambda x, v, body: kick(x, v, body, period, periodic, size),
        lambda x, body, offset, ref: rigidify(x, body, offset, ref, period, periodic, size),
        lambda state, f: nucleate(state, f, k, dx, period, periodic),
        dissolve,
        spread,
    )
