"""Faults of the machine stop a run cleanly and leave it resumable.

A full disk (ENOSPC, raised by the write that fills it) exits 3 with one line naming the
file, leaves no temporary file and a manifest that parses, and ``--restart`` goes on to the
same end as a run never stopped; SIGTERM (a scheduler's stop) says what was kept and exits
143, as Ctrl-C exits 130.
"""

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from sphjax import cli
from sphjax.cli import exits
from sphjax.running import atomic, io, rundir

ROOT = Path(__file__).resolve().parents[1]
RUN = ["run", "poiseuille", "--resolution", "10", "--t-end", "0.03", "--every", "0.005"]


def _final(out: Path) -> np.ndarray:
    return np.asarray(io.last_state(out).x)


def test_a_full_disk_stops_with_the_path_and_the_run_resumes_to_the_same_end(
    tmp_path, monkeypatch, capsys
):
    whole = tmp_path / "whole"
    assert cli.main([*RUN, "--out", str(whole), "--quiet"]) == 0
    out = tmp_path / "run"
    real, replaced = atomic.durable_replace, []

    def fills_the_disk(tmp, path):
        replaced.append(path)
        if len(replaced) > 8:  # the disk is full from the ninth file on
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp))
        real(tmp, path)

    monkeypatch.setattr(atomic, "durable_replace", fills_the_disk)
    capsys.readouterr()
    assert cli.main([*RUN, "--out", str(out), "--quiet"]) == 3
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert "No space left on device" in lines[0] and "free some space" in lines[0]
    assert str(replaced[8]) in lines[0] and "--restart" in lines[0]
    assert not list(out.rglob("*.tmp"))
    record = rundir.manifest(out)  # whole and followable
    assert record["kind"] == "run" and "scene.json" in record["files"]
    assert io.last_state(out) is not None

    monkeypatch.setattr(atomic, "durable_replace", real)
    assert cli.main([*RUN, "--out", str(out), "--quiet", "--restart"]) == 0
    assert np.array_equal(_final(out), _final(whole))


def test_sigterm_says_what_was_kept_exits_143_and_the_run_goes_on(tmp_path):
    out = tmp_path / "run"
    argv = ["run", "poiseuille", "--resolution", "10", "--t-end", "60", "--every", "0.005"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "sphjax.cli", *argv, "--out", str(out), "--quiet"],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    while len(io.snapshot_files(out)) < 3 and time.monotonic() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    last = err.strip().splitlines()[-1]
    assert "terminated (SIGTERM)" in last and str(out) in last and "--restart" in last
    assert "Traceback" not in err
    assert not list(out.rglob("*.tmp")) and rundir.manifest(out)["kind"] == "run"
    state = io.last_state(out)
    t_end = float(state.t) + 0.01
    rerun = [*argv[:-4], "--t-end", str(t_end), "--every", "0.005", "--out", str(out)]
    assert cli.main([*rerun, "--quiet", "--restart"]) == 0
    assert int(io.last_state(out).step) > int(state.step)


def test_a_sigterm_that_lands_in_a_finaliser_is_not_lost():
    """Python ignores an exception raised in a finaliser: a SIGTERM handled there must still
    stop the command (it once went on running, its stop printed as "Exception ignored")."""

    class Finaliser:
        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(100):  # bytecodes, where Python runs the handler: inside __del__
                pass

    stopped = False
    try:
        with exits._terminable():
            Finaliser()  # dropped at once: __del__ runs here
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:  # the work of the command
                time.sleep(0.01)
    except cli.Terminated:
        stopped = True
    assert stopped
    assert signal.getsignal(signal.SIGTERM) is not exits._terminate
