"""Error against run time: Poiseuille and Couette for every integrator, kernel, correction
and precision.

    python experiments/bench_accuracy.py                  # everything (~25 min on 2 cores)
    python experiments/bench_accuracy.py --plot-only      # re-draw from the JSON

For each case, resolution (particles across the channel: the peer's 10, 20, 40, 80, and
for sphjax also 12, 14, 28, 56 between them), integrator ("kdk", "euler"),
kernel ("cubic" h = 1.3 dx, "wendland" h = 2 dx), Bonet-Kulasegaram correction (on, the
default, or off) and precision, the relative L2 error of u(y) against the series solution
at t = 0.1125 s, and the wall time of the stepping to get there (compilation and the first
step excluded, ``compile_s`` reports them; the comparison with the series solution is not
timed), the fastest of three runs from rest. float32 is run for the default settings only
(cubic, kdk, corrected).

The peer JAX-SPH (v0.1.0, its own Poiseuille case "pf": width 1, nu = 100, F = 1000, walls,
quintic kernel, semi-implicit Euler, float64) runs from its own virtual environment
(``--peer-python``, ``--peer-runner``) at the same resolutions and the same dimensionless
time nu t / width^2 (ours: nu = 1e-6 m^2/s, width = 1 mm, so its t_end = our t / 100); its
run time is its timed loop (its compile excluded likewise), the fastest of three likewise.

The ``comparison`` block of the JSON puts the two codes side by side, from the same run:
per particle-step at each resolution (sphjax's default settings: cubic, kdk, corrected,
float64; each
code's step timed as the difference of a long and a short loop, so that neither carries
its per-call overhead), and
for each error level JAX-SPH reaches, its wall time over sphjax's wall time to the same
error. sphjax's time is read off its Pareto front (the points no other setting beats in
both error and time), interpolated linearly in log error - log time between neighbouring
points of the front (``ratio``); ``ratio_step`` uses instead the fastest sphjax point that
is at least as accurate, a lower bound, and ``ratio_default`` the front of the default
settings alone.

Writes results/bench_accuracy.json and results/bench_accuracy.png.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import tempfile
from pathlib import Path

from common import panels, per_iteration

from sphjax import build, scenes
from sphjax.analysis.validate import validate

KERNELS = {"cubic": 1.3, "wendland": 2.0}
REPEATS = 3  # each code's wall time is the fastest of three runs from rest to t
DEFAULT = {"integrator": "kdk", "kernel": "cubic", "correction": True, "dtype": "float64"}
# every integrator, kernel and correction in float64; float32 for the default only
SETTINGS = [
    {"integrator": i, "kernel": k, "correction": c, "dtype": "float64"}
    for i in ("kdk", "euler")
    for k in KERNELS
    for c in (True, False)
] + [{**DEFAULT, "dtype": "float32"}]


def step_ms(case: str, resolution: int, **numerics) -> float:
    """ms per step as the difference of a long and a short loop, the way the peer's step is
    timed (per-call overhead and compilation cancel)."""
    sim = build(scenes.SCENES[case](resolution, **numerics))
    params = sim.params()
    carry = sim.init(params)
    wall, _ = per_iteration(lambda n: sim.advance(carry, params, n).state.x, 50, 450, 3)
    return 1e3 * wall


def ours(cases, resolutions, t, precisions):
    # one untimed run first: the process's one-time costs (imports, first host transfers)
    # would otherwise land in the first row's wall time
    validate(cases[0], resolutions[0], times=(0.1 * t,))
    for case in cases:
        for res in resolutions:
            for settings in SETTINGS:
                if settings["dtype"] not in precisions:
                    continue
                kernel = settings["kernel"]
                r = validate(
                    case, res, times=(t,), repeats=REPEATS, h_ratio=KERNELS[kernel], **settings
                )
                row = {
                    "code": "sphjax",
                    "case": case,
                    "resolution": res,
                    **settings,
                    "h_ratio": KERNELS[kernel],
                    "particles": r["particles"],
                    "steps": r["steps"],
                    "dt": r["dt"],
                    "t": r["errors"][-1]["t"],
                    "l2_rel": r["errors"][-1]["l2_rel"],
                    "wall_s": r["wall_s"],
                    "compile_s": r["compile_s"],
                    "ms_per_step": 1e3 * r["wall_s"] / max(r["steps"] - 1, 1),
                }
                row["us_per_particle_step"] = 1e3 * row["ms_per_step"] / row["particles"]
                if case == "poiseuille" and settings == DEFAULT:
                    ms = step_ms(case, res, h_ratio=KERNELS[kernel], **settings)
                    row["ms_per_step_loop_diff"] = ms
                print(json.dumps(row), flush=True)
                yield row


def peer(resolutions, t, python, runner):
    for res in resolutions:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "peer.json"
            cmd = [python, runner, "--dx", repr(1.0 / res), "--t-end", repr(t / 100.0)]
            cmd += ["--out-json", str(out), "--work-dir", tmp, "--repeats", str(REPEATS)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                print(f"peer failed at {res} across:\n{proc.stderr[-2000:]}", flush=True)
                continue
            rec = json.loads(out.read_text())[-1]
        row = {
            "code": "jax-sph 0.1.0",
            "case": "poiseuille",
            "resolution": res,
            "integrator": "semi-implicit euler",
            "kernel": "quintic",
            "dtype": "float64",
            "particles": rec["particles"],
            "steps": rec["steps"],
            "dt": rec["dt"] * 100.0,  # in our time units: t_ours = 100 t_peer
            "t": rec["t_end"] * 100.0,
            "l2_rel": rec["l2_rel"],
            "wall_s": rec["loop_s"],  # fastest of REPEATS timed loops from rest
            "wall_s_first": rec.get("loop_s_first"),
            "compile_s": rec["compile_s"],
            # difference of its timed loops (long - short run): compile and start-up cancel
            "ms_per_step": rec["ms_per_step_loop_diff"],
        }
        row["us_per_particle_step"] = 1e3 * row["ms_per_step"] / row["particles"]
        print(json.dumps(row), flush=True)
        yield row


def pareto(rows) -> list[dict]:
    """The points no other point beats in both wall time and error, fastest first."""
    front = []
    for r in sorted(rows, key=lambda r: r["wall_s"]):
        if not front or r["l2_rel"] < front[-1]["l2_rel"]:
            front.append(r)
    return front


def time_at_error(front: list[dict], err: float) -> float | None:
    """Wall time to ``err`` along the front (log-log), None if the front never gets there."""
    if err < front[-1]["l2_rel"]:
        return None
    if err >= front[0]["l2_rel"]:
        return front[0]["wall_s"]
    for fast, slow in zip(front, front[1:], strict=False):
        if slow["l2_rel"] <= err <= fast["l2_rel"]:
            s = math.log(err / fast["l2_rel"]) / math.log(slow["l2_rel"] / fast["l2_rel"])
            return fast["wall_s"] * (slow["wall_s"] / fast["wall_s"]) ** s
    raise AssertionError("unreachable: the front's errors decrease")


def comparison(rows) -> dict:
    """sphjax against the peer on Poiseuille: per particle-step and wall time at equal error."""
    ours = [r for r in rows if r["code"] == "sphjax" and r["case"] == "poiseuille"]
    theirs = [r for r in rows if r["code"] != "sphjax"]
    default = [r for r in ours if all(r[k] == v for k, v in DEFAULT.items())]
    per_step, at_error, front, front_default = [], [], pareto(ours), pareto(default)
    for p in sorted(theirs, key=lambda r: r["resolution"]):
        mine = [r for r in default if r["resolution"] == p["resolution"]]
        if mine:
            us = 1e3 * mine[0]["ms_per_step_loop_diff"] / mine[0]["particles"]
            per_step.append(
                {
                    "resolution": p["resolution"],
                    "particles": [mine[0]["particles"], p["particles"]],
                    "us_per_particle_step": [us, p["us_per_particle_step"]],
                    "ratio": p["us_per_particle_step"] / us,
                    "method": "both: difference of a long and a short timed loop",
                }
            )
        good = [r for r in ours if r["l2_rel"] <= p["l2_rel"]]
        if good:
            best = min(good, key=lambda r: r["wall_s"])
            mine_default = time_at_error(front_default, p["l2_rel"])
            at_error.append(
                {
                    "resolution": p["resolution"],
                    "peer_l2_rel": p["l2_rel"],
                    "peer_wall_s": p["wall_s"],
                    "sphjax_wall_s": time_at_error(front, p["l2_rel"]),
                    "ratio": p["wall_s"] / time_at_error(front, p["l2_rel"]),
                    "step_point": {
                        k: best[k] for k in ("resolution", "l2_rel", "wall_s", *DEFAULT)
                    },
                    "ratio_step": p["wall_s"] / best["wall_s"],
                    # the default settings alone (cubic, kdk, corrected, float64)
                    "sphjax_wall_s_default": mine_default,
                    "ratio_default": mine_default and p["wall_s"] / mine_default,
                }
            )
    return {"per_particle_step": per_step, "wall_time_at_error": at_error}


def plot(rows, path):
    with panels(path, 1, 2, figsize=(11, 4.5), sharey=True, dpi=120) as (_, axes):
        for ax, case in zip(axes, ("poiseuille", "couette"), strict=True):
            groups = {}
            for r in rows:
                if r["case"] != case:
                    continue
                if r["code"] == "sphjax":
                    plain = "" if r.get("correction", True) else " uncorrected"
                    key = f"sphjax {r['kernel']}{plain} {r['integrator']} {r['dtype']}"
                else:
                    key = r["code"]
                groups.setdefault(key, []).append(r)
            for key, rs in sorted(groups.items()):
                rs = sorted(rs, key=lambda r: r["resolution"])
                style = dict(marker="o", ms=4)
                if not key.startswith("sphjax"):
                    style = dict(marker="s", ms=5, color="k", lw=2)
                elif "float32" in key:
                    style["ls"] = ":"
                elif "uncorrected" in key:
                    style["ls"] = "--"
                ax.loglog([r["wall_s"] for r in rs], [r["l2_rel"] for r in rs], label=key, **style)
                for r in rs:
                    ax.annotate(str(r["resolution"]), (r["wall_s"], r["l2_rel"]), fontsize=6)
            ax.set_title(f"{case}, t = {rows[0]['t']:.4g} s (labels: particles across)")
            ax.set_xlabel("wall time to t (s), compile excluded")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        axes[0].set_ylabel("relative L2 error of u(y)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--resolutions", default="10,20,40,80", help="the peer's (particles across)")
    ap.add_argument(
        "--sphjax-resolutions",
        default="10,12,14,20,28,40,56,80",
        help="sphjax's: the peer's and points between them, so that its front is measured "
        "where the peer's error levels fall rather than interpolated across a factor of two",
    )
    ap.add_argument("--t", type=float, default=0.1125, help="physical time compared (s)")
    ap.add_argument("--cases", default="poiseuille,couette")
    ap.add_argument("--precisions", default="float64,float32")
    ap.add_argument("--peer-python", default="/work/peer/venv/bin/python")
    ap.add_argument("--peer-runner", default="/work/peer/run_peer.py")
    ap.add_argument("--no-peer", action="store_true")
    ap.add_argument("--plot-only", action="store_true")
    ap.add_argument("--out", default="results/bench_accuracy.json")
    a = ap.parse_args()
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if a.plot_only:
        rows = json.loads(out.read_text())["rows"]
    else:
        res = [int(r) for r in a.resolutions.split(",")]
        own = [int(r) for r in a.sphjax_resolutions.split(",")]
        rows = []
        meta = {"t": a.t, "resolutions": res, "sphjax_resolutions": own}

        def save():
            out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))

        for row in ours(a.cases.split(","), own, a.t, a.precisions.split(",")):
            rows.append(row)
            save()
        if not a.no_peer and "poiseuille" in a.cases:
            for row in peer(res, a.t, a.peer_python, a.peer_runner):
                rows.append(row)
                save()
    data = json.loads(out.read_text())
    data["comparison"] = comparison(rows)
    out.write_text(json.dumps(data, indent=1))
    print(json.dumps(data["comparison"], indent=1))
    plot(rows, out.with_suffix(".png"))
    print(f"wrote {out} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
