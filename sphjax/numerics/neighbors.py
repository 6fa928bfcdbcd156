"""Pair lists on jax-md neighbour lists: each interacting pair once, i < j.

jax-md's Dense list (cell list, distance-pruned, with a skin) is the source of truth; at
each rebuild it is compacted into flat ordered pair arrays ``(i, j)`` of a fixed capacity,
padded with ``N`` (an index past the last particle: gathers fill, scatters drop). On a CPU
the same arrays come straight from a compiled cell list instead (``sphjax.numerics.backend``,
``sphjax.numerics.native``), some ten times faster than jax-md's rebuild and list compaction. Pairs the
scene never needs (wall-wall) are masked before they cost anything. Overflow of the jax-md
list, of its cell list, or of the compacted capacity is sticky: the runner re-allocates and
re-runs the chunk, so no pair is ever dropped silently.

A list can be split at each rebuild by a per-particle ``role``: pairs of two ``INNER``
particles go to ``(i_in, j_in)``, pairs with a ``SKIP`` particle nowhere, all others to
``(i, j)``, each list with its own capacity. The fluid pass computes the inner pairs
without the wall and boundary terms (``fluid.pair_pass``), which they do not need, and
parked particles act on nothing; this holds as long as no particle leaves the role
``INNER`` or ``SKIP`` it had at the last rebuild, so one that does triggers a rebuild
(``needs_rebuild``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sphjax.numerics.backend import XLA, PairBackend

if TYPE_CHECKING:
    from jax_md import partition

Array = jnp.ndarray
SKIP, OUTER, INNER = 0, 1, 2  # roles of a particle in a split list


class Pairs(NamedTuple):
    """Ordered pairs within cutoff + skin of the reference positions."""

    i: Array  # (P,) int32, padded with N
    j: Array  # (P,) int32, padded with N
    nbrs: partition.NeighborList | None  # None with the compiled finder
    overflow: Array  # () bool, sticky
    rebuilds: Array  # () int32, number of rebuilds since allocation
    i_in: Array | None = None  # (Q,) pairs of two INNER particles, padded with N; None: no split
    j_in: Array | None = None
    role: Array | None = None  # (N,) int32, the roles the lists were split by
    reference: Array | None = None  # (N, d) the positions at the last rebuild


def pair_arrays(pairs: Pairs) -> tuple[Array, Array]:
    """All listed pairs, both lists, as one ``(i, j)``."""
    if pairs.i_in is None:
        return pairs.i, pairs.j
    return jnp.concatenate([pairs.i, pairs.i_in]), jnp.concatenate([pairs.j, pairs.j_in])


def wrap(dr: Array, period: Array, periodic: tuple[bool, ...]) -> Array:
    """Minimum-image displacement along the periodic axes only."""
    mask = jnp.asarray(periodic)
    return jnp.where(mask, dr - period * jnp.round(dr / period), dr)


def padded_box(extent, periodic, cutoff: float) -> np.ndarray:
    """The jax-md box: the periodic extent, or the extent plus room for a non-periodic axis
    (at least 3.2 list radii, three cells)."""
    extent = np.asarray(extent, dtype=float)
    return np.where(periodic, extent, np.maximum(extent + 3.0 * cutoff, 3.2 * cutoff))


class PairListFns(NamedTuple):
    """``allocate(x, extra_capacity=0, role=None)``; the others take ``(x, pairs, role=None)``,
    ``role`` the particles' current roles for a split list (None: no split)."""

    allocate: Callable[..., Pairs]
    needs_rebuild: Callable[..., Array]
    rebuild: Callable[..., Pairs]
    update: Callable[..., Pairs]


def _cell_list(box, cutoff, skin, capacity_multiplier, exclude, all_pairs: bool = False):
    """jax-md's dense neighbour list in the padded box, by cells or (``all_pairs``) testing
    every pair (imported here: jax-md takes seconds to import and the compiled finder does
    not need it)."""
    from jax_md import partition, space

    displacement, _ = space.periodic(jnp.asarray(box))
    mask_fn = None
    if exclude is not None:
        excl = jnp.asarray(exclude, dtype=bool)
        n = excl.shape[0]

        def mask_fn(idx):
            both = excl[:, None] & jnp.concatenate([excl, jnp.zeros(1, bool)])[idx]
            return jnp.where(both, n, idx)

    return partition.neighbor_list(
        displacement,
        jnp.asarray(box),
        cutoff,
        dr_threshold=skin,
        capacity_multiplier=capacity_multiplier,
        disable_cell_list=all_pairs,
        custom_mask_function=mask_fn,
        format=partition.Dense,
    )


class _Finder(NamedTuple):
    """How a backend finds the lists: ``allocate(x, extra_capacity, role, extra)`` with
    ``extra_capacity`` more slots per particle in jax-md's rows and ``extra`` more slots in
    each compacted list; ``rebuild(x, pairs, role)`` at the capacities of ``pairs``."""

    allocate: Callable[..., Pairs]
    rebuild: Callable[..., Pairs]


def _listed(idx: Array, role: Array | None):
    """Masks of jax-md's (rows, idx) slots to list: all pairs, or (outer, inner) of a split."""
    n = idx.shape[0]
    rows = jnp.broadcast_to(jnp.arange(n, dtype=jnp.int32)[:, None], idx.shape)
    keep = (idx < n) & (idx > rows)
    if role is None:
        return rows, (keep,)
    ra, rb = role[:, None], jnp.concatenate([role, jnp.full(1, SKIP, role.dtype)])[idx]
    keep = keep & (ra != SKIP) & (rb != SKIP)
    both = (ra == INNER) & (rb == INNER)
    return rows, (keep & ~both, keep & both)


def _compact(rows: Array, idx: Array, keep: Array, capacity: int):
    """The slots ``keep`` as a flat list ``(i, j)`` of ``capacity``, and how many there are."""
    n = idx.shape[0]
    count = jnp.sum(keep)
    slot = jnp.where(keep, jnp.cumsum(keep.ravel()).reshape(idx.shape) - 1, capacity)
    i = jnp.full(capacity, n, jnp.int32).at[slot.ravel()].set(rows.ravel(), mode="drop")
    j = jnp.full(capacity, n, jnp.int32).at[slot.ravel()].set(idx.ravel(), mode="drop")
    return i, j, count


def _lists(rows: Array, idx: Array, masks, capacities) -> tuple[list, Array]:
    """The compacted lists of ``_listed``'s masks and whether any overflowed its capacity."""
    out = [_compact(rows, idx, k, c) for k, c in zip(masks, capacities, strict=True)]
    over = jnp.any(jnp.stack([count > c for (_, _, count), c in zip(out, capacities, strict=True)]))
    return [(i, j) for i, j, _ in out], over


def _pack(lists_, nbrs, over, rebuilds, role, reference) -> Pairs:
    """``Pairs`` from the (outer[, inner]) lists."""
    (i, j), *rest = lists_
    i_in, j_in = rest[0] if rest else (None, None)
    return Pairs(i, j, nbrs, over, rebuilds, i_in, j_in, role, reference)


def _capacities(pairs: Pairs) -> list[int]:
    """The capacity of each list of ``pairs``."""
    return [pairs.i.shape[0]] + ([] if pairs.i_in is None else [pairs.i_in.shape[0]])


def _jaxmd_finder(neighbor_fn, pair_slack: float) -> _Finder:
    """The lists compacted from jax-md's dense rows at each rebuild, each row sorted first:
    the order in which jax-md fills a row depends on its width and its cell list's
    capacity, which a restart sizes afresh, and the list's order is the order of the sums."""

    def allocate(x, extra_capacity, role, extra) -> Pairs:
        nbrs = neighbor_fn.allocate(x, extra_capacity=extra_capacity)
        idx = jnp.sort(nbrs.idx, axis=1)
        rows, masks = _listed(idx, role)
        capacities = [int(int(jnp.sum(k)) * pair_slack) + extra for k in masks]
        lists_, _ = _lists(rows, idx, masks, capacities)
        over = jnp.asarray(nbrs.did_buffer_overflow)
        return _pack(lists_, nbrs, over, jnp.int32(0), role, nbrs.reference_position)

    def rebuild(x, pairs: Pairs, role) -> Pairs:
        nbrs = neighbor_fn.update(x, pairs.nbrs)
        idx = jnp.sort(nbrs.idx, axis=1)
        rows, masks = _listed(idx, role)
        lists_, over = _lists(rows, idx, masks, _capacities(pairs))
        over = pairs.overflow | nbrs.did_buffer_overflow | over
        return _pack(lists_, nbrs, over, pairs.rebuilds + 1, role, nbrs.reference_position)

    return _Finder(allocate, rebuild)


def _compiled_finder(find, exclude, pair_slack: float) -> _Finder:
    """The lists straight from a compiled finder (``PairBackend.find_pairs``)."""
    excluded = None if exclude is None else jnp.asarray(exclude, jnp.int32)

    def found(x, role, capacities):
        """The finder's lists (as ``_lists``) and whether any overflowed."""
        split = len(capacities) > 1
        out = find(x, role if split else None, excluded, capacities[0], capacities[-1] * split)
        i, j, i_in, j_in, count = out
        lists_ = [(i, j)] + ([(i_in, j_in)] if split else [])
        return lists_, jnp.any(count[: len(capacities)] > jnp.asarray(capacities))

    def allocate(x, extra_capacity, role, extra) -> Pairs:
        *_, count = find(x, role, excluded, 0, 0)  # counts only
        counts = [int(count[0])] + ([] if role is None else [int(count[1])])
        lists_, over = found(x, role, [int(c * pair_slack) + extra for c in counts])
        return _pack(lists_, None, over, jnp.int32(0), role, x)

    def rebuild(x, pairs: Pairs, role) -> Pairs:
        lists_, over = found(x, role, _capacities(pairs))
        return _pack(lists_, None, pairs.overflow | over, pairs.rebuilds + 1, role, x)

    return _Finder(allocate, rebuild)


def _check_box(extent, periodic, radius: float) -> None:
    """Refuse a periodic box shorter than two list radii (a pair would meet two images)."""
    box_extent = np.asarray(extent, dtype=float)
    if np.any(np.asarray(periodic) & (box_extent < 2.0 * radius)):
        raise ValueError(
            f"a periodic box of {box_extent} m is shorter than two pair-list radii "
            f"(cutoff + skin = {radius:.3g} m): a pair would meet more than one image; use "
            "more particles across it or a smaller h_ratio"
        )


def pair_list(
    extent,
    periodic: tuple[bool, ...],
    cutoff: float,
    skin: float,
    exclude: np.ndarray | None = None,
    capacity_multiplier: float = 1.25,
    pair_slack: float = 1.25,
    backend: PairBackend = XLA,
) -> PairListFns:
    """Functions to allocate and update ordered pair lists (jax-md style).

    ``extent``: the period along periodic axes. ``exclude``: a static bool mask; pairs whose
    two particles are both excluded (e.g. wall-wall) are never listed.

    ``capacity_multiplier`` sizes jax-md's per-particle rows (touched only at a rebuild);
    ``pair_slack`` sizes the compacted list, which every step pays for slot by slot: the
    fluid list of a nearly incompressible flow keeps its pair count within a few per cent
    of the initial one (``integrate`` uses 1.05); a list that does overflow is re-allocated
    and its chunk re-run.

    ``backend`` (``sphjax.numerics.backend``): where it has a finder of its own (the C++ cell list of
    ``sphjax.numerics.native``), the lists come from it instead of jax-md (the same pairs; ``nbrs``
    is then None and ``capacity_multiplier`` unused): on a CPU jax-md's rebuild of the
    vessel's list at dx = 1 um took ~30 ms, some fifteen steps, for its 9 x 37 candidates
    per particle.

    A periodic box shorter than three list radii, where jax-md's cell list misses pairs, is
    searched without cells (every pair tested, N^2: the small validation strips), so that a
    scene lists the same pairs on either path. Either finder needs the box at least two
    list radii long (one periodic image per pair).
    """
    radius = cutoff + skin
    _check_box(extent, periodic, radius)
    box = padded_box(extent, periodic, radius)
    period = jnp.asarray(np.where(periodic, extent, box))
    if backend.find_pairs is not None:
        finder = _compiled_finder(backend.find_pairs(radius, periodic, extent), exclude, pair_slack)
    else:
        short = bool(np.any(np.asarray(periodic) & (np.asarray(extent, float) < 3.0 * radius)))
        cells = _cell_list(box, cutoff, skin, capacity_multiplier, exclude, short)
        finder = _jaxmd_finder(cells, pair_slack)

    def allocate(
        x: Array, extra_capacity: int = 0, role: Array | None = None, extra_pairs=None
    ) -> Pairs:
        """Lists with ``extra_capacity`` more slots per particle in jax-md's rows and, in
        each compacted list, ``extra_pairs`` more pair slots (default: as many per particle)."""
        extra = 16 + (extra_capacity * x.shape[0] if extra_pairs is None else extra_pairs)
        return finder.allocate(x, extra_capacity, role, extra)

    def needs_rebuild(x: Array, pairs: Pairs, role: Array | None = None) -> Array:
        dr = wrap(x - pairs.reference, period, periodic)
        moved = jnp.max(jnp.sum(dr**2, axis=-1)) > (0.5 * skin) ** 2
        if role is None or pairs.role is None:
            return moved
        left = (pairs.role != OUTER) & (role != pairs.role)  # left INNER or SKIP
        return moved | jnp.any(left)

    def rebuild(x: Array, pairs: Pairs, role: Array | None = None) -> Pairs:
        role = None if pairs.i_in is None else (pairs.role if role is None else role)
        return finder.rebuild(x, pairs, role)

    def update(x: Array, pairs: Pairs, role: Array | None = None) -> Pairs:
        return jax.lax.cond(
            needs_rebuild(x, pairs, role),
            lambda x, p: rebuild(x, p, role),
            lambda _, p: p,
            x,
            pairs,
        )

    return PairListFns(allocate, needs_rebuild, rebuild, update)
