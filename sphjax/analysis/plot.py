"""Figures: particle snapshots in the style of the paper's Figs. 1-2, and time series."""

from __future__ import annotations

import os
import sys

import matplotlib

if "MPLBACKEND" not in os.environ and "matplotlib.pyplot" not in sys.modules:
    matplotlib.use("Agg")  # headless by default; a backend already chosen (Jupyter's) is kept
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sphjax.physics import bodies  # noqa: E402
from sphjax.running import owned
from sphjax.state import FLUID, RESERVE, WALL  # noqa: E402


def snapshot(state, lay, path=None, title: str = "", ax=None):
    """The particles (µm) with a legend of what is shown: plasma light grey, resting
    platelets dark grey, activated platelets red, the wall grey and its injured part brick
    red (squares). Reserve particles, parked beyond the outlet, are not in the vessel and
    not drawn. Drawn on ``ax``, or on a new figure saved to ``path`` (if given)."""
    x = np.asarray(state.x) * 1e6
    kind = np.asarray(state.kind)
    plate, act = bodies.shown(state)
    shown = kind != RESERVE
    own = ax is None
    if own:
        extent = np.ptp(x[shown], axis=0)
        fig, ax = plt.subplots(figsize=(10, 10 * extent[1] / extent[0] + 0.8))
    wall = kind == WALL
    injured = np.asarray(lay.injured)
    layers = (
        ("wall", wall & ~injured, {"s": 4, "c": "#9ea7b3", "marker": "s"}),
        ("injury", injured, {"s": 4, "c": "#b03a2e", "marker": "s"}),
        ("plasma", shown & ~wall & ~plate, {"s": 6, "c": "#d9d9d9"}),
        ("platelet, resting", shown & plate & ~act, {"s": 12, "c": "#404040"}),
        ("platelet, activated", shown & plate & act & (kind == FLUID), {"s": 14, "c": "#c0392b"}),
    )
    for label, mask, style in layers:
        if mask.any():
            ax.scatter(*x[mask].T, lw=0, label=label, **style)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False, markerscale=2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    ax.set_title(title or f"t = {float(state.t):.4g} s")
    if own:
        fig.tight_layout()
        if path is not None:
            owned.save_figure(fig, path, dpi=120)
        plt.close(fig)
    return ax


def series(rows, key: str, path, ylabel: str, scale: float = 1.0, label=None, ax=None):
    """One observable against time (several runs: call with the same ``ax``)."""
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot([r["t"] for r in rows], [r.get(key, np.nan) * scale for r in rows], label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    if label is not None:
        ax.legend()
    if own:
        fig.tight_layout()
        owned.save_figure(fig, path, dpi=120)
        plt.close(fig)
    return ax
