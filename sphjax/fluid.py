"""Weakly compressible SPH: equation of state and the fused pair pass.

One pass over the ordered pairs (each pair once) gives, for every particle a:

- continuity (paper Eq. 5, D rho / Dt = -rho div v):
      D rho_a / Dt = rho_a sum_b V_b (v_a - v_b) . grad_a W_ab,        V_b = m_b / rho_b
  optionally with the density diffusion of delta-SPH (Antuono et al. 2010) (``pair_pass``);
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
from sphjax.native import pair_rates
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
    grad_rho: Array  # (N, 2) sum_b V_b (rho_b - rho_a) grad_a W_ab; zero without diffusion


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
    fluid: Array | None = None  # (N,) 1 for integrated particles: density diffuses among these
    grad_rho: Array | None = None  # (N, 2) renormalised density gradient, lagged (delta-SPH)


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
    block: int = 32768,
    diffusion: float = 0.0,
    compiled: bool = False,
) -> Callable[[PassInput, Array, Array], Rates]:
    """The fused pass: ``rates(inp, i, j)`` over ordered pairs (i, j) padded with N.

    Only the terms the scene needs are traced: without boundary particles no extrapolation
    sums, without ``inp.corr`` no correction. ``corrected_continuity=False`` (the default)
    keeps the plain kernel gradient in the continuity equation (the correction then acts on
    the pressure and viscous terms only), so that D rho / Dt is the rate of change of the
    summation density sum_b m_b W_ab for a uniform density (``scene.Numerics``).

    ``diffusion`` = delta h c0 adds the density diffusion of delta-SPH (Antuono, Colagrossi,
    Marrone & Molteni 2010, Eq. 9) to continuity:
        D_a = delta h c0 sum_b V_b psi_ab . grad_a W_ab,
        psi_ab = 2 (rho_b - rho_a) x_ba / r^2 - (G_a + G_b),
    G the renormalised density gradient L_a sum_b V_b (rho_b - rho_a) grad_a W_ab, taken from
    the previous pass (``inp.grad_rho``; this pass returns its raw sum in ``grad_rho``).
    Density flows from denser to lighter neighbours; for a density linear in x, psi_ab .
    grad_a W_ab vanishes pair by pair, so a pressure gradient (the channel's, the
    hydrostatic one) is left alone even where the support is cut, at walls and buffers.
    Without the G term (the form of Molteni & Colagrossi 2009) such a cut support diffuses
    the mean gradient itself: in the vessel it cost 0.75 % of the flux at delta = 0.01,
    against 0.44 % with it (scenes.vessel).
    It acts between integrated particles only (``inp.fluid``): walls and buffers take their
    density from the fluid's pressure, not from the same field continued, and among the
    fluid the term moves density without creating any: sum_a V_a D_a = 0.

    Everything a pair needs of a particle that takes a division (p / rho^2, 1 / rho, V = m /
    rho, 1 / d) is formed once per particle, in a table with one extra row at index N for
    the padding pairs: they pair that row with itself, which has no mass and feeds nothing,
    and their sums land in the extra row, which is dropped. The pairs are taken in equal
    blocks of at most ``block`` (a scan; 0 = all at once), so that the per-pair temporaries
    of a large list stay in cache: on a CPU, blocks of up to 32,768 made the 16,384-particle
    Taylor-Green step 1.2x faster than one sweep, and cost the vessel's ~100,000 pairs
    nothing against one sweep (experiments/bench_step.py).

    ``rates`` takes the pairs of a split list (``neighbors``) in two such passes: the inner
    pairs, of two fluid particles, without the wall and boundary terms, which vanish or go
    unused for them (the boundary sums are read for boundary particles only); in the vessel
    at dx = 1 um they are three quarters of the pairs, at 55 % of the cost per pair.

    ``compiled`` takes the sums in one compiled loop over both lists instead (``sphjax.native``,
    float64 on a CPU), from the same fields with the same arithmetic (it forms the quotients
    itself and skips the padding pairs); its derivatives are this pass's.
    """

    def fields(inp: PassInput) -> dict[str, Array | None]:
        """The per-particle fields the pass reads (``native.FIELDS``), None where unused."""
        fl = g = None
        if diffusion:
            fl = jnp.ones_like(inp.rho) if inp.fluid is None else inp.fluid
            g = jnp.zeros_like(inp.x) if inp.grad_rho is None else inp.grad_rho
        corr = inp.corr
        return {
            "x": inp.x,
            "v": inp.v,
            "rho": inp.rho,
            "p": inp.p,
            "m": inp.m,
            "source": inp.source if boundaries else None,
            "L": None if corr is None else corr.L.reshape(-1, 4),
            "lap": None if corr is None else corr.lap,
            "d": inp.wall_dist,
            "wall": inp.wall,
            "fluid": fl,
            "grad_rho": g,
        }

    def table(f: dict[str, Array | None]) -> dict[str, Array]:
        """The fields and the quotients a pair reads, with the padding row N."""

        def pad(a, fill):
            return jnp.concatenate([a, jnp.full((1,) + a.shape[1:], fill, a.dtype)])

        inv_rho = 1.0 / f["rho"]
        t = {
            "x": pad(f["x"], 0.0),
            "v": pad(f["v"], 0.0),
            "rho": pad(f["rho"], 1.0),
            "inv_rho": pad(inv_rho, 1.0),
            "p_rho2": pad(f["p"] * inv_rho**2, 0.0),
            "m": pad(f["m"], 0.0),
            "vol": pad(f["m"] * inv_rho, 0.0),
        }
        if boundaries:
            t.update(p=pad(f["p"], 0.0), source=pad(f["source"], 0.0))
        if f["L"] is not None:
            t.update(L=pad(f["L"].reshape(-1, 2, 2), 0.0), lap=pad(f["lap"], 1.0))
        if diffusion:
            t.update(fluid=pad(f["fluid"], 0.0), grad_rho=pad(f["grad_rho"], 0.0))
        if f["d"] is not None:
            d = f["d"]
            t.update(d=pad(d, 1.0), inv_d=pad(1.0 / d, 1.0), wall=pad(f["wall"], 0.0))
        return t

    def block_sums(t: dict[str, Array], i: Array, j: Array, outer: bool) -> Array:
        """(N + 1, k) sums over the pairs (i, j), columns as in ``rates``; without the wall
        and boundary terms unless ``outer``."""
        n1 = t["x"].shape[0]

        def a(name):
            return t[name].at[i].get(mode="promise_in_bounds")

        def b(name):
            return t[name].at[j].get(mode="promise_in_bounds")

        dr = wrap(a("x") - b("x"), period, periodic)
        r2 = jnp.sum(dr**2, axis=-1)
        w = kernel.w(r2, h)
        f = kernel.f(r2, h)  # (1/r) dW/dr <= 0
        grad = dr * f[:, None]  # grad_a W_ab
        if "L" in t:
            lsym = 0.5 * (a("L") + b("L"))
            grad_c = jnp.sum(lsym * grad[:, None, :], axis=-1)
        else:
            grad_c = grad
        # pressure: a_a = -m_b (p_a/rho_a^2 + p_b/rho_b^2) grad
        press = -(a("p_rho2") + b("p_rho2"))[:, None] * grad_c
        # Morris viscosity, per unit mass of the partner
        va, vb = a("v"), b("v")
        dvv = va - vb
        if "d" in t and outer:  # no slip at the wall surface (Morris et al. 1997)
            with jax.named_scope("walls"):
                w_a, w_b = a("wall"), b("wall")
                ratio = jnp.where(
                    w_b > w_a,
                    b("d") * a("inv_d"),
                    jnp.where(w_a > w_b, a("d") * b("inv_d"), 0.0),
                )
                dvv = jnp.minimum(1.0 + ratio, beta_max)[:, None] * dvv
        visc_c = nu * (a("inv_rho") + b("inv_rho")) * f
        if "lap" in t:
            visc_c = visc_c * 0.5 * (a("lap") + b("lap"))
        force = press + visc_c[:, None] * dvv  # per unit partner mass
        # continuity
        s = jnp.sum((va - vb) * (grad_c if corrected_continuity else grad), axis=-1)
        rho_a, rho_b, vol_a, vol_b = a("rho"), b("rho"), a("vol"), b("vol")
        div_a, div_b = rho_a * s, rho_b * s
        if diffusion:  # delta-SPH, between integrated particles only
            g_ab = jnp.sum((a("grad_rho") + b("grad_rho")) * dr, axis=-1)
            spread = diffusion * a("fluid") * b("fluid") * (2.0 * (rho_b - rho_a) + g_ab) * f
            div_a, div_b = div_a - spread, div_b + spread
        cols_a = [b("m")[:, None] * force, (vol_b * div_a)[:, None]]
        cols_b = [-a("m")[:, None] * force, (vol_a * div_b)[:, None]]
        if boundaries and outer:  # extrapolation sums, fed by source particles only
            wb, wa = w * b("source"), w * a("source")  # a receives from b, b from a
            cols_a += [
                wb[:, None],
                (wb * b("p"))[:, None],
                (wb * rho_b)[:, None] * dr,
                wb[:, None] * vb,
            ]
            cols_b += [
                wa[:, None],
                (wa * a("p"))[:, None],
                -(wa * rho_a)[:, None] * dr,
                wa[:, None] * va,
            ]
        if "L" in t:
            moment_ab = -f[:, None] * jnp.stack(
                [dr[:, 0] ** 2, dr[:, 0] * dr[:, 1], dr[:, 1] ** 2], -1
            )
            cols_a.append(vol_b[:, None] * moment_ab)
            cols_b.append(vol_a[:, None] * moment_ab)
        if diffusion:  # sum_b V_b (rho_b - rho_a) grad_a W_ab, the same for b
            cols_a.append((vol_b * (rho_b - rho_a))[:, None] * grad)
            cols_b.append((vol_a * (rho_b - rho_a))[:, None] * grad)
        ca, cb = jnp.concatenate(cols_a, -1), jnp.concatenate(cols_b, -1)
        out = jax.ops.segment_sum(ca, i, n1, indices_are_sorted=True)  # i is sorted
        return out.at[j].add(cb, mode="promise_in_bounds")

    def sums(t: dict[str, Array], i: Array, j: Array, outer: bool, k: int) -> Array:
        """``block_sums`` over all pairs, ``block`` at a time."""
        n1, count = t["x"].shape[0], i.shape[0]
        if block <= 0 or count <= block:
            return block_sums(t, i, j, outer)
        blocks = -(-count // block)
        size = -(-count // blocks)  # equal blocks of at most ``block`` pairs, little padding
        fill = jnp.full(blocks * size - count, n1 - 1, i.dtype)
        ii = jnp.concatenate([i, fill]).reshape(blocks, size)
        jj = jnp.concatenate([j, fill]).reshape(blocks, size)

        def add(acc, ij):
            return acc + block_sums(t, *ij, outer), None

        out, _ = jax.lax.scan(add, jnp.zeros((n1, k), t["x"].dtype), (ii, jj))
        return out

    # columns: acc (2), drho, [bsum (6)], [moment (3)], [grad_rho (2)]
    moment_at = 9 if boundaries else 3

    def both(t: dict[str, Array], i: Array, j: Array, i_in: Array, j_in: Array, k: int):
        """(N + 1, k) sums over the outer pairs and the lean inner ones."""
        out = sums(t, i, j, True, k)
        if i_in.shape[0]:
            lean = sums(t, i_in, j_in, False, k - 6 * boundaries)
            if boundaries:  # no boundary sums among inner pairs
                lean = jnp.concatenate([lean[:, :3], jnp.zeros_like(out[:, 3:9]), lean[:, 3:]], -1)
            out = out + lean
        return out

    def widths(corr: bool) -> tuple[int, int]:
        """Where the density gradient's columns start, and the number of columns."""
        grad_at = moment_at + 3 * corr
        return grad_at, grad_at + 2 * bool(diffusion)

    def columns(out: Array, n: int, corr: bool) -> tuple:
        """acc, drho and the used ones of bsum, moment, grad_rho (empty if unused)."""
        grad_at, _ = widths(corr)
        empty = jnp.zeros((0,), out.dtype)
        return (
            out[:n, 0:2],
            out[:n, 2],
            out[:n, 3:9] if boundaries else empty,
            out[:n, moment_at : moment_at + 3] if corr else empty,
            out[:n, grad_at : grad_at + 2] if diffusion else empty,
        )

    def xla_rates(f: dict, i: Array, j: Array, i_in: Array, j_in: Array) -> tuple:
        corr = f["L"] is not None
        out = both(table(f), i, j, i_in, j_in, widths(corr)[1])
        return columns(out, f["x"].shape[0], corr)

    def rates(inp: PassInput, i: Array, j: Array, i_in=None, j_in=None) -> Rates:
        """Rates over the pairs (i, j) and, if given, the inner pairs (i_in, j_in)
        (``neighbors.Pairs``), which skip the wall and boundary terms."""
        n, corr = inp.x.shape[0], inp.corr is not None
        if i_in is None:
            i_in = j_in = jnp.zeros((0,), i.dtype)
        f = fields(inp)
        if compiled:
            grad_at, k = widths(corr)
            args = (kernel.name, h, nu, period, periodic, boundaries, beta_max)
            args += (corrected_continuity, diffusion, k, moment_at, grad_at)
            acc, drho, bsum, moment, grad_rho = pair_rates(*args, xla_rates)(f, i, j, i_in, j_in)
        else:
            acc, drho, bsum, moment, grad_rho = xla_rates(f, i, j, i_in, j_in)

        def full(a, width):
            return a if a.shape[0] else jnp.zeros((n, width), acc.dtype)

        return Rates(acc, drho, full(bsum, 6), full(moment, 3), full(grad_rho, 2))

    return rates
