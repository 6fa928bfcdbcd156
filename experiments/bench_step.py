"""Cost of one time step: ms/step, us per particle-step, rebuild rate, split between passes.

    python experiments/bench_step.py [--quick] [--cases vessel,bodies,poiseuille,taylor-green,xla,skin,block]
    python experiments/bench_step.py --developed RUN/snapshots/000600000.h5  # adds that case
    python experiments/bench_step.py --cases bodies --rounds 6 --out results/bench_step_bodies.json
    python experiments/bench_step.py --per-simulated-second --rounds 4

ms/step is the difference of a long and a short run divided by the difference in steps, so
compilation and the per-call overhead cancel; each run is repeated and the fastest kept
(the machine is shared, and the fastest repeat is the least disturbed). ``cpu`` columns are
the process CPU time over the same runs (XLA may use both cores).

The split times each piece jitted on its own, on the same state, as a loop of that piece
alone: the fluid pair pass (with its boundary values), the platelet spring pass, the
per-step neighbour check (no rebuild) and one rebuild of each list. ``other`` is what the
step costs beyond those (the kicks, the drift, inflow recycling), amortising rebuilds at
the measured rate. The ``xla`` cases repeat the vessel and Poiseuille with the pair pass in
XLA (``pair_backend="xla"``) instead of the compiled kernel (``sphjax.numerics.native``, the
default). The ``developed`` case (with ``--developed``) starts instead from a snapshot of a run (``--developed``;
the scene is the run's ``scene.json``): a flow that has run for a while, with a grown
thrombus, rebuilds its lists at its own rate, not at the rate of the first steps from rest.
Writes results/bench_step.json. ``--per-simulated-second`` instead times the vessel with
platelets (Re 0.01) at dx = 2 and 1 um under each time-step scheme of ``SCHEMES`` in
alternation (``interleaved``), from a developed thrombus, and writes the block ``per_simulated_second`` of
results/bench_step.json: per dx and scheme the step's dt, ms/step and wall seconds per
simulated second, and on the scaled schemes' rows the ``speedup`` over the present one.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import jax
import numpy as np
from common import RESULTS, keep, per_iteration

import sphjax
from sphjax import scenes
from sphjax.numerics import backend
from sphjax.numerics.neighbors import pair_arrays
from sphjax.running import config, io


def loop(body, init):
    """jit(n -> n iterations of body starting from init); n is traced (one compile)."""
    return jax.jit(lambda n: jax.lax.fori_loop(0, n, lambda _, c: body(c), init))


def bench_scene(
    label: str, scene, n_short: int, n_long: int, repeats: int, with_split=True, state=None
) -> dict:
    """``state``: start from it (a snapshot) instead of the scene's initial state."""
    sim = sphjax.build(scene)
    params = sim.params()
    carry = sim.advance(sim.init(params, state=state), params, 2)
    pairs = carry.pairs
    parts = sim.parts

    # the whole step, through the runner (overflow and finiteness checks included)
    counts = {}

    def run(k):
        out = sim.advance(carry, params, k)
        counts[k] = int(out.pairs.rebuilds) - int(carry.pairs.rebuilds)
        return out.state.x

    step_wall, step_cpu = per_iteration(run, n_short, n_long, repeats)
    rebuild_rate = counts[n_long] / n_long  # rebuilds per step over the long run

    # the pieces, each alone on the same state
    s0, pp = carry.state, carry.platelet_pairs
    if not with_split:
        return summary(
            label, scene, sim, carry, params, n_long, step_wall, step_cpu, rebuild_rate, {}
        )
    split = {}
    # "+ 0 * carry" keeps each piece's inputs loop-variant, so XLA cannot hoist it
    fluid = loop(lambda s: parts.fluid_pass(s._replace(x=s.x + 0.0 * s.acc), pairs, params), s0)
    split["fluid_pass"] = per_iteration(fluid, 20, 20 + n_long // 2, repeats)
    check = loop(lambda p: parts.pair_fns.update(s0.x, p), pairs)
    split["neighbor_check"] = per_iteration(check, 20, 20 + n_long // 2, repeats)
    rebuild = loop(lambda p: parts.pair_fns.rebuild(s0.x + 0.0 * p.reference, p), pairs)
    split["rebuild"] = per_iteration(rebuild, 2, 2 + max(n_long // 20, 4), repeats)
    amortised = np.add(split["neighbor_check"], rebuild_rate * np.asarray(split["rebuild"]))
    if parts.platelet_fns is not None:
        pf = parts.platelet_fns

        def springs(c):
            acc, act = c
            a, act = pf.forces(s0._replace(x=s0.x + 0.0 * acc, activation=act), pp, params)
            return acc + a, act

        plate = loop(springs, (0.0 * s0.acc, s0.activation))
        split["platelet_pass"] = per_iteration(plate, 20, 20 + n_long // 2, repeats)
        pcheck = loop(lambda p: pf.update(s0.x, p, s0.platelet), pp)
        split["platelet_check"] = per_iteration(pcheck, 20, 20 + n_long // 2, repeats)
        prebuild = loop(lambda p: pf.rebuild(s0.x + 0.0 * p.reference[0], p, s0.platelet), pp)
        split["platelet_rebuild"] = per_iteration(prebuild, 2, 2 + max(n_long // 20, 4), repeats)
        amortised += np.add(
            split["platelet_check"], rebuild_rate * np.asarray(split["platelet_rebuild"])
        )
    passes = np.add(split["fluid_pass"], split.get("platelet_pass", (0.0, 0.0))) + amortised
    split["other"] = tuple(np.subtract((step_wall, step_cpu), passes))
    return summary(
        label, scene, sim, carry, params, n_long, step_wall, step_cpu, rebuild_rate, split
    )


def summary(label, scene, sim, carry, params, n_long, step_wall, step_cpu, rebuild_rate, split):
    n, (i, _) = sim.n_particles, pair_arrays(carry.pairs)
    real_pairs = int(np.sum(np.asarray(i) < n))
    last, _ = pair_arrays(sim.advance(carry, params, n_long).pairs)  # after the flow has moved
    fill = int(np.sum(np.asarray(last) < n)) / int(last.shape[0])
    row = {
        "case": label,
        "particles": n,
        "pairs": real_pairs,
        "pair_capacity": int(i.shape[0]),
        "inner_pairs": None
        if carry.pairs.i_in is None
        else int(np.sum(np.asarray(carry.pairs.i_in) < n)),
        "pair_fill_after_long_run": fill,
        "kernel": scene.numerics.kernel,
        "pair_pass": backend.choose(scene).name,
        "h_ratio": scene.numerics.h_ratio,
        "skin_dx": scene.numerics.skin,
        "dt": scene.dt,
        "ms_per_step": 1e3 * step_wall,
        "us_per_particle_step": 1e6 * step_wall / n,
        "cpu_ms_per_step": 1e3 * step_cpu,
        "steps_per_rebuild": (1.0 / rebuild_rate) if rebuild_rate > 0 else None,
        "split_ms": {k: 1e3 * v[0] for k, v in split.items()},
        "split_cpu_ms": {k: 1e3 * v[1] for k, v in split.items()},
        "split_cpu_fraction": {k: v[1] / step_cpu for k, v in split.items()},
    }
    print(
        f"{label:28s} N={n:6d} {row['ms_per_step']:8.3f} ms/step "
        f"{row['us_per_particle_step']:6.3f} us/particle-step  cpu {row['cpu_ms_per_step']:.3f} ms  "
        f"rebuild every {row['steps_per_rebuild'] or float('inf'):.0f} steps",
        flush=True,
    )
    if split:
        print(
            "    split cpu ms: " + ", ".join(f"{k} {v:.3f}" for k, v in row["split_cpu_ms"].items())
        )
    return row


def developed(snapshot: str):
    """The scene of the run a snapshot belongs to (RUN/snapshots/STEP.h5), and its state."""
    path = Path(snapshot)
    scene = config.from_dict(json.loads((path.parent.parent / "scene.json").read_text()))
    return scene, io.read_state(path)


def cases(which: set[str], snapshot: str | None = None):
    out = []
    if snapshot is not None:
        scene, state = developed(snapshot)
        t = float(state.t)
        out += [(f"vessel dx=1um, platelets, developed (t = {t:.3g} s)", scene, 40, 640, state)]
    if "vessel" in which:
        out += [
            ("vessel dx=1um, platelets", scenes.vessel(re=0.02), 40, 240),
            (
                "vessel dx=1um, no platelets",
                scenes.vessel(re=0.02, platelet_density=None),
                40,
                240,
            ),
        ]
    if "bodies" in which:  # the same placement seed: 2 x 2 bodies against one particle each
        out += [
            ("vessel dx=1um, platelet bodies 2x2", scenes.vessel(re=0.02), 40, 240),
            (
                "vessel dx=1um, one-particle platelets",
                scenes.vessel(re=0.02, platelet_area=0.0),
                40,
                240,
            ),
        ]
    if "poiseuille" in which:
        out += [(f"poiseuille {r} across", scenes.poiseuille(r), 50, 400) for r in (20, 40, 80)]
    if "taylor-green" in which:
        out += [(f"taylor-green {r}x{r}", scenes.taylor_green(r), 30, 200) for r in (32, 64, 128)]
    if (
        "xla" in which
    ):  # the same scenes with the pair pass in XLA (sphjax.numerics.native is the default)
        out += [
            (
                "vessel dx=1um, platelets, xla pass",
                scenes.vessel(re=0.02, pair_backend="xla"),
                40,
                240,
            ),
            (
                "vessel dx=1um, no platelets, xla pass",
                scenes.vessel(re=0.02, platelet_density=None, pair_backend="xla"),
                40,
                240,
            ),
        ]
        out += [
            (f"poiseuille {r} across, xla pass", scenes.poiseuille(r, pair_backend="xla"), 50, 400)
            for r in (20, 40, 80)
        ]
    if "skin" in which:  # the skin trades pair slots against rebuilds
        out += [
            (f"vessel dx=1um, platelets, skin {k} dx", scenes.vessel(re=0.02, skin=k), 40, 240)
            for k in (0.2, 0.3)
        ]
    if "block" in which:  # most pairs per block of the XLA pass (default 32768; 0 = all at once)
        out += [
            (
                f"vessel dx=1um, platelets, xla pass, pair_block {b}",
                scenes.vessel(re=0.02, pair_backend="xla", pair_block=b),
                40,
                240,
            )
            for b in (0, 4096, 16384)
        ]
    return out


SCHEMES = {  # the keywords of scenes.vessel that make each time-step scheme
    "present": {},
    "inertia 10, delta-SPH 0.1": {"inertia": 10.0, "density_diffusion": 0.1},
}


DEVELOPED = {  # a developed thrombus per dx (t = 0.2 s, Re 0.01, seed 0, the present scheme)
    2e-6: "ensembles/dx2_rerun/re0.01_seed0/snapshots/000328634.h5",
    1e-6: "ensembles/dx1_body/re0.01_seed0/snapshots/000657267.h5",
}


def per_simulated_second(rounds: int, repeats: int) -> list[dict]:
    """Wall seconds per simulated second of each scheme at each dx (``SCHEMES``), the
    schemes of one dx timed in alternation, each from the same developed state
    (``DEVELOPED``: from rest, a scaled inertia's flow starts s times slower and rebuilds
    its lists less often than it will)."""
    rows = []
    for dx in (2e-6, 1e-6):
        pair = [(name, scenes.vessel(re=0.01, dx=dx, **kw)) for name, kw in SCHEMES.items()]
        start = io.read_state(RESULTS / DEVELOPED[dx])
        timed = interleaved(pair, rounds, repeats, start)
        for (name, scene), ms in zip(pair, timed["ms_per_step"], strict=True):
            rows.append(
                {
                    "dx": dx,
                    "scheme": name,
                    "dt": scene.dt,
                    "ms_per_step": min(ms),
                    "s_per_simulated_s": min(ms) * 1e-3 / scene.dt,
                    "load_average_1min": timed["load_average_1min"],
                }
            )
        base = rows[-len(pair)]["s_per_simulated_s"]
        for r in rows[-len(pair) + 1 :]:
            r["speedup"] = base / r["s_per_simulated_s"]
    return rows


def interleaved(pair: list, rounds: int, repeats: int, state=None) -> dict:
    """ms/step of two cases measured in alternation, ``rounds`` times each (``per_iteration``
    of the runner, 10 -> 70 steps, fastest of ``repeats``): a load that changes while one
    case runs slows both alike, which two cases run one after the other do not share. The
    ratio is that of the fastest rounds, and the median of the per-round ratios. ``state``:
    both start from it instead of their initial states."""
    runs = []
    for _, scene, *_ in pair:
        sim = sphjax.build(scene)
        params = sim.params()
        carry = sim.advance(sim.init(params, state=state), params, 2)
        runs.append(lambda k, sim=sim, carry=carry, params=params: sim.advance(carry, params, k))
    ms = [[], []]
    for _ in range(rounds):
        for k, run in enumerate(runs):
            ms[k].append(1e3 * per_iteration(lambda n, run=run: run(n).state.x, 10, 70, repeats)[0])
    a, b = np.array(ms)
    return {
        "cases": [label for label, *_ in pair],
        "ms_per_step": [a.round(4).tolist(), b.round(4).tolist()],
        "ratio_fastest": float(a.min() / b.min()),
        "ratio_median": float(np.median(a / b)),
        "load_average_1min": os.getloadavg()[0],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", default="vessel,poiseuille,taylor-green,xla,skin,block")
    ap.add_argument("--quick", action="store_true", help="fewer steps and repeats (smoke test)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--developed", help="a run's snapshot: add the case that starts from it")
    ap.add_argument("--out", default="results/bench_step.json")
    ap.add_argument(
        "--rounds", type=int, default=0, help="bodies: also time the pair in alternation (rounds)"
    )
    ap.add_argument(
        "--per-simulated-second",
        action="store_true",
        help="time the vessel's schemes per simulated second (block per_simulated_second)",
    )
    a = ap.parse_args()
    if a.per_simulated_second:
        block = per_simulated_second(max(a.rounds, 1), 1 if a.quick else a.repeats)
        keep(a.out, {"per_simulated_second": block})
        for r in block:
            print(json.dumps(r))
        return
    rows = []
    meta = {
        "jax": jax.__version__,
        "device": jax.devices()[0].device_kind,
        "cpu_count": os.cpu_count(),
        "machine": platform.processor() or platform.machine(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "method": "difference of a long and a short run, fastest of repeats; compile excluded",
    }
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    for label, scene, n_short, n_long, *state in cases(set(a.cases.split(",")), a.developed):
        if a.quick:
            n_short, n_long = 5, 25
        repeats = 1 if a.quick else a.repeats
        split = not any(k in label for k in ("skin ", "block ", "xla pass"))
        rows.append(bench_scene(label, scene, n_short, n_long, repeats, split, *state))
        rows[-1]["load_average_1min"] = os.getloadavg()[0]
        keep(a.out, {"meta": meta, "rows": rows})
    if a.rounds and "bodies" in a.cases.split(","):
        pair = cases({"bodies"})
        meta["interleaved"] = interleaved(pair, a.rounds, 1 if a.quick else 12)
        keep(a.out, {"meta": meta, "rows": rows})
        print(json.dumps(meta["interleaved"], indent=1))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
