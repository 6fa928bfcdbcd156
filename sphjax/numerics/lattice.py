"""Initial particle placement on a square lattice (cell centres, spacing dx)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sphjax.numerics import draws
from sphjax.physics import bodies
from sphjax.physics.lumen import Lumen
from sphjax.scene import Scene, SceneError
from sphjax.state import FLUID, INLET, OUTLET, RESERVE, WALL


class Layout(NamedTuple):
    """Static description of the particle set; numpy arrays."""

    x: np.ndarray  # (N, 2)
    kind: np.ndarray  # (N,) int32
    wall_side: np.ndarray  # (N,) int8: 0 not a wall, 1 lower, 2 upper
    injured: np.ndarray  # (N,) bool: wall particle of the injured segment
    platelet: np.ndarray  # (N,) bool
    extent: np.ndarray  # (2,) period along periodic axes / extent of the particle set
    x_in: float  # inlet plane (inflow scenes)
    x_out: float  # outlet plane
    y_lo: float  # lower wall surface
    y_hi: float  # upper wall surface (where the lumen is straight)
    lumen: Lumen  # the walls' surfaces
    injury: tuple[float, float] | None = None  # (x0, x1) of the injured stretch of the lower wall
    body: np.ndarray | None = None  # (N,) int32 platelet bodies' anchors, N for plasma (``bodies``)
    offset: np.ndarray | None = None  # (N, 2) members' offsets in their bodies' frames


class Placed(NamedTuple):
    """The platelets at t = 0 (``placement``); body and offset None for one-particle ones."""

    platelet: np.ndarray  # (N,) bool
    body: np.ndarray | None = None
    offset: np.ndarray | None = None


def _grid(x0, nx, y0, ny, dx):
    i, k = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    return np.stack([x0 + (i.ravel() + 0.5) * dx, y0 + (k.ravel() + 0.5) * dx], -1)


def layout(scene: Scene) -> Layout:
    """Fluid, walls, inlet/outlet buffers and parked reserve particles for a scene."""
    g, dx = scene.geometry, scene.numerics.dx
    nx, ny = round(g.length / dx), round(g.width / dx)
    wl = g.wall_layers
    b = g.buffer_layers if g.inflow else 0
    w, bx = wl * dx, b * dx
    blocks = [(_grid(bx, nx, w, ny, dx), FLUID, 0)]
    if g.inflow:
        blocks += [
            (_grid(0.0, b, w, ny, dx), INLET, 0),
            (_grid(bx + g.length, b, w, ny, dx), OUTLET, 0),
            (_grid(2 * bx + g.length, g.reserve_columns, w, ny, dx), RESERVE, 0),
        ]
    wall_nx = nx + 2 * b
    if wl:
        blocks += [
            (_grid(0.0, wall_nx, 0.0, wl, dx), WALL, 1),
            (_grid(0.0, wall_nx, w + g.width, wl, dx), WALL, 2),
        ]
    x = np.concatenate([blk[0] for blk in blocks])
    kind = np.concatenate([np.full(len(blk[0]), blk[1], np.int32) for blk in blocks])
    side = np.concatenate([np.full(len(blk[0]), blk[2], np.int8) for blk in blocks])
    lumen = _lumen(g, bx, w)
    if not lumen.straight:
        x, kind, side = _narrowed(x, kind, side, lumen, dx, wl)
    injured = np.zeros(len(x), bool)
    if g.injury is not None:
        start, length = g.injury
        xs = x[:, 0] - bx
        injured = (side == 1) & (xs >= start) & (xs <= start + length)
    span = None if g.injury is None else (bx + g.injury[0], bx + g.injury[0] + g.injury[1])
    placed = Placed(np.zeros(len(x), bool))
    if scene.platelets is not None:
        placed = placement(scene, x, kind, span, lumen, scene.platelets.seed)
    if g.inflow:
        extent = np.array([2 * bx + g.length + g.reserve_columns * dx, 2 * w + g.width])
    else:
        extent = np.array([g.length, 2 * w + g.width])
    periods = [e for e, per in zip(extent, g.periodic, strict=True) if per]
    if periods and scene.cutoff + scene.numerics.skin * dx > 0.5 * min(periods):
        raise SceneError(
            f"the periodic box ({extent[0]:g} x {extent[1]:g} m) is too small for the kernel "
            f"support {scene.cutoff:g} m: make it at least {2 * scene.cutoff:g} m along each "
            f"periodic axis"
        )
    ends = (bx, bx + g.length, w, w + g.width)
    return Layout(x, kind, side, injured, placed.platelet, extent, *ends, lumen, span, *placed[1:])


def _lumen(g, bx: float, w: float) -> Lumen:
    """The walls' surfaces of the geometry, its particles offset by ``bx`` along x and
    ``w`` along y."""
    if g.constriction is None:
        return Lumen(w, w + g.width)
    severity, centre, length, *eccentricity = g.constriction
    return Lumen(w, w + g.width, severity, bx + centre, length, *eccentricity)


def _narrowed(x, kind, side, lumen: Lumen, dx: float, layers: int):
    """The lattice refitted, column by column, to a narrowed lumen. Over the constriction
    each column of fluid and wall particles (spacing dx along x) is laid afresh between
    the column's two surfaces: the first fluid particle and each wall layer at
    (k + 1/2) dx from its surface along the normal (vertical offset (k + 1/2) dx
    sqrt(1 + y'^2)), as in a straight channel, and the fluid particles between the first
    above each wall evenly spaced, as many as fit at about dx (the spacing differs from dx
    by at most dx / (2 (n - 1)), n the column's fluid particles). Where the lumen is
    straight this is the lattice itself."""
    half = 0.5 * lumen.length
    refit = (kind == FLUID) | (kind == WALL)
    refit &= np.abs(x[:, 0] - lumen.centre) < half
    # one column per lattice index: the blocks' abscissae differ in their last bits
    columns = (np.unique(np.round(x[refit, 0] / dx - 0.5)) + 0.5) * dx
    lo, hi, slope_lo, slope_hi = lumen.walls(columns, np)
    # vertical offset per unit normal distance from each wall
    stretch_lo, stretch_hi = np.sqrt(1.0 + slope_lo**2), np.sqrt(1.0 + slope_hi**2)
    blocks = []
    for xc, a, b, k, m in zip(columns, lo, hi, stretch_lo, stretch_hi, strict=True):
        first, last = a + 0.5 * dx * k, b - 0.5 * dx * m
        n = max(round((last - first) / dx), 0) + 1
        fluid_y = np.linspace(first, last, n)
        below = a - (np.arange(layers) + 0.5) * dx * k
        above = b + (np.arange(layers) + 0.5) * dx * m
        ys = np.concatenate([fluid_y, below, above])
        kinds = np.repeat([FLUID, WALL, WALL], [n, layers, layers])
        sides = np.repeat([0, 1, 2], [n, layers, layers])
        blocks.append((np.stack([np.full(len(ys), xc), ys], -1), kinds, sides))
    x = np.concatenate([x[~refit]] + [blk[0] for blk in blocks])
    kind = np.concatenate([kind[~refit]] + [blk[1] for blk in blocks]).astype(np.int32)
    side = np.concatenate([side[~refit]] + [blk[2] for blk in blocks]).astype(np.int8)
    return x, kind, side


def placement(scene: Scene, x, kind, span, lumen: Lumen, seed: int) -> Placed:
    """The platelets at t = 0 (draws keyed on ``seed``, counter ``INITIAL``): each non-wall
    particle with probability density dx^2, or, for bodies of k x k particles
    (``Platelets.side``), each k x k block of the fluid lattice with probability
    density (k dx)^2 and each inlet-buffer particle as a pending anchor with probability
    density dx^2 (``bodies``); none within d_ad + d_ag of the injured surface for a quiet
    start (``scene.Platelets``)."""
    pl, p, dx = scene.platelets, scene.params, scene.numerics.dx
    k = pl.side(dx)
    quiet = pl.start == "quiet" and span is not None

    def far(points):
        if not quiet:
            return np.ones(len(points), bool)
        gap = np.asarray(lumen.to_injury(points, span))
        return np.sqrt(np.sum(gap**2, -1)) > float(p.d_ad) + float(p.d_ag)

    n = len(x)
    u = np.asarray(draws.uniform(seed, np.arange(n), draws.INITIAL))
    if k == 1:
        return Placed((kind != WALL) & (u < pl.fraction(dx)) & far(x))
    members, centroids = bodies.tile(x, kind, k, dx)
    chosen = (u[members[:, 0]] < pl.density * (k * dx) ** 2) & far(centroids)
    members, centroids = members[chosen], centroids[chosen]
    platelet = (kind == INLET) & (u < pl.fraction(dx))
    platelet[members[:, 0]] = True
    body = np.full(n, n, np.int32)
    body[members] = members[:, :1]
    offset = np.zeros((n, 2))
    offset[members] = x[members] - centroids[:, None, :]
    return Placed(platelet, body, offset)
