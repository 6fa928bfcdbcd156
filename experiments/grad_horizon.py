"""How far a gradient through the platelet springs agrees with finite differences, at the
paper's stiffness.

    PYTHONPATH=. python experiments/grad_horizon.py [--horizons 1000 3000 10000]
        [--seeds 0 1 2 3] [--widths 2.5e-7 5e-7] [--steps taper logistic]

Scene: the twin experiment's vessel (``experiments/twin.py``: 20 x 10 um,
dx = 2 um, 30 % platelets, Re = 0.05, dt = 5e-7 s, platelets on the injury from t = 0, the
thrombus counted from a platelet's first link) at the paper's K_ad = 9e9, K_ag = 4.5e9
1/s^2, d_ad = 3 um, one scene per placement seed. Loss: L = (h(T) / dx)^2, h the robust
height at the horizon T, the one a run reports (``fit.make_loss`` with one target 0). For each cutoff step, width w,
seed and horizon: the reverse-mode gradient in log parameters, g = theta dL/dtheta for
K_ad, K_ag and d_ad (``jax.value_and_grad`` of the loss, as ``fit`` takes it), and central
finite differences of the same loss, (L(theta (1 + e)) - L(theta (1 - e))) / 2e at
relative steps e = 1e-3 and 1e-4.

Cutoff steps: ``taper`` is ``platelets.taper``, the springs' own; ``logistic`` is the step
sigmoid((d - r) / w), put in its place for this script's runs only (with the springs in
XLA: the C++ kernel has the taper). One program per step, seed and horizon serves every
width (the scene is built for the widest). Writes results/grad_horizon.json and
results/grad_horizon.png (|g - FD| / |FD| against the horizon) and prints a table, as it
goes; ``--resume`` goes on with a results file (``--out``) that a stopped run left, and
``--replot`` summarises and plots an earlier one again.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from common import ROOT, panels, scaled
from twin import NAMES, PAPER, RE, SCENE

from sphjax import scenes
from sphjax.analysis import fit
from sphjax.numerics import backend, native
from sphjax.numerics.integrate import make_step
from sphjax.numerics.lattice import layout
from sphjax.physics import platelets
from sphjax.running.simulation import Simulation

STEPS_FD = (1e-3, 1e-4)


def logistic(r, d, width):
    """sigmoid((d - r) / w) in place of ``platelets.taper`` (the hard indicator at w = 0)."""
    soft = jax.nn.sigmoid((d - r) / jnp.where(width > 0, width, 1.0))
    return jnp.where(width > 0, soft, (r <= d).astype(r.dtype))


@contextlib.contextmanager
def cutoff_step(kind: str):
    """Within it, scenes are built and traced with the cutoff step ``kind``."""
    if kind == "taper":
        yield
        return
    saved = platelets.taper, backend.NATIVE
    platelets.taper = logistic
    backend.NATIVE = backend.NATIVE._replace(springs=lambda periodic, period, xla: xla)
    try:
        yield
    finally:
        platelets.taper, backend.NATIVE = saved


def fresh(scene) -> Simulation:
    """The scene's simulation built anew (``build`` keeps recent ones, with their springs):
    its springs are those of the cutoff step in force."""
    lay = layout(scene)
    return Simulation(scene, lay, make_step(scene, lay))


def programs(seed: int, n: int, widest: float, extra: int = 0):
    """(simulation, forward loss, value and gradient, compile time), compiled, for the
    vessel of ``seed`` over ``n`` steps, built for the width ``widest``, with ``extra`` pair
    slots per particle."""
    sim = fresh(scenes.vessel(re=RE, **{**SCENE, **PAPER, "smoothing": widest, "seed": seed}))
    loss = fit.make_loss(sim, [n * sim.scene.dt], [0.0], extra=extra)
    t0, p = time.perf_counter(), sim.params()
    forward = jax.jit(loss).lower(p).compile()
    value_and_grad = jax.jit(jax.value_and_grad(loss, has_aux=True)).lower(p).compile()
    return sim, forward, value_and_grad, time.perf_counter() - t0


def measure(sim, forward, value_and_grad, w: float) -> dict:
    """g and the finite differences at width ``w``; raises on a pair-list overflow."""
    p = sim.params(smoothing=w)
    t0 = time.perf_counter()
    (value, aux), g = jax.block_until_ready(value_and_grad(p))
    t_grad = time.perf_counter() - t0
    overflow = bool(aux.overflow)
    fd = {}
    t0 = time.perf_counter()
    for name in NAMES:
        for e in STEPS_FD:
            (plus, a), (minus, b) = forward(scaled(p, name, 1 + e)), forward(scaled(p, name, 1 - e))
            overflow |= bool(a.overflow) | bool(b.overflow)
            fd[f"{name}@{e:g}"] = (float(plus) - float(minus)) / (2 * e)
    if overflow:
        raise fit.PairOverflowError("a pair list overflowed")
    return {
        "loss": float(value),
        "height_um": float(aux.values[-1]) * 1e6,
        "grad_log": {k: float(getattr(g, k)) * float(getattr(p, k)) for k in NAMES},
        "fd_log": fd,
        "wall_s_gradient": t_grad,
        "wall_s_fd": time.perf_counter() - t0,
    }


def run_one(kind: str, seed: int, n: int, widths) -> list:
    """Rows for every width of one step, seed and horizon (one compiled program)."""
    with cutoff_step(kind):
        sim, forward, vg, t_compile = programs(seed, n, max(widths))
        assert (native.SPRINGS in forward.as_text()) is (kind == "taper" and native.available())
        try:
            found = [measure(sim, forward, vg, w) for w in widths]
        except fit.PairOverflowError:
            extra = fit.capacity(sim, sim.params(), n)
            sim, forward, vg, t_compile = programs(seed, n, max(widths), extra)
            found = [measure(sim, forward, vg, w) for w in widths]
    return [
        {"step": kind, "smoothing": w, "seed": seed, "steps": n, "wall_s_compile": t_compile} | row
        for w, row in zip(widths, found, strict=True)
    ]


def relative_error(row: dict, name: str, e: float) -> float:
    fd = row["fd_log"][f"{name}@{e:g}"]
    return abs(row["grad_log"][name] - fd) / max(abs(fd), 1e-300)


def summarise(rows: list) -> list:
    """Per step, width, horizon and parameter: g over the seeds (mean, std, signs), the
    median over seeds of |g - FD| / |FD| at each FD step and of |FD(1e-3) - FD(1e-4)| /
    |FD(1e-4)| (whether the finite differences themselves agree), and the seeds whose g is
    within 1 % of FD(1e-4) and of its sign."""
    out = []
    groups = sorted({(r["step"], r["smoothing"], r["steps"]) for r in rows})
    for kind, w, n in groups:
        members = [r for r in rows if (r["step"], r["smoothing"], r["steps"]) == (kind, w, n)]
        for name in NAMES:
            g = np.array([r["grad_log"][name] for r in members])
            fd = [np.array([r["fd_log"][f"{name}@{e:g}"] for r in members]) for e in STEPS_FD]
            out.append(
                {
                    "step": kind,
                    "smoothing": w,
                    "steps": n,
                    "param": name,
                    "seeds": len(members),
                    "grad_mean": float(g.mean()),
                    "grad_std": float(g.std(ddof=1)) if len(g) > 1 else 0.0,
                    "grad_positive": int(np.sum(g > 0)),
                    "fd_1e-4_mean": float(fd[1].mean()),
                    "fd_1e-4_positive": int(np.sum(fd[1] > 0)),
                    **{
                        f"median_rel_err_{e:g}": float(
                            np.median([relative_error(r, name, e) for r in members])
                        )
                        for e in STEPS_FD
                    },
                    "median_fd_disagreement": float(
                        np.median(np.abs(fd[0] - fd[1]) / np.maximum(np.abs(fd[1]), 1e-300))
                    ),
                    "within_1pct": int(sum(relative_error(r, name, 1e-4) <= 0.01 for r in members)),
                    "sign_as_fd": int(np.sum(np.sign(g) == np.sign(fd[1]))),
                }
            )
    return out


def table(summary: list) -> str:
    head = (
        "| step | w (um) | steps | param | g mean | g std | g > 0 | FD(1e-4) > 0 "
        "| err 1e-3 | err 1e-4 | FD 1e-3 vs 1e-4 | within 1 % | sign as FD |"
    )
    lines = [head, "|" + "---|" * 13]
    for s in summary:
        k = s["seeds"]
        lines.append(
            f"| {s['step']} | {s['smoothing'] * 1e6:g} | {s['steps']} | {s['param']} "
            f"| {s['grad_mean']:.3g} | {s['grad_std']:.3g} | {s['grad_positive']}/{k} "
            f"| {s['fd_1e-4_positive']}/{k} | {s['median_rel_err_0.001']:.2g} "
            f"| {s['median_rel_err_0.0001']:.2g} | {s['median_fd_disagreement']:.2g} "
            f"| {s['within_1pct']}/{k} | {s['sign_as_fd']}/{k} |"
        )
    return "\n".join(lines)


def plot(rows: list, path: Path):
    with panels(path, 1, len(NAMES), figsize=(11, 3.4), sharey=True) as (_, axes):
        keys = sorted({(r["step"], r["smoothing"]) for r in rows})
        for ax, name in zip(axes, NAMES, strict=True):
            for k, (kind, w) in enumerate(keys):
                mine = [r for r in rows if (r["step"], r["smoothing"]) == (kind, w)]
                ns = sorted({r["steps"] for r in mine})
                err = [[relative_error(r, name, 1e-4) for r in mine if r["steps"] == n] for n in ns]
                label = f"{kind}, w = {w * 1e6:g} um"
                (line,) = ax.loglog(ns, [np.median(e) for e in err], "-o", label=label)
                shift = 1.0 + 0.06 * (k - (len(keys) - 1) / 2)  # seeds side by side
                for n, e in zip(ns, err, strict=True):
                    ax.scatter([n * shift] * len(e), e, s=8, color=line.get_color(), alpha=0.5)
            ax.axhline(1.0, color="k", lw=0.5)
            ax.set_title(name)
            ax.set_xlabel("horizon (steps)")
        axes[0].set_ylabel("|reverse - FD(1e-4)| / |FD(1e-4)|")
        axes[0].legend(fontsize=7)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--horizons", type=int, nargs="+", default=[1000, 3000, 10000])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--widths", type=float, nargs="+", default=[2.5e-7, 5e-7])
    ap.add_argument("--steps", nargs="+", default=["taper", "logistic"])
    ap.add_argument("--out", default=str(ROOT / "results" / "grad_horizon.json"))
    ap.add_argument("--replot", action="store_true", help="summarise and plot --out again")
    ap.add_argument(
        "--resume", action="store_true", help="keep the runs in --out and make only the others"
    )
    args = ap.parse_args()
    out = Path(args.out)
    if args.replot:
        result = json.loads(out.read_text())
        result["summary"] = summarise(result["runs"])
        out.write_text(json.dumps(result, indent=1))
        print(table(result["summary"]))
        plot(result["runs"], out.with_suffix(".png"))
        return
    out.parent.mkdir(exist_ok=True)
    rows, t0 = [], time.perf_counter()
    if args.resume and out.exists():
        earlier = json.loads(out.read_text())
        rows, t0 = earlier["runs"], t0 - earlier["wall_s"]
    for n in args.horizons:
        for kind in args.steps:
            for seed in args.seeds:
                if any((r["step"], r["seed"], r["steps"]) == (kind, seed, n) for r in rows):
                    continue
                for row in run_one(kind, seed, n, args.widths):
                    rows.append(row)
                    print(json.dumps(row), flush=True)
                summary = summarise(rows)
                result = {
                    "scene": "vessel 20 x 10 um, dx 2 um, 30 % platelets, Re 0.05, dt 5e-7 s",
                    "params": PAPER,
                    "loss": "(h(T) / dx)^2, h = the robust height (fit.make_loss)",
                    "fd_steps": list(STEPS_FD),
                    "wall_s": time.perf_counter() - t0,
                    "summary": summary,
                    "runs": rows,
                }
                out.write_text(json.dumps(result, indent=1))
    print(table(summarise(rows)))
    plot(rows, out.with_suffix(".png"))


if __name__ == "__main__":
    main()
