"""The thrombus under a pulsatile inflow against the steady inflow of the same mean.

    python experiments/pulsatile_thrombus.py run [--amplitude 0.5 --seeds 5 --t-end 0.05]
    python experiments/pulsatile_thrombus.py report [--amplitude 0.5]

The vessel at dx = 2 um, mean Re 0.02, the model's rules; two drives, steady (a = 0) and
pulsed, U (1 + a sin(2 pi t / T)) with T = 10 ms (Womersley number 0.25: each cycle is
quasi-steady, the shear at the injury swinging between 1 - a and 1 + a times the steady
one), a = 0.5 (modest) or 0.9 (strong: the flow nearly stops once a cycle), each with the
same seeds, all in one compiled program per amplitude (``sphjax.running.sweep``; the scene is
built for the pulse's peak, its runs in ``--out``/a<amplitude>). ``report`` pools the members with
``sphjax.analysis.ensemble``: per drive, the thrombus count, thickness and robust height at the
last output with 95 % intervals, pulsed minus steady with its interval
(``ensemble.difference``, called only with ``ensemble.MIN_MEMBERS`` members a side), the
same difference paired by seed (the mean of each seed's pulsed minus steady, with its
bootstrap interval: the two drives share each seed's placement and draws), and the first
separation times. Writes block ``a<amplitude>`` of results/pulsatile_thrombus.json.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import ROOT, keep

OUT = ROOT / "runs" / "pulsatile_thrombus"
RE, PERIOD = 0.02, 0.01
MEASURES = ("thrombus", "thickness", "robust_height")


def cmd_run(args) -> None:
    from sphjax import sweep
    from sphjax.running.sweep import re_sweep, stack

    a = args.amplitude
    scene, params = re_sweep([RE], dx=2e-6, dt=None, pulse_amplitude=a, pulse_period=PERIOD)
    pulsed = scene.params._replace(inlet_velocity=float(params.inlet_velocity[0]))
    drives = stack([pulsed._replace(pulse_amplitude=0.0), pulsed], params.K_ad.dtype)
    out = Path(args.out) / f"a{a:g}"
    sweep(scene, drives, args.t_end, every=args.every, out=out, seeds=range(args.seeds))


def cmd_report(args) -> None:
    from sphjax.analysis import ensemble

    amp = args.amplitude
    dirs = sorted((Path(args.out) / f"a{amp:g}").glob("member_*"))
    stats = ensemble.summary(dirs, key=lambda m: m.params["pulse_amplitude"])
    steady, pulsed = stats["groups"]
    t = min(steady["t"][-1], pulsed["t"][-1])
    rows = {}
    seeds = [[m["seed"] for m in g["members"]] for g in (steady, pulsed)]
    for name in MEASURES:
        a, b = ([m[-1] for m in g["observables"][name]["members"]] for g in (steady, pulsed))
        by_seed = dict(zip(seeds[0], a, strict=True))
        paired = [y - by_seed[k] for k, y in zip(seeds[1], b, strict=True) if k in by_seed]
        rows[name] = {
            "steady": ensemble.interval(a),
            "pulsed": ensemble.interval(b),
            "pulsed_minus_steady": ensemble.difference(a, b),
            "paired_by_seed": ensemble.interval(paired),
        }
    firsts = {g["key"]: g.get("first_separation", {}).get("members") for g in (steady, pulsed)}
    out = {
        "re_mean": RE,
        "pulse": {"amplitude": amp, "period_s": PERIOD},
        "t_s": t,
        "members_per_drive": len(steady["members"]),
        "at_t": rows,
        "first_separation_s": {"steady": firsts[0.0], "pulsed": firsts[amp]},
    }
    keep(ROOT / "results" / "pulsatile_thrombus.json", {f"a{amp:g}": out})
    for name, r in rows.items():
        d = r["pulsed_minus_steady"]
        print(
            f"{name:14s} steady {r['steady']['mean']:.4g} pulsed {r['pulsed']['mean']:.4g} "
            f"diff {d['diff']:.3g} ({d['lo']:.3g}, {d['hi']:.3g})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="verb", required=True)
    r = sub.add_parser("run")
    r.add_argument("--seeds", type=int, default=5)
    r.add_argument("--t-end", type=float, default=0.05)
    r.add_argument("--every", type=float, default=0.005)
    s = sub.add_parser("report")
    for p, func in ((r, cmd_run), (s, cmd_report)):
        p.add_argument("--amplitude", type=float, default=0.5, help="a, in [0, 1)")
        p.add_argument("--out", default=str(OUT))
        p.set_defaults(func=func)
    args = ap.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
