"""Cost of the gradient against the forward run, and how the gradient behaves.

    PYTHONPATH=. python experiments/grad_bench.py [--horizons 1000 10000 100000]

Scene: a tiny vessel (20 um x 10 um, dx = 2 um, 249 particles, 30 % platelets, smoothing
0.2 um, K_ad = 9e8, K_ag = 4.5e8 1/s^2). Loss: L = (h(T) / dx)^2, h the robust thrombus
height at the horizon T (``fit.make_loss``). Each (mode, horizon) runs in its own process so that its
peak resident memory (ru_maxrss) is its own; XLA's compiled memory analysis (temporaries)
is recorded as well. Forward = the jitted loss; gradient = jitted value_and_grad of the
same loss (nested checkpointing, levels from ``gradients.auto_levels``: the fewest whose
carries fit in 256 MiB, or ``--budget`` MiB). Times are the least of ``--repeat`` calls (default 3) after
compilation (compiled ahead), wall and the process's CPU time. The gradient's process times
the forward run too, the two in turn, and the ratios are of those (the forward's own
process gives its memory): on a shared machine read the CPU-time ratio, and run with
XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" (one thread).
Horizons given to --memory-only are compiled, not run (XLA's temporaries only). Then, in
one process: the gradient norm (in log parameters) against the smoothing width
at 10,000 steps (at 1,000 the tiny vessel's robust height is still 0: no gradient). Writes
results/grad_bench.json.

    PYTHONPATH=. python experiments/grad_bench.py --vessel --horizons 1000 10000

The same forward and gradient runs on the paper's vessel (130 x 20 um, dx = 2 um, Re 0.02,
K_ad = 9e9, K_ag = 4.5e9, smoothing 0.2 um, the paper's rules: platelets on the injury from
t = 0, so a thrombus forms within the horizon; the thrombus from a platelet's first link):
block ``vessel`` of results/grad_bench.json (``--block``), whose rows of other horizons
are kept.

    PYTHONPATH=. python experiments/grad_bench.py --trace

Where the gradient's time goes on the paper's vessel, piece by piece (the pass, its
adjoint, the springs, theirs, the pair lists, the rest of the step in XLA forward and
backward), from a trace of each compiled thunk: results/grad_profile.json.
"""

from __future__ import annotations

import argparse
import gzip
import json
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
from common import ROOT, stored
from twin import NAMES

import sphjax
from sphjax.analysis import fit
from sphjax.numerics import gradients, native
from sphjax.numerics.neighbors import pair_arrays

MODES = ("forward", "gradient")


def scene(smoothing=2e-7, vessel=False):
    if vessel:  # the paper's vessel at its K and rules (platelets on the injury at t = 0)
        return sphjax.scenes.vessel(
            re=0.02, dx=2e-6, smoothing=smoothing, persist=0.0, paper_rules=True
        )
    return sphjax.scenes.vessel(
        length=20e-6,
        width=10e-6,
        injury_start=5e-6,
        injury_length=10e-6,
        dx=2e-6,
        dt=5e-7,
        platelet_fraction=0.3,
        paper_rules=True,
        smoothing=smoothing,
        K_ad=9e8,
        K_ag=4.5e8,
    )


def problem(n, sc, levels=None, extra=0):
    sim = sphjax.build(sc)
    return sim, sim.params(), fit.make_loss(sim, [n * sc.dt], [0.0], extra=extra, levels=levels)


def timed(fns, p, execute=True, repeat=1):
    """Each of ``fns`` compiled for ``p``: its last result, its (wall, CPU) seconds and its
    memory analysis. The calls take turns, ``repeat`` rounds of them, and each keeps its
    least time: a shared machine's speed drifts (a forward run of 10^4 steps of the paper's
    vessel took 3.8-7.1 CPU s in one hour here), and a slow spell then slows them alike."""
    compiled = [jax.jit(f).lower(p).compile() for f in fns]
    mems = [c.memory_analysis() for c in compiled]
    if not execute:
        return None, None, mems
    outs, best = [None] * len(fns), [(float("inf"), float("inf"))] * len(fns)
    for _ in range(repeat):
        for k, c in enumerate(compiled):
            t0, c0 = time.perf_counter(), time.process_time()
            outs[k] = jax.block_until_ready(c(p))
            took = (time.perf_counter() - t0, time.process_time() - c0)
            best[k] = (min(best[k][0], took[0]), min(best[k][1], took[1]))
    return outs, best, mems


def one(mode: str, n: int, vessel: bool = False, repeat: int = 1, budget: int = 256) -> dict:
    if mode.startswith("compile-"):
        # compiled memory only (XLA's buffer assignment), without running the horizon
        sim = sphjax.build(scene())
        p = sim.params()
        loss = fit.make_loss(sim, [n * sim.scene.dt], [0.0])  # lists as allocated at t = 0
        fn = loss if mode == "compile-forward" else jax.value_and_grad(loss, has_aux=True)
        _, _, (mem,) = timed([fn], p, execute=False)
        return {"mode": mode, "steps": n, "temp_bytes": int(mem.temp_size_in_bytes)}
    extra = 0
    while True:  # the run itself is the dry run; on overflow, size the lists by a dry run
        sc = scene(vessel=vessel)  # levels as a fit's carry (no event log) gets them
        carry = sphjax.build(sc).init()._replace(events=None)
        levels = gradients.auto_levels(n, gradients.carry_bytes(carry), budget << 20)
        sim, p, loss = problem(n, sc, levels, extra=extra)
        if mode == "forward":
            ((value, aux),), times, mems = timed([loss], p, repeat=repeat)
            grad = None
        else:  # the forward run in turn with it, in the same process: the ratio's base
            vg = jax.value_and_grad(loss, has_aux=True)
            (((value, aux), g), _), times, mems = timed([vg, loss], p, repeat=repeat)
            grad = {k: float(getattr(g, k)) * float(getattr(p, k)) for k in NAMES}
        if not bool(aux.overflow) or extra > 0:
            break
        extra = fit.capacity(sim, p, n)
    assert not bool(aux.overflow), "pair list overflow in the benchmark run"
    row = {
        "mode": mode,
        "steps": n,
        "particles": sim.n_particles,
        "wall_s": times[0][0],
        "cpu_s": times[0][1],
        "repeat": repeat,
        "loss": float(value),
        "height": float(aux.values[-1]),
        "temp_bytes": int(mems[0].temp_size_in_bytes),
        "levels": levels,
        "budget_mib": budget,
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    if grad is not None:
        row["forward_wall_s"], row["forward_cpu_s"] = times[1]
        row["grad_log"] = grad
        row["grad_norm"] = float(jnp.linalg.norm(jnp.asarray(list(grad.values()))))
        row["finite"] = all(map(jnp.isfinite, grad.values()))
    return row


def ratios_of(runs: list) -> list:
    """Gradient against forward at each horizon of ``runs``: time (the two timed in turn in
    the gradient's process), compiled temporaries and peak memory (their own processes)."""
    ratios = []
    for n in sorted({r["steps"] for r in runs}):
        f, g = (next(r for r in runs if r["steps"] == n and r["mode"] == m) for m in MODES)
        ratios.append(
            {
                "steps": n,
                "time_ratio": g["wall_s"] / g["forward_wall_s"],
                "cpu_ratio": g["cpu_s"] / g["forward_cpu_s"],
                "temp_ratio": g["temp_bytes"] / max(f["temp_bytes"], 1),
                "rss_ratio": g["peak_rss_bytes"] / f["peak_rss_bytes"],
                "grad_norm": g["grad_norm"],
            }
        )
        print(json.dumps(ratios[-1]), flush=True)
    return ratios


def smoothing_sweep(widths, n=10000) -> list:
    # one compiled gradient for every width: the pair lists are built for the widest
    _, p, loss = problem(n, scene(max(widths)))
    vg = jax.jit(jax.value_and_grad(lambda q: loss(q)[0]))
    rows = []
    for w in widths:
        q = p._replace(smoothing=jnp.asarray(w))
        value, g = vg(q)
        grad = {k: float(getattr(g, k)) * float(getattr(q, k)) for k in NAMES}
        norm = float(jnp.linalg.norm(jnp.asarray(list(grad.values()))))
        rows.append({"smoothing": w, "loss": float(value), "grad_log": grad, "grad_norm": norm})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def step_profile(n: int = 20, reps: int = 10) -> dict:
    """Single-threaded CPU ms per step: the forward step, its gradient with a checkpoint per
    step and with every step's intermediates stored, and the fluid and platelet passes
    alone, forward and forward + backward."""
    sim = sphjax.build(scene())
    p = sim.params()
    c0 = sim.init(p, None)

    def cpu_ms(fn, *args):
        jax.block_until_ready(fn(*args))
        t = time.process_time()
        for _ in range(reps):
            out = fn(*args)
        jax.block_until_ready(out)
        return (time.process_time() - t) / reps * 1e3

    def steps(step):
        def run(state, params):
            return gradients.plain(step, n)(c0._replace(state=state), params).state

        def loss(state, params):
            s = run(state, params)
            return jnp.sum(s.x**2) + jnp.sum(s.v**2)

        return run, jax.grad(loss, argnums=(0, 1), allow_int=True)

    def total(tree):
        return sum(jnp.sum(a**2) for a in jax.tree_util.tree_leaves(tree) if a.dtype.kind == "f")

    def with_grad(fn):
        return jax.jit(fn), jax.jit(jax.grad(lambda s, q: total(fn(s, q)), (0, 1), allow_int=True))

    run, grad_stored = steps(sim.parts.step)
    _, grad_ckpt = steps(jax.checkpoint(sim.parts.step))
    fl, fl_g = with_grad(lambda s, q: sim.parts.fluid_pass(s, c0.pairs, q))
    pl, pl_g = with_grad(lambda s, q: sim.parts.platelet_fns.forces(s, c0.platelet_pairs, q))
    args = (c0.state, p)
    out = {
        "step_forward": cpu_ms(jax.jit(run), *args) / n,
        "step_gradient_checkpointed": cpu_ms(jax.jit(grad_ckpt), *args) / n,
        "step_gradient_stored": cpu_ms(jax.jit(grad_stored), *args) / n,
        "fluid_pass_forward": cpu_ms(fl, *args),
        "fluid_pass_gradient": cpu_ms(fl_g, *args),
        "platelet_pass_forward": cpu_ms(pl, *args),
        "platelet_pass_gradient": cpu_ms(pl_g, *args),
        "fluid_pairs": int(pair_arrays(c0.pairs)[0].shape[0]),
        "platelet_pairs": int(c0.platelet_pairs.i.shape[0]),
    }
    print(json.dumps(out), flush=True)
    return out


PIECES = {
    native.TARGET: "pass",
    native.ADJOINT: "pass adjoint",
    native.SPRINGS: "springs",
    native.SPRINGS_ADJOINT: "springs adjoint",
    native.FIND_PAIRS: "pair lists",
}


def _pieces(hlo: str) -> dict:
    """Each instruction of a compiled module's text: the piece of the step it runs (the
    compiled kernels by their targets; the rest XLA's, its backward where jax named it a
    transpose)."""
    pieces = {}
    for line in hlo.splitlines():
        m = re.match(r"\s*(?:ROOT )?%?([\w.\-]+) = ", line)
        if m is None:
            continue
        target = re.search(r'custom_call_target="(\w+)"', line)
        op = re.search(r'op_name="([^"]*)"', line)
        if target and target.group(1) in PIECES:
            pieces[m.group(1)] = PIECES[target.group(1)]
        else:
            backward = op is not None and "transpose(" in op.group(1)
            pieces[m.group(1)] = "XLA backward" if backward else "XLA forward"
    return pieces


def trace_profile(n: int = 200) -> dict:
    """Where a gradient's time goes on the paper's vessel: a forward run and a gradient of
    ``n`` steps with a checkpoint per step (one level), each traced once by
    ``jax.profiler``, and every compiled thunk's time summed by the piece it runs
    (``_pieces``), in ms per step. Control flow (conditionals, loops) is left out: it holds
    thunks counted on their own."""
    sim, p, loss = problem(n, scene(vessel=True), levels=1)
    fns = {"forward": loss, "gradient": jax.value_and_grad(loss, has_aux=True)}
    out = {"scene": "the paper's vessel (grad_bench --vessel)", "steps": n, "levels": 1}
    for name, fn in fns.items():
        compiled = jax.jit(fn).lower(p).compile()
        pieces = _pieces(compiled.as_text())
        jax.block_until_ready(compiled(p))
        with tempfile.TemporaryDirectory() as tmp:
            with jax.profiler.trace(tmp, create_perfetto_trace=True):
                jax.block_until_ready(compiled(p))
            (trace,) = Path(tmp).rglob("perfetto_trace.json.gz")
            events = json.loads(gzip.decompress(trace.read_bytes()))["traceEvents"]
        ms = dict.fromkeys([*PIECES.values(), "XLA forward", "XLA backward"], 0.0)
        for e in events:
            op = e.get("args", {}).get("hlo_op")
            if e.get("ph") != "X" or op is None or op.startswith(("cond", "while", "call")):
                continue
            ms[pieces.get(op, "XLA forward")] += e["dur"] / 1e3 / n
        out[name] = {k: v for k, v in ms.items() if v > 0} | {"total": sum(ms.values())}
        print(name, json.dumps(out[name]), flush=True)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--horizons", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument(
        "--memory-only", type=int, nargs="*", default=[], help="horizons to compile, not run"
    )
    ap.add_argument("--one", nargs=2, default=None, help=argparse.SUPPRESS)
    ap.add_argument(
        "--step-profile",
        action="store_true",
        help="only the per-step profile of the gradient (results/grad_bench_step.json)",
    )
    ap.add_argument(
        "--trace",
        action="store_true",
        help="only where a gradient's time goes on the paper's vessel (results/grad_profile.json)",
    )
    ap.add_argument(
        "--vessel",
        action="store_true",
        help="the paper's vessel (130 x 20 um, dx = 2 um, Re 0.02, its K): block 'vessel'",
    )
    ap.add_argument(
        "--repeat", type=int, default=3, help="calls timed per run; the least time is kept"
    )
    ap.add_argument(
        "--budget",
        type=int,
        default=256,
        help="MiB of carries the checkpoint levels may hold (gradients.auto_levels)",
    )
    ap.add_argument("--block", default="vessel", help="the block --vessel writes")
    ap.add_argument("--out", default=str(ROOT / "results" / "grad_bench.json"))
    args = ap.parse_args()
    if args.step_profile:
        out = Path(args.out).with_name("grad_bench_step.json")
        out.write_text(json.dumps(step_profile(), indent=1))
        return
    if args.trace:
        out = Path(args.out).with_name("grad_profile.json")
        out.write_text(json.dumps(trace_profile(), indent=1))
        return
    if args.one:
        row = one(args.one[0], int(args.one[1]), args.vessel, args.repeat, args.budget)
        print("RESULT " + json.dumps(row))
        return
    runs, compiled = [], []
    for n, modes, rows in [(n, MODES, runs) for n in args.horizons] + [
        (n, ("compile-forward", "compile-gradient"), compiled) for n in args.memory_only
    ]:
        for mode in modes:
            proc = subprocess.run(
                [sys.executable, __file__, "--one", mode, str(n), "--repeat", str(args.repeat)]
                + ["--budget", str(args.budget)]
                + ["--vessel"] * args.vessel,
                capture_output=True,
                text=True,
                check=True,
            )
            line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")][-1]
            rows.append(json.loads(line[7:]))
            print(json.dumps(rows[-1]), flush=True)
    path = Path(args.out)
    path.parent.mkdir(exist_ok=True)
    if args.vessel:  # the horizons run now replace theirs; the others' rows are kept
        out = stored(path)
        earlier = out.get(args.block, {}).get("runs", [])
        kept = [r for r in earlier if r["steps"] not in args.horizons]
        runs = sorted(kept + runs, key=lambda r: (r["steps"], r["mode"] != "forward"))
        sc = scene(vessel=True)
        out[args.block] = {
            "scene": f"the paper's vessel 130 x 20 um, dx 2 um, Re 0.02, dt {sc.dt:.3g} s, "
            "K_ad 9e9, K_ag 4.5e9, smoothing 0.2 um, the paper's rules",
            "runs": runs,
            "ratios": ratios_of(runs),
        }
        path.write_text(json.dumps(out, indent=1))
        return
    ratios = ratios_of(runs)
    sweep = smoothing_sweep([4e-7, 2e-7, 1e-7, 5e-8, 2.5e-8])
    out = stored(path)  # keeps block "vessel"
    out |= {
        "scene": "vessel 20 x 10 um, dx 2 um, 249 particles, dt 5e-7 s",
        "runs": runs,
        "ratios": ratios,
        "compiled_only": compiled,
        "smoothing": sweep,
    }
    path.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
