"""The platelets' steric contact: a platelet holds its own size against its neighbours and
the walls, so that a bonded cluster's pull is carried by its platelets, not by the fluid.

Without it, a cluster of bonded platelets pulls itself together with the virial pressure of
its bonds and the fluid holds it only by compressing, so the sound speed must cover the
springs' tension (``scene.spring_scale``: c0 = 1.64 m/s for the paper's springs against the
0.44-0.77 m/s the flow needs). With ``Platelets.steric`` = c > 0 the platelets repel one
another, and the walls, with the normal force of the linear soft-sphere contact of the
discrete element method (Cundall & Strack, Geotechnique 29, 1979), the contact that SPH
codes give floating bodies (Canelas et al., Int. J. Numer. Meth. Fluids 2016), here without
the dashpot (the fluid around damps the platelets' relative motion). Per unit mass, with n
the unit vector from platelet i towards platelet j, their centres r apart:

    a_i = -K_c (r0 - r) n,    a_j = -a_i                     for r < r0,
    a_i =  K_c (r0 / 2 - d) n_w                              for d < r0 / 2,

the second for a platelet whose centre is d from a wall surface (n_w the surface's normal
into the lumen; the injured segment is part of the lower wall). r0, the bond's rest length,
is the centre distance of two platelets of side r0 face to face (the default body of
(2 um)^2, ``Platelets.area``), and r0 / 2 that of a platelet whose face lies on the wall.
Both act between every two live platelets, bonded or not: a platelet has a size either way.
The force is continuous (zero at contact) with a stiffness that steps from 0 to K_c there,
as a wall's repulsion (``walls.repel``) does, so it is differentiable everywhere but at
contact itself. Equal masses (one-particle platelets, or bodies of rho0 A_p) make the pair
forces sum to zero.

The stiffness K_c = c max(K_ad, K_ag) (``scene.steric_stiffness``) is tied to the springs:
the explicit step takes it with the springs' rule, sqrt(K_c) dt <= 0.16 (``scene.limits``,
entry ``steric``), so that c <= 1 sets no tighter dt than the springs. A contact of K_c
holds the pull of one bond at its full stretch, K (d - r0), at an overlap of
(K / K_c) (d - r0): 1 um at c = 1 for the paper's springs, half of r0. What the contact
leaves, the fluid still holds at the sound speed the flow alone needs; the densest fluid
particle with and without the contact is measured in ``experiments/steric.py``
(``docs/model.md``).
"""

from __future__ import annotations

from collections.abc import Callable

import jax.numpy as jnp

from sphjax.numerics import neighbors
from sphjax.physics.kernels import safe_sqrt
from sphjax.physics.lumen import Lumen

Array = jnp.ndarray


def between(x: Array, live: Array, a: Array, b: Array, stiffness, r0, period, periodic) -> Array:
    """(N, 2) the accelerations of the contact between the particle pairs (a, b) (padding
    n, dropped) of the ``live`` platelets whose points ``x`` are closer than r0."""
    dr = x.at[b].get(mode="fill", fill_value=0.0) - x.at[a].get(mode="fill", fill_value=0.0)
    dr = neighbors.wrap(dr, period, periodic)
    r = safe_sqrt(jnp.sum(dr**2, -1))
    on = live.at[a].get(mode="fill", fill_value=False) & live.at[b].get(
        mode="fill", fill_value=False
    )
    push = jnp.where(on, stiffness * jnp.maximum(r0 - r, 0.0) / jnp.where(r > 0, r, 1.0), 0.0)
    push = push[:, None] * dr  # on b, away from a
    acc = jnp.zeros_like(x).at[a].add(-push, mode="drop")
    return acc.at[b].add(push, mode="drop")


def against_walls(x: Array, live: Array, lumen: Lumen, stiffness, r0) -> Array:
    """(N, 2) the accelerations of the contact of each ``live`` platelet, at its point ``x``,
    with the wall surfaces its centre is closer to than r0 / 2."""
    half = 0.5 * r0
    if lumen.straight:
        y = x[:, 1]
        below = jnp.maximum(half - (y - lumen.y_lo), 0.0)
        above = jnp.maximum(half - (lumen.y_hi - y), 0.0)
        a_y = jnp.where(live, stiffness * (below - above), 0.0)
        return jnp.stack([jnp.zeros_like(a_y), a_y], -1)
    d_lo, n_lo, d_hi, n_hi = lumen.surfaces(x)
    below = jnp.maximum(half - d_lo, 0.0)[:, None]
    above = jnp.maximum(half - d_hi, 0.0)[:, None]
    return jnp.where(live[:, None], stiffness * (below * n_lo + above * n_hi), 0.0)


def contact_fn(lumen: Lumen, period, periodic, walled: bool) -> Callable:
    """``acc(x, live, a, b, stiffness, r0)``: the contact's accelerations, between the pairs
    (a, b) and, where the scene has walls, with the walls."""

    def acc(x, live, a, b, stiffness, r0):
        out = between(x, live, a, b, stiffness, r0, period, periodic)
        return out + against_walls(x, live, lumen, stiffness, r0) if walled else out

    return acc
