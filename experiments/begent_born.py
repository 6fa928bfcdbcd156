"""Thrombus growth rate against flow velocity, with and without an activation delay.

    python experiments/begent_born.py run --root runs/begent_born --seeds 3 --t-end 0.2
    python experiments/begent_born.py report --root runs/begent_born --seeds 8
    python experiments/begent_born.py run --root runs/begent_born --seeds 3 --t-end 0.2 --agonist
    python experiments/begent_born.py report --root runs/begent_born --seeds 3 --agonist

Begent & Born (Nature 227:926, 1970) found that the growth rate of a thrombus rises with
blood velocity to a maximum and then falls; Pivkin, Richardson & Karniadakis (PNAS
103:17164, 2006) reproduce the maximum only once each platelet has an activation delay; the
paper's model activates a platelet at its first contact. Here the vessel
at dx = 2 um (the model's rules) runs at mean velocities U from 100 to 3,000 um/s
(Re = U W / nu = 0.002-0.06), each with ``--seeds`` seeds, without a delay and with
``--tau-act`` (default 20 ms: near the wall a platelet crosses the 30 um injury in about
0.04 s at U = 1,000 um/s, 0.4 s at 100, 0.013 s at 3,000, so the delay decides at which
flows a triggered platelet is still over the injury when it becomes adhesive).

``run`` runs every member as one task of a study per delay (``sphjax.analysis.ensemble.run``, the
root ``tau<delay>/``: a member per core here, ``--workers N`` for fewer, or on a Dask
cluster with ``--scheduler ADDRESS``); the same command continues an interrupted study
from each member's newest snapshot and runs nothing already done, and a root made before
run directories had manifests is adopted. ``--first-seed`` and ``--delay-only`` run a part
(seeds K to --seeds - 1, with the delay alone). ``report`` fits each member's growth rate, the
least-squares slope of its thrombus count against time over [--t0, --t1] (default 0.05 s
to the time every member has reached), and writes ``results/begent_born.json`` and
``results/begent_born.png``: per U and delay the member rates, their mean and 95 %
bootstrap interval, the rates normalised by the largest mean, each member's first
thrombus and its count at --t1, and whether the curve has an interior maximum that the
intervals resolve (the largest mean's interval lies above the intervals at both ends).
The experimental points are not read here: the comparison is of shape only (a rise to a
maximum, then a fall). ``--agonist`` runs and reports the agonist model instead
(``vessel(agonist=True, activation="agonist")``, no delay: a platelet is activated by the
injury or by released ADP above c_act, not by contact), under the root ``agonist/``, into
the block ``agonist`` of results/begent_born.json: does the maximum emerge from the
agonist's transport alone?
"""

from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

import numpy as np
from common import RESULTS, TOL, keep, panels

from sphjax import scenes
from sphjax.analysis import ensemble
from sphjax.running import cluster

VELOCITIES = (100e-6, 250e-6, 500e-6, 1000e-6, 1500e-6, 3000e-6)  # m/s, mean inlet velocity
AGONIST = {"agonist": True, "activation": "agonist"}  # the vessel's keywords of ``--agonist``
WIDTH, NU = 20e-6, 1e-6


def members(args):
    """(U, tau_act, seed, root of its delay) of every member: seeds ``--first-seed`` to
    ``--seeds`` - 1, without the delay and with it (``--delay-only``: with it alone);
    with ``--agonist``, the agonist's members alone (root ``agonist/``, no delay)."""
    if args.agonist:
        for u in args.velocities:
            for seed in range(args.first_seed, args.seeds):
                yield u, 0.0, seed, Path(args.root) / "agonist"
        return
    for tau in (args.tau_act,) if args.delay_only else (0.0, args.tau_act):
        for u in args.velocities:
            for seed in range(args.first_seed, args.seeds):
                yield u, tau, seed, Path(args.root) / f"tau{tau:g}"


def cmd_run(args) -> None:
    """Per delay, every (U, seed) member a task of one study (``sphjax.analysis.ensemble.run``) on
    one cluster; each member's line of its ``ensemble.json`` printed at the end."""
    taus = (args.tau_act,) if args.delay_only else (0.0, args.tau_act)
    res = [u * WIDTH / NU for u in args.velocities]
    model = AGONIST if args.agonist else {}
    with cluster.connect(args.workers, args.scheduler) as client:
        for tau in (0.0,) if args.agonist else taus:
            scene = functools.partial(
                scenes.vessel,
                dx=args.dx,
                reserve_columns=args.reserve_columns,
                tau_act=tau,
                c0=args.c0,
                **model,
            )
            done = ensemble.run(
                scene,
                re=res,
                seeds=range(args.first_seed, args.seeds),
                t_end=args.t_end,
                root=Path(args.root) / ("agonist" if args.agonist else f"tau{tau:g}"),
                every=args.every,
                client=client,
                adopt=True,  # the roots this script made before manifests
            )
            for line in done.members:
                print(json.dumps({"tau_act": tau, **line}), flush=True)


def growth_rate(rows: list[dict], t0: float, t1: float) -> float | None:
    """Least-squares slope of the thrombus count against time over [t0, t1] (platelets /
    s); None where the run has not reached t1 or the window holds fewer than three outputs."""
    t = np.array([r["t"] for r in rows])
    n = np.array([r["thrombus"] for r in rows], float)
    inside = (t >= t0 - TOL) & (t <= t1 + TOL)
    if t[-1] < t1 - TOL or inside.sum() < 3:
        return None
    return float(np.polyfit(t[inside], n[inside], 1)[0])


def onset(rows: list[dict]) -> float | None:
    """The first output time with a thrombus (s), None if none yet."""
    return next((r["t"] for r in rows if r["thrombus"] > 0), None)


def cmd_report(args) -> None:
    members_at = {}
    for u, tau, seed, root in members(args):
        d = root / f"re{u * WIDTH / NU:g}_seed{seed}"
        if (d / "observables.json").exists():
            rows = json.loads((d / "observables.json").read_text())
            members_at.setdefault(tau, {}).setdefault(u, []).append(rows)
    reached = [rows[-1]["t"] for by_u in members_at.values() for m in by_u.values() for rows in m]
    t1 = args.t1 if args.t1 is not None else min(reached)
    reach = [min(reached), max(reached)] if reached else None
    curves = {f"{tau:g}": curve(by_u, args.t0, t1) for tau, by_u in members_at.items()}
    if args.agonist:
        block = {"window_s": [args.t0, t1], "t_reached_s": reach, **curves["0"]}
        keep(RESULTS / "begent_born.json", {"agonist": block})
        print(json.dumps(curves["0"]["interior_maximum"], indent=1))
        return
    out = {"window_s": [args.t0, t1], "tau_act_s": args.tau_act, "t_reached_s": reach}
    out["curves"] = curves
    keep(RESULTS / "begent_born.json", out)
    figure(out, RESULTS / "begent_born.png")
    print(json.dumps({k: v["interior_maximum"] for k, v in out["curves"].items()}, indent=1))


def curve(by_u: dict, t0: float, t1: float) -> dict:
    """The growth-rate curve of one model: per U its members' rates over [t0, t1], their mean
    and 95 % interval, normalised by the largest mean, each member's first thrombus and
    count at t1; whether it has a resolved interior maximum (``interior``)."""
    points = []
    for u in sorted(by_u):
        runs = by_u[u]
        rates = [r for r in (growth_rate(m, t0, t1) for m in runs) if r is not None]
        points.append(
            {
                "U_um_s": u * 1e6,
                "re": u * WIDTH / NU,
                "rates": rates,
                **ensemble.interval(rates),
                "first_thrombus_s": [onset(m) for m in runs],
                "thrombus_at_t1": [
                    next((r["thrombus"] for r in m if abs(r["t"] - t1) <= TOL), None) for m in runs
                ],
            }
        )
    top = max((p["mean"] for p in points if p["mean"] is not None), default=None)
    for p in points:
        p["normalised"] = None if top in (None, 0) or p["mean"] is None else p["mean"] / top
    return {"points": points, "interior_maximum": interior(points)}


def interior(rows: list[dict]) -> dict:
    """Whether the largest mean rate lies inside the range and its 95 % interval above the
    intervals of both end velocities (the maximum is resolved)."""
    valid = [r for r in rows if r["mean"] is not None]
    if len(valid) < 3:
        return {"resolved": None, "why": "fewer than three velocities"}
    k = int(np.argmax([r["mean"] for r in valid]))
    peak, ends = valid[k], (valid[0], valid[-1])
    inside = 0 < k < len(valid) - 1
    resolved = inside and all(
        peak["lo"] is not None and e["hi"] is not None and peak["lo"] > e["hi"] for e in ends
    )
    return {"resolved": bool(resolved), "peak_U_um_s": peak["U_um_s"], "inside": inside}


def figure(out: dict, path: Path) -> None:
    with panels(path, figsize=(5.5, 3.8), dpi=120) as (_, ax):
        for tau, curve in out["curves"].items():
            pts = [p for p in curve["points"] if p["mean"] is not None]
            top = max(p["mean"] for p in pts) or 1.0
            u = [p["U_um_s"] for p in pts]
            mean = np.array([p["mean"] for p in pts]) / top
            lo = np.array([p["mean"] if p["lo"] is None else p["lo"] for p in pts]) / top
            hi = np.array([p["mean"] if p["hi"] is None else p["hi"] for p in pts]) / top
            label = "no delay" if float(tau) == 0 else f"tau_act = {1e3 * float(tau):g} ms"
            ax.errorbar(u, mean, yerr=[mean - lo, hi - mean], marker="o", capsize=3, label=label)
        ax.set(xscale="log", xlabel="mean velocity U (µm/s)", ylabel="growth rate / its maximum")
        t0, t1 = out["window_s"]
        ax.set_title(
            f"thrombus growth rate over {t0:g}-{t1:.3g} s against flow, 95 % intervals over seeds",
            fontsize=8,
        )
        ax.legend(fontsize=8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="verb", required=True)
    for name, func in (("run", cmd_run), ("report", cmd_report)):
        p = sub.add_parser(name)
        p.add_argument("--root", required=True)
        p.add_argument("--seeds", type=int, default=3)
        p.add_argument("--tau-act", type=float, default=0.02)
        p.add_argument("--velocities", type=float, nargs="+", default=list(VELOCITIES))
        p.add_argument("--first-seed", type=int, default=0, help="seeds K..seeds-1 only")
        p.add_argument("--delay-only", action="store_true", help="the members with the delay")
        p.add_argument(
            "--agonist",
            action="store_true",
            help="the agonist model (activation by released ADP, no delay): block agonist",
        )
        p.set_defaults(func=func)
        if name == "run":
            p.add_argument("--dx", type=float, default=2e-6)
            p.add_argument("--t-end", type=float, default=0.05)
            p.add_argument("--every", type=float, default=0.005)
            p.add_argument("--reserve-columns", type=int, default=3)
            p.add_argument("--c0", type=float, default=None, help="sound speed, m/s")
            p.add_argument(
                "--workers", type=int, default=None, help="processes (default: a core each)"
            )
            p.add_argument("--scheduler", default=None, help="a Dask scheduler's address instead")
        else:
            p.add_argument("--t0", type=float, default=0.05, help="start of the rate fit, s")
            p.add_argument(
                "--t1", type=float, default=None, help="end of the rate fit, s (default: reached)"
            )
    args = ap.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
