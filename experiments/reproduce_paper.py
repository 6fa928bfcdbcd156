"""The paper's thrombus experiment (Sec. 5, Figs. 1-2): Re = 0.01, 0.02, 0.03 to t = 0.6 s.

    python experiments/reproduce_paper.py run --dx 2e-6 --root runs/reproduce_paper/dx2
    python experiments/reproduce_paper.py report --root runs/reproduce_paper/dx2

``run`` advances the three Reynolds numbers in one process, in turns of one output interval
(``--every``), writing a snapshot and the observables at each; an interrupted run leaves all
three at about the same time and continues from the newest snapshots with the same command. ``report`` reads the run
directories and writes, per resolution, a block of ``results/reproduce_paper.json``:
thrombus height at 0.2 s and 0.6 s and its mean over 0.1 s windows, the first separation
time, adhered counts, the vessel's occupancy and the park per snapshot, why a run stopped,
the simulated time reached and the wall time; and the analogues of the paper's Figs. 1 and 2
(Re 0.01 and 0.03 at 0.2 s and 0.6 s) and a figure of height against time.

Separation: an output at which some activated platelet in the vessel is no longer linked
to the injured wall by a chain of bonds (``observables.thrombus``). Outputs are every
``--every`` seconds, so a separation time is resolved to that interval.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np
from common import PAPER_RE, RESULTS, keep

from sphjax import scenes
from sphjax.analysis import events, plot
from sphjax.numerics.lattice import layout
from sphjax.running import config, io, rundir, runner
from sphjax.running.simulation import NonFiniteError, StarvedError, build
from sphjax.state import FLUID, RESERVE

TIMES = (0.2, 0.6)
WINDOW = 0.1  # s: heights are also averaged over windows this long (one output is noisy)


def scene_for(
    re: float,
    dx: float,
    dt: float | None,
    reserve_columns: int = 3,
    diffusion: float = 0.0,
    tau_act: float = 0.0,
    c0: float | None = None,
):
    return scenes.vessel(
        re=re,
        dx=dx,
        dt=dt,
        reserve_columns=reserve_columns,
        density_diffusion=diffusion,
        tau_act=tau_act,
        c0=c0,
    )


def run_dir(root: Path, re: float, seed: int | None = None) -> Path:
    return root / (f"re{re:g}" if seed is None else f"re{re:g}_seed{seed}")


class Run:
    """One Reynolds number (and platelet seed): its simulation, carry and output directory
    (restartable). Runs of one Re with other seeds may share ``sim``: the seed is data."""

    def __init__(self, re: float, setup: list, root: Path, seed: int | None = None, sim=None):
        self.re, self.scene, self.out = re, scene_for(re, *setup), run_dir(root, re, seed)
        if seed is not None:
            self.scene = self.scene.replace(
                platelets=dataclasses.replace(self.scene.platelets, seed=seed)
            )
        self.out.mkdir(parents=True, exist_ok=True)
        state = io.last_state(self.out)
        self.check_setup(state is not None, setup)
        self.sim = build(self.scene) if sim is None else sim
        self.params = self.sim.params()
        start = self.sim.initial_state(self.params, seed) if state is None else state
        self.carry = self.sim.init(self.params, start)
        series = self.out / "observables.json"
        self.rows = json.loads(series.read_text()) if state is not None and series.exists() else []
        self.rows = [r for r in self.rows if r["step"] <= int(self.carry.state.step)]
        log = self.out / "events.json"
        self.log = json.loads(log.read_text())["rows"] if state is not None and log.exists() else []
        self.log = [r for r in self.log if r["step"] <= int(self.carry.state.step)]
        if state is None:
            self.write()
        wall = self.out / "wall.json"
        self.wall = json.loads(wall.read_text()) if state is not None and wall.exists() else 0.0

    def check_setup(self, resuming: bool, setup: list) -> None:
        """Refuse to resume a run directory written with another scene."""
        path, text = self.out / "scene.json", rundir.scene_json(self.scene)
        if resuming and path.exists() and not rundir.same_scene(path, self.scene):
            raise SystemExit(
                f"{self.out} holds a run of another scene ({path}): resume it with the "
                f"options it was started with, or give another --root"
            )
        path.write_text(text)
        config.save(self.out / "scene.toml", self.scene)
        (self.out / "setup.json").write_text(json.dumps(setup))

    def write(self) -> None:
        s = self.carry.state
        if not self.rows or self.rows[-1]["step"] != int(s.step):
            self.rows.append(runner.observe(self.sim, s, self.params))
        io.write_snapshot(self.out, s, self.scene, runner.pressure(self.sim, s))
        (self.out / "observables.json").write_text(json.dumps(self.rows, indent=1))
        record = {"events": events.merged(self.log), "rows": self.log}
        (self.out / "events.json").write_text(json.dumps(record, indent=1))

    def advance_to(self, t: float) -> bool:
        """Step on to time t (False: the run is there already)."""
        n = round(t / self.scene.dt) - int(self.carry.state.step)
        if n <= 0:
            return False
        start = time.perf_counter()
        carry, new = self.sim.drain(self.sim.advance(self.carry, self.params, n))
        self.log += new
        self.carry = self.sim.refresh(carry)
        self.carry.state.x.block_until_ready()
        self.wall += time.perf_counter() - start
        self.write()
        (self.out / "wall.json").write_text(json.dumps(self.wall))
        return True


def round_robin(runs: list, stops, show) -> None:
    """Advance every run to each time of ``stops`` in turn, printing ``show(run)`` (a dict)
    after each advance; a run that fails stops alone (``stopped.json``), the others go on."""
    for t_stop in stops:
        for run in list(runs):
            try:
                if not run.advance_to(float(t_stop)):
                    continue  # a resumed run is past this output
            except (StarvedError, NonFiniteError) as err:
                (run.out / "stopped.json").write_text(json.dumps({"reason": str(err)}))
                print(f"{run.out} stopped: {err}", flush=True)
                runs.remove(run)
                continue
            print(json.dumps(show(run)), flush=True)


def cmd_run(args) -> None:
    """Advance the Reynolds numbers in turns of one output interval, in one process."""
    root = Path(args.root)
    setup = [args.dx, args.dt, args.reserve_columns, args.density_diffusion, 0.0, args.c0]
    runs = [Run(re, setup, root) for re in args.re]
    stops = np.arange(args.every, args.t_end + 0.5 * args.every, args.every)
    round_robin(
        list(runs),
        stops,
        lambda run: {"re": run.re, "dx": args.dx, "wall_s": round(run.wall, 1), **run.rows[-1]},
    )
    for run in runs:
        io.write_trajectory(run.out)


def at_time(rows: list[dict], t: float, dt: float) -> dict | None:
    """The output row at time t, or None if the run has not reached it."""
    best = min(rows, key=lambda r: abs(r["t"] - t))
    return best if abs(best["t"] - t) <= 0.5 * max(dt, 1e-12) + 1e-9 else None


def occupancy(out: Path, scene) -> list[dict]:
    """Per snapshot: fluid particles inside the vessel (away from its ends by one buffer
    depth), particles left in the park, and the closest approach of a plasma particle to a
    wall surface (in dx; 0.5 on the lattice). On the lattice the vessel count is fixed; a
    count that grows means particles crowd closer than the lattice, and the park drains."""
    g, dx = scene.geometry, scene.numerics.dx
    start, margin = g.buffer_layers * dx, g.buffer_layers * dx  # the vessel begins at the inlet
    y_lo = g.wall_layers * dx
    rows = []
    for f in io.snapshot_files(out):
        s = io.read_state(f)
        x, kind = np.asarray(s.x), np.asarray(s.kind)
        along = x[:, 0] - start
        inside = (kind == FLUID) & (along > margin) & (along < g.length - margin)
        y = x[(kind == FLUID) & ~np.asarray(s.platelet), 1] - y_lo
        rows.append(
            {
                "t": float(s.t),
                "vessel": int(inside.sum()),
                "park": int((kind == RESERVE).sum()),
                "plasma_wall_gap_dx": round(float(np.minimum(y, g.width - y).min() / dx), 4),
            }
        )
    return rows


def window_means(rows: list[dict], width: float, key: str = "height") -> dict:
    """Mean of a thrombus measure (um) over consecutive windows [k w, (k + 1) w) that the
    run covered completely, keyed by the window's end time."""
    t = np.array([r["t"] for r in rows])
    h = np.array([r.get(key, np.nan) for r in rows]) * 1e6
    out = {}
    for k in range(int(t[-1] / width + 1e-4)):  # a run to 0.6 s ends within dt of it
        inside = (t >= k * width - 1e-9) & (t < (k + 1) * width - 1e-9)
        out[f"{(k + 1) * width:.1f}s"] = round(float(h[inside].mean()), 3)
    return out


def stored_numerics(out: Path) -> dict:
    """The numerics a run directory was started with ({} if it predates scene.json)."""
    path = out / "scene.json"
    return json.loads(path.read_text())["numerics"] if path.exists() else {}


def summarise(root: Path, re: float) -> dict | None:
    out = run_dir(root, re)
    series = out / "observables.json"
    if not series.exists():
        return None
    rows = json.loads(series.read_text())
    scene = scene_for(re, *json.loads((out / "setup.json").read_text()))
    wall = json.loads((out / "wall.json").read_text()) if (out / "wall.json").exists() else 0.0
    every = rows[1]["t"] - rows[0]["t"] if len(rows) > 1 else 0.0
    sep = next((r for r in rows if r["embolised"] > 0), None)
    log = out / "events.json"
    emboli = []
    if log.exists():
        emboli = [e for e in json.loads(log.read_text())["events"] if e["kind"] == "embolisation"]
    entry = {
        "re": re,
        "inlet_velocity_m_s": float(scene.params.inlet_velocity),
        "dx_m": scene.numerics.dx,
        "dt_s": float(f"{rows[-1]['t'] / max(rows[-1]['step'], 1):.6g}"),  # the run's own
        "particles": len(layout(scene).x),
        "t_reached_s": rows[-1]["t"],
        "steps": rows[-1]["step"],
        "wall_s": round(wall, 1),
        "output_interval_s": every,
        "first_separation_s": None if sep is None else sep["t"],
        "first_separation_size": None if sep is None else sep["largest_embolus"],
        "embolisations": len(emboli),
        "first_embolisation": emboli[0] if emboli else None,
        "largest_embolisation": max((e["count"] for e in emboli), default=0),
        "max_adhered": max(r["adhered"] for r in rows),
        "reserve_columns": scene.geometry.reserve_columns,
        "density_diffusion": stored_numerics(out).get("density_diffusion", 0.0),
        "height_mean_um": window_means(rows, WINDOW),
        "robust_height_mean_um": window_means(rows, WINDOW, "robust_height"),
        "thickness_mean_um": window_means(rows, WINDOW, "thickness"),
        "occupancy": (occ := occupancy(out, scene)),
        "plasma_wall_gap_min_dx": min(r["plasma_wall_gap_dx"] for r in occ),
        "stopped": (
            json.loads((out / "stopped.json").read_text())["reason"]
            if (out / "stopped.json").exists()
            else None
        ),
        "final": rows[-1],
    }
    for t in TIMES:
        row = at_time(rows, t, every)
        key = f"{t:g}s"
        for name in ("height", "robust_height", "thickness"):
            value = None if row is None or name not in row else round(row[name] * 1e6, 3)
            entry[f"{name}_um_{key}"] = value
        entry[f"adhered_{key}"] = None if row is None else row["adhered"]
        entry[f"thrombus_{key}"] = None if row is None else row["thrombus"]
        entry[f"embolised_{key}"] = None if row is None else row["embolised"]
    return entry


def snapshot_at(out: Path, t: float):
    files = io.snapshot_files(out)
    states = [(abs(float(io.read_state(f).t) - t), f) for f in files]
    gap, f = min(states)
    return io.read_state(f) if gap < 1e-3 else None


def figures(root: Path, tag: str, entries: dict) -> list[str]:
    made = []
    for fig_no, re in ((1, 0.01), (2, 0.03)):
        out = run_dir(root, re)
        if not out.exists():
            continue
        scene = scene_for(re, *json.loads((out / "setup.json").read_text()))
        lay = layout(scene)
        fig, axes = plot.plt.subplots(2, 1, figsize=(10, 5.2))
        last = io.last_state(out)
        for ax, t, label in zip(axes, TIMES, "ab", strict=True):
            state, note = snapshot_at(out, t), ""
            if state is None and t == TIMES[0] and last is not None:
                state, note = last, f" (the last output: {t:g} s not reached)"
            if state is None:
                ax.set_title(f"({label}) t = {t:g} s: not reached")
                ax.axis("off")
                continue
            title = f"({label}) Re = {re:g}, t = {float(state.t):.3g} s{note}"
            plot.snapshot(state, lay, ax=ax, title=title)
        fig.tight_layout()
        path = RESULTS / f"reproduce_paper_{tag}_fig{fig_no}.png"
        fig.savefig(path, dpi=110)
        plot.plt.close(fig)
        made.append(path.name)
    fig, (ax, occ) = plot.plt.subplots(1, 2, figsize=(11, 4))
    for e in entries:
        rows = json.loads((run_dir(root, e["re"]) / "observables.json").read_text())
        ax = plot.series(rows, "height", None, "thrombus height (µm)", 1e6, f"Re = {e['re']:g}", ax)
        o = e["occupancy"]
        occ.plot([r["t"] for r in o], [r["vessel"] for r in o], label=f"Re = {e['re']:g}")
    ax.set_title(f"thrombus height, dx = {entries[0]['dx_m'] * 1e6:g} um")
    occ.set(xlabel="t (s)", ylabel="fluid particles inside the vessel")
    occ.set_title("vessel occupancy (fixed on the lattice)")
    occ.legend()
    path = RESULTS / f"reproduce_paper_{tag}_height.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plot.plt.close(fig)
    made.append(path.name)
    return made


def decreasing(values) -> bool:
    return bool(np.all(np.diff(np.asarray(values, float)) < 0))


def claims(entries: list[dict]) -> dict:
    """The paper's two claims, judged on the numbers (None where the runs cannot say).

    A run without a separation counts as separating later than any run that has one, if it
    reached at least as far in time; with no separation in any run the claim is undecided.
    One Reynolds number alone decides nothing (an empty dict).
    """
    by_re = sorted(entries, key=lambda e: e["re"])
    out = {}
    if len(by_re) < 2:
        return out
    for t in TIMES:
        h = [e[f"height_um_{t:g}s"] for e in by_re]
        out[f"thinner_at_higher_re_{t:g}s"] = None if None in h else decreasing(h)
        h = [e.get(f"thickness_um_{t:g}s") for e in by_re]
        out[f"thickness_smaller_at_higher_re_{t:g}s"] = None if None in h else decreasing(h)
    # separation: the earlier of the first output with a separated platelet and the event
    # log's first embolisation (a log that began when a run was resumed misses earlier ones)
    sep = []
    for e in by_re:
        seen = [e["first_separation_s"], (e.get("first_embolisation") or {}).get("t")]
        seen = [t for t in seen if t is not None]
        sep.append(min(seen) if seen else None)
    reached = min(e["t_reached_s"] for e in by_re)
    late = [e["t_reached_s"] for s, e in zip(sep, by_re, strict=True) if s is None]
    if len(late) > 1 or (late and min(late) < max(s for s in sep if s is not None)):
        out["earlier_separation_at_higher_re"] = None
    else:
        out["earlier_separation_at_higher_re"] = decreasing(
            [np.inf if s is None else s for s in sep]
        )
    out["compared_up_to_s"] = reached
    common = set.intersection(*(set(e["height_mean_um"]) for e in by_re))
    out["thinner_at_higher_re_window_means"] = {
        w: decreasing([e["height_mean_um"][w] for e in by_re]) for w in sorted(common)
    }
    if all("at_common_time" in e for e in by_re):
        h = [e["at_common_time"]["height"] for e in by_re]
        out["thinner_at_higher_re_at_common_time"] = decreasing(h)
    return out


def cmd_report(args) -> None:
    root = Path(args.root)
    tag = args.tag or root.name
    entries = [e for e in (summarise(root, re) for re in PAPER_RE) if e is not None]
    common = min(e["t_reached_s"] for e in entries)  # the latest output all runs reached
    for e in entries:
        rows = json.loads((run_dir(root, e["re"]) / "observables.json").read_text())
        e["at_common_time"] = at_time(rows, common, e["output_interval_s"])
    block = {
        "root": str(root),
        "common_time_s": common,
        "runs": entries,
        "claims": claims(entries),
        "figures": figures(root, tag, entries),
    }
    keep(RESULTS / "reproduce_paper.json", {tag: block})
    print(json.dumps(block, indent=1))


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--dx", type=float, default=1e-6)
    r.add_argument(
        "--dt",
        type=float,
        default=None,
        help="default: the largest stable one (the paper's 5e-7 at dx = 1 um needs --c0 0.95)",
    )
    r.add_argument(
        "--c0",
        type=float,
        default=None,
        help="sound speed, m/s (default: from the flow and the springs; a run made under "
        "an earlier rule continues with the c0 in its scene.toml's [resolved])",
    )
    r.add_argument("--t-end", type=float, default=0.6)
    r.add_argument(
        "--density-diffusion",
        type=float,
        default=0.0,
        help="delta of the density diffusion term (scenes.vessel); default 0",
    )
    r.add_argument("--every", type=float, default=0.005, help="output interval, s")
    r.add_argument("--re", type=float, nargs="+", default=list(PAPER_RE))
    r.add_argument(
        "--reserve-columns",
        type=int,
        default=3,
        help="parked columns beyond the outlet (raise it if a run stops with the park dry)",
    )
    r.add_argument("--root", required=True)
    r.set_defaults(func=cmd_run)
    s = sub.add_parser("report")
    s.add_argument("--root", required=True)
    s.add_argument(
        "--tag", default=None, help="key in results/reproduce_paper.json (default: root name)"
    )
    s.set_defaults(func=cmd_report)
    args = p.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
