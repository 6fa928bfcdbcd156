"""The paper's claims judged over an ensemble of seeds, with 95 % intervals.

    python experiments/ensembles.py run --root runs/ensembles/dx2 --seeds 8 --t-end 0.2
    python experiments/ensembles.py report --root runs/ensembles/dx2
    python experiments/ensembles.py report --root runs/ensembles/dx2 --pool results/ensemble_dx2.json
    python experiments/ensembles.py resolution --coarse runs/ensembles/dx2 --fine runs/ensembles/dx1 --at 0.05 0.1
    python experiments/ensembles.py keep --root runs/ensembles/dx1 --to results/ensembles/dx1
    python experiments/ensembles.py resolution --coarse results/ensembles/dx2_rerun --fine results/ensembles/dx2_inertia10 --labels present "inertia 10" --re 0.01 --window 0.1 0.2 --out results/inertia_equivalence.json
    python experiments/ensembles.py reobserve --root runs/ensembles/dx1 --seeds 4

``run`` runs every (Re, seed) of Re 0.01, 0.02, 0.03 as one task of a study
(``sphjax.analysis.ensemble.run``: a member per core of this machine, ``--workers N`` for fewer, or
on a Dask cluster with ``--scheduler ADDRESS``); the same command continues an interrupted
study from each member's newest snapshot and runs nothing already done, and more
``--seeds`` or a later ``--t-end`` extend it. A root of member runs made before run
directories had manifests, or a copy ``keep`` made, is adopted (``study.adopt``).
``report`` pools the member directories with ``sphjax.analysis.ensemble`` (and,
with ``--pool``, the members of statistics an earlier report saved, ``ensemble.merge``) and
writes the block ``ensemble.<tag>`` (default the root's name) of
``results/reproduce_paper.json`` (the verdicts, the density, the members drawn), the
statistics in ``results/ensemble_<tag>.json`` and the figures ``results/ensemble_<tag>.png``
and ``_members.png``: per Re and observable the mean and 95 % interval at each output, the window means with block-bootstrap
intervals, the first separation times and embolus sizes; and each of the paper's
statements as the difference of means between adjacent Re with its 95 % interval:
supported (every interval excludes 0 on the claimed side), contradicted (one excludes it
on the other side) or undecided. ``resolution`` compares two ensembles of the same Re at
two spacings (``resolution``) and writes results/ensemble_resolution.json; either side may
be the statistics file a ``report`` wrote, so that an ensemble whose run directories are
gone still serves (``--coarse results/ensemble_dx2_tension.json``). ``keep`` copies the
members' records and newest snapshots (``run`` continues from a copy, ``report`` pools it).
``reobserve`` measures the members' snapshots again (``sphjax.running.runner.reobserve``), so that
members run before a measure was added (``packing``) gain it where their snapshots are.
"""

from __future__ import annotations

import argparse
import functools
import json
import shutil
from pathlib import Path

import numpy as np
from common import PAPER_RE, RESULTS, TOL, panels, stored

from sphjax import scenes
from sphjax.analysis import ensemble
from sphjax.running import runner
from sphjax.state import FLUID

MEASURES = ("height", "robust_height", "thickness", "thrombus")  # each height measure, count
RESOLVED = ("thickness", "thrombus", "robust_height", "packing")  # compared between spacings
SNAPSHOT_RE = 0.03  # the Re of the resolution figure's snapshots
TIMES = (0.2, 0.6)
WINDOWS = ((0.1, 0.2), (0.5, 0.6))


def cmd_run(args) -> None:
    """Every member a task of one study (``sphjax.analysis.ensemble.run``), each member's line of
    ``ROOT/ensemble.json`` printed at the end."""
    scene = functools.partial(
        scenes.vessel,
        dx=args.dx,
        reserve_columns=args.reserve_columns,
        c0=args.c0,
        **({} if args.inertia == 1 else {"inertia": args.inertia}),
        **({} if not args.density_diffusion else {"density_diffusion": args.density_diffusion}),
    )
    done = ensemble.run(
        scene,
        re=args.re,
        seeds=range(args.first_seed, args.seeds),
        t_end=args.t_end,
        root=args.root,
        every=args.every,
        workers=args.workers,
        client=args.scheduler,
        adopt=True,  # this script's roots of before manifests, and the copies ``keep`` makes
    )
    for line in done.members:
        print(json.dumps(line), flush=True)


def verdict(rows: list[dict], sign: int = -1) -> str:
    """supported: every adjacent pair's interval excludes 0 on the claimed side;
    contradicted: some pair's excludes 0 on the other side; else undecided."""
    signs = [r["sign"] for r in rows]
    if rows and all(s == sign for s in signs):
        return "supported"
    return "contradicted" if any(s == -sign for s in signs) else "undecided"


def _pairs(groups: list[dict], values) -> list[dict]:
    """The difference of means (and its interval) between adjacent Re of ``values(g)``."""
    return [
        {"from": a["key"], "to": b["key"], **ensemble.difference(values(a), values(b))}
        for a, b in zip(groups, groups[1:], strict=False)
    ]


def _at(g: dict, name: str, t: float) -> list[float]:
    j = int(np.argmin(np.abs(np.asarray(g["t"]) - t)))
    return [m[j] for m in _members(g, name)]


def _window(g: dict, name: str, t0: float, t1: float) -> list[float]:
    """Each member's mean of ``name`` over t0..t1 (over its outputs with a value: NaN for
    none; no members where the ensemble does not record ``name``)."""
    t = np.asarray(g["t"])
    inside = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    values = [np.asarray(m, float)[inside] for m in _members(g, name)]
    return [float(np.nanmean(v)) if np.isfinite(v).any() else np.nan for v in values]


def _members(g: dict, name: str) -> list:
    """The members' series of ``name`` (none where the ensemble does not record it)."""
    return g["observables"].get(name, {"members": []})["members"]


def claims(stats: dict, reached: float) -> dict:
    """The paper's statements at 95 %: a thinner thrombus (each height measure, the
    thickness, the count) at higher Re at 0.2 and 0.6 s and as window means, an earlier
    first separation at higher Re, and a separated part at 0.6 s."""
    groups, out = stats["groups"], {}
    for name in MEASURES:
        for t in (t for t in TIMES if t <= reached + TOL):
            rows = _pairs(groups, lambda g, t=t, name=name: _at(g, name, t))
            out[f"{name}_lower_at_higher_re_{t:g}s"] = {"verdict": verdict(rows), "pairs": rows}
        for t0, t1 in (w for w in WINDOWS if w[1] <= reached + TOL):
            rows = _pairs(groups, lambda g, a=t0, b=t1, name=name: _window(g, name, a, b))
            key = f"{name}_lower_at_higher_re_{t0:g}_{t1:g}s_mean"
            out[key] = {"verdict": verdict(rows), "pairs": rows}

    def first(g):  # a member without a separation counts as separating when the runs end
        return [reached if v is None else v for v in g["first_separation"]["members"]]

    rows = _pairs(groups, first)
    out["earlier_separation_at_higher_re"] = {"verdict": verdict(rows), "pairs": rows}
    if reached >= 0.6 - TOL:
        share = {
            g["key"]: ensemble.interval([float(v > 0) for v in _at(g, "embolised", 0.6)])
            for g in groups
        }
        some = all(s["lo"] is not None and s["lo"] > 0 for s in share.values())
        out["separated_part_at_0.6s"] = {
            "verdict": "supported" if some else "undecided",
            "share_of_members": share,
        }
    return out


def density(dirs: list[Path]) -> dict:
    """The largest |rho / rho0 - 1| over every snapshot after t = 0, of plasma and of
    platelet particles apart (a platelet in the thrombus is pressed by its springs), per Re."""
    from sphjax.running import config, io

    out: dict = {}
    for d in dirs:
        scene = config.load(d / "scene.toml")
        re = float(f"{scene.params.inlet_velocity * scene.geometry.width / scene.fluid.nu:.6g}")
        worst = out.setdefault(re, {"plasma": 0.0, "platelets": 0.0, "snapshots": 0})
        for path in io.snapshot_files(d)[1:]:
            s = io.read_state(path)
            fluid, plate = np.asarray(s.kind) == FLUID, np.asarray(s.platelet)
            dev = np.abs(np.asarray(s.rho) / scene.fluid.rho0 - 1.0)
            for name, mask in (("plasma", fluid & ~plate), ("platelets", fluid & plate)):
                if mask.any():
                    worst[name] = max(worst[name], float(dev[mask].max()))
            worst["snapshots"] += 1
    return out


def _worst(a: dict, b: dict) -> dict:
    """Per Re the larger of two ``density`` results, their snapshots added."""
    out = {}
    for re in sorted(set(a) | set(b)):
        x, y = a.get(re, {}), b.get(re, {})
        out[re] = {k: max(x.get(k, 0.0), y.get(k, 0.0)) for k in ("plasma", "platelets")}
        out[re]["snapshots"] = x.get("snapshots", 0) + y.get("snapshots", 0)
    return out


def _median_member(g: dict) -> tuple[Path, int, int]:
    """The member of a group whose thrombus count at the last common output is the
    group's median (of those whose run directory is here, the nearest to it): its
    directory, its index and its rank by count."""
    final = [m[-1] for m in g["observables"]["thrombus"]["members"]]
    order = [int(k) for k in np.argsort(final)]
    here = [r for r, k in enumerate(order) if Path(g["members"][k]["dir"]).exists()]
    rank = min(here, key=lambda r: abs(r - len(final) // 2))
    return Path(g["members"][order[rank]]["dir"]), order[rank], rank


def representative(stats: dict, path: Path) -> list[str]:
    """The analogue of the paper's Figs. 1-2: per Re, the member whose thrombus count at
    the last common output is the median of its group (``_median_member``), at that output
    (named)."""
    from sphjax.analysis import plot
    from sphjax.numerics.lattice import layout
    from sphjax.running import config, io

    groups, chosen = stats["groups"], []
    with panels(path, len(groups), 1, figsize=(10, 2.6 * len(groups))) as (_, axes):
        for ax, g in zip(np.atleast_1d(axes), groups, strict=True):
            d, k, rank = _median_member(g)
            final = [m[-1] for m in g["observables"]["thrombus"]["members"]]
            state = io.last_state(d)
            scene = config.load(d / "scene.toml")
            title = (
                f"Re = {g['key']:g}, t = {float(state.t):.3g} s: {d.name} (seed {g['members'][k]['seed']}, "
                f"{rank + 1} of {len(final)} members by count: {final[k]:g} platelets in the thrombus)"
            )
            plot.snapshot(state, layout(scene), ax=ax, title=title)
            chosen.append(d.name)
    return chosen


def resolution_figure(sides: dict, path: Path, names=RESOLVED) -> Path:
    """The spacings side by side (``sides``: label -> statistics): per Re they share, a row
    of ``names``, each side's mean and 95 % band against time up to the time they share;
    and per side its median member at Re ``SNAPSHOT_RE`` (``_median_member``, where its run
    directory is here), at its snapshot nearest that time."""
    from sphjax.analysis import plot
    from sphjax.numerics.lattice import layout
    from sphjax.running import config, io, owned

    res = sorted(set.intersection(*({g["key"] for g in st["groups"]} for st in sides.values())))
    shown = [
        n
        for n in names
        if any(n in g["observables"] for st in sides.values() for g in st["groups"])
    ]
    fig = plot.plt.figure(figsize=(3.6 * len(shown), 2.8 * len(res) + 2.6 * len(sides)))
    grid = fig.add_gridspec(len(res) + len(sides), len(shown))
    scale = {"robust_height": 1e6, "thickness": 1e6}
    t_common = min(st["groups"][0]["t"][-1] for st in sides.values())
    for row, re in enumerate(res):
        for col, name in enumerate(shown):
            ax = fig.add_subplot(grid[row, col])
            for label, st in sides.items():
                g = next((g for g in st["groups"] if g["key"] == re), None)
                if g is None or name not in g["observables"]:
                    continue
                obs, f = g["observables"][name], scale.get(name, 1.0)
                t = np.asarray(g["t"])
                band = [
                    np.asarray([np.nan if v is None else v for v in obs[k]], float) * f
                    for k in ("lo", "hi")
                ]
                (line,) = ax.plot(
                    t,
                    np.asarray(obs["mean"], float) * f,
                    label=f"{label} (n = {len(g['members'])})",
                )
                ax.fill_between(t, *band, color=line.get_color(), alpha=0.25, lw=0)
            unit = " (µm)" if name in scale else ""
            ax.set(xlabel="t (s)", title=f"Re {re:g}: {name}{unit}", xlim=(0.0, t_common))
            if row == col == 0:
                ax.legend(fontsize=7)
    for row, (label, st) in enumerate(sides.items(), start=len(res)):
        ax = fig.add_subplot(grid[row, :])
        g = next((g for g in st["groups"] if g["key"] == SNAPSHOT_RE), st["groups"][-1])
        try:
            d, _, _ = _median_member(g)
        except ValueError:  # no member's run directory is here
            ax.set_axis_off()
            ax.set_title(f"{label}: no member's run directory is here")
            continue
        state = io.read_state(_snapshot_at(d, t_common))
        title = f"{label}, Re {g['key']:g}: {d.name} at t = {float(state.t):.3g} s (the median member by count)"
        plot.snapshot(state, layout(config.load(d / "scene.toml")), ax=ax, title=title)
    fig.tight_layout()
    owned.save_figure(fig, path, dpi=100)
    plot.plt.close(fig)
    return Path(path)


def _snapshot_at(d: Path, t: float) -> Path:
    """A member's snapshot nearest to time ``t`` (its newest where only that is kept)."""
    from sphjax.running import io

    files = io.snapshot_files(d)
    return min(files, key=lambda f: abs(float(io.read_state(f).t) - t))


KEPT = ("height", "robust_height", "thickness", "thrombus", "embolised", "largest_embolus")


def _kept(stats: dict) -> dict:
    """The statistics with the observables of ``KEPT`` only (the file stays small)."""
    groups = [
        {**g, "observables": {k: v for k, v in g["observables"].items() if k in KEPT}}
        for g in stats["groups"]
    ]
    return {**stats, "groups": groups}


def _rounded(tree):
    """Floats to 5 significant digits, through lists and dicts."""
    if isinstance(tree, float):
        return float(f"{tree:.5g}")
    if isinstance(tree, dict):
        return {k: _rounded(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_rounded(v) for v in tree]
    return tree


def members(root: Path, seeds: int | None = None, re: list[float] | None = None) -> list[Path]:
    """The member directories under ``root``; with ``seeds``, those of seeds 0..seeds-1 only
    (others may still be on their way); with ``re``, those of these Re only (the study's
    names, ``re<Re>_seed<k>``)."""
    dirs = sorted(d for d in root.iterdir() if (d / "observables.json").exists())
    if seeds is not None:
        dirs = [d for d in dirs if int(d.name.rsplit("_seed", 1)[1]) < seeds]
    if re is not None:
        dirs = [d for d in dirs if float(d.name[2:].rsplit("_seed", 1)[0]) in re]
    return dirs


def cmd_report(args) -> None:
    root = Path(args.root)
    tag = args.tag or root.name
    dirs = members(root, args.seeds)
    stats = ensemble.summary(dirs, windows=WINDOWS, block=4)
    pooled = [json.loads(Path(f).read_text()) for f in args.pool or ()]
    if pooled:  # members whose run directories are gone, from the statistics kept of them
        stats = ensemble.merge(*pooled, stats, windows=WINDOWS, block=4)
    path = RESULTS / "reproduce_paper.json"
    blocks = stored(path)
    worst = density(dirs)
    if pooled:  # with the densities the pooled members' report measured
        earlier = blocks.get("ensemble", {}).get(tag, {}).get("max_density_deviation", {})
        worst = _worst(worst, {float(k): v for k, v in earlier.items()})
    reached = min(g["t"][-1] for g in stats["groups"])
    block = {
        "root": str(root),
        "pooled": list(args.pool or ()),
        "members": sum(len(g["members"]) for g in stats["groups"]),
        "seeds_per_re": {g["key"]: len(g["members"]) for g in stats["groups"]},
        "t_reached_s": reached,
        "claims": claims(stats, reached),
        "max_density_deviation": worst,
        "statistics": f"results/ensemble_{tag}.json",
    }
    compact = json.dumps(_rounded(_kept(stats)), separators=(",", ":"))
    (RESULTS / f"ensemble_{tag}.json").write_text(compact + "\n")
    blocks.setdefault("ensemble", {})[tag] = block
    path.write_text(json.dumps(blocks, indent=1) + "\n")
    ensemble.figure(stats, RESULTS / f"ensemble_{tag}.png")
    block["representative"] = representative(stats, RESULTS / f"ensemble_{tag}_members.png")
    path.write_text(json.dumps(blocks, indent=1) + "\n")
    print(json.dumps({k: v["verdict"] for k, v in block["claims"].items()}, indent=1))


def _separated_by(g: dict, t: float) -> list[float]:
    """1 for a member whose first separation came by ``t``, else 0."""
    return [float(v is not None and v <= t + 1e-9) for v in g["first_separation"]["members"]]


MARGIN = 0.25  # the equivalence margin: a fraction of the coarse mean


def _compared(re: float, name: str, a: list, b: list) -> dict:
    """Fine minus coarse of one measure, ``a`` the coarse members' values, ``b`` the fine:
    "equivalent" where the whole 95 % interval lies within +-MARGIN of the coarse mean
    (an equivalence test: an interval that merely holds 0 says nothing about how large a
    difference it hides), "differs" where it excludes 0 with enough members
    (``ensemble.MIN_MEMBERS``) on each side, "no data" without two members a side, else
    "undecided" (``bound``: the margin, in the measure's units); ``members_needed``, the
    members a side that would decide it at the measured difference and spreads
    (``ensemble.members_needed``)."""
    d = ensemble.difference(a, b)
    coarse = ensemble.interval(a)
    bound = None if coarse["mean"] is None else MARGIN * abs(coarse["mean"])
    within = d["lo"] is not None and bound is not None and -bound <= d["lo"] <= d["hi"] <= bound
    verdict = "equivalent" if within else ("differs" if d["sign"] else "undecided")
    verdict = "no data" if d["diff"] is None else verdict
    plan = None if bound is None else ensemble.members_needed(a, b, bound)
    return {"re": re, "measure": name, "verdict": verdict, "bound": bound, **d} | {
        "coarse": coarse,
        "fine": ensemble.interval(b),
        "members_needed": plan,
    }


def _common(coarse: dict, fine: dict, t: float):
    """The (coarse, fine) groups of each Re that both ensembles hold to time ``t``."""
    fines = {g["key"]: g for g in fine["groups"]}
    for gc in coarse["groups"]:
        gf = fines.get(gc["key"])
        if gf is not None and min(gc["t"][-1], gf["t"][-1]) >= t - 1e-6:
            yield gc, gf


def resolution(coarse: dict, fine: dict, t: float) -> list[dict]:
    """Per Re that both ensembles hold, at the output nearest ``t``: each of ``RESOLVED``,
    the share of members separated by ``t`` and their first separation times, fine minus
    coarse with its 95 % interval (``_compared``)."""
    rows = []
    for gc, gf in _common(coarse, fine, t):
        for name in (*RESOLVED, "separated", "first_separation"):
            if name == "separated":
                a, b = _separated_by(gc, t), _separated_by(gf, t)
            elif name == "first_separation":  # over the members separated by t
                a, b = (
                    [v for v in g[name]["members"] if v is not None and v <= t] for g in (gc, gf)
                )
            else:
                a, b = _at(gc, name, t), _at(gf, name, t)
            rows.append(_compared(gc["key"], name, a, b))
    return rows


def resolution_window(coarse: dict, fine: dict, t0: float, t1: float) -> list[dict]:
    """As ``resolution`` for each of ``RESOLVED`` averaged per member over t0..t1 (one
    output is a noisy sample of a thrombus that breaks and re-forms)."""
    return [
        _compared(gc["key"], name, _window(gc, name, t0, t1), _window(gf, name, t0, t1))
        for gc, gf in _common(coarse, fine, t1)
        for name in RESOLVED
    ]


def _side(root: Path, seeds: int | None, re: list[float] | None = None) -> dict:
    """One side of a resolution check: the statistics of the member directories under
    ``root``, or those a report saved (``results/ensemble_<tag>.json``, whose run
    directories need not be here any more)."""
    if root.suffix == ".json":
        stats = json.loads(root.read_text())
        return {"stats": stats, "members": sum(len(g["members"]) for g in stats["groups"])}
    dirs = members(root, seeds, re)
    every = members(root, seeds)  # the stops of every Re, pooled or not
    return {"stats": ensemble.summary(dirs), "members": len(dirs), "stopped": stopped(every)}


def stopped(dirs: list[Path]) -> list[dict]:
    """The members a guard stopped before their end (``error.json``): where and why."""
    out = []
    for d in dirs:
        if (d / "error.json").exists():
            e = json.loads((d / "error.json").read_text())
            out.append({"member": d.name, **{k: e.get(k) for k in ("step", "t", "quantity")}})
    return out


def cmd_resolution(args) -> None:
    sides = {}
    for side, root, seeds in (
        ("coarse", args.coarse, args.coarse_seeds),
        ("fine", args.fine, args.fine_seeds),
    ):
        sides[side] = {"root": root, **_side(Path(root), seeds, args.re)}
    coarse, fine = sides["coarse"]["stats"], sides["fine"]["stats"]
    rows = [{"t": t, **r} for t in args.at for r in resolution(coarse, fine, t)]
    for t0, t1 in args.window or ():
        rows += [{"t": f"{t0:g}-{t1:g}", **r} for r in resolution_window(coarse, fine, t0, t1)]
    out = {
        "at_s": args.at,
        "windows_s": args.window or [],
        "what": args.what,
        **{f"{k}_root": v["root"] for k, v in sides.items()},
        **{f"{k}_members": v["members"] for k, v in sides.items()},
        **{f"{k}_stopped": v.get("stopped", []) for k, v in sides.items()},
        "rows": rows,
    }
    Path(args.out).write_text(json.dumps(_rounded(out), indent=1) + "\n")
    if args.figure:
        labels = dict(zip(("coarse", "fine"), args.labels, strict=True))
        resolution_figure({labels[k]: v["stats"] for k, v in sides.items()}, Path(args.figure))
    g = lambda v: "-" if v is None else f"{v:.4g}"  # noqa: E731
    for r in rows:
        print(
            f"t {r['t']} Re {r['re']:g} {r['measure']:16s} coarse {g(r['coarse']['mean'])} "
            f"(n {r['coarse']['n']}) fine {g(r['fine']['mean'])} (n {r['fine']['n']}) "
            f"diff {g(r['diff'])} ({g(r['lo'])}, {g(r['hi'])}) {r['verdict']} "
            f"(decided at {g(r['members_needed'])} a side)"
        )


def table(block: dict) -> str:
    """The verdicts as a markdown table: each statement, its verdict, and per adjacent pair
    of Re the difference of means with its 95 % interval."""
    unit = {"height": ("µm", 1e6), "robust_height": ("µm", 1e6), "thickness": ("µm", 1e6)}
    lines = ["| statement | verdict | difference of means (95 % interval) |", "|---|---|---|"]
    for key, claim in block["claims"].items():
        name = key.split("_lower")[0]
        u, f = unit.get(name, ("s" if "separation" in key else "platelets", 1.0))
        pairs = "; ".join(
            f"{p['from']:g} → {p['to']:g}: {f * p['diff']:+.3g} ({f * p['lo']:+.3g}, {f * p['hi']:+.3g}) {u}"
            for p in claim.get("pairs", [])
            if p["diff"] is not None
        )
        lines.append(f"| `{key}` | {claim['verdict']} | {pairs} |")
    return "\n".join(lines)


# what ``keep`` copies of a member besides its newest snapshot
RECORDS = ("observables.json", "events.json", "scene.toml", "scene.json", "setup.json", "wall.json")


def cmd_keep(args) -> None:
    """Copy each member's records and its newest snapshot from ``--root`` to ``--to``: what
    ``report`` pools and what ``run --root <to>`` continues from, small enough to commit,
    so that an ensemble outlives the machine it ran on."""
    root, dest = Path(args.root), Path(args.to)
    for d in members(root):
        kept = dest / d.name
        (kept / "snapshots").mkdir(parents=True, exist_ok=True)
        for name in RECORDS + ("error.json",):  # a member the guard stopped keeps why
            if (d / name).exists():
                shutil.copy2(d / name, kept / name)
        newest = max((d / "snapshots").glob("*.h5"))
        for old in (kept / "snapshots").glob("*.h5"):
            old.unlink()
        shutil.copy2(newest, kept / "snapshots" / newest.name)
        print(f"{kept}: records and {newest.name}")


def cmd_reobserve(args) -> None:
    for d in members(Path(args.root), args.seeds):
        rows = runner.reobserve(d)
        print(
            f"{d}: {sum(r.get('packing') is not None for r in rows)} of {len(rows)} rows measured"
        )


def cmd_table(args) -> None:
    block = json.loads((RESULTS / "reproduce_paper.json").read_text())["ensemble"][args.tag]
    print(f"{block['members']} members, to t = {block['t_reached_s']:.3g} s\n")
    print(table(block))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="verb", required=True)
    r = sub.add_parser("run")
    r.add_argument("--root", required=True)
    r.add_argument("--dx", type=float, default=2e-6)
    r.add_argument("--seeds", type=int, default=8)
    r.add_argument(
        "--first-seed", type=int, default=0, help="run seeds K..seeds-1 only (of the study)"
    )
    r.add_argument("--re", type=float, nargs="+", default=list(PAPER_RE))
    r.add_argument("--t-end", type=float, default=0.2)
    r.add_argument("--every", type=float, default=0.005)
    r.add_argument("--reserve-columns", type=int, default=3)
    r.add_argument("--c0", type=float, default=None, help="sound speed, m/s (reproduce_paper)")
    r.add_argument("--inertia", type=float, default=1.0, help="mass scaling (Numerics.inertia)")
    r.add_argument("--density-diffusion", type=float, default=0.0, help="delta-SPH's delta")
    r.add_argument(
        "--workers", type=int, default=None, help="processes here (default: a core each)"
    )
    r.add_argument("--scheduler", default=None, help="a Dask scheduler's address instead")
    r.set_defaults(func=cmd_run)
    s = sub.add_parser("report")
    s.add_argument("--root", required=True)
    s.add_argument("--tag", default=None)
    s.add_argument("--seeds", type=int, default=None, help="pool seeds 0..N-1 only")
    s.add_argument(
        "--pool",
        action="append",
        help="also pool the members of this saved statistics file (results/ensemble_<tag>.json)",
    )
    s.set_defaults(func=cmd_report)
    v = sub.add_parser("resolution", help="one ensemble against a finer one at a time")
    v.add_argument("--coarse", required=True, help="root of the dx = 2 um ensemble")
    v.add_argument("--fine", required=True, help="root of the dx = 1 um ensemble")
    v.add_argument("--at", type=float, nargs="+", default=[0.2], help="times compared, s")
    v.add_argument(
        "--window", type=float, nargs=2, action="append", help="also compare means over T0 T1, s"
    )
    v.add_argument("--coarse-seeds", type=int, default=None, help="pool seeds 0..N-1 only")
    v.add_argument("--re", type=float, nargs="+", default=None, help="pool these Re only")
    v.add_argument("--fine-seeds", type=int, default=None, help="pool seeds 0..N-1 only")
    v.add_argument(
        "--out", default=str(RESULTS / "ensemble_resolution.json"), help="the JSON written"
    )
    v.add_argument("--figure", help="also draw the sides' means and snapshots (PNG)")
    v.add_argument("--labels", nargs=2, default=["dx = 2 µm", "dx = 1 µm"], help="the sides' names")
    v.add_argument(
        "--what",
        default="fine minus coarse at fixed platelet number density (the default 8.8e10 / m^2)",
        help="what the comparison is, for the file",
    )
    v.set_defaults(func=cmd_resolution)
    k = sub.add_parser("keep", help="copy the members' records and newest snapshots")
    k.add_argument("--root", required=True)
    k.add_argument("--to", required=True, help="e.g. results/ensembles/<tag>")
    k.set_defaults(func=cmd_keep)
    o = sub.add_parser("reobserve", help="measure the members' snapshots again")
    o.add_argument("--root", required=True)
    o.add_argument("--seeds", type=int, default=None, help="seeds 0..N-1 only (finished ones)")
    o.set_defaults(func=cmd_reobserve)
    t = sub.add_parser("table", help="the verdicts of a reported block as markdown")
    t.add_argument("--tag", default="dx2")
    t.set_defaults(func=cmd_table)
    args = ap.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
