"""Dummy-particle walls: pressure extrapolated from the fluid, prescribed velocity.

For a boundary particle w with fluid neighbours f (Adami, Hu & Adams 2012, Eq. 27):

    p_w = [sum_f p_f W_wf + (g - a_w) . sum_f rho_f x_wf W_wf] / sum_f W_wf

and rho_w follows from p_w by the equation of state. The wall's own velocity enters
continuity and the viscous term; no slip at the wall surface comes from the distance ratio
of Morris et al. (1997) in the pair pass (``fluid.pair_pass``). A wall that moves at
constant velocity has a_w = 0 (Couette).

The extrapolated pressure repels a fluid particle from the wall only as far as its own
density rises on approach. Where the density does not follow the packing (the corrected
continuity equation, ``scene.Numerics``) fluid particles were seen to pass through the
four dummy layers of the vessel. ``reflect`` makes the wall surface impermeable whatever
the pressure does: a fluid particle whose drift took it across the surface is mirrored
back and loses its normal velocity (an inelastic contact). Reversing that velocity instead
biased the continuity equation, which then saw such a particle leave the wall at every
step: a platelet that its springs held on the surface at dx = 1 um lost density every step
(1019 to 713 kg/m^3 in 0.35 ms), its tension pulled it harder into the wall, and the step
went faster than sound at t = 2.4 ms. Stopped instead, it sat on the surface at 1013 kg/m^3.

The extrapolated pressure does not keep fluid off the surface: the wall takes the pressure
of the fluid around it, so it barely pushes back a particle that came closer to the surface
than its neighbours (one put 0.05 dx above it stayed there for 1,000 steps), and the
adhesion springs pull platelets onto the injured surface. In the vessel with platelets at
dx = 2 um, plasma particles came within 0.14-0.19 dx of a surface within 0.08 s (at
Re 0.02 all of them 36-75 um from the inlet, over the injured segment and beside it;
0.0 dx in the 0.6 s runs); at dx = 1 um platelets sat on the surface (3e-5 dx) from 2 ms
on, held by the reflection. Plasma alone kept 0.47 dx (Re 0.01, dx = 2 um, 0.08 s;
experiments/vessel_symptoms.py). ``repel`` adds the pressure that the particle's own
compression against the impermeable surface would build: a fluid particle of volume dx^2
whose centre is d < dx / 2 from the surface overlaps the wall by a fraction
eps = (dx / 2 - d) / dx of its volume; the weakly compressible fluid answers that strain
with dp = rho0 c0^2 eps (the linear equation of state), acting on the particle's face dx:

    a_n = dp dx / (rho0 dx^2) = c0^2 (dx / 2 - d) / dx^2      for d < dx / 2, else 0,

along the wall's normal into the fluid. The first lattice row sits at d = dx / 2, so a
lattice (the validation flows) feels nothing. It is a linear spring of omega = c0 / dx:
omega dt = 0.25 h / dx at the acoustic limit dt = 0.25 h / c0 (0.5 at the vessel's
h = 2 dx), inside the leapfrog's omega dt < 2 wherever h <= 2 dx.
"""

from __future__ import annotations

import jax.numpy as jnp

from sphjax.physics.lumen import Lumen

Array = jnp.ndarray


def _inverse_weight(bsum: Array) -> Array:
    """1 / sum W over the fluid around each particle, 0 where none is near."""
    sw = bsum[:, 0]
    return jnp.where(sw > 0, 1.0 / jnp.where(sw > 0, sw, 1.0), 0.0)


def extrapolate(bsum: Array, body_force: Array) -> Array:
    """(N,) Shepard-weighted pressure of the fluid around each particle, 0 where none is near."""
    return (bsum[:, 1] + bsum[:, 2:4] @ body_force) * _inverse_weight(bsum)


def mean_velocity(bsum: Array, fallback: Array) -> Array:
    """(N, 2) Shepard-weighted velocity of the fluid around each particle, or ``fallback``."""
    near = (bsum[:, 0] > 0)[:, None]
    return jnp.where(near, bsum[:, 4:6] * _inverse_weight(bsum)[:, None], fallback)


def repel(acc: Array, x: Array, lumen: Lumen, dx: float, c0: float) -> Array:
    """``acc`` (N, 2) plus the acceleration c0^2 (dx/2 - d) / dx^2 along the wall's normal
    into the lumen of each particle d < dx/2 from a surface, 0 farther away (module
    docstring). Where the lumen is straight it is added to the y column alone, as one
    scatter-add (which keeps the sum from being fused into a multiply-add)."""
    stiffness, d0 = (c0 / dx) ** 2, 0.5 * dx
    if lumen.straight:
        y = x[:, 1]
        below = jnp.maximum(d0 - (y - lumen.y_lo), 0.0)
        above = jnp.maximum(d0 - (lumen.y_hi - y), 0.0)
        return acc.at[:, 1].add(stiffness * (below - above))
    d_lo, n_lo, d_hi, n_hi = lumen.surfaces(x)
    below = jnp.maximum(d0 - d_lo, 0.0)[:, None]
    above = jnp.maximum(d0 - d_hi, 0.0)[:, None]
    return acc + stiffness * (below * n_lo + above * n_hi)


def reflect(x: Array, v: Array, mobile: Array, lumen: Lumen) -> tuple[Array, Array]:
    """Mirror the ``mobile`` particles that crossed a wall surface back across it (across its
    tangent, ``lumen``), with their velocity normal to it set to 0."""
    if lumen.straight:
        y = x[:, 1:]
        normal = jnp.arange(x.shape[1]) == 1  # the y column, selected elementwise (one kernel)
        below, above = (mobile[:, None] & (y < lumen.y_lo)), (mobile[:, None] & (y > lumen.y_hi))
        mirrored = jnp.where(below, 2 * lumen.y_lo - y, 2 * lumen.y_hi - y)
        x = jnp.where(normal & (below | above), mirrored, x)
        return x, jnp.where(normal & (below | above), 0.0, v)
    d_lo, n_lo, d_hi, n_hi = lumen.surfaces(x)
    for d, n in ((d_lo, n_lo), (d_hi, n_hi)):
        out = (mobile & (d < 0))[:, None]
        x = jnp.where(out, x - 2 * d[:, None] * n, x)
        v = jnp.where(out, v - jnp.sum(v * n, -1, keepdims=True) * n, v)
    return x, v


def wall_velocity(wall_side: Array, upper_velocity: Array) -> Array:
    """(N, 2) prescribed velocity: 0 on the lower wall, (upper_velocity, 0) on the upper."""
    vx = jnp.where(wall_side == 2, upper_velocity, 0.0)
    return jnp.stack([vx, jnp.zeros_like(vx)], -1)
