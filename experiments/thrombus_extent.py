"""Where the counted thrombus lies: over the injury, or along the wall downstream of it.

    python experiments/thrombus_extent.py --root results/ensembles/dx2_tension --window 0.6 0.6

Activation is permanent and spreads to a resting platelet within d_ag of an activated one,
so by late times a thrombus can trail a chain of linked platelets along the wall beyond
the injury, all of it counted (``observables.thrombus``). This reads every snapshot of each
member (``io.snapshot_files``) in ``--window`` and splits the thrombus platelets
(``diagnostics.thrombus_members``) by abscissa: over the injured stretch, downstream of its
end, upstream of its start. Per member (mean over its snapshots in the window), then per Re
(mean and 95 % interval over members, ``ensemble.interval``), and between adjacent Re
(``ensemble.difference``, as the paper's claims are judged):

- ``count``, ``over``, ``downstream``, ``upstream``: platelets in the thrombus, and in each part;
- ``downstream_share``: downstream / count;
- ``over_robust_height``: the 90th percentile of the heights above the wall of the part over
  the injury (the reported ``robust_height`` restricted to it), m;
- ``over_thickness``: that part's count x (sqrt(3)/2) r0^2 / L, m (``thickness`` restricted).

Writes the block of the root's name (``--tag``) in results/thrombus_extent.json.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from common import RESULTS, keep

from sphjax.analysis import diagnostics, ensemble

MEASURES = (
    "count",
    "over",
    "downstream",
    "upstream",
    "downstream_share",
    "over_robust_height",
    "over_thickness",
)


def _snapshot(state, scene) -> dict:
    frame, start, length = diagnostics.frame(scene), *scene.geometry.injury
    x = np.asarray(state.x)
    held = diagnostics.thrombus_members(state, scene.platelets.persist)
    along = x[held, 0] - frame.x_in
    over = (along >= start) & (along <= start + length)
    heights = x[held, 1][over] - frame.y_lo
    r0 = float(scene.params.r0)
    count = int(held.sum())
    return {
        "count": count,
        "over": int(over.sum()),
        "downstream": int(np.sum(along > start + length)),
        "upstream": int(np.sum(along < start)),
        "downstream_share": float(np.sum(along > start + length) / count) if count else 0.0,
        "over_robust_height": float(np.percentile(heights, 90)) if len(heights) else 0.0,
        "over_thickness": float(over.sum() * 0.5 * np.sqrt(3.0) * r0**2 / length),
    }


def member(directory: Path, window: tuple[float, float]) -> dict:
    """The measures of one run directory, averaged over its snapshots in ``window``."""
    scene, states = diagnostics.window_states(directory, window)
    rows = [_snapshot(state, scene) for state in states]
    means = {k: float(np.mean([r[k] for r in rows])) if rows else None for k in MEASURES}
    return means | {"snapshots": len(rows), "dir": str(directory)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", required=True)
    ap.add_argument("--re", type=float, nargs="+", default=(0.01, 0.02, 0.03))
    ap.add_argument("--window", type=float, nargs=2, default=(0.6, 0.6))
    ap.add_argument("--tag", default=None, help="the block written (default: the root's name)")
    args = ap.parse_args()
    window = tuple(args.window)
    groups = {}
    for re in args.re:
        dirs = sorted(Path(args.root).glob(f"re{re:g}_seed*"))
        found = [member(d, window) for d in dirs]
        groups[f"{re:g}"] = [m for m in found if m["snapshots"]]
    out = {"root": args.root, "window_s": list(window), "members": groups, "measures": {}}
    keys = list(groups)
    for name in MEASURES:
        values = {k: [m[name] for m in groups[k]] for k in keys}
        out["measures"][name] = {
            "per_re": {k: ensemble.interval(v) for k, v in values.items()},
            "steps": [
                {"from": a, "to": b, **ensemble.difference(values[a], values[b])}
                for a, b in zip(keys, keys[1:], strict=False)
            ],
        }
        row = out["measures"][name]
        means = ", ".join(f"{k}: {row['per_re'][k]['mean']:.4g}" for k in keys)
        steps = ", ".join(
            f"{s['from']}->{s['to']} {s['diff']:.3g} ({s['lo']:.3g}, {s['hi']:.3g})"
            for s in row["steps"]
        )
        print(f"{name:19s} {means} | {steps}")
    keep(RESULTS / "thrombus_extent.json", {args.tag or Path(args.root).name: out})


if __name__ == "__main__":
    main()
