"""What the experiment scripts share: where the results go, the JSON blocks they keep
there, a parameter scaled, a loss history's first row at a level, and the paper's Re."""

from __future__ import annotations

import json
from pathlib import Path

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
