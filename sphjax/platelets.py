"""Platelet adhesion and aggregation springs (paper Sec. 3, Eqs. 6-7; Kamada et al. 2010).

Accelerations per unit mass, n_ij the unit vector from i towards j:

    adhesion    a_i = K_ad (|r_iw| - r0) n_iw    for |r_iw| <= d_ad, w an injured-wall particle
    aggregation a_i = K_ag (|r_ij| - r0) n_ij    for |r_ij| <= d_ag, i or j activated
                a_j = -a_i                        (Newton's third law)

The rules implemented:

- a platelet within d_ad of an injured-wall particle is pulled towards it and becomes
  activated; an activated platelet pulls the platelets within d_ag, which become activated;
- activation is permanent while the platelet is in the vessel; no bond is stored: a spring
  exists while its two ends are within the cutoff, so a bond stretched past d breaks and a
  piece of thrombus can separate and be carried downstream (an embolus; it stays activated);
- only platelets that are fluid particles interact (not those in the inlet/outlet buffers);
  a platelet recycled through the outlet re-enters at the inlet as a platelet, non-activated.

``Params.smoothing`` = w > 0 replaces each indicator |r| <= d by the logistic step
sigmoid((d - |r|) / w), and activation becomes continuous: a_i <- max(a_i, max_w s_ad(r_iw),
max_j a_j s_ag(r_ij)); with w = 0 this is exactly the hard rule above. The springs act over
platelet and injured-wall pairs only, from a neighbour list of that subset (~10 % of the
particles), so their cost is a small fraction of the fluid pass.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from sphjax import native, neighbors
from sphjax.kernels import safe_sqrt
from sphjax.state import FLUID, Params, State

Array = jnp.ndarray


class PlateletFns(NamedTuple):
    allocate: Callable[..., neighbors.Pairs]
    update: Callable[[Array, neighbors.Pairs], neighbors.Pairs]
    rebuild: Callable[[Array, neighbors.Pairs], neighbors.Pairs]
    forces: Callable[[State, neighbors.Pairs, Params], tuple[Array, Array]]
    subset: np.ndarray  # global indices: platelets, then injured-wall particles
    cutoff: float
    needs_rebuild: Callable[[Array, neighbors.Pairs], Array]


SPRING_PARAMS = ("K_ad", "K_ag", "d_ad", "d_ag", "r0", "smoothing")  # the order the kernel takes

# free slots per particle in the compacted platelet list at allocation: in the vessel at
# dx = 1 um, 4 give 3,324 slots for 880 pairs at t = 0; sized for a packed thrombus it had
# 25,772, and the step was 0.3-0.5 ms (10-15 %) slower (an A/B of the two on one state)
PAIR_SLACK = 4


def within(r: Array, d: Array, width: Array) -> Array:
    """Indicator of r <= d: hard for width 0, a logistic step of that width otherwise."""
    soft = jax.nn.sigmoid((d - r) / jnp.where(width > 0, width, 1.0))
    return jnp.where(width > 0, soft, (r <= d).astype(r.dtype))


def list_cutoff(params: Params) -> float:
    """Pair-list radius: every spring that can be non-zero, with room to fit d and w."""
    d = max(float(params.d_ad), float(params.d_ag))
    return 1.5 * d + 8.0 * float(params.smoothing)


def packed_capacity(scene, cutoff: float) -> int:
    """Neighbours a platelet can have in a grown thrombus, beyond those it has at t = 0.

    Platelets start scattered (~9 % of the particles: a few neighbours each), but a
    thrombus packs them at the spring length r0: a hexagonal packing at spacing r0 puts
    pi R^2 2 / (sqrt(3) r0^2) of them within R = list cutoff + skin, and a platelet on the
    injured wall also sees (2 R / dx + 1) x wall_layers wall particles. Sizing the list for
    that from the start keeps it from overflowing as the thrombus grows.
    """
    dx = scene.numerics.dx
    reach = cutoff + scene.numerics.skin * dx
    spacing = max(float(scene.params.r0), 0.5 * dx)
    platelets = math.pi * reach**2 * 2.0 / (math.sqrt(3.0) * spacing**2)
    wall = (2.0 * reach / dx + 1.0) * scene.geometry.wall_layers
    return math.ceil(platelets + wall)


def platelet_fns(scene, lay, compiled: bool = False) -> PlateletFns:
    """Pair list over platelets and injured-wall particles, and their spring forces
    (``compiled``: in the C++ loop of ``sphjax.native``, with the XLA form's gradient)."""
    plate = np.flatnonzero(lay.platelet)
    injured = np.flatnonzero(lay.injured)
    subset = np.concatenate([plate, injured]).astype(np.int32)
    n = len(lay.x)
    wall_flag = np.concatenate([np.zeros(len(plate), bool), np.ones(len(injured), bool)])
    cutoff = list_cutoff(scene.params)
    fns = neighbors.pair_list(
        lay.extent,
        scene.geometry.periodic,
        cutoff,
        scene.numerics.skin * scene.numerics.dx,
        exclude=wall_flag,
        compiled=compiled,
    )
    glob = jnp.asarray(np.concatenate([subset, [n]]).astype(np.int32))
    is_wall_sub = jnp.asarray(np.concatenate([wall_flag, [False]]))
    period = jnp.asarray(np.where(scene.geometry.periodic, lay.extent, 1e30))

    def xla_springs(x, act, prm, kind, glob, is_wall_sub, i, j):
        """(acceleration, activation) from the springs over the subset pairs (i, j)."""
        K_ad, K_ag, d_ad, d_ag, r0, w = prm
        a_idx, b_idx = glob[i], glob[j]  # padding maps to n
        dr = x.at[b_idx].get(mode="fill", fill_value=1e6) - x.at[a_idx].get(
            mode="fill", fill_value=-1e6
        )
        dr = neighbors.wrap(dr, period, scene.geometry.periodic)
        r = safe_sqrt(jnp.sum(dr**2, -1))
        unit = dr / jnp.where(r > 0, r, 1.0)[:, None]  # from a towards b
        wall_a, wall_b = is_wall_sub[i], is_wall_sub[j]
        live = lambda idx: kind.at[idx].get(mode="fill", fill_value=-1) == FLUID  # noqa: E731
        act_a = act.at[a_idx].get(mode="fill", fill_value=0.0)
        act_b = act.at[b_idx].get(mode="fill", fill_value=0.0)
        s_ad = within(r, d_ad, w)
        s_ag = within(r, d_ag, w)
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

    run = native.springs(scene.geometry.periodic, lay.extent, xla_springs) if compiled else None

    def forces(state: State, pairs: neighbors.Pairs, params: Params):
        prm = jnp.stack([jnp.asarray(getattr(params, k), state.x.dtype) for k in SPRING_PARAMS])
        args = (state.x, state.activation, prm, state.kind, glob, is_wall_sub, pairs.i, pairs.j)
        return (run or xla_springs)(*args)

    packed = packed_capacity(scene, cutoff)

    def allocate(x, extra_capacity: int = 0):
        """Rows sized for a packed thrombus (they cost only at a rebuild), and a compacted
        list (which every step pays for, slot by slot) with ``PAIR_SLACK`` + extra_capacity
        free slots per particle: a thrombus that outgrows it overflows the list, and the
        runner re-runs the chunk with this list grown (``simulation``)."""
        slack = (PAIR_SLACK + extra_capacity) * len(subset)
        return fns.allocate(x[subset], packed + extra_capacity, extra_pairs=slack)

    def update(x, pairs):
        return fns.update(x[subset], pairs)

    def rebuild(x, pairs):
        return fns.rebuild(x[subset], pairs)

    def needs_rebuild(x, pairs):
        return fns.needs_rebuild(x[subset], pairs)

    return PlateletFns(allocate, update, rebuild, forces, subset, cutoff, needs_rebuild)
