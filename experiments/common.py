"""What the experiment scripts share: where the results go, the JSON blocks they keep
there, a parameter scaled, a loss history's first row at a level, the paper's Re, and the
seconds per iteration of a loop, and a figure of panels saved on leaving."""

from __future__ import annotations

import json
import time
from contextlib import contextmanager
from pathlib import Path

import jax
import jax.numpy as jnp

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "results"
PAPER_RE = (0.01, 0.02, 0.03)  # the Reynolds numbers of the paper's vessel runs
# an output time falls on a whole step: a run that reached t_end holds a last output
# within a step (<= 1e-6 s at the steps used) of it
TOL = 1e-6


def stored(path) -> dict:
    """The JSON object in the file ``path``, {} where there is no file yet."""
    path = Path(path)
    return json.loads(path.read_text()) if path.exists() else {}


def keep(path, blocks: dict) -> None:
    """Write ``blocks`` into the JSON object in ``path``: a block of the same name replaced
    where it stood, the others kept (indent 1, a newline at the end)."""
    Path(path).write_text(json.dumps(stored(path) | blocks, indent=1) + "\n")


def scaled(p, name: str, factor: float):
    """``p`` with its parameter ``name`` multiplied by ``factor``."""
    return p._replace(**{name: jnp.asarray(float(getattr(p, name)) * factor)})


def reached(rows: list, level: float) -> dict | None:
    """The first row whose loss is at or below ``level``: its index (1-based) and time."""
    for k, r in enumerate(rows):
        if r["loss"] <= level:
            return {"runs": k + 1, "wall_s": r["wall_s"]}
    return None


def _timed(fn, *args):
    """(wall s, cpu s, result) of one blocking call."""
    w, c = time.perf_counter(), time.process_time()
    out = jax.block_until_ready(fn(*args))
    return time.perf_counter() - w, time.process_time() - c, out


def per_iteration(fn, n_short: int, n_long: int, repeats: int):
    """Seconds per iteration of ``fn(n)`` (a loop of n iterations): the fastest repeat of
    the long run minus the fastest of the short one, over the difference in iterations."""
    jax.block_until_ready(fn(n_short))  # compile
    short = [_timed(fn, n_short)[:2] for _ in range(repeats)]
    long_ = [_timed(fn, n_long)[:2] for _ in range(repeats)]
    dn = n_long - n_short
    wall = (min(w for w, _ in long_) - min(w for w, _ in short)) / dn
    cpu = (min(c for _, c in long_) - min(c for _, c in short)) / dn
    return wall, cpu


@contextmanager
def panels(path, *grid, dpi: int = 110, **kw):
    """``(fig, axes)`` of ``plt.subplots(*grid, **kw)`` (Agg); on leaving, laid out tight,
    saved to ``path`` at ``dpi`` and closed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(*grid, **kw)
    yield fig, axes
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
