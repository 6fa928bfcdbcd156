"""Ensemble statistics on hand-built run directories with known answers."""

import json

import numpy as np
import pytest

from sphjax import scenes
from sphjax.analysis import ensemble
from sphjax.running import config


def _member(root, name, re, seed, heights, separations=()):
    d = root / name
    d.mkdir()
    scene = scenes.vessel(re=re, dx=2e-6, dt=None, seed=seed)
    config.save(d / "scene.toml", scene)
    rows = [
        {"t": 0.01 * k, "step": k, "height": h, "thrombus": 10 * k} for k, h in enumerate(heights)
    ]
    (d / "observables.json").write_text(json.dumps(rows))
    events = [
        {"kind": "embolisation", "t": t, "count": 3, "step": 1, "x": 0, "y": 0} for t in separations
    ]
    (d / "events.json").write_text(json.dumps({"events": events, "rows": []}))
    return d


def test_groups_means_and_intervals(tmp_path):
    dirs = [
        _member(tmp_path, "a", 0.01, 0, [0.0, 1.0, 2.0], [0.02]),
        _member(tmp_path, "b", 0.01, 1, [0.0, 3.0, 4.0]),
        _member(tmp_path, "c", 0.03, 0, [0.0, 5.0, 5.0], [0.015, 0.02]),
    ]
    stats = ensemble.summary(dirs, windows=[(0.01, 0.02)], block=1)
    low, high = stats["groups"]
    assert low["key"] == 0.01 and high["key"] == 0.03
    h = low["observables"]["height"]
    assert h["mean"] == [0.0, 2.0, 3.0]
    assert h["lo"][1] >= 1.0 and h["hi"][1] <= 3.0 and h["lo"][1] < 2.0 < h["hi"][1]
    assert h["lo"][0] == h["hi"][0] == 0.0  # identical members: no spread
    assert high["observables"]["height"]["lo"] == [None] * 3  # one member: no interval
    assert low["first_separation"]["members"] == [0.02, None] and low["separated"] == 1
    assert high["first_separation"]["mean"] == 0.015 and high["emboli"] == [3, 3]
    window = low["windows"][0]["height"]
    assert window["mean"] == pytest.approx(2.5) and window["outputs"] == 2
    assert 1.0 <= window["lo"] < 2.5 < window["hi"] <= 4.0


def test_merged_statistics_are_those_of_all_the_runs(tmp_path):
    dirs = [
        _member(tmp_path, "a", 0.01, 0, [0.0, 1.0, 2.0], [0.02]),
        _member(tmp_path, "b", 0.01, 1, [0.0, 3.0, 4.0]),
        _member(tmp_path, "c", 0.03, 0, [0.0, 5.0, 5.0], [0.015, 0.02]),
        _member(tmp_path, "d", 0.01, 2, [0.0, 2.0, 9.0, 9.0], [0.01]),
    ]
    kw = dict(windows=[(0.01, 0.02)], block=1)
    saved = json.loads(json.dumps(ensemble.summary(dirs[:3], **kw)))  # as a report keeps it
    merged = ensemble.merge(saved, ensemble.summary(dirs[3:], **kw), **kw)
    assert merged == ensemble.summary(dirs, **kw)  # d's fourth output is beyond a's and b's
    low = merged["groups"][0]
    assert low["observables"]["height"]["mean"] == [0.0, 2.0, 5.0]
    assert low["first_separation"]["members"] == [0.02, None, 0.01] and low["emboli"] == [3, 3]
    late = ensemble.summary([_member(tmp_path, "e", 0.01, 3, [0.0, 1.0], [])])
    late["groups"][0]["t"] = [0.0, 0.02]
    with pytest.raises(ValueError, match="other times"):
        ensemble.merge(saved, late)


def test_two_schedules_of_one_output_interval_pool_and_another_interval_does_not(tmp_path):
    """Runs made before ``runner.simulate`` output at the nearest step to each k every, it
    outputs every round(every / dt) steps: the same output times within half a step per
    output, pooled; a run output 2 % more often is refused."""
    from sphjax.scene import SceneError

    dt = scenes.vessel(re=0.01, dx=2e-6, dt=None).dt
    every = 1000.4 * dt  # a fraction of a step over a whole number: the schedules drift
    nearest = [round(k * every / dt) for k in range(40)]
    whole = [k * round(every / dt) for k in range(40)]
    assert max(abs(a - b) for a, b in zip(nearest, whole, strict=True)) >= 15  # steps apart

    def run(name, seed, steps):
        d = _member(tmp_path, name, 0.01, seed, [0.0] * len(steps))
        rows = [{"t": n * dt, "step": n, "height": 0.0, "thrombus": 0} for n in steps]
        (d / "observables.json").write_text(json.dumps(rows))
        return d

    pooled = ensemble.summary([run("old", 0, nearest), run("new", 1, whole)])
    assert len(pooled["groups"][0]["members"]) == 2
    other = [round(k * 1.02 * every / dt) for k in range(40)]
    with pytest.raises(SceneError, match="other times"):
        ensemble.summary([run("a", 2, nearest), run("b", 3, other)])


def test_interval_covers_the_mean_at_the_stated_rate():
    # the percentile bootstrap of the mean of 20 normal samples: its 95 % interval holds
    # the true mean in ~93-95 % of repetitions (the bootstrap is slightly narrow at n = 20;
    # 400 repetitions give a binomial sd of 1.1 %), so 0.89-0.99 allows 4 sd either side
    rng = np.random.default_rng(1)
    hits = 0
    for k in range(400):
        s = ensemble.interval(rng.normal(0.0, 1.0, 20), resamples=500, seed=k)
        hits += s["lo"] <= 0.0 <= s["hi"]
    assert 0.89 <= hits / 400 <= 0.99


def test_block_bootstrap_widens_for_correlated_outputs():
    # a random walk is strongly correlated in time: blocks of consecutive outputs keep that,
    # so the interval of its window mean is wider than with blocks of one output
    rng = np.random.default_rng(2)
    walks = np.cumsum(rng.normal(size=(6, 200)), axis=1)
    narrow = ensemble.window_interval(walks, block=1)
    wide = ensemble.window_interval(walks, block=40)
    assert narrow["mean"] == wide["mean"]
    assert (wide["hi"] - wide["lo"]) > (narrow["hi"] - narrow["lo"])


def test_window_means_leave_out_outputs_and_members_without_a_value():
    # a measure of a thrombus not there yet (packing) is NaN: the window mean is that of
    # the values there are, a member with none is not a member of it
    s = np.array([[1.0, 3.0, 5.0, 7.0], [np.nan, 2.0, 2.0, 2.0], [np.nan] * 4])
    w = ensemble.window_interval(s, block=2)
    assert w["n"] == 2 and w["mean"] == pytest.approx(22.0 / 7.0, rel=1e-15)
    assert w["lo"] < w["mean"] < w["hi"]
    assert ensemble.window_interval(np.full((3, 4), np.nan), block=2)["mean"] is None


def test_difference_resolves_a_clear_order_and_not_noise():
    rng = np.random.default_rng(3)
    low, high = rng.normal(10.0, 1.0, 12), rng.normal(7.0, 1.0, 12)
    d = ensemble.difference(low, high)
    assert d["sign"] == -1 and d["lo"] < d["diff"] < d["hi"] < 0
    same = ensemble.difference(rng.normal(5.0, 1.0, 12), rng.normal(5.0, 1.0, 12))
    assert same["sign"] == 0 and same["lo"] < 0 < same["hi"]
    assert ensemble.difference([1.0], [2.0, 3.0])["sign"] == 0  # one member decides nothing
    # a clear order of three members each is reported, but not called: too few members
    few = ensemble.difference([1.0, 1.1, 0.9], [5.0, 5.1, 4.9])
    assert few["lo"] > 0 and few["sign"] == 0
    enough = ensemble.difference([1.0, 1.1, 0.9, 1.05, 0.95], [5.0, 5.1, 4.9, 5.05, 4.95])
    assert enough["sign"] == 1


def test_members_needed_gives_the_ensemble_whose_interval_reaches_the_margin():
    """Two normal ensembles of spread 1 whose means differ by 0.2, margin 0.7: at the
    projected n a side the bootstrap interval's half-width, averaged over draws, is the
    gap 0.5 between the difference and the margin (within 10 %: the percentile interval
    of n members is narrower by sqrt((n - 1) / n), and 40 draws leave ~3 % of noise)."""
    rng = np.random.default_rng(3)
    plan = ensemble.members_needed(rng.normal(0, 1, 400), rng.normal(0.2, 1, 400), 0.7)
    assert 28 <= plan <= 36  # (1.96 sqrt 2 / 0.5)^2 = 30.7, with the spreads' sampling
    widths = []
    for _ in range(40):
        d = ensemble.difference(rng.normal(0, 1, plan), rng.normal(0.2, 1, plan), resamples=500)
        widths.append(0.5 * (d["hi"] - d["lo"]))
    assert abs(np.mean(widths) / 0.5 - 1) < 0.1
    assert ensemble.members_needed([1.0], [1.0, 2.0], 0.5) is None


def test_rows_a_resume_of_the_older_schedule_repeated_pool_as_one_output():
    """An output of the older schedule (the nearest step to each k every) lies a few steps
    before a multiple of the interval: resumed from it, the run wrote its next output at
    that multiple, 2 steps on. The statistics read such a row as the output it repeats."""
    rows = [{"t": 0.005 * k, "step": 16432 * k} for k in range(6)]
    rows.insert(6, {"t": rows[5]["t"] + 6e-7, "step": rows[5]["step"] + 2})
    rows += [{"t": 0.005 * k + 6e-7, "step": 16432 * k + 2} for k in range(6, 9)]
    kept = ensemble._outputs(rows)
    assert [r["step"] for r in kept] == [r["step"] for i, r in enumerate(rows) if i != 6]
    end = rows[:5] + [{"t": 0.0201, "step": 66000}]  # a run's end, however close, is kept
    assert ensemble._outputs(end) == end
