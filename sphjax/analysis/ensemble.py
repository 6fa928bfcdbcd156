"""Ensemble statistics: the thrombus as a stochastic process, judged over seeds.

Whether a platelet is caught depends on where the platelets happen to be, so one run is
one sample. ``summary(dirs)`` pools any run directories (a sweep's members, runs made on
other days or machines), groups them by Reynolds number (or any ``key``) and gives, for
every observable of ``sphjax.analysis.observables.thrombus`` at every output time, the member
values, their mean and a 95 % bootstrap confidence interval of the mean; the mean over a
time window with an interval from a block bootstrap (members resampled, and within each
member blocks of consecutive outputs, which keeps their correlation); and from the event
logs the first separation time of every member and every embolus size.

``run(scene, re=..., seeds=..., t_end=..., root=...)`` makes such an ensemble: every
member one task on Dask (``sphjax.running.study``, ``sphjax.running.cluster``), on the cores of this
machine or on a cluster, pooled by ``summary``.

Bootstrap (Efron & Tibshirani 1993): the percentile interval of the statistic over
``resamples`` resamplings with replacement, from a fixed generator seed so that the same
runs give the same interval. With fewer than 2 members there is no interval (None).
"""

from __future__ import annotations

import math
import os
import statistics
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sphjax.running import owned, reads

if TYPE_CHECKING:  # annotations only: importing the ensemble does not import JAX
    from sphjax.running.work import Limits
    from sphjax.scene import Scene

OBSERVABLES = (
    "height",
    "robust_height",
    "thickness",
    "footprint",
    "thrombus",
    "adhered",
    "activated",
    "linked",
    "embolised",
    "largest_embolus",
    "instant_height",
    "packing",
)
LEVEL = 0.95
MIN_MEMBERS = 5  # members per ensemble before a difference is called (``difference``)
RESAMPLES = 2000


def _outputs(rows: list[dict]) -> list[dict]:
    """The rows at distinct output times. A run made under the older schedule (the nearest
    step to each k every) and resumed under today's (every round(every / dt) steps) wrote
    its next output a few steps after the one it resumed from: that row, less than half an
    interval after the row before it, repeats an output time and is left out (the last row,
    a run's end, is kept)."""
    if len(rows) < 3:
        return rows
    t = np.array([r["t"] for r in rows])
    half = 0.5 * float(np.median(np.diff(t)))
    kept = [rows[0]]
    for k in range(1, len(rows)):
        if k == len(rows) - 1 or t[k] - kept[-1]["t"] >= half:
            kept.append(rows[k])
    return kept


class Member:
    """One run directory: its outputs (t and observables), events and parameters."""

    def __init__(self, directory):
        self.dir = Path(directory)
        self.rows = _outputs(reads.observables(self.dir / "observables.json", OBSERVABLES))
        stored = self.dir / "events.json"
        self.events = reads.events(stored)["events"] if stored.exists() else None
        self.scene = _scene(self.dir / "scene.toml")
        self.params, self.geometry = self.scene.params._asdict(), self.scene.geometry
        self.seed = None if self.scene.platelets is None else self.scene.platelets.seed
        self.nu = self.scene.fluid.nu

    @property
    def re(self) -> float:
        """U W / nu of the mean inlet velocity, to 6 significant digits (``reynolds``)."""
        return reynolds(self.scene)

    @property
    def t(self) -> np.ndarray:
        return np.array([r["t"] for r in self.rows])

    def series(self, name: str) -> np.ndarray:
        return np.array([r.get(name, np.nan) for r in self.rows], float)

    def first_separation(self) -> float | None:
        """The time of the first embolisation in the event log (None: none, or no log)."""
        times = [e["t"] for e in self.events or [] if e["kind"] == "embolisation"]
        return min(times) if times else None

    def emboli(self) -> list[int]:
        return [e["count"] for e in self.events or [] if e["kind"] == "embolisation"]


def reynolds(scene) -> float:
    """U W / nu of a scene's mean inlet velocity U and width W, to 6 significant digits."""
    u = float(scene.params.inlet_velocity) * scene.geometry.width / scene.fluid.nu
    return float(f"{u:.6g}")


def _scene(path: Path):
    """The scene a run of platelets was made of (its ``scene.toml``, ``sphjax.running.config``)."""
    from sphjax.running import config
    from sphjax.scene import SceneError

    try:
        scene = config.load(path)
    except SceneError as err:
        raise reads.refused(path, str(err)) from None
    if scene.platelets is None:
        raise SceneError(
            f"{path.parent} is a run of {scene.name} without platelets: ensemble statistics "
            f"are of the thrombus (runs of the vessel with platelets)"
        )
    return scene


def run_directories(paths: Sequence) -> list[Path]:
    """``paths`` as distinct run directories, else SceneError: each a directory with
    ``observables.json``, none named twice (the same run would count as two members)."""
    from sphjax.scene import SceneError

    dirs = [Path(p) for p in paths]
    missing = [str(d) for d in dirs if not (d / "observables.json").is_file()]
    if missing:
        raise SceneError(f"not run directories (no observables.json): {' '.join(missing)}")
    seen: dict[Path, Path] = {}
    for d in dirs:
        if d.resolve() in seen:
            raise SceneError(f"{d} and {seen[d.resolve()]} are the same run: name each run once")
        seen[d.resolve()] = d
    return dirs


def windows(values: Sequence[float]) -> list[tuple[float, float]]:
    """``--window T0 T1 [T0 T1 ...]`` as (t0, t1) pairs, each with t0 < t1."""
    from sphjax.scene import SceneError

    if len(values) % 2:
        raise SceneError("--window takes pairs T0 T1 (s)")
    pairs = list(zip(values[::2], values[1::2], strict=True))
    for t0, t1 in pairs:
        if not t0 < t1:
            raise SceneError(f"--window {t0:g} {t1:g} is empty or reversed: give T0 < T1 (s)")
    return pairs


def _same_scene(members: list[Member]) -> None:
    """Refuse members of different scenes (name or geometry): their statistics would mix
    different flows. They may differ in Re, seed and parameters."""
    from sphjax.scene import SceneError

    first = members[0]
    for m in members[1:]:
        if (m.scene.name, m.geometry) != (first.scene.name, first.geometry):
            raise SceneError(
                f"{m.dir} is a run of another scene than {first.dir} (its name or geometry "
                f"differs): pool runs of one scene"
            )


def _finite(values) -> np.ndarray:
    """The values that are numbers (None and NaN dropped)."""
    return np.asarray([x for x in values if x is not None and math.isfinite(x)], float)


def interval(values, level: float = LEVEL, resamples: int = RESAMPLES, seed: int = 0) -> dict:
    """Mean of ``values`` (NaN dropped) and the percentile bootstrap interval of the mean."""
    v = _finite(values)
    out = {"n": len(v), "mean": float(v.mean()) if len(v) else None, "lo": None, "hi": None}
    if len(v) >= 2:
        rng = np.random.default_rng(seed)
        means = v[rng.integers(0, len(v), (resamples, len(v)))].mean(1)
        out["lo"], out["hi"] = (float(q) for q in np.quantile(means, _tails(level)))
    return out


def difference(a, b, level: float = LEVEL, resamples: int = RESAMPLES, seed: int = 0) -> dict:
    """mean(b) - mean(a) of two independent ensembles, with the percentile interval from
    resampling each with replacement; ``sign`` is -1 or +1 where the interval excludes 0
    (the ensembles resolve the order), else 0, and 0 also while either ensemble has fewer
    than ``MIN_MEMBERS``: the interval of a few members is too narrow (for two normal
    ensembles of n members each, the 95 % interval held the true difference in 77 % of 300
    trials at n = 3, 84 % at 4, 89 % at 5, 90-92 % at 6-12)."""
    a, b = _finite(a), _finite(b)
    out = {"diff": None, "lo": None, "hi": None, "sign": 0, "n": [len(a), len(b)]}
    if len(a) < 2 or len(b) < 2:
        return out
    rng = np.random.default_rng(seed)
    draws = [v[rng.integers(0, len(v), (resamples, len(v)))].mean(1) for v in (a, b)]
    lo, hi = np.quantile(draws[1] - draws[0], _tails(level))
    out.update(diff=float(b.mean() - a.mean()), lo=float(lo), hi=float(hi))
    if min(len(a), len(b)) >= MIN_MEMBERS:
        out["sign"] = -1 if hi < 0 else (1 if lo > 0 else 0)
    return out


def members_needed(a, b, margin: float, level: float = LEVEL) -> int | None:
    """Members a side at which the interval of ``difference(a, b)`` would decide an
    equivalence test of bound ``margin``, were the measured difference D and per-member
    spreads s_a, s_b the true ones: n = ceil((z (s_a^2 + s_b^2)^(1/2) / |margin - |D||)^2),
    z the normal quantile of ``level``. Where |D| < margin the interval would then lie
    within +-margin (equivalent), where |D| > margin outside it (a difference larger than
    the margin). A projection, for planning an ensemble: an estimate of s from a few
    members is itself uncertain by about 1 / sqrt(2 (n - 1)). None without two members a
    side or where |D| = margin."""
    a, b = _finite(a), _finite(b)
    if len(a) < 2 or len(b) < 2:
        return None
    gap = abs(abs(margin) - abs(b.mean() - a.mean()))
    if gap == 0.0:
        return None
    z = statistics.NormalDist().inv_cdf(0.5 + 0.5 * level)
    spread = math.sqrt(a.var(ddof=1) + b.var(ddof=1))
    return max(2, math.ceil((z * spread / gap) ** 2))


def window_interval(
    series: np.ndarray,
    block: int,
    level: float = LEVEL,
    resamples: int = RESAMPLES,
    seed: int = 0,
) -> dict:
    """Mean over members and times of ``series`` (members x outputs of one window), with a
    moving-block bootstrap interval: members resampled, and in each a series of the same
    length made of random blocks of ``block`` consecutive outputs. Outputs without a value
    (NaN: a measure of a thrombus not there yet) are left out of the means, and members
    without any."""
    s = np.asarray(series, float)
    s = s[~np.all(np.isnan(s), 1)]
    m, n = s.shape
    mean = float(np.nanmean(s)) if m else None
    out = {"n": m, "outputs": n, "mean": mean, "lo": None, "hi": None}
    block = max(1, min(block, n))
    if m * n < 2:
        return out
    rng = np.random.default_rng(seed)
    starts = np.arange(n - block + 1)
    k = math.ceil(n / block)
    picks = rng.integers(0, m, (resamples, m))
    firsts = rng.choice(starts, (resamples, m, k))
    idx = (firsts[..., None] + np.arange(block)).reshape(resamples, m, -1)[..., :n]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a draw of outputs without values
        means = np.nanmean(s[picks[..., None], idx], (1, 2))
    out["lo"], out["hi"] = (float(q) for q in np.nanquantile(means, _tails(level)))
    return out


def _tails(level: float) -> tuple[float, float]:
    return (1 - level) / 2, 1 - (1 - level) / 2


def summary(
    dirs: Sequence,
    key: Callable[[Member], float] = lambda m: m.re,
    windows: Sequence[tuple[float, float]] = (),
    block: int = 4,
) -> dict:
    """Statistics of the runs in ``dirs``, grouped by ``key`` (default the Reynolds number).

    Per group: the members (directory, seed), the output times common to all, and for each
    observable the member values and mean / lo / hi at every time; the window means of
    ``windows`` ((t0, t1) pairs, s); the first separation time of each member (None if it
    had none; the interval is over those that had one) and every embolus size.
    """
    members = [Member(d) for d in dirs]
    _same_scene(members)
    groups: dict[float, list[Member]] = {}
    for m in members:
        groups.setdefault(key(m), []).append(m)
    return {
        "level": LEVEL,
        "groups": [_group(k, g, windows, block) for k, g in sorted(groups.items())],
    }


def _group(label, members: list[Member], windows, block: int) -> dict:
    from sphjax.scene import SceneError

    n = min(len(m.rows) for m in members)
    slack = same_times(members, n)
    for m in members[1:]:
        if np.any(np.abs(m.t[:n] - members[0].t[:n]) > slack):
            raise SceneError(
                f"{m.dir} was output at other times than {members[0].dir}: pool runs made "
                f"with the same output interval (every)"
            )
    series = {name: np.stack([m.series(name)[:n] for m in members]) for name in OBSERVABLES}
    info = [{"dir": str(m.dir), "seed": m.seed} for m in members]
    out = _statistics(label, info, members[0].t[:n], series, windows, block)
    if all(m.events is not None for m in members):
        out |= _separations([m.first_separation() for m in members])
        out["emboli"] = [size for m in members for size in m.emboli()]
    return out


def same_times(members: list[Member], n: int) -> np.ndarray:
    """How far apart the k-th outputs of ``members`` may lie and still be one output time:
    (k / 2 + 1) dt. The same interval ``every`` is output at the nearest step to each
    k every (runs made before ``runner.simulate`` scheduled them) or at every
    round(every / dt) steps; the two differ by less than half a step per output (and a
    step of rounding), while another interval drifts by whole steps within a few outputs."""
    dt = max(m.scene.dt for m in members)
    return (0.5 * np.arange(n) + 1.0) * dt + 1e-12


def _statistics(label, info: list[dict], t: np.ndarray, series: dict, windows, block) -> dict:
    """A group's statistics from its members' ``series`` (name -> members x outputs at
    ``t``): per observable the values and mean / lo / hi at every time, and the windows."""
    out = {"key": label, "members": info, "t": t.tolist(), "observables": {}, "windows": []}
    for name, values in series.items():
        if np.all(np.isnan(values)):
            continue
        stats = [interval(values[:, j]) for j in range(values.shape[1])]
        out["observables"][name] = {
            "members": values.tolist(),
            **{k: [s[k] for s in stats] for k in ("mean", "lo", "hi")},
        }
    for t0, t1 in windows:
        inside = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
        if not inside.any():  # the runs have not reached the window
            continue
        row = {"t0": t0, "t1": t1}
        for name, obs in out["observables"].items():
            row[name] = window_interval(np.asarray(obs["members"])[:, inside], block)
        out["windows"].append(row)
    return out


def _separations(firsts: list) -> dict:
    """The first separation time of each member (None: none) and their interval."""
    return {
        "first_separation": {"members": firsts, **interval(firsts)},
        "separated": sum(f is not None for f in firsts),
    }


def merge(*parts: dict, windows: Sequence[tuple[float, float]] = (), block: int = 4) -> dict:
    """The statistics of the union of the members of several ``summary`` results (a
    report's saved statistics and runs made since, say), group by group, as ``summary``
    gives them over all those runs: for the output times and observables that every part
    of a group holds, and the separations and emboli where every part has them (as each
    part saw them: a longer part's may lie beyond the common times)."""
    groups: dict[float, list[dict]] = {}
    for part in parts:
        for g in part["groups"]:
            groups.setdefault(g["key"], []).append(g)
    return {
        "level": LEVEL,
        "groups": [_merged(k, gs, windows, block) for k, gs in sorted(groups.items())],
    }


def _merged(label, gs: list[dict], windows, block: int) -> dict:
    n = min(len(g["t"]) for g in gs)
    t = np.asarray(gs[0]["t"][:n])
    for g in gs[1:]:
        if not np.allclose(g["t"][:n], t, rtol=1e-4, atol=1e-9):
            raise ValueError(f"the ensembles of {label} were output at other times: no merge")
    names = [k for k in OBSERVABLES if all(k in g["observables"] for g in gs)]
    series = {
        k: np.concatenate([np.asarray(g["observables"][k]["members"])[:, :n] for g in gs])
        for k in names
    }
    info = [m for g in gs for m in g["members"]]
    out = _statistics(label, info, t, series, windows, block)
    if all("first_separation" in g for g in gs):
        out |= _separations([f for g in gs for f in g["first_separation"]["members"]])
        out["emboli"] = [size for g in gs for size in g["emboli"]]
    return out


def figure(stats: dict, path, names=("robust_height", "thickness", "thrombus")) -> Path:
    """Mean and 95 % band against time per group for ``names``, and the distributions of
    first separation times and embolus sizes."""
    from sphjax.analysis.plot import plt

    panels = len(names) + 2
    fig, axes = plt.subplots(1, panels, figsize=(3.6 * panels, 3.4))
    scale = {"height": 1e6, "robust_height": 1e6, "thickness": 1e6, "footprint": 1e6}
    for g in stats["groups"]:
        t = np.asarray(g["t"])
        label = f"{g['key']:g} (n = {len(g['members'])})"
        for ax, name in zip(axes, names, strict=False):
            obs, f = g["observables"][name], scale.get(name, 1.0)
            mean = np.asarray(obs["mean"], float) * f
            lo = np.asarray([np.nan if v is None else v for v in obs["lo"]], float) * f
            hi = np.asarray([np.nan if v is None else v for v in obs["hi"]], float) * f
            (line,) = ax.plot(t, mean, label=label)
            ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.25, lw=0)
        firsts = [v for v in g.get("first_separation", {}).get("members", []) if v is not None]
        axes[-2].hist(firsts, bins=np.linspace(0.0, t[-1], 21), alpha=0.5, label=label)
        axes[-1].hist(g.get("emboli", []), bins=np.arange(0.5, 40.5), alpha=0.5, label=label)
    units = {n: " (µm)" for n in scale}
    for ax, name in zip(axes, names, strict=False):
        ax.set(xlabel="t (s)", title=f"{name}{units.get(name, '')}, mean and 95 % CI")
    axes[-2].set(xlabel="first separation (s)", title="first separation per member")
    axes[-1].set(xlabel="platelets", title="embolus sizes")
    axes[0].legend(fontsize=7, title="Re")
    fig.tight_layout()
    owned.save_figure(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)


class Study(NamedTuple):
    """What ``run`` did: the root, every member's line of its record, the statistics."""

    root: Path
    members: list[dict]
    statistics: dict | None  # ``summary`` of the members done (None: none is)


def run(
    scene: Scene | Callable[..., Scene],
    re: float | Sequence[float] | None = None,
    seeds: int | Sequence[int] = 1,
    *,
    t_end: float,
    root: str | os.PathLike,
    every: float | None = None,
    client: object = None,
    workers: int | None = None,
    limits: Limits | None = None,
    progress: bool = True,
    adopt: bool = False,
) -> Study:
    """Run every member of a study (``sphjax.running.study``: one per Re of ``re`` and seed of
    ``seeds``, each ``scene(re=Re)`` with that platelet seed, or a Scene with each seed) to
    ``t_end`` (s), outputs every ``every`` s, as one Dask task each, and pool those done
    with ``summary``.

    Where: ``client`` (a ``dask.distributed.Client``, a scheduler's address or a cluster
    object such as ``dask_jobqueue.SLURMCluster``), else a ``LocalCluster`` of ``workers``
    single-threaded processes, one per core by default (``sphjax.running.cluster``: how XLA's
    threads are set). Member ``re<Re>_seed<seed>`` is a run directory of ``root``, claimed
    as an ensemble; ``root/ensemble.json`` records each member's state. Everything is
    checked before anything is written (``study.plan``). A member that reached ``t_end``
    is not run again and one stopped part way resumes from its newest snapshot, so the same
    call made twice does only the missing work; one a guard stopped is recorded as failed
    and not run again. Ctrl-C cancels the tasks (every member stays resumable), records
    them as stopped and raises KeyboardInterrupt. With ``adopt``, member runs in ``root``
    written without a manifest (before manifests existed, or copied) are claimed and
    continued (``study.adopt``), else refused. Needs ``sphjax[cluster]`` (Dask).

    Args:
        scene: a function of ``re`` returning a Scene (``sphjax.scenes.vessel``), or a Scene.
        re: the Reynolds numbers, one group each (None with a Scene).
        seeds: the platelet seeds of each group, or their number (0..N-1).
        t_end: simulated time of every member, s.
        root: the study's directory, one run directory per member.
        every: output interval, s; default ``t_end``.
        client: where the tasks run: a Dask client, a scheduler's address or a cluster.
        workers: without ``client``, the local cluster's worker processes.
        limits: bounds on each member's work (``work.Limits``).
        progress: a bar over the members.
        adopt: claim member runs in ``root`` written without a manifest.

    Returns:
        ``Study``: the root, each member's line of ``ensemble.json`` (its state: done,
        failed with why, stopped) and the ``summary`` of those done (None if none is).

    Raises:
        SceneError: a bad argument, a root that is not this study's, or work past
            ``limits``; nothing is written.
        KeyboardInterrupt: Ctrl-C, after every member was recorded as stopped.
    """
    from sphjax.running import cluster, study

    found = study.members(scene, re, seeds)
    study.plan(found, t_end, root, every, limits, adopt)
    cluster.where(workers, client)  # before anything is written: Dask, the workers
    if adopt:
        study.adopt(root, found)
    root = study.claim(root, found)
    entries = study.read(root)
    todo = study.pending(found, root, t_end, every)
    for m in found:
        if study.finished(root / m.name, m.scene, t_end, every):
            entries[m.name] = study.entry(m, "done", t=study.reached(root / m.name))
    study.write(root, entries, t_end)
    if todo:
        with cluster.connect(workers, client) as connected:
            task = study.task(t_end, every, limits)
            _submit(connected, task, todo, root, entries, t_end, progress)
    lines = [entries[m.name] for m in found]
    done = [root / m.name for m in found if entries[m.name]["state"] == "done"]
    return Study(root, lines, summary(done) if done else None)


def _submit(client, task, todo: list, root: Path, entries: dict, t_end, progress: bool) -> None:
    """Run ``task`` for each member of ``todo`` on ``client``, recording each in ``entries``
    and ``ensemble.json`` as it ends, with a bar over them (and the dashboard's address)."""
    import sys

    from sphjax.running import cluster, runner, study

    link = cluster.dashboard(client)
    if link and progress:
        print(f"sphjax: the dashboard is at {link}", file=sys.stderr)
    for m in todo:
        entries[m.name] = study.entry(m, "running")
    study.write(root, entries, t_end)
    bar = runner.progress_bar(len(todo), 0, progress, "members", unit="member")
    try:
        for m, outcome in cluster.submit(client, task, root, todo):
            entries[m.name] = study.entry(m, **outcome)
            study.write(root, entries, t_end)
            bar.update(1)
    except KeyboardInterrupt:
        for m in todo:
            if entries[m.name]["state"] == "running":
                entries[m.name] = study.entry(m, "stopped")
        study.write(root, entries, t_end)
        raise
    finally:
        bar.close()
