"""Initial particle placement on a square lattice (cell centres, spacing dx)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from sphjax import draws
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
    y_hi: float  # upper wall surface
    injury: tuple[float, float] | None = None  # (x0, x1) of the injured segment of y = y_lo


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
    injured = np.zeros(len(x), bool)
    if g.injury is not None:
        start, length = g.injury
        xs = x[:, 0] - bx
        injured = (side == 1) & (xs >= start) & (xs <= start + length)
    span = None if g.injury is None else (bx + g.injury[0], bx + g.injury[0] + g.injury[1])
    platelet = np.zeros(len(x), bool)
    if scene.platelets is not None:
        platelet = placement(scene, x, kind, span, w, scene.platelets.seed)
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
    return Layout(x, kind, side, injured, platelet, extent, bx, bx + g.length, w, w + g.width, span)


def placement(scene: Scene, x, kind, span, y_lo: float, seed: int) -> np.ndarray:
    """Which particles are platelets at t = 0: each non-wall particle with probability
    density dx^2 (``draws`` keyed on ``seed``, counter ``INITIAL``), none within
    d_ad + d_ag of the injured surface for a quiet start (``scene.Platelets``)."""
    pl, p = scene.platelets, scene.params
    n = len(x)
    u = np.asarray(draws.uniform(seed, np.arange(n), draws.INITIAL))
    chosen = (kind != WALL) & (u < pl.fraction(scene.numerics.dx))
    if pl.start == "quiet" and span is not None:
        gap = np.asarray(to_segment(x, span, y_lo))
        chosen &= np.sqrt(np.sum(gap**2, -1)) > float(p.d_ad) + float(p.d_ag)
    return chosen


def to_segment(x, span, y0):
    """(N, 2) vectors from points x to their nearest points of the segment span x [y0]."""
    nearest_x = jnp.clip(x[:, 0], span[0], span[1])
    return jnp.stack([nearest_x - x[:, 0], y0 - x[:, 1]], -1)
