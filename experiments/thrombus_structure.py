"""What a thrombus is made of at two spacings: its packing, and the supply that feeds it.

    python experiments/thrombus_structure.py --coarse runs/ensembles/dx2_tension \
        --fine runs/ensembles/dx1_tension --re 0.03 --window 0.1 0.2
    python experiments/thrombus_structure.py --coarse results/thrombus_structure.json \
        --fine runs/ensembles/dx1_body --out results/thrombus_structure_bodies.json

Reads every snapshot of each member (``io.snapshot_files``) in the window and measures,
per member (mean over its snapshots), then per side (mean and 95 % interval over members,
``ensemble.interval``), and fine minus coarse (``ensemble.difference``):

- ``packing``: ``sphjax.analysis.observables.packing`` around each thrombus platelet
  (``diagnostics.thrombus_members``; a body's members count with it);
- ``neighbour_um``: each thrombus platelet's distance to its nearest thrombus platelet
  (their centres);
- ``supply``: resting platelets per um^2 within 6 um of the lower wall (d_ad + d_ag) over
  5-35 um from the inlet, upstream of the injury: the platelets the flow brings within
  reach; ``bulk``: the same across the whole width.

Either side may be the JSON an earlier run wrote (its members' measures). Writes
results/thrombus_structure.json (``--out``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from common import ROOT

from sphjax.analysis import diagnostics, ensemble, observables
from sphjax.physics import bodies
from sphjax.physics.platelets import ACTIVE
from sphjax.state import FLUID

REACH = 6e-6  # m, d_ad + d_ag above the wall
UPSTREAM = (5e-6, 35e-6)  # m from the inlet, before the injury
MEASURES = ("packing", "neighbour_um", "supply", "bulk")


def _snapshot(state, scene) -> dict:
    frame, width = diagnostics.frame(scene), scene.geometry.width
    x = np.asarray(state.x)
    platelet = (np.asarray(state.kind) == FLUID) & np.asarray(state.platelet)
    held = diagnostics.thrombus_members(state, scene.platelets.persist)
    rest = platelet & ~(np.asarray(state.activation) >= ACTIVE)
    along, up = x[:, 0] - frame.x_in, x[:, 1] - frame.y_lo
    before = (along > UPSTREAM[0]) & (along < UPSTREAM[1])
    area = (UPSTREAM[1] - UPSTREAM[0]) * 1e6
    out = {
        "supply": float(np.sum(rest & before & (up < REACH)) / (area * REACH * 1e6)),
        "bulk": float(np.sum(rest & before) / (area * width * 1e6)),
    }
    if held.sum() >= 2:
        centres = np.asarray(bodies.points(state))
        out["packing"] = observables.packing(state, held, centres)
        mutual = np.linalg.norm(centres[held][:, None] - centres[held][None], axis=-1)
        np.fill_diagonal(mutual, np.inf)
        out["neighbour_um"] = float(np.mean(mutual.min(1)) * 1e6)
    return out


def member(directory: Path, window: tuple[float, float]) -> dict:
    """The measures of one run directory, averaged over its snapshots in ``window``."""
    scene, states = diagnostics.window_states(directory, window)
    rows = [_snapshot(state, scene) for state in states]
    return {k: float(np.nanmean([r.get(k, np.nan) for r in rows])) for k in MEASURES} | {
        "snapshots": len(rows)
    }


def _side(root: Path, side: str, re: float, window: tuple[float, float]) -> list[dict]:
    """The members' measures of one side: from the run directories under ``root``, or
    those an earlier run of this script saved (``root`` its JSON, of the same Re and
    window), whose run directories need not be here any more."""
    if root.suffix != ".json":
        dirs = sorted(root.glob(f"re{re:g}_seed*"))
        return [member(d, window) | {"dir": str(d)} for d in dirs]
    saved = json.loads(root.read_text())
    if saved["re"] != re or list(saved["window_s"]) != list(window):
        raise SystemExit(
            f"{root} holds Re {saved['re']:g} over {saved['window_s']} s: give --re and --window "
            "of that file, or run directories"
        )
    return saved["members"][side]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--coarse", required=True)
    ap.add_argument("--fine", required=True)
    ap.add_argument("--re", type=float, default=0.03)
    ap.add_argument("--window", type=float, nargs=2, default=(0.1, 0.2))
    ap.add_argument("--out", default=str(ROOT / "results" / "thrombus_structure.json"))
    args = ap.parse_args()
    window = tuple(args.window)
    sides = {}
    for side in ("coarse", "fine"):
        sides[side] = _side(Path(getattr(args, side)), side, args.re, window)
    out = {"re": args.re, "window_s": list(window), "members": sides, "measures": {}}
    for name in MEASURES:
        a, b = ([m[name] for m in sides[s]] for s in ("coarse", "fine"))
        out["measures"][name] = {
            "coarse": ensemble.interval(a),
            "fine": ensemble.interval(b),
            "fine_minus_coarse": ensemble.difference(a, b),
        }
        row = out["measures"][name]
        print(
            f"{name:13s} coarse {row['coarse']['mean']:.4g} fine {row['fine']['mean']:.4g} "
            f"difference {row['fine_minus_coarse']['diff']:.3g} "
            f"({row['fine_minus_coarse']['lo']:.3g}, {row['fine_minus_coarse']['hi']:.3g})"
        )
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
