"""Weakly compressible SPH: equation of state and the fused pair pass.

One pass over the ordered pairs (each pair once) gives, for every particle a:

- continuity (paper Eq. 5, D rho / Dt = -rho div v):
      D rho_a / Dt = rho_a sum_b V_b (v_a - v_b) . grad_a W_ab,        V_b = m_b / rho_b
- pressure gradient, momentum-conserving symmetric form (Monaghan 1992):
      -sum_b m_b (p_a / rho_a^2 + p_b / rho_b^2) grad_a W_ab
- laminar viscosity (Morris, Fox & Zhu 1997):
      sum_b m_b (mu_a + mu_b) / (rho_a rho_b) x_ab . grad_a W_ab / r_ab^2 v_ab
  written with F = (1/r) dW/dr, so x_ab . grad_a W_ab / r^2 = F is finite at r = 0 and
  Morris's regulariser 0.01 h^2 is not needed (on a lattice with h = 2 dx it lowers the
  effective viscosity by 1.5 %);
  with no slip at the wall surface: for a fluid particle a at distance d_a from the wall
  and a wall particle w at depth d_w, v_aw is replaced by beta (v_a - v_w),
  beta = min(1 + d_w / d_a, beta_max) (Morris, Fox & Zhu 1997, Eq. 28);
- the sums the boundary particles need from their fluid neighbours (Adami, Hu & Adams 2012):
  sum W, sum W p, sum W rho x_ab, sum W v
- optionally the Bonet-Kulasegaram (2000) moment matrix
      M_a = sum_b V_b grad_a W_ab (x) (x_b - x_a),  grad~_a W_ab = L_a grad_a W_ab, L_a = M_a^-1
  used in the symmetric form (L_a + L_b) / 2 so that pair forces stay antisymmetric, and
  the Laplacian normalised by tr M / d the same way.

Every contribution to b is the mirror of the one to a, so momentum is conserved to
round-off by construction.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sphjax.kernels import Kernel
from sphjax.neighbors import wrap

Array = jnp.ndarray


class EOS(NamedTuple):
    pressure: Callable[[Array], Array]
    density: Callable[[Array], Array]


def equation_of_state(rho0: float, c0: float, gamma: float) -> EOS:
    """Tait: p = rho0 c0^2 / gamma [(rho/rho0)^gamma - 1] and its inverse (gamma = 1: linear)."""
    b = rho0 * c0**2 / gamma

    def pressure(rho):
        return b * ((rho / rho0) ** gamma - 1.0)

    def density(p):
        return rho0 * jnp.maximum(1.0 + p / b, 1e-6) ** (1.0 / gamma)

    return EOS(pressure, density)


class Rates(NamedTuple):
    acc: Array  # (N, 2)
    drho: Array  # (N,)
    bsum: Array  # (N, 6)
    moment: Array  # (N, 3)


class PassInput(NamedTuple):
    """Per-particle fields the pair pass reads."""

    x: Array  # (N, 2)
    v: Array  # (N, 2) velocity; a wall particle's own (prescribed) velocity
    rho: Array  # (N,)
    p: Array  # (N,)
    m: Array  # (N,) mass; 0 for parked particles, which then act on nothing
    source: Array  # (N,) 1 where the particle feeds boundary extrapolation
    corr: Correction | None  # Bonet-Kulasegaram correction, or None
    wall_dist: Array | None  # (N,) distance to the nearest wall surface, or None (no walls)
    wall: Array | None  # (N,) 1 for wall particles


class Correction(NamedTuple):
    L: Array  # (N, 2, 2) gradient correction M^-1
    lap: Array  # (N,) Laplacian normalisation d / tr M


def correction(moment: Array, use: Array) -> Correction:
    """L = M^-1 and d / tr M from [Mxx, Mxy, Myy]; identity where ``use`` is false or M singular.

    tr M = -sum_b V_b F_ab r_ab^2 equals d (= 2) for the continuous kernel; dividing the
    viscous term by tr M / d removes the lattice bias of the SPH Laplacian (about 1 % for
    the cubic spline at h = 1.3 dx).
    """
    mxx, mxy, myy = moment[:, 0], moment[:, 1], moment[:, 2]
    det = mxx * myy - mxy**2
    ok = use & (det > 0.25) & (mxx > 0)  # a full support gives M = I
    det = jnp.where(ok, det, 1.0)
    lxx = jnp.where(ok, myy / det, 1.0)
    lyy = jnp.where(ok, mxx / det, 1.0)
    lxy = jnp.where(ok, -mxy / det, 0.0)
    L = jnp.stack([jnp.stack([lxx, lxy], -1), jnp.stack([lxy, lyy], -1)], -2)
    lap = jnp.where(ok, 2.0 / jnp.where(ok, mxx + myy, 1.0), 1.0)
    return Correction(L, lap)


def pair_pass(
    kernel: Kernel,
    h: float,
    nu: float,
    period: Array,
    periodic: tuple[bool, ...],
    boundaries: bool = True,
    beta_max: float = 8.0,
    corrected_continuity: bool = False,
) -> Callable[[PassInput, Array, Array], Rates]:
    """The fused pass: ``rates(inp, i, j)`` over ordered pairs (i, j) padded with N.

    Only the terms the scene needs are traced: without boundary particles no extrapolation
    sums, without ``inp.corr`` no correction. ``corrected_continuity=False`` (the default)
    keeps the plain kernel gradient in the continuity equation (the correction then acts on
    the pressure and viscous terms only), so that D rho / Dt is the rate of change of the
    summation density sum_b m_b W_ab for a uniform density (``scene.Numerics``).
    """
    far = 1e6 * float(max(period))

    def gather(a, idx, fill=0.0):
        return a.at[idx].get(mode="fill", fill_value=fill)

    def rates(inp: PassInput, i: Array, j: Array) -> Rates:
        n = inp.x.shape[0]
        dr = wrap(gather(inp.x, i, far) - gather(inp.x, j, -far), period, periodic)
        r2 = jnp.sum(dr**2, axis=-1)
        w = kernel.w(r2, h)
        f = kernel.f(r2, h)  # (1/r) dW/dr <= 0
        grad = dr * f[:, None]  # grad_a W_ab
        if inp.corr is not None:
            lsym = 0.5 * (gather(inp.corr.L, i) + gather(inp.corr.L, j))
            grad_c = jnp.sum(lsym * grad[:, None, :], axis=-1)
        else:
            grad_c = grad
        rho_a, rho_b = gather(inp.rho, i, 1.0), gather(inp.rho, j, 1.0)
        m_a, m_b = gather(inp.m, i), gather(inp.m, j)
        p_a, p_b = gather(inp.p, i), gather(inp.p, j)
        # pressure: a_a = -m_b (p_a/rho_a^2 + p_b/rho_b^2) grad
        pp = p_a / rho_a**2 + p_b / rho_b**2
        press = -pp[:, None] * grad_c
        # Morris viscosity, per unit mass of the partner
        va, vb = gather(inp.v, i), gather(inp.v, j)
        dvv = va - vb
        if inp.wall_dist is not None:  # no slip at the wall surface (Morris et al. 1997)
            with jax.named_scope("walls"):
                d_a, d_b = gather(inp.wall_dist, i, 1.0), gather(inp.wall_dist, j, 1.0)
                w_a, w_b = gather(inp.wall, i), gather(inp.wall, j)
                ratio = jnp.where(w_b > w_a, d_b / d_a, jnp.where(w_a > w_b, d_a / d_b, 0.0))
                dvv = jnp.minimum(1.0 + ratio, beta_max)[:, None] * dvv
        visc_c = nu * (rho_a + rho_b) / (rho_a * rho_b) * f
        if inp.corr is not None:
            visc_c = visc_c * 0.5 * (gather(inp.corr.lap, i, 1.0) + gather(inp.corr.lap, j, 1.0))
        visc = visc_c[:, None] * dvv
        force = press + visc  # per unit partner mass
        acc_a = m_b[:, None] * force
        acc_b = -m_a[:, None] * force
        # continuity
        s = jnp.sum((va - vb) * (grad_c if corrected_continuity else grad), axis=-1)
        drho_a = rho_a * m_b / rho_b * s
        drho_b = rho_b * m_a / rho_a * s
        cols_a = [acc_a, drho_a[:, None]]
        cols_b = [acc_b, drho_b[:, None]]
        if boundaries:  # extrapolation sums, fed by source particles only
            src_a, src_b = gather(inp.source, i), gather(inp.source, j)
            wb, wa = w * src_b, w * src_a  # a receives from b, b from a
            cols_a += [
                wb[:, None],
                (wb * p_b)[:, None],
                (wb * rho_b)[:, None] * dr,
                wb[:, None] * vb,
            ]
            cols_b += [
                wa[:, None],
                (wa * p_a)[:, None],
                -(wa * rho_a)[:, None] * dr,
                wa[:, None] * va,
            ]
        if inp.corr is not None:
            outer = -f[:, None] * jnp.stack([dr[:, 0] ** 2, dr[:, 0] * dr[:, 1], dr[:, 1] ** 2], -1)
            cols_a.append((m_b / rho_b)[:, None] * outer)
            cols_b.append((m_a / rho_a)[:, None] * outer)
        ca, cb = jnp.concatenate(cols_a, -1), jnp.concatenate(cols_b, -1)
        out = jax.ops.segment_sum(ca, i, n, indices_are_sorted=True)  # i is sorted
        out = out.at[j].add(cb, mode="drop")
        k = 9 if boundaries else 3
        bsum = out[:, 3:9] if boundaries else jnp.zeros((n, 6), out.dtype)
        moment = out[:, k : k + 3] if inp.corr is not None else jnp.zeros((n, 3), out.dtype)
        return Rates(out[:, 0:2], out[:, 2], bsum, moment)

    return rates
