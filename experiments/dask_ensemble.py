"""Members per hour of one study on Dask with 1 and with 2 worker processes, whether every
member is the same bit for bit either way, and a worker killed in the middle of a member.

    python experiments/dask_ensemble.py --root runs/dask_ensemble --seeds 8 --t-end 0.02

The study: the quick vessel (dx = 2 um, Re 0.03, stable dt) with platelet seeds
0..N-1 to ``--t-end``, outputs every fifth of it, run by ``sphjax.analysis.ensemble.run`` on a
``LocalCluster`` of 1 and then of 2 single-threaded workers (``sphjax.running.cluster``), each
into a new root; the wall time of each includes starting the cluster and every member's
compilation. ``identical``: every member of the 2-worker study holds the same snapshots
(every field, bit for bit), observables and events as the same member of the 1-worker
study, where it ran alone in its worker. ``fault``: seed 0 again in a third root on one
worker, the worker killed (SIGKILL) once the member has written ``--kill-after``
snapshots; ``resumed_identical``: the member, resumed by the scheduler from its newest
snapshot, ends the same bit for bit as in the 1-worker study. The machine's load average
before and after is recorded beside the numbers (a loaded machine shares its cores).
Writes results/distributed.json and prints it.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
from common import RESULTS

from sphjax import scenes
from sphjax.analysis import ensemble
from sphjax.running import cluster, io

QUICK = {"dx": 2e-6, "dt": None}
RE = 0.03


def same_run(a: Path, b: Path) -> bool:
    """Whether two run directories hold the same snapshots (every field, bit for bit),
    observables and events."""
    snaps = [p.name for p in io.snapshot_files(a)]
    if not snaps or snaps != [p.name for p in io.snapshot_files(b)]:
        return False
    for name in snaps:
        x, y = io.read_state(a / "snapshots" / name), io.read_state(b / "snapshots" / name)
        for u, v in zip(x, y, strict=True):
            if (u is None) != (v is None) or (u is not None and not np.array_equal(u, v)):
                return False
    return all(
        json.loads((a / f).read_text()) == json.loads((b / f).read_text())
        for f in ("observables.json", "events.json")
    )


def timed(run, root: Path, workers: int) -> dict:
    """One study on a new LocalCluster of ``workers``: wall time and members per hour."""
    start = time.perf_counter()
    done = run(root=root, workers=workers)
    wall = time.perf_counter() - start
    states = [m["state"] for m in done.members]
    return {
        "workers": workers,
        "members": len(states),
        "done": states.count("done"),
        "wall_s": round(wall, 1),
        "members_per_hour": round(3600 * states.count("done") / wall, 1),
    }


def killed_once(run, root: Path, member: str, after: int) -> dict:
    """The study of one member on one worker, the worker killed once ``member`` has
    written ``after`` snapshots: where it was killed and where the member resumed."""
    out = root / member
    killed = []
    with cluster.connect(workers=1) as client:

        def kill():
            deadline = time.monotonic() + 3600
            while len(io.snapshot_files(out)) < after and time.monotonic() < deadline:
                time.sleep(0.01)
            for pid in client.run(os.getpid).values():
                os.kill(pid, signal.SIGKILL)
            killed.append(io.snapshot_files(out)[-1].name)

        killer = threading.Thread(target=kill)
        killer.start()
        done = run(root=root, client=client)
        killer.join()
    (line,) = done.members
    last = io.snapshot_files(out)[-1].name
    return {
        "killed": bool(killed) and killed[0] < last,  # before the member's last output
        "killed_after": killed[0] if killed else None,
        "state": line["state"],
        "from_step": line.get("from_step"),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", default="runs/dask_ensemble", help="a new directory for the studies")
    ap.add_argument("--seeds", type=int, default=8, help="members: seeds 0..N-1")
    ap.add_argument("--t-end", type=float, default=0.02, help="simulated time per member, s")
    ap.add_argument("--kill-after", type=int, default=3, help="snapshots before the kill")
    ap.add_argument("--out", default=str(RESULTS / "distributed.json"))
    args = ap.parse_args()
    root = Path(args.root)
    if root.exists():
        raise SystemExit(f"{root} exists: the timings need new studies, give another --root")
    scene = functools.partial(scenes.vessel, **QUICK)
    every = args.t_end / 5
    run = functools.partial(
        ensemble.run, scene, re=[RE], t_end=args.t_end, every=every, progress=False
    )
    load_before = os.getloadavg()
    rows = [timed(functools.partial(run, seeds=args.seeds), root / f"w{w}", w) for w in (1, 2)]
    load_after = os.getloadavg()
    names = [f"re{RE:g}_seed{k}" for k in range(args.seeds)]
    identical = all(same_run(root / "w1" / n, root / "w2" / n) for n in names)
    fault = killed_once(
        functools.partial(run, seeds=[0]), root / "fault", names[0], args.kill_after
    )
    fault["resumed_identical"] = same_run(root / "w1" / names[0], root / "fault" / names[0])
    out = {
        "study": {
            "scene": "vessel, quick preset (dx = 2 um, stable dt)",
            "re": RE,
            "seeds": args.seeds,
            "t_end_s": args.t_end,
            "every_s": every,
        },
        "machine": {
            "cores": os.cpu_count(),
            "load_average_1_5_15_before": [round(v, 2) for v in load_before],
            "load_average_1_5_15_after": [round(v, 2) for v in load_after],
        },
        "workers": [r["workers"] for r in rows],
        "members_per_hour": [r["members_per_hour"] for r in rows],
        "speedup": round(rows[1]["members_per_hour"] / rows[0]["members_per_hour"], 2),
        "runs": rows,
        "identical": identical,
        "fault": fault,
    }
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
