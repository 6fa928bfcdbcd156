"""The thrombus under a pulsatile inflow against the steady inflow of the same mean.

    python experiments/pulsatile_thrombus.py run [--seeds 5 --t-end 0.05]
    python experiments/pulsatile_thrombus.py report

The vessel at dx = 2 um, mean Re 0.02, the model's rules; two drives, steady (a = 0) and
pulsed, U (1 + a sin(2 pi t / T)) with a = 0.5 and T = 10 ms (Womersley number 0.25: each
cycle is quasi-steady, the shear at the injury swinging between 0.5 and 1.5 times the
steady one), each with the same seeds, all in one compiled program (``sphjax.sweep``; the
scene is built for the pulse's peak). ``report`` pools the members with
``sphjax.ensemble``: per drive, the thrombus count, thickness and robust height at the
last output with 95 % intervals, pulsed minus steady with its interval
(``ensemble.difference``, called only with ``ensemble.MIN_MEMBERS`` members a side), and
the first separation times. Writes results/pulsatile_thrombus.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "runs" / "pulsatile_thrombus"
RE, AMPLITUDE, PERIOD = 0.02, 0.5, 0.01
MEASURES = ("thrombus", "thickness", "robust_height")


def cmd_run(args) -> None:
    from sphjax import sweep
    from sphjax.sweep import re_sweep, stack

    scene, params = re_sweep([RE], dx=2e-6, dt=None, pulse_amplitude=AMPLITUDE, pulse_period=PERIOD)
    pulsed = scene.params._replace(inlet_velocity=float(params.inlet_velocity[0]))
    drives = stack([pulsed._replace(pulse_amplitude=0.0), pulsed], params.K_ad.dtype)
    sweep(scene, drives, args.t_end, every=args.every, out=args.out, seeds=range(args.seeds))


def cmd_report(args) -> None:
    from sphjax import ensemble

    dirs = sorted(Path(args.out).glob("member_*"))
    stats = ensemble.summary(dirs, key=lambda m: m.params["pulse_amplitude"])
    steady, pulsed = stats["groups"]
    t = min(steady["t"][-1], pulsed["t"][-1])
    rows = {}
    for name in MEASURES:
        a, b = ([m[-1] for m in g["observables"][name]["members"]] for g in (steady, pulsed))
        rows[name] = {
            "steady": ensemble.interval(a),
            "pulsed": ensemble.interval(b),
            "pulsed_minus_steady": ensemble.difference(a, b),
        }
    firsts = {g["key"]: g.get("first_separation", {}).get("members") for g in (steady, pulsed)}
    out = {
        "re_mean": RE,
        "pulse": {"amplitude": AMPLITUDE, "period_s": PERIOD},
        "t_s": t,
        "members_per_drive": len(steady["members"]),
        "at_t": rows,
        "first_separation_s": {"steady": firsts[0.0], "pulsed": firsts[AMPLITUDE]},
    }
    (ROOT / "results" / "pulsatile_thrombus.json").write_text(json.dumps(out, indent=1) + "\n")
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
    r.add_argument("--out", default=str(OUT))
    r.set_defaults(func=cmd_run)
    s = sub.add_parser("report")
    s.add_argument("--out", default=str(OUT))
    s.set_defaults(func=cmd_report)
    args = ap.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
