"""Figures: particle snapshots in the style of the paper's Figs. 1-2, and time series."""

from __future__ import annotations

import os
import sys

import matplotlib

if "MPLBACKEND" not in os.environ and "matplotlib.pyplot" not in sys.modules:
    matplotlib.use("Agg")  # headless by default; a backend already chosen (Jupyter's) is kept
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sphjax.state import FLUID, RESERVE, WALL  # noqa: E402


def snapshot(state, lay, path=None, title: str = "", ax=None):
    """Plasma light grey, platelets dark grey, activated platelets red, walls (injury) black."""
    x = np.asarray(state.x) * 1e6
    kind = np.asarray(state.kind)
    plate = np.asarray(state.platelet)
    act = np.asarray(state.activation) >= 0.5
    shown = kind != RESERVE  # parked particles are not in the vessel
    own = ax is None
    if own:
        extent = np.ptp(x[shown], axis=0)
        fig, ax = plt.subplots(figsize=(10, 10 * extent[1] / extent[0] + 0.8))
    wall = kind == WALL
    injured = np.asarray(lay.injured)
    ax.scatter(*x[wall & ~injured].T, s=4, c="#9ea7b3", marker="s", lw=0)
    ax.scatter(*x[injured].T, s=4, c="#b03a2e", marker="s", lw=0)
    plasma = shown & ~wall & ~plate
    ax.scatter(*x[plasma].T, s=6, c="#d9d9d9", lw=0)
    ax.scatter(*x[shown & plate & ~act].T, s=12, c="#404040", lw=0)
    ax.scatter(*x[shown & plate & act & (kind == FLUID)].T, s=14, c="#c0392b", lw=0)
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    ax.set_title(title or f"t = {float(state.t):.4g} s")
    if own:
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=120)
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
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return ax
