"""How the platelets of the vessel's initial state link up within the aggregation cutoff.

Activation spreads from an activated platelet to every platelet within d_ag (paper
Sec. 3), so a platelet that touches the thrombus activates at once the whole cluster of
platelets linked to it by gaps <= d_ag. The platelets are a fixed fraction of the
particles, so their number per area goes as 1/dx^2, and the clusters depend on the
resolution. This prints, per dx and seed, the platelets per um^2, the mean number within
d_ag of a platelet, and the cluster sizes (the mean is the size of the cluster a random
platelet belongs to), and writes results/platelet_clusters.json. The scene is the one
``experiments/reproduce_paper.py`` runs (12 reserve columns).

    PYTHONPATH=. python experiments/platelet_clusters.py
"""

from __future__ import annotations

import json

import numpy as np
from common import RESULTS

from sphjax import scenes
from sphjax.numerics.lattice import layout
from sphjax.state import FLUID


def cluster_sizes(close: np.ndarray) -> np.ndarray:
    """Sizes of the connected components of the graph with adjacency matrix ``close``."""
    parent = np.arange(len(close))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(np.triu(close, 1)), strict=True):
        parent[root(i)] = root(j)
    return np.bincount([root(i) for i in range(len(close))])


def main() -> None:
    rows = []
    for dx in (1e-6, 2e-6):
        for seed in range(3):
            scene = scenes.vessel(dx=dx, dt=None, seed=seed, reserve_columns=12)
            lay = layout(scene)
            fluid = np.asarray(lay.kind) == FLUID
            plate = fluid & np.asarray(lay.platelet)
            x = np.asarray(lay.x)[plate]
            d = float(scene.params.d_ag) * (1 + 1e-9)  # lattice gaps of exactly d_ag count
            close = np.linalg.norm(x[:, None] - x[None], axis=-1) <= d
            sizes = cluster_sizes(close)
            near = close.sum(1) - 1
            row = {
                "dx_um": dx * 1e6,
                "seed": seed,
                "platelets": int(plate.sum()),
                "per_um2": round(float(plate.sum() / (fluid.sum() * (dx * 1e6) ** 2)), 4),
                "neighbours_within_d_ag": round(float(near.mean()), 2),
                "largest_cluster": int(sizes.max()),
                "clusters_of_5_or_more": int((sizes >= 5).sum()),
                "mean_cluster_of_a_platelet": round(float((sizes**2).sum() / sizes.sum()), 1),
            }
            rows.append(row)
            print(row)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "platelet_clusters.json").write_text(json.dumps({"rows": rows}, indent=1))


if __name__ == "__main__":
    main()
