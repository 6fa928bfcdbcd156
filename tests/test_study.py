"""A study's members as tasks: who they are, what is refused before any work, how a
member ends (done, stopped by a guard) and, on a LocalCluster, a worker killed in the
middle of a member: the member resumes from its snapshot and ends bit for bit as the run
that was never stopped; the same study submitted again runs nothing."""

import contextlib
import functools
import json
import os
import signal
import sys
import threading
import time
import types

import numpy as np
import pytest

from sphjax import cli, scenes
from sphjax.analysis import ensemble
from sphjax.running import atomic, cluster, io, rundir, runner, study
from sphjax.running.simulation import NonFiniteError
from sphjax.scene import SceneError

# 20 um x 10 um vessel at dx = 1 um, platelets of one particle each: compiled in seconds
TINY = {
    "length": 20e-6,
    "width": 10e-6,
    "injury_start": 5e-6,
    "injury_length": 10e-6,
    "dx": 1e-6,
    "platelet_area": 0.0,
}
tiny = functools.partial(scenes.vessel, **TINY)
CLI_TINY = ["ensemble", "run", "vessel", "--re", "0.03", "--seeds", "1", "--quiet"]
CLI_TINY += ["--length", "20e-6", "--width", "10e-6", "--injury", "5e-6", "10e-6"]
CLI_TINY += ["--dx", "1e-6", "--platelet-area", "0"]


def test_members_are_one_per_re_and_seed_each_built_at_its_re():
    found = study.members(tiny, re=[0.01, 0.03], seeds=2)
    assert [m.name for m in found] == [
        "re0.01_seed0",
        "re0.01_seed1",
        "re0.03_seed0",
        "re0.03_seed1",
    ]
    assert [m.scene.platelets.seed for m in found] == [0, 1, 0, 1]
    assert [ensemble.reynolds(m.scene) for m in found] == [0.01, 0.01, 0.03, 0.03]
    one = study.members(tiny(re=0.02), seeds=[7, 3])
    assert [m.name for m in one] == ["re0.02_seed7", "re0.02_seed3"]


@pytest.mark.parametrize(
    "scene, re, seeds, says",
    [
        (tiny, [0.01], 0, "at least 1"),
        (tiny, [0.01], [2, 2], "twice"),
        (tiny, [0.01], [-1], "distinct whole numbers"),
        (tiny, [0.01], 1.5, "distinct whole numbers"),
        (tiny, [0.01, 0.01], 1, "twice"),
        (tiny, [0.0], 1, "positive"),
        (tiny, None, 1, "give re="),
        ("vessel", [0.01], 1, "a function re -> Scene"),
        (functools.partial(scenes.vessel, platelet_density=None), [0.01], 1, "without platelets"),
        (tiny(re=0.01), [0.01], 1, "instead of a Scene"),
    ],
)
def test_bad_studies_are_refused_saying_what_to_change(scene, re, seeds, says):
    with pytest.raises(SceneError, match=says):
        study.members(scene, re, seeds)


def test_a_root_sphjax_did_not_write_is_refused_and_left_alone(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    found = study.members(tiny, [0.01], 1)
    with pytest.raises(SceneError, match="not written by sphjax"):
        study.plan(found, 1e-4, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_a_member_of_another_scene_is_refused_before_any_work(tmp_path):
    found = study.members(tiny, [0.01], 1)
    root = study.claim(tmp_path / "study", found)
    member = rundir.claim(root / found[0].name, found[0].scene)
    atomic.write_text(rundir.own(member, member / "scene.json"), rundir.scene_json(found[0].scene))
    assert study.plan(found, 1e-4, root)  # the same scene: continued
    other = study.members(functools.partial(tiny, K_ad=1e9), [0.01], 1)
    with pytest.raises(SceneError, match="another scene"):
        study.plan(other, 1e-4, root)


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--workers", "0"], "--workers: '0' is not a positive whole number"),
        (["--workers", "2", "--scheduler", "tcp://h:8786"], "give one of them"),
        (["--seeds", "0"], "--seeds: '0' is not a positive whole number"),
    ],
)
def test_cli_refuses_bad_options_before_any_work(tmp_path, capsys, extra, says):
    argv = ["ensemble", "run", "vessel", "--re", "0.03", "--seeds", "2", "--quick"]
    argv += ["--root", str(tmp_path / "study"), *extra]
    try:
        code = cli.main(argv)
    except SystemExit as stop:  # argparse's refusal
        code = stop.code
    assert code == 2
    assert says in capsys.readouterr().err
    assert not (tmp_path / "study").exists()


def test_cli_check_reports_the_study_and_writes_nothing(tmp_path, capsys):
    root = tmp_path / "study"
    assert (
        cli.main([*CLI_TINY, "--seeds", "3", "--t-end", "1e-4", "--root", str(root), "--check"])
        == 0
    )
    report = json.loads(capsys.readouterr().out)
    assert report["check"] == "ok" and report["members"] == 3
    assert report["steps"] == round(1e-4 / tiny(re=0.03).dt)
    assert not root.exists()


def test_without_dask_the_error_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as if absent
    with pytest.raises(SceneError, match=r'pip install "sphjax\[cluster\]"'):
        ensemble.run(tiny, re=[0.03], seeds=1, t_end=1e-4, root=tmp_path / "study")
    assert not (tmp_path / "study").exists()


@pytest.mark.parametrize(
    "where, says",
    [
        ({"workers": 0}, "at least 1|>= 1"),
        ({"workers": 2, "client": "tcp://h:8786"}, "not both"),
    ],
)
def test_bad_workers_are_refused_before_the_root_is_written(tmp_path, where, says):
    pytest.importorskip("dask.distributed")
    with pytest.raises(SceneError, match=says):
        ensemble.run(tiny, re=[0.03], seeds=1, t_end=1e-4, root=tmp_path / "study", **where)
    assert not (tmp_path / "study").exists()


def test_a_member_a_guard_stops_is_recorded_and_not_run_again(tmp_path, monkeypatch):
    def blows_up(scene, t_end, out, *args, **kw):
        raise NonFiniteError(12, 3.6e-6, 5, "fluid", "v")

    monkeypatch.setattr(runner, "simulate", blows_up)
    found = study.members(tiny, [0.03], 2)
    root = study.claim(tmp_path / "study", found)
    outcome = study.task(1e-4)(root, found[0])
    assert outcome["state"] == "failed" and outcome["guard"] is True
    assert "step 12" in outcome["why"]
    study.write(root, {found[0].name: study.entry(found[0], **outcome)}, 1e-4)
    assert [m.name for m in study.pending(found, root, 1e-4, None)] == [found[1].name]
    assert study.read(root)[found[0].name]["state"] == "failed"
    assert rundir.manifest(root)["kind"] == "ensemble"


def test_one_process_at_a_time_runs_a_member(tmp_path, monkeypatch):
    """A task waits while another holds the member's lock (a task of an interrupted
    submission still running on its worker), then goes on."""
    ran = []

    def simulate(*args, **kw):
        ran.append(time.monotonic())
        return types.SimpleNamespace(observables=[{"t": 1e-4}])

    monkeypatch.setattr(runner, "simulate", simulate)
    found = study.members(tiny, [0.03], 1)
    root = study.claim(tmp_path / "study", found)
    task = threading.Thread(target=lambda: ran.append(study.task(1e-4)(root, found[0])))
    with study.exclusive(study.lock(root, found[0])):
        task.start()
        time.sleep(0.5)
        assert ran == [] and task.is_alive()  # waiting for the lock
        released = time.monotonic()
    task.join(10)
    assert ran[0] >= released and ran[1]["state"] == "done"


def _same_run(a, b) -> None:
    """Two run directories hold the same snapshots, bit for bit, and the same records."""
    snaps = [p.name for p in io.snapshot_files(a)]
    assert snaps == [p.name for p in io.snapshot_files(b)]
    for name in snaps:
        x, y = io.read_state(a / "snapshots" / name), io.read_state(b / "snapshots" / name)
        for field in x._fields:
            u, v = getattr(x, field), getattr(y, field)
            if u is not None:
                assert np.array_equal(np.asarray(u), np.asarray(v)), (name, field)
    for record in ("observables.json", "events.json"):
        assert json.loads((a / record).read_text()) == json.loads((b / record).read_text())


def test_a_worker_killed_mid_member_resumes_to_the_same_end(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    scene = tiny(re=0.03)
    t_end, every = 1600 * scene.dt, 200 * scene.dt
    run = functools.partial(
        ensemble.run, tiny, re=[0.03], seeds=[0], t_end=t_end, every=every, progress=False
    )
    with cluster.connect(workers=1) as client:
        flags = client.run(lambda: os.environ.get("XLA_FLAGS", ""))
        assert all(cluster.EIGEN in f for f in flags.values())
        whole = run(root=tmp_path / "whole", client=client)
        assert [m["state"] for m in whole.members] == ["done"]
        member = tmp_path / "killed" / "re0.03_seed0"
        killed = []

        def kill_in_the_middle():
            while len(io.snapshot_files(member)) < 3 and time.monotonic() < deadline:
                time.sleep(0.01)
            for pid in client.run(os.getpid).values():
                os.kill(pid, signal.SIGKILL)
                killed.append(io.snapshot_files(member)[-1].name)

        deadline = time.monotonic() + 120
        killer = threading.Thread(target=kill_in_the_middle)
        killer.start()
        resumed = run(root=tmp_path / "killed", client=client)
        killer.join()
    assert killed and killed[0] != "000001600.h5"  # killed before the end
    (line,) = resumed.members
    assert line["state"] == "done" and line["from_step"] > 0  # resumed, not started again
    _same_run(tmp_path / "whole" / "re0.03_seed0", member)
    record = json.loads((tmp_path / "killed" / "ensemble.json").read_text())
    assert [m["state"] for m in record["members"]] == ["done"]
    before = {p: p.stat().st_mtime_ns for p in member.rglob("*")}
    capsys.readouterr()
    again = [*CLI_TINY, "--t-end", repr(t_end), "--every", repr(every)]
    assert cli.main([*again, "--root", str(tmp_path / "killed"), "--workers", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["done"] == 1  # submitted again: nothing run
    assert {p: p.stat().st_mtime_ns for p in member.rglob("*")} == before
    stats = json.loads((tmp_path / "killed" / "statistics.json").read_text())
    assert stats["groups"][0]["members"][0]["seed"] == 0
    assert (tmp_path / "killed" / "ensemble.png").is_file()


def test_the_slurm_recipe_starts_single_threaded_workers():
    """The recipe of docs/sweeps.md: one-core jobs, each worker one thread, XLA's
    threads set as on a local worker (its job script, written without SLURM)."""
    jobqueue = pytest.importorskip("dask_jobqueue")
    slurm = jobqueue.SLURMCluster(
        cores=1,
        processes=1,
        memory="4GB",
        walltime="04:00:00",
        job_script_prologue=cluster.prologue(),
    )
    try:
        script = slurm.job_script()
    finally:
        slurm.close()
    assert "--cpus-per-task=1" in script and "--nthreads 1" in script
    assert f"export XLA_FLAGS={cluster.EIGEN}" in script.replace("'", "")
    assert "export OMP_NUM_THREADS=1" in script


def test_ctrl_c_records_the_unfinished_members_as_stopped(tmp_path, monkeypatch):
    """Interrupted after one member ended, the record says which is done and which
    stopped (the next submission continues it), and the interruption goes on up."""
    pytest.importorskip("dask.distributed")

    def one_then_interrupted(client, task, root, members):
        yield members[0], {"state": "done", "from_step": 0, "t": 1e-4}
        raise KeyboardInterrupt

    monkeypatch.setattr(cluster, "connect", lambda *a: contextlib.nullcontext())
    monkeypatch.setattr(cluster, "submit", one_then_interrupted)
    root = tmp_path / "study"
    with pytest.raises(KeyboardInterrupt):
        ensemble.run(tiny, re=[0.03], seeds=2, t_end=1e-4, root=root, progress=False)
    states = {
        m["name"]: m["state"] for m in json.loads((root / "ensemble.json").read_text())["members"]
    }
    assert states == {"re0.03_seed0": "done", "re0.03_seed1": "stopped"}


def _legacy(member_dir, keep_only_newest=False):
    """A member run as sphjax wrote one before manifests: the run's files and no
    ``sphjax-run.json`` or trajectory; with ``keep_only_newest``, as ``ensembles.py keep``
    copies one (the records and the newest snapshot)."""
    (member_dir / rundir.MANIFEST).unlink()
    for name in ("trajectory.h5", "trajectory.xdmf"):
        (member_dir / name).unlink()
    if keep_only_newest:
        for snap in io.snapshot_files(member_dir)[:-1]:
            snap.unlink()
    (member_dir / "wall.json").write_text("12.5")  # a record of the script that ran it


@pytest.mark.slow  # a LocalCluster and three runs to compile: ~90 s on a loaded CPU
def test_a_root_of_runs_made_before_manifests_is_adopted_and_continued(tmp_path, capsys):
    """Member directories named and made as a study's, without manifests (the roots of
    before, and the copies kept of them): refused with what to pass, then adopted: claimed,
    the short one continued from its newest snapshot to the end of the same run made in
    one go, the finished one not run again, no file of their own listed or touched."""
    pytest.importorskip("dask.distributed")
    scene = tiny(re=0.03)
    t_half, t_end, every = 300 * scene.dt, 600 * scene.dt, 150 * scene.dt
    old = tmp_path / "old"
    found = study.members(tiny, [0.03], 2)
    for m, t in zip(found, (t_half, t_end), strict=True):
        runner.simulate(m.scene, t, old / m.name, every, progress=False)
        _legacy(old / m.name, keep_only_newest=m.seed == 1)
    argv = [*CLI_TINY, "--seeds", "2", "--t-end", repr(t_end), "--every", repr(every)]
    argv += ["--root", str(old)]
    assert cli.main(argv) == 2
    assert "pass --adopt" in capsys.readouterr().err
    assert cli.main([*argv, "--adopt", "--check"]) == 0  # checked, nothing written
    assert rundir.manifest(old) is None and rundir.manifest(old / found[0].name) is None
    done = ensemble.run(
        tiny, re=[0.03], seeds=2, t_end=t_end, every=every, root=old, workers=1, adopt=True
    )
    line = {m["name"]: m for m in done.members}
    assert line["re0.03_seed0"]["state"] == "done"
    assert line["re0.03_seed0"]["from_step"] == 300  # continued, not started again
    assert line["re0.03_seed1"]["from_step"] == 600  # already at the end: assembled
    assert rundir.manifest(old)["kind"] == "ensemble"
    for m in found:
        d = old / m.name
        assert rundir.manifest(d)["kind"] == "run" and (d / "trajectory.h5").is_file()
        assert "wall.json" not in rundir.manifest(d)["files"]  # its own record stays its own
        assert (d / "wall.json").read_text() == "12.5"
    whole = runner.simulate(found[0].scene, t_end, tmp_path / "whole", every, progress=False)
    _same_run(whole.out, old / found[0].name)


def test_adoption_lists_a_members_run_files_and_nothing_else(tmp_path):
    """What adoption claims, on a hand-made member of before manifests (no run needed):
    the files a run writes and its snapshots; the script's record and a user's file stay
    unlisted; the root lists the member; afterwards the root is a study's like any."""
    found = study.members(tiny, [0.03], 2)
    d = tmp_path / found[0].name
    (d / "snapshots").mkdir(parents=True)
    atomic.write_text(d / "scene.json", rundir.scene_json(found[0].scene))
    (d / "observables.json").write_text("[]")
    (d / "snapshots" / "000000150.h5").write_bytes(b"")
    (d / "snapshots" / "mine.h5").write_bytes(b"")
    (d / "setup.json").write_text("[]")
    with pytest.raises(SceneError, match="pass --adopt"):
        study.plan(found, 1e-4, tmp_path)
    study.plan(found, 1e-4, tmp_path, adopt=True)
    assert rundir.manifest(tmp_path) is None  # checked, nothing written
    assert [m.name for m in study.adopt(tmp_path, found)] == [found[0].name]
    listed = ["observables.json", "scene.json", "snapshots/000000150.h5"]
    assert rundir.manifest(d)["files"] == listed
    assert rundir.manifest(tmp_path)["files"] == [found[0].name]
    assert study.adopt(tmp_path, found) == []  # adopted once: nothing more to adopt
    study.plan(found, 1e-4, tmp_path)  # continued as a study's own


def test_adoption_refuses_a_member_directory_that_holds_no_run(tmp_path):
    found = study.members(tiny, [0.03], 1)
    (tmp_path / found[0].name).mkdir()
    (tmp_path / found[0].name / "notes.txt").write_text("mine")
    with pytest.raises(SceneError, match="holds files but no run"):
        study.plan(found, 1e-4, tmp_path, adopt=True)
    assert rundir.manifest(tmp_path) is None
