"""Platelet adhesion and aggregation springs (paper Sec. 3, Eqs. 6-7; Kamada et al. 2010).

Accelerations per unit mass (K per unit mass, ``state.Params``), n the unit vector from
the platelet i towards its partner:

    adhesion    a_i = K_ad (|r_is| - r0) n_is    for |r_is| <= d_ad
    aggregation a_i = K_ag (|r_ij| - r0) n_ij    for |r_ij| <= d_ag, i or j activated
                a_j = -a_i                        (Newton's third law)

Adhesion (``Platelets.adhesion``): with ``"surface"`` (the default) s is the nearest point
of the injured segment of the wall surface, so a platelet feels one spring, rests at r0
above the surface and is pulled off by K_ad (d_ad - r0) per unit mass whatever the wall's
discretisation; with the paper's ``"particles"`` there is a spring to every injured wall
particle within d_ad (2 at dx = 2 um, 10-14 at 1 um, ~40 at 0.5 um: a stiffness that grows
as dx^-2, with a rest height that depends on dx).

The rules:

- a platelet within d_ad of the injury is pulled towards it and becomes activated; an
  activated platelet pulls the platelets within d_ag, which become activated;
- activation is permanent while the platelet is in the vessel; a spring exists while its
  two ends are within the cutoff, so a bond stretched past d breaks and a piece of
  thrombus can separate and be carried downstream (an embolus; it stays activated);
- only platelets that are fluid particles interact (not those in the inlet/outlet buffers).

``Params.smoothing`` = w > 0 replaces each indicator |r| <= d by the taper (``taper``)

    phi(r) = 1 for r <= d - w,    S((d - r) / w) for d - w < r < d,    0 for r >= d,
    S(u) = u^2 (3 - 2 u)    (smoothstep: phi and phi' are continuous),

so that a spring's force K (r - r0) phi(r) is continuous with its slope, equals the hard
rule's outside the edge d - w < r < d and is zero from d on (compact support: no tail).
Activation becomes continuous: a_i <- max(a_i, phi_ad(r_is), max_j a_j phi_ag(r_ij)). On
the edge the force's slope K (phi + (r - r0) phi') has the negative part K (r - r0) phi',
with |phi'| = 6 u (1 - u) / w <= 1.5 / w, u = (d - r) / w. Its largest magnitude,
max |K (r - r0) phi'| = 6 K max_u (a - u) u (1 - u) with a = (d - r0) / w, lies between
1.5 K (d - r0 - w/2) / w (its value at the middle of the edge, r = d - w/2) and
1.5 K (d - r0) / w, and exceeds the first by O(K w / (d - r0)); for the paper's
d - r0 = 1 um it is 5.28 K at w = 0.25 um and 2.31 K at 0.5 um (the slope itself, with
K phi, falls to -4.85 K and -1.97 K). A perturbation of a platelet on the edge grows
there at a rate up to the square root of that stiffness, which limits the horizon over
which a gradient through the springs can be trusted (``docs/fitting.md``). With w = 0 the
rules are exactly the hard ones above, their limit as w -> 0.

Activation delay (``Params.tau_act`` > 0; Pivkin, Richardson & Karniadakis 2006, who
found a maximum of growth against flow only with one): a platelet is triggered when the
rules above would activate it, and only ``tau_act`` after its first trigger
(``State.contact``) does it become activated: until then it is not pulled to the injured
surface (``"surface"`` adhesion) and does not bond or activate others. A platelet that
leaves the vessel is reset. With ``tau_act`` = 0 (the default) the rules are the
paper's, to the bit; the delay is a hard rule also where ``smoothing`` > 0.

Links. Each platelet carries ``State.hops``, the number of bonds on the shortest chain that
links it to the injury (0: adhered, an activated platelet within d_ad; a bond: two
activated platelets within d_ag), relaxed once per step from its partners' values
(``link``): hops_i <- 0 if adhered, else min(LINK_CAP, min_j hops_j + 1). A chain that
breaks makes the values beyond it count up, one per step, to LINK_CAP, so a piece that
broke off is seen as unlinked within LINK_CAP steps. ``State.linked_since`` is when the
platelet's link began; the thrombus is what has stayed linked for ``Platelets.persist``.

The pair list covers the platelets only (and the injured wall particles for
``"particles"``): the members are taken from ``State.platelet`` at each rebuild, which an
open supply changes as particles enter, so the list is rebuilt when they change. It is
found by brute force over the members (~300 in the vessel at any dx, since the density is
physical), which costs well under a millisecond at a rebuild.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sphjax import native, neighbors
from sphjax.kernels import safe_sqrt
from sphjax.lattice import Layout, to_segment
from sphjax.scene import list_cutoff
from sphjax.state import FLUID, Params, State

Array = jnp.ndarray


SPRING_PARAMS = ("K_ad", "K_ag", "d_ad", "d_ag", "r0", "smoothing")  # the order the kernel takes
LINK_CAP = 32  # hops at which a platelet counts as unlinked (deeper than any thrombus here)
ACTIVE = 0.5  # activation above which a platelet counts as activated (the hard observables)

# free pair slots per subset particle in the list at allocation; a thrombus that packs more
# overflows it and the runner re-runs the chunk with the list grown (``simulation``)
PAIR_SLACK = 4


class PlateletPairs(NamedTuple):
    """The platelet pair list: pairs (i, j) of the subset (the members, then the injured wall
    particles of ``"particles"`` adhesion), padded with the subset's size."""

    members: Array  # (P,) int32 particle indices of the platelets, padded with N
    i: Array  # (Q,) int32
    j: Array  # (Q,) int32
    flags: Array  # (N,) bool: State.platelet at the last rebuild
    reference: Array  # (S, 2) subset positions at the last rebuild
    overflow: Array  # () bool, sticky: more members or pairs than slots
    rebuilds: Array  # () int32


class PlateletFns(NamedTuple):
    allocate: Callable[..., PlateletPairs]  # (x, extra_capacity=0, flags=None)
    update: Callable[[Array, PlateletPairs, Array], PlateletPairs]  # (x, pairs, flags)
    rebuild: Callable[[Array, PlateletPairs, Array], PlateletPairs]
    needs_rebuild: Callable[[Array, PlateletPairs, Array], Array]
    forces: Callable[[State, PlateletPairs, Params], tuple[Array, Array]]
    link: Callable[[State, PlateletPairs, Params], State]
    cutoff: float


def _rounded(n: int, step: int) -> int:
    """n rounded up to a multiple of step: runs from other seeds or placements mostly get
    the same list shapes, and so reuse one compiled step."""
    return -(-n // step) * step


def taper(r: Array, d: Array, width: Array) -> Array:
    """phi(r): the indicator of r <= d, tapered over ``width`` w > 0 (module docstring),

        phi = 1 for r <= d - w,    S(u) = u^2 (3 - 2 u), u = (d - r) / w, on the edge,
        phi = 0 for r >= d;

    phi and phi' are continuous, phi vanishes from d on, and |phi'| = 6 u (1 - u) / w peaks
    at 1.5 / w at r = d - w/2. In a spring force K (r - r0) phi(r) the edge adds the
    negative stiffness K (r - r0) phi'(r), whose largest magnitude lies between
    1.5 K (d - r0 - w/2) / w and 1.5 K (d - r0) / w. w = 0 gives the hard indicator
    itself, the limit w -> 0."""
    u = jnp.clip((d - r) / jnp.where(width > 0, width, 1.0), 0.0, 1.0)
    return jnp.where(width > 0, u * u * (3.0 - 2.0 * u), (r <= d).astype(r.dtype))


def delay(state: State, triggered: Array, params: Params) -> tuple[Array, Array]:
    """(activation, contact) of the next state under the activation delay: ``triggered``
    is what the rules would make the activation now; a platelet's first trigger
    (``triggered`` >= ACTIVE) starts its clock, and the activation follows ``triggered``
    only ``tau_act`` after it (at once when ``tau_act`` = 0)."""
    first = (triggered >= ACTIVE) & jnp.isinf(state.contact)
    contact = jnp.where(first, state.t, state.contact)
    ready = (params.tau_act <= 0) | (state.t - contact >= params.tau_act)
    return jnp.where(ready, triggered, state.activation), contact


def platelet_fns(scene, lay: Layout, compiled: bool = False) -> PlateletFns:
    """Pair list over the platelets (and the injured wall for ``"particles"`` adhesion) and
    their spring forces (``compiled``: in the C++ loop of ``sphjax.native``, with the XLA
    form's gradient)."""
    surface = scene.platelets.adhesion == "surface"
    injured = np.zeros(0, np.int32) if surface else np.flatnonzero(lay.injured).astype(np.int32)
    n, n_wall = len(lay.x), len(injured)
    cutoff = list_cutoff(scene.sizing)
    radius = cutoff + scene.numerics.skin * scene.numerics.dx
    periodic = scene.geometry.periodic
    period = jnp.asarray(np.where(periodic, lay.extent, 1e30))
    span, y_lo = lay.injury, lay.y_lo

    def xla_springs(x, act, prm, kind, glob, is_wall_sub, i, j):
        """(acceleration, activation) from the springs over the subset pairs (i, j)."""
        K_ad, K_ag, d_ad, d_ag, r0, w = prm
        a_idx, b_idx = glob[i], glob[j]  # padding maps to n
        dr = x.at[b_idx].get(mode="fill", fill_value=1e6) - x.at[a_idx].get(
            mode="fill", fill_value=-1e6
        )
        dr = neighbors.wrap(dr, period, periodic)
        r = safe_sqrt(jnp.sum(dr**2, -1))
        unit = dr / jnp.where(r > 0, r, 1.0)[:, None]  # from a towards b
        wall_a, wall_b = is_wall_sub[i] > 0, is_wall_sub[j] > 0
        live = lambda idx: kind.at[idx].get(mode="fill", fill_value=-1) == FLUID  # noqa: E731
        act_a = act.at[a_idx].get(mode="fill", fill_value=0.0)
        act_b = act.at[b_idx].get(mode="fill", fill_value=0.0)
        s_ad = taper(r, d_ad, w)
        s_ag = taper(r, d_ag, w)
        adhesive = wall_a ^ wall_b  # exactly one end is the injured wall
        platelet_pair = ~wall_a & ~wall_b & live(a_idx) & live(b_idx)
        either = 1.0 - (1.0 - act_a) * (1.0 - act_b)
        gate = (adhesive & live(jnp.where(wall_a, b_idx, a_idx))) | platelet_pair
        k = jnp.where(adhesive, K_ad * s_ad, K_ag * s_ag * either)
        k = jnp.where(gate, k, 0.0)
        acc_pair = (k * (r - r0))[:, None] * unit  # on a, towards b
        acc = jnp.zeros_like(x)
        acc = acc.at[jnp.where(wall_a, n, a_idx)].add(acc_pair, mode="drop")
        acc = acc.at[jnp.where(wall_b, n, b_idx)].add(-acc_pair, mode="drop")
        # activation: from the wall (adhesion) or from an activated partner (aggregation)
        src_a = jnp.where(gate, jnp.where(adhesive, s_ad, act_b * s_ag), 0.0)
        src_b = jnp.where(gate, jnp.where(adhesive, s_ad, act_a * s_ag), 0.0)
        new = act.at[jnp.where(wall_a, n, a_idx)].max(src_a, mode="drop")
        new = new.at[jnp.where(wall_b, n, b_idx)].max(src_b, mode="drop")
        return acc, new

    run = native.springs(periodic, lay.extent, xla_springs) if compiled else xla_springs

    def surface_gap(x):
        """(N, 2) vector from each particle to the nearest point of the injured segment."""
        return to_segment(x, span, y_lo)

    def surface_springs(state: State, params: Params):
        """Adhesion to the injured surface: (acceleration, activation source) per particle."""
        gap = surface_gap(state.x)
        r = safe_sqrt(jnp.sum(gap**2, -1))
        live = state.platelet & (state.kind == FLUID)
        s = jnp.where(live, taper(r, params.d_ad, params.smoothing), 0.0)
        pull = params.K_ad * s * (r - params.r0) / jnp.where(r > 0, r, 1.0)
        return pull[:, None] * gap, s

    def is_wall_of(members: Array) -> Array:
        """(S + 1,) whether each subset slot (and the padding) is an injured wall particle."""
        p, idx = members.shape[0], jnp.arange(members.shape[0] + n_wall + 1)
        return (idx >= p) & (idx < p + n_wall)

    def glob_of(pairs: PlateletPairs) -> Array:
        return jnp.concatenate([pairs.members, jnp.asarray(injured), jnp.full(1, n, jnp.int32)])

    def forces(state: State, pairs: PlateletPairs, params: Params):
        prm = jnp.stack([jnp.asarray(getattr(params, k), state.x.dtype) for k in SPRING_PARAMS])
        wall = is_wall_of(pairs.members).astype(jnp.int32)
        args = (state.x, state.activation, prm, state.kind, glob_of(pairs), wall, pairs.i, pairs.j)
        acc, act = run(*args)
        if surface and span is not None:
            a_ad, s_ad = surface_springs(state, params)
            held = jnp.where(params.tau_act > 0, state.activation, 1.0)  # no pull while delayed
            acc, act = acc + held[:, None] * a_ad, jnp.maximum(act, s_ad)
        return acc, act

    def link(state: State, pairs: PlateletPairs, params: Params) -> State:
        """One relaxation of ``State.hops`` (module docstring), and ``linked_since``."""
        x = jax.lax.stop_gradient(state.x)
        bonded = state.platelet & (state.kind == FLUID) & (state.activation >= ACTIVE)
        glob = glob_of(pairs)
        a, b = glob[pairs.i], glob[pairs.j]
        xa = x.at[a].get(mode="fill", fill_value=0.0)
        xb = x.at[b].get(mode="fill", fill_value=0.0)
        r2 = jnp.sum(neighbors.wrap(xb - xa, period, periodic) ** 2, -1)
        ok = lambda idx: bonded.at[idx].get(mode="fill", fill_value=False)  # noqa: E731
        wall = is_wall_of(pairs.members)
        wall_a, wall_b = wall[pairs.i], wall[pairs.j]
        if surface and span is not None:
            adhered = bonded & (jnp.sum(surface_gap(x) ** 2, -1) <= params.d_ad**2)
        elif surface:
            adhered = jnp.zeros(n, bool)
        else:
            touch = (wall_a ^ wall_b) & (r2 <= params.d_ad**2)
            ends = jnp.where(touch, jnp.where(wall_a, b, a), n)
            adhered = bonded & jnp.zeros(n, bool).at[ends].set(True, mode="drop")
        bond = ~wall_a & ~wall_b & ok(a) & ok(b) & (r2 <= params.d_ag**2)
        hops = state.hops
        cap = jnp.asarray(LINK_CAP, hops.dtype)
        via_b = jnp.where(bond, hops.at[b].get(mode="fill", fill_value=LINK_CAP) + 1, cap)
        via_a = jnp.where(bond, hops.at[a].get(mode="fill", fill_value=LINK_CAP) + 1, cap)
        best = jnp.full(n, LINK_CAP, hops.dtype).at[a].min(via_b, mode="drop")
        best = best.at[b].min(via_a, mode="drop")
        new = jnp.where(adhered, 0, jnp.where(bonded, jnp.minimum(best, cap), cap))
        linked, was = new < LINK_CAP, hops < LINK_CAP
        since = jnp.where(linked, jnp.where(was, state.linked_since, state.t), jnp.inf)
        return state._replace(hops=new.astype(hops.dtype), linked_since=since.astype(x.dtype))

    def subset_x(x, members):
        idx = jnp.concatenate([members, jnp.asarray(injured)])
        return jax.lax.stop_gradient(x).at[idx].get(mode="fill", fill_value=0.0)

    def find(xs, valid, capacity: int):
        """Pairs of valid subset particles within ``radius`` (not two wall particles), by
        brute force: (i, j, count), padded with the subset's size."""
        m = xs.shape[0]
        a, b = (jnp.asarray(t, jnp.int32) for t in np.triu_indices(m, 1))
        d2 = jnp.sum(neighbors.wrap(xs[b] - xs[a], period, periodic) ** 2, -1)
        wall = jnp.arange(m) >= m - n_wall
        keep = valid[a] & valid[b] & ~(wall[a] & wall[b]) & (d2 <= radius**2)
        slot = jnp.where(keep, jnp.cumsum(keep) - 1, capacity)
        i = jnp.full(capacity, m, jnp.int32).at[slot].set(a, mode="drop")
        j = jnp.full(capacity, m, jnp.int32).at[slot].set(b, mode="drop")
        return i, j, jnp.sum(keep)

    def build_list(x, flags, n_members: int, capacity: int, overflow, rebuilds):
        members = jnp.nonzero(flags, size=n_members, fill_value=n)[0].astype(jnp.int32)
        xs = subset_x(x, members)
        valid = jnp.concatenate([members < n, jnp.ones(n_wall, bool)])
        i, j, count = find(xs, valid, capacity)
        over = overflow | (jnp.sum(flags) > n_members) | (count > capacity)
        return PlateletPairs(members, i, j, flags, xs, over, rebuilds)

    def allocate(x, extra_capacity: int = 0, flags=None) -> PlateletPairs:
        """A list with room for twice the platelets there are (an open supply keeps their
        number near the inflow's while the thrombus holds more) and ``PAIR_SLACK`` +
        ``extra_capacity`` free pair slots per subset particle; a list that overflows is
        grown by the runner, which re-runs the chunk."""
        flags = jnp.asarray(lay.platelet) if flags is None else jnp.asarray(flags)
        n_members = _rounded(2 * int(jnp.sum(flags)) + 64 + 16 * extra_capacity, 64)
        m = n_members + n_wall
        first = build_list(x, flags, n_members, m * (m - 1) // 2, False, jnp.int32(0))
        found = int(jnp.sum(first.i < m))
        capacity = _rounded(int(1.25 * found) + (PAIR_SLACK + extra_capacity) * m, 1024)
        return build_list(x, flags, n_members, capacity, jnp.asarray(False), jnp.int32(0))

    def needs_rebuild(x, pairs: PlateletPairs, flags) -> Array:
        moved = subset_x(x, pairs.members) - pairs.reference
        far = jnp.max(jnp.sum(neighbors.wrap(moved, period, periodic) ** 2, -1))
        half_skin = 0.5 * scene.numerics.skin * scene.numerics.dx
        return (far > half_skin**2) | jnp.any(flags != pairs.flags)

    def rebuild(x, pairs: PlateletPairs, flags) -> PlateletPairs:
        n_members, capacity = pairs.members.shape[0], pairs.i.shape[0]
        return build_list(x, flags, n_members, capacity, pairs.overflow, pairs.rebuilds + 1)

    def update(x, pairs: PlateletPairs, flags) -> PlateletPairs:
        return jax.lax.cond(
            needs_rebuild(x, pairs, flags), rebuild, lambda _, p, __: p, x, pairs, flags
        )

    return PlateletFns(allocate, update, rebuild, needs_rebuild, forces, link, cutoff)
