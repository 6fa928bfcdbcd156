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
- activation is permanent while the platelet is in the vessel (with
  ``Platelets.activation = "agonist"`` an activated platelet no longer activates its
  partners: the injury and the agonist do, ``agonist``); a spring exists while its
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

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sphjax.numerics import neighbors
from sphjax.numerics.backend import XLA, PairBackend
from sphjax.numerics.lattice import Layout
from sphjax.physics import steric
from sphjax.physics.kernels import safe_sqrt
from sphjax.physics.lumen import Lumen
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


class Subset(NamedTuple):
    """What the springs and the list read of a scene and its layout, fixed for a run: the
    subset is the members (platelets, up to the list's room) and then the injured wall
    particles of ``"particles"`` adhesion."""

    n: int  # particles in the layout
    injured: np.ndarray  # (n_wall,) int32 the injured wall particles of the subset
    surface: bool  # ``"surface"`` adhesion
    span: tuple | None  # the injured segment (``Layout.injury``), or None
    lumen: Lumen  # the walls' surfaces
    periodic: tuple[bool, ...]
    period: Array  # (2,) the period along periodic axes, 1e30 along the others
    radius: float  # the list radius, cutoff + skin
    half_skin: float
    spreads: bool  # an activated platelet activates its partners (``"contact"`` activation)
    steric: float  # the steric contact's stiffness over max(K_ad, K_ag) (``Platelets.steric``)
    contact: Callable | None  # its accelerations (``steric.contact_fn``), None without it


def _subset(scene, lay: Layout) -> Subset:
    """The ``Subset`` of a scene on its layout."""
    surface = scene.platelets.adhesion == "surface"
    injured = np.zeros(0, np.int32) if surface else np.flatnonzero(lay.injured).astype(np.int32)
    periodic = scene.geometry.periodic
    skin = scene.numerics.skin * scene.numerics.dx
    period = jnp.asarray(np.where(periodic, lay.extent, 1e30))
    c = scene.platelets.steric
    walled = scene.geometry.wall_layers > 0
    return Subset(
        n=len(lay.x),
        injured=injured,
        surface=surface,
        span=lay.injury,
        lumen=lay.lumen,
        periodic=periodic,
        period=period,
        radius=list_cutoff(scene.sizing) + skin,
        half_skin=0.5 * skin,
        spreads=scene.platelets.activation == "contact",
        steric=c,
        contact=steric.contact_fn(lay.lumen, period, periodic, walled) if c > 0 else None,
    )


def _xla_springs(sub: Subset, x, act, spring_params, kind, particle_of, is_wall_sub, i, j):
    """(acceleration, activation) from the springs over the subset pairs (i, j)."""
    n = sub.n
    K_ad, K_ag, d_ad, d_ag, r0, w = spring_params
    a_idx, b_idx = particle_of[i], particle_of[j]  # padding maps to n
    dr = x.at[b_idx].get(mode="fill", fill_value=1e6) - x.at[a_idx].get(
        mode="fill", fill_value=-1e6
    )
    dr = neighbors.wrap(dr, sub.period, sub.periodic)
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


def _surface_gap(sub: Subset, x: Array) -> Array:
    """(N, 2) vector from each particle to the nearest point of the injured segment."""
    return sub.lumen.to_injury(x, sub.span)


def _surface_springs(sub: Subset, state: State, params: Params):
    """Adhesion to the injured surface: (acceleration, activation source) per particle."""
    gap = _surface_gap(sub, state.x)
    r = safe_sqrt(jnp.sum(gap**2, -1))
    live = state.platelet & (state.kind == FLUID)
    s = jnp.where(live, taper(r, params.d_ad, params.smoothing), 0.0)
    pull = params.K_ad * s * (r - params.r0) / jnp.where(r > 0, r, 1.0)
    return pull[:, None] * gap, s


def _is_wall_of(sub: Subset, members: Array) -> Array:
    """(S + 1,) whether each subset slot (and the padding) is an injured wall particle."""
    p, idx = members.shape[0], jnp.arange(members.shape[0] + len(sub.injured) + 1)
    return (idx >= p) & (idx < p + len(sub.injured))


def _particles_of(sub: Subset, pairs: PlateletPairs) -> Array:
    """(S + 1,) the particle index of each subset slot (and n for the padding)."""
    tail = jnp.full(1, sub.n, jnp.int32)
    return jnp.concatenate([pairs.members, jnp.asarray(sub.injured), tail])


def _forces(sub: Subset, run: Callable, state: State, pairs: PlateletPairs, params: Params):
    """(acceleration, activation) from every spring, ``run`` the subset pairs' springs."""
    spring_params = jnp.stack(
        [jnp.asarray(getattr(params, k), state.x.dtype) for k in SPRING_PARAMS]
    )
    wall = _is_wall_of(sub, pairs.members).astype(jnp.int32)
    particle_of = _particles_of(sub, pairs)
    acc, act = run(
        state.x, state.activation, spring_params, state.kind, particle_of, wall, pairs.i, pairs.j
    )
    if not sub.spreads:  # the agonist rule: the bonds stay, the partners' activation goes
        act = state.activation
    if sub.contact is not None:  # the platelets' steric contact (``sphjax.physics.steric``)
        live = state.platelet & (state.kind == FLUID)
        k_c = sub.steric * jnp.maximum(params.K_ad, params.K_ag)
        a, b = particle_of[pairs.i], particle_of[pairs.j]
        acc = acc + sub.contact(state.x, live, a, b, k_c, params.r0)
    if sub.surface and sub.span is not None:
        a_ad, s_ad = _surface_springs(sub, state, params)
        held = jnp.where(params.tau_act > 0, state.activation, 1.0)  # no pull while delayed
        acc, act = acc + held[:, None] * a_ad, jnp.maximum(act, s_ad)
    return acc, act


def _adhered(sub: Subset, x, bonded, ends: tuple, r2: Array, params: Params) -> Array:
    """(N,) the bonded platelets within d_ad of the injury (the roots of the chains), from
    the subset pairs' ``ends`` (a, b, wall_a, wall_b) and squared lengths ``r2``."""
    if sub.surface and sub.span is not None:
        return bonded & (jnp.sum(_surface_gap(sub, x) ** 2, -1) <= params.d_ad**2)
    if sub.surface:
        return jnp.zeros(sub.n, bool)
    a, b, wall_a, wall_b = ends
    touch = (wall_a ^ wall_b) & (r2 <= params.d_ad**2)
    at = jnp.where(touch, jnp.where(wall_a, b, a), sub.n)
    return bonded & jnp.zeros(sub.n, bool).at[at].set(True, mode="drop")


def _pair_r2(sub: Subset, x, a, b) -> Array:
    """The squared distances of the particle pairs (a, b), padding at 0."""
    xa = x.at[a].get(mode="fill", fill_value=0.0)
    xb = x.at[b].get(mode="fill", fill_value=0.0)
    return jnp.sum(neighbors.wrap(xb - xa, sub.period, sub.periodic) ** 2, -1)


def _link(sub: Subset, state: State, pairs: PlateletPairs, params: Params) -> State:
    """One relaxation of ``State.hops`` (module docstring), and ``linked_since``."""
    n = sub.n
    x = jax.lax.stop_gradient(state.x)
    bonded = state.platelet & (state.kind == FLUID) & (state.activation >= ACTIVE)
    particle_of, wall = _particles_of(sub, pairs), _is_wall_of(sub, pairs.members)
    a, b = particle_of[pairs.i], particle_of[pairs.j]
    wall_a, wall_b = wall[pairs.i], wall[pairs.j]
    r2 = _pair_r2(sub, x, a, b)
    ok = lambda idx: bonded.at[idx].get(mode="fill", fill_value=False)  # noqa: E731
    adhered = _adhered(sub, x, bonded, (a, b, wall_a, wall_b), r2, params)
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


def _subset_x(sub: Subset, x: Array, members: Array) -> Array:
    """(S, 2) the positions of the subset's particles (0 for the padding)."""
    idx = jnp.concatenate([members, jnp.asarray(sub.injured)])
    return jax.lax.stop_gradient(x).at[idx].get(mode="fill", fill_value=0.0)


def _find(sub: Subset, xs: Array, valid: Array, capacity: int):
    """Pairs of valid subset particles within the list radius (not two wall particles), by
    brute force: (i, j, count), padded with the subset's size."""
    m = xs.shape[0]
    a, b = (jnp.asarray(t, jnp.int32) for t in np.triu_indices(m, 1))
    d2 = jnp.sum(neighbors.wrap(xs[b] - xs[a], sub.period, sub.periodic) ** 2, -1)
    wall = jnp.arange(m) >= m - len(sub.injured)
    keep = valid[a] & valid[b] & ~(wall[a] & wall[b]) & (d2 <= sub.radius**2)
    slot = jnp.where(keep, jnp.cumsum(keep) - 1, capacity)
    i = jnp.full(capacity, m, jnp.int32).at[slot].set(a, mode="drop")
    j = jnp.full(capacity, m, jnp.int32).at[slot].set(b, mode="drop")
    return i, j, jnp.sum(keep)


def _build_list(sub: Subset, x, flags, n_members: int, capacity: int, overflow, rebuilds):
    """The list of the platelets ``flags`` with room for ``n_members`` and ``capacity`` pairs."""
    members = jnp.nonzero(flags, size=n_members, fill_value=sub.n)[0].astype(jnp.int32)
    xs = _subset_x(sub, x, members)
    valid = jnp.concatenate([members < sub.n, jnp.ones(len(sub.injured), bool)])
    i, j, count = _find(sub, xs, valid, capacity)
    over = overflow | (jnp.sum(flags) > n_members) | (count > capacity)
    return PlateletPairs(members, i, j, flags, xs, over, rebuilds)


def _allocate(sub: Subset, lay: Layout, x, extra_capacity: int = 0, flags=None) -> PlateletPairs:
    """A list with room for twice the platelets there are (an open supply keeps their
    number near the inflow's while the thrombus holds more) and ``PAIR_SLACK`` +
    ``extra_capacity`` free pair slots per subset particle; a list that overflows is
    grown by the runner, which re-runs the chunk."""
    flags = jnp.asarray(lay.platelet) if flags is None else jnp.asarray(flags)
    n_members = _rounded(2 * int(jnp.sum(flags)) + 64 + 16 * extra_capacity, 64)
    m = n_members + len(sub.injured)
    first = _build_list(sub, x, flags, n_members, m * (m - 1) // 2, False, jnp.int32(0))
    found = int(jnp.sum(first.i < m))
    capacity = _rounded(int(1.25 * found) + (PAIR_SLACK + extra_capacity) * m, 1024)
    return _build_list(sub, x, flags, n_members, capacity, jnp.asarray(False), jnp.int32(0))


def _needs_rebuild(sub: Subset, x, pairs: PlateletPairs, flags) -> Array:
    """Whether a subset particle moved half a skin or the platelets changed."""
    moved = _subset_x(sub, x, pairs.members) - pairs.reference
    far = jnp.max(jnp.sum(neighbors.wrap(moved, sub.period, sub.periodic) ** 2, -1))
    return (far > sub.half_skin**2) | jnp.any(flags != pairs.flags)


def _rebuild(sub: Subset, x, pairs: PlateletPairs, flags) -> PlateletPairs:
    """The list found afresh at its capacities."""
    n_members, capacity = pairs.members.shape[0], pairs.i.shape[0]
    return _build_list(sub, x, flags, n_members, capacity, pairs.overflow, pairs.rebuilds + 1)


def _update(sub: Subset, x, pairs: PlateletPairs, flags) -> PlateletPairs:
    """The list, rebuilt where ``_needs_rebuild``."""
    return jax.lax.cond(
        _needs_rebuild(sub, x, pairs, flags),
        functools.partial(_rebuild, sub),
        lambda _, p, __: p,
        x,
        pairs,
        flags,
    )


def platelet_fns(scene, lay: Layout, backend: PairBackend = XLA) -> PlateletFns:
    """Pair list over the platelets (and the injured wall for ``"particles"`` adhesion) and
    their spring forces, on ``backend`` (``sphjax.numerics.backend``: the compiled one runs them in
    the C++ loop of ``sphjax.numerics.native``, with the XLA form's gradient)."""
    sub = _subset(scene, lay)
    xla = functools.partial(_xla_springs, sub)
    run = backend.springs(sub.periodic, lay.extent, xla)
    part = functools.partial
    return PlateletFns(
        part(_allocate, sub, lay),
        part(_update, sub),
        part(_rebuild, sub),
        part(_needs_rebuild, sub),
        part(_forces, sub, run),
        part(_link, sub),
        list_cutoff(scene.sizing),
    )
