"""Diagnostics: numpy measures of a state that tell whether a run is healthy, and what its
thrombus is made of, on a vessel with flat walls.

The vessel's frame (``lattice.layout``): with inflow the inlet plane is at x_in = B dx (B
buffer layers, 0 without inflow), the lower wall's surface at y_lo = L dx (L wall layers)
and the upper one at y_hi = y_lo + W (W the lumen's width). From it:

- ``density_error``: rho_a / rho0 - 1 of each fluid particle, the weak compressibility's
  error (|.| ~ (u / c0)^2 at speed u, 1 % at c0 = 10 u);
- ``wall_gap``: each fluid particle's distance to the nearer wall surface,
  min(y - y_lo, y_hi - y) / dx: 0.5 on the starting lattice, below 0 inside a wall;
- ``thrombus_members``: the thrombus platelets of ``observables.thrombus`` (activated
  fluid platelets linked to the injury for at least ``persist``, ``events.in_thrombus``);
- ``window_states``: a run directory's scene and its snapshots in a time window.

They read the state as it is (host arrays); nothing here is differentiable.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

from sphjax.analysis.events import in_thrombus
from sphjax.physics.platelets import ACTIVE
from sphjax.running import config, io
from sphjax.scene import Scene
from sphjax.state import FLUID

# snapshot times are whole steps written as floats: a window's ends hold within this, s
WINDOW_TOL = 1e-9


class Frame(NamedTuple):
    """Where a flat-walled vessel's lumen lies, m (module docstring)."""

    x_in: float  # the inlet plane
    y_lo: float  # the lower wall's surface
    y_hi: float  # the upper wall's surface


def frame(scene: Scene) -> Frame:
    """The lumen's frame of ``scene`` (x_in = B dx, y_lo = L dx, y_hi = y_lo + W)."""
    g, dx = scene.geometry, scene.numerics.dx
    y_lo = g.wall_layers * dx
    return Frame((g.buffer_layers if g.inflow else 0) * dx, y_lo, y_lo + g.width)


def density_error(scene: Scene, state) -> tuple[np.ndarray, np.ndarray]:
    """(indices of the fluid particles, rho_a / rho0 - 1 of each), in float64."""
    fluid = np.flatnonzero(np.asarray(state.kind) == FLUID)
    return fluid, np.asarray(state.rho, np.float64)[fluid] / scene.fluid.rho0 - 1.0


def wall_gap(scene: Scene, state) -> tuple[np.ndarray, np.ndarray]:
    """(indices of the fluid particles, min(y - y_lo, y_hi - y) / dx of each)."""
    f = frame(scene)
    fluid = np.flatnonzero(np.asarray(state.kind) == FLUID)
    y = np.asarray(state.x)[fluid, 1]
    return fluid, np.minimum(y - f.y_lo, f.y_hi - y) / scene.numerics.dx


def thrombus_members(state, persist: float) -> np.ndarray:
    """(N,) bool: activated fluid platelets in the thrombus (``events.in_thrombus``)."""
    platelet = (np.asarray(state.kind) == FLUID) & np.asarray(state.platelet)
    activated = np.asarray(state.activation) >= ACTIVE
    return platelet & activated & np.asarray(in_thrombus(state, persist))


def window_states(directory, window: tuple[float, float]) -> tuple[Scene, Iterator]:
    """(scene, states): the scene of a run directory (its scene.toml) and its snapshots
    (``io.snapshot_files``) whose t lies in ``window`` = (t0, t1) s, ends included."""
    scene = config.load(Path(directory) / "scene.toml")
    t0, t1 = window
    if t0 > t1:
        raise ValueError(f"window ({t0:g}, {t1:g}) s: give its start before its end")

    def states():
        for path in io.snapshot_files(directory):
            state = io.read_state(path)
            if t0 - WINDOW_TOL <= float(state.t) <= t1 + WINDOW_TOL:
                yield state

    return scene, states()
