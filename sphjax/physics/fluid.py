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

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from sphjax.numerics.backend import XLA, PairBackend
from sphjax.numerics.neighbors import wrap
from sphjax.physics.kernels import Kernel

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


class PassConfig(NamedTuple):
    """The static settings of a scene's pair pass, as ``pair_pass`` takes them."""

    kernel: Kernel
    h: float
    nu: float
    period: Array  # (2,) the box along the periodic axes
    periodic: tuple[bool, ...]
    boundaries: bool  # boundary particles: the extrapolation sums and the source field
    beta_max: float  # the most no-slip factor beta (Morris, Fox & Zhu 1997, Eq. 28)
    corrected_continuity: bool
    block: int  # the most pairs per block (0 = all at once)
    diffusion: float  # delta h c0 of delta-SPH; 0 = none
    backend: PairBackend  # where the sums run (``sphjax.numerics.backend``)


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
    backend: PairBackend = XLA,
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

    ``backend`` (``sphjax.numerics.backend``) may take the sums in one compiled loop over both lists
    instead (``sphjax.numerics.native``, float64 on a CPU), from the same fields with the same
    arithmetic (it forms the quotients itself and skips the padding pairs); its derivatives
    are this pass's (forward mode runs this pass's JVP, reverse mode a compiled adjoint that
    gives the same cotangents).
    """
    cfg = PassConfig(
        kernel,
        h,
        nu,
        period,
        periodic,
        boundaries,
        beta_max,
        corrected_continuity,
        block,
        diffusion,
        backend,
    )
    return functools.partial(_rates, cfg)


def _fields(cfg: PassConfig, inp: PassInput) -> dict[str, Array | None]:
    """The per-particle fields the pass reads (``native.FIELDS``), None where unused."""
    fl = g = None
    if cfg.diffusion:
        fl = jnp.ones_like(inp.rho) if inp.fluid is None else inp.fluid
        g = jnp.zeros_like(inp.x) if inp.grad_rho is None else inp.grad_rho
    corr = inp.corr
    return {
        "x": inp.x,
        "v": inp.v,
        "rho": inp.rho,
        "p": inp.p,
        "m": inp.m,
        "source": inp.source if cfg.boundaries else None,
        "L": None if corr is None else corr.L.reshape(-1, 4),
        "lap": None if corr is None else corr.lap,
        "d": inp.wall_dist,
        "wall": inp.wall,
        "fluid": fl,
        "grad_rho": g,
    }


def _pad(a: Array, fill: float) -> Array:
    """``a`` with one more row of ``fill`` (the padding pairs' row N)."""
    return jnp.concatenate([a, jnp.full((1,) + a.shape[1:], fill, a.dtype)])


def _table(cfg: PassConfig, f: dict[str, Array | None]) -> dict[str, Array]:
    """The fields and the quotients a pair reads, with the padding row N."""
    inv_rho = 1.0 / f["rho"]
    t = {
        "x": _pad(f["x"], 0.0),
        "v": _pad(f["v"], 0.0),
        "rho": _pad(f["rho"], 1.0),
        "inv_rho": _pad(inv_rho, 1.0),
        "p_rho2": _pad(f["p"] * inv_rho**2, 0.0),
        "m": _pad(f["m"], 0.0),
        "vol": _pad(f["m"] * inv_rho, 0.0),
    }
    if cfg.boundaries:
        t.update(p=_pad(f["p"], 0.0), source=_pad(f["source"], 0.0))
    if f["L"] is not None:
        t.update(L=_pad(f["L"].reshape(-1, 2, 2), 0.0), lap=_pad(f["lap"], 1.0))
    if cfg.diffusion:
        t.update(fluid=_pad(f["fluid"], 0.0), grad_rho=_pad(f["grad_rho"], 0.0))
    if f["d"] is not None:
        d = f["d"]
        t.update(d=_pad(d, 1.0), inv_d=_pad(1.0 / d, 1.0), wall=_pad(f["wall"], 0.0))
    return t


def _side(t: dict[str, Array], index: Array) -> Callable[[str], Array]:
    """``get(name)``: the table's field ``name`` at the particles ``index``, gathered once."""

    @functools.cache
    def get(name: str) -> Array:
        return t[name].at[index].get(mode="promise_in_bounds")

    return get


class Pair(NamedTuple):
    """A block of pairs (a, b): the fields of either side and the kernel at x_ab."""

    a: Callable[[str], Array]  # a("rho"): the field at each pair's first particle
    b: Callable[[str], Array]  # the same at its second
    dr: Array  # (P, 2) x_ab = x_a - x_b, wrapped across periodic axes
    w: Array  # (P,) W_ab
    f: Array  # (P,) F_ab = (1/r) dW/dr <= 0
    grad: Array  # (P, 2) grad_a W_ab = x_ab F_ab
    grad_c: Array  # (P, 2) (L_a + L_b) / 2 grad_a W_ab with the correction, else grad


def _pair(cfg: PassConfig, t: dict[str, Array], i: Array, j: Array) -> Pair:
    """The pairs (i, j) of the table ``t``."""
    a, b = _side(t, i), _side(t, j)
    dr = wrap(a("x") - b("x"), cfg.period, cfg.periodic)
    r2 = jnp.sum(dr**2, axis=-1)
    w = cfg.kernel.w(r2, cfg.h)
    f = cfg.kernel.f(r2, cfg.h)
    grad = dr * f[:, None]
    grad_c = grad
    if "L" in t:
        lsym = 0.5 * (a("L") + b("L"))
        grad_c = jnp.sum(lsym * grad[:, None, :], axis=-1)
    return Pair(a, b, dr, w, f, grad, grad_c)


def _pressure(pr: Pair) -> Array:
    """-(p_a / rho_a^2 + p_b / rho_b^2) grad_a W_ab per unit partner mass (Monaghan 1992)."""
    return -(pr.a("p_rho2") + pr.b("p_rho2"))[:, None] * pr.grad_c


def _no_slip(cfg: PassConfig, pr: Pair, dv: Array) -> Array:
    """beta v_ab, beta = min(1 + d_w / d_a, beta_max) between a fluid particle a and a wall
    particle w, 1 between two of a kind (Morris, Fox & Zhu 1997, Eq. 28)."""
    a, b = pr.a, pr.b
    with jax.named_scope("walls"):
        w_a, w_b = a("wall"), b("wall")
        ratio = jnp.where(
            w_b > w_a,
            b("d") * a("inv_d"),
            jnp.where(w_a > w_b, a("d") * b("inv_d"), 0.0),
        )
        return jnp.minimum(1.0 + ratio, cfg.beta_max)[:, None] * dv


def _viscous(cfg: PassConfig, pr: Pair, dv: Array, lap: bool) -> Array:
    """nu (1 / rho_a + 1 / rho_b) F_ab dv per unit partner mass (Morris, Fox & Zhu 1997),
    times (lap_a + lap_b) / 2 where the Laplacian is normalised (``lap``)."""
    visc_c = cfg.nu * (pr.a("inv_rho") + pr.b("inv_rho")) * pr.f
    if lap:
        visc_c = visc_c * 0.5 * (pr.a("lap") + pr.b("lap"))
    return visc_c[:, None] * dv


def _spread(cfg: PassConfig, pr: Pair) -> Array:
    """-delta h c0 psi_ab . grad_a W_ab = delta h c0 (2 (rho_b - rho_a) + (G_a + G_b) . x_ab)
    F_ab, between integrated particles only (Antuono et al. 2010, Eq. 9)."""
    a, b = pr.a, pr.b
    g_ab = jnp.sum((a("grad_rho") + b("grad_rho")) * pr.dr, axis=-1)
    return cfg.diffusion * a("fluid") * b("fluid") * (2.0 * (b("rho") - a("rho")) + g_ab) * pr.f


def _continuity(cfg: PassConfig, pr: Pair) -> tuple[Array, Array]:
    """The pair's D rho / Dt of a and of b per unit partner volume: rho (v_a - v_b) .
    grad_a W_ab (paper Eq. 5), less / plus the density diffusion."""
    # its own v_a - v_b: one shared with the viscous term would add up the cotangents of
    # v in another order, and reverse-mode derivatives would change in the last bits
    dv = pr.a("v") - pr.b("v")
    s = jnp.sum(dv * (pr.grad_c if cfg.corrected_continuity else pr.grad), axis=-1)
    div_a, div_b = pr.a("rho") * s, pr.b("rho") * s
    if cfg.diffusion:
        spread = _spread(cfg, pr)
        div_a, div_b = div_a - spread, div_b + spread
    return div_a, div_b


def _boundary_terms(pr: Pair) -> tuple[list[Array], list[Array]]:
    """The extrapolation sums' terms W, W p, W rho x_ab, W v of a from b and of b from a, fed
    by source particles only (Adami, Hu & Adams 2012)."""
    a, b = pr.a, pr.b
    wb, wa = pr.w * b("source"), pr.w * a("source")  # a receives from b, b from a
    cols_a = [wb[:, None], (wb * b("p"))[:, None], (wb * b("rho"))[:, None] * pr.dr]
    cols_b = [wa[:, None], (wa * a("p"))[:, None], -(wa * a("rho"))[:, None] * pr.dr]
    return cols_a + [wb[:, None] * b("v")], cols_b + [wa[:, None] * a("v")]


def _moment(pr: Pair) -> Array:
    """-F_ab [x^2, x y, y^2] of x_ab: a pair's term of M per unit partner volume (Bonet &
    Kulasegaram 2000), the same for a and b."""
    dr = pr.dr
    return -pr.f[:, None] * jnp.stack([dr[:, 0] ** 2, dr[:, 0] * dr[:, 1], dr[:, 1] ** 2], -1)


def _pair_columns(
    cfg: PassConfig, t: dict[str, Array], i: Array, j: Array, outer: bool
) -> tuple[Array, Array]:
    """Each pair's columns (as in ``_columns``) for a and for b; without the wall and
    boundary terms unless ``outer``."""
    pr = _pair(cfg, t, i, j)
    a, b = pr.a, pr.b
    press = _pressure(pr)
    dv = a("v") - b("v")
    dvv = _no_slip(cfg, pr, dv) if "d" in t and outer else dv
    force = press + _viscous(cfg, pr, dvv, "lap" in t)  # per unit partner mass
    div_a, div_b = _continuity(cfg, pr)
    vol_a, vol_b = a("vol"), b("vol")
    cols_a = [b("m")[:, None] * force, (vol_b * div_a)[:, None]]
    cols_b = [-a("m")[:, None] * force, (vol_a * div_b)[:, None]]
    if cfg.boundaries and outer:
        terms_a, terms_b = _boundary_terms(pr)
        cols_a += terms_a
        cols_b += terms_b
    if "L" in t:
        moment_ab = _moment(pr)
        cols_a.append(vol_b[:, None] * moment_ab)
        cols_b.append(vol_a[:, None] * moment_ab)
    if cfg.diffusion:  # sum_b V_b (rho_b - rho_a) grad_a W_ab, the same for b
        # (each column its own rho_b - rho_a, as _continuity its own v_a - v_b)
        cols_a.append((vol_b * (b("rho") - a("rho")))[:, None] * pr.grad)
        cols_b.append((vol_a * (b("rho") - a("rho")))[:, None] * pr.grad)
    return jnp.concatenate(cols_a, -1), jnp.concatenate(cols_b, -1)


def _block_sums(cfg: PassConfig, t: dict[str, Array], i: Array, j: Array, outer: bool) -> Array:
    """(N + 1, k) sums over the pairs (i, j), columns as in ``_columns``."""
    ca, cb = _pair_columns(cfg, t, i, j, outer)
    out = jax.ops.segment_sum(ca, i, t["x"].shape[0], indices_are_sorted=True)  # i is sorted
    return out.at[j].add(cb, mode="promise_in_bounds")


def _sums(cfg: PassConfig, t: dict[str, Array], i: Array, j: Array, outer: bool, k: int) -> Array:
    """``_block_sums`` over all pairs, ``cfg.block`` at a time."""
    n1, count, block = t["x"].shape[0], i.shape[0], cfg.block
    if block <= 0 or count <= block:
        return _block_sums(cfg, t, i, j, outer)
    blocks = -(-count // block)
    size = -(-count // blocks)  # equal blocks of at most ``block`` pairs, little padding
    fill = jnp.full(blocks * size - count, n1 - 1, i.dtype)
    ii = jnp.concatenate([i, fill]).reshape(blocks, size)
    jj = jnp.concatenate([j, fill]).reshape(blocks, size)

    def add(acc, ij):
        return acc + _block_sums(cfg, t, *ij, outer), None

    out, _ = jax.lax.scan(add, jnp.zeros((n1, k), t["x"].dtype), (ii, jj))
    return out


def _both(cfg: PassConfig, t: dict[str, Array], i, j, i_in, j_in, cols: dict) -> Array:
    """(N + 1, k) sums (``layout`` ``cols``) over the outer pairs and the lean inner ones."""
    k = _width(cols)
    out = _sums(cfg, t, i, j, True, k)
    if i_in.shape[0]:
        at, width = cols.get("bsum", (k, 0))  # no boundary sums among inner pairs
        lean = _sums(cfg, t, i_in, j_in, False, k - width)
        if width:
            gap = jnp.zeros((lean.shape[0], width), lean.dtype)
            lean = jnp.concatenate([lean[:, :at], gap, lean[:, at:]], -1)
        out = out + lean
    return out


# a row of the pass's sums, in this order (a sum the scene does not use takes no columns):
# the layout of the XLA pass and of the compiled loop alike (``layout``)
COLUMNS = (("acc", 2), ("drho", 1), ("bsum", 6), ("moment", 3), ("grad_rho", 2))


def column_map(cfg: PassConfig, corr: bool) -> dict[str, tuple[int, int]]:
    """(first column, width) of each sum the pass computes, in the order of ``COLUMNS``."""
    used = {"bsum": cfg.boundaries, "moment": corr, "grad_rho": bool(cfg.diffusion)}
    out, at = {}, 0
    for name, width in COLUMNS:
        if used.get(name, True):
            out[name] = (at, width)
            at += width
    return out


def _width(cols: dict[str, tuple[int, int]]) -> int:
    """The number of columns of a ``layout``."""
    return max(at + width for at, width in cols.values())


def _columns(cols: dict[str, tuple[int, int]], out: Array, n: int) -> tuple:
    """The sums of ``COLUMNS`` from the first n rows ``out`` (empty where unused)."""

    def column(name):
        if name not in cols:
            return jnp.zeros((0,), out.dtype)
        at, width = cols[name]
        return out[:n, at : at + width]

    return column("acc"), out[:n, cols["drho"][0]], *map(column, ("bsum", "moment", "grad_rho"))


def _xla_rates(cfg: PassConfig, f: dict, i: Array, j: Array, i_in: Array, j_in: Array) -> tuple:
    """The sums of ``_columns`` from the fields ``f``, in XLA."""
    cols = column_map(cfg, f["L"] is not None)
    out = _both(cfg, _table(cfg, f), i, j, i_in, j_in, cols)
    return _columns(cols, out, f["x"].shape[0])


def _on_backend(cfg: PassConfig, corr: bool) -> Callable:
    """``sums(f, i, j, i_in, j_in)``, the sums of ``_columns``, on the pass's backend,
    which is handed the column layout and ``_xla_rates`` (the reference, and the
    derivatives)."""
    settings = dict(
        kernel_name=cfg.kernel.name,
        h=cfg.h,
        nu=cfg.nu,
        period=cfg.period,
        periodic=cfg.periodic,
        boundaries=cfg.boundaries,
        beta_max=cfg.beta_max,
        corrected_continuity=cfg.corrected_continuity,
        diffusion=cfg.diffusion,
        columns=column_map(cfg, corr),
    )
    return cfg.backend.rates(settings, functools.partial(_xla_rates, cfg))


def _rates(cfg: PassConfig, inp: PassInput, i: Array, j: Array, i_in=None, j_in=None) -> Rates:
    """Rates over the pairs (i, j) and, if given, the inner pairs (i_in, j_in)
    (``neighbors.Pairs``), which skip the wall and boundary terms."""
    n = inp.x.shape[0]
    if i_in is None:
        i_in = j_in = jnp.zeros((0,), i.dtype)
    sums = _on_backend(cfg, inp.corr is not None)
    acc, drho, bsum, moment, grad_rho = sums(_fields(cfg, inp), i, j, i_in, j_in)

    def full(a, width):
        return a if a.shape[0] else jnp.zeros((n, width), acc.dtype)

    return Rates(acc, drho, full(bsum, 6), full(moment, 3), full(grad_rho, 2))
