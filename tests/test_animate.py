"""``sphjax animate`` writes a GIF with one frame per snapshot; mp4 without ffmpeg says why."""

import pytest
from PIL import Image

from sphjax import cli, scenes
from sphjax.analysis.animate import AnimationError, animate
from sphjax.running import io
from sphjax.running.runner import pressure
from sphjax.running.simulation import build


def _run_dir(directory, frames=3):
    scene = scenes.vessel(dx=2e-6, dt=None)
    sim = build(scene)
    state = sim.initial_state()
    for k in range(frames):
        moved = state._replace(t=state.t + 1e-4 * k, step=state.step + k, x=state.x + 1e-6 * k)
        io.write_snapshot(directory, moved, scene, pressure(sim, moved))
    io.write_trajectory(directory)
    return directory


def test_tiny_gif(tmp_path):
    run = _run_dir(tmp_path / "run")
    assert cli.main(["animate", str(run), "--dpi", "30", "--quiet"]) == 0
    with Image.open(run / "animation.gif") as gif:
        assert gif.n_frames == 3
        assert gif.size[0] > gif.size[1]  # the vessel is long and thin


def test_mp4_without_ffmpeg_says_what_to_do(tmp_path, monkeypatch):
    from matplotlib import animation

    monkeypatch.setattr(animation.FFMpegWriter, "isAvailable", classmethod(lambda cls: False))
    run = _run_dir(tmp_path / "run", frames=1)
    with pytest.raises(AnimationError, match=r"ffmpeg.*\.gif"):
        animate(run / "trajectory.h5", tmp_path / "a.mp4", progress=False)


def test_unknown_suffix(tmp_path):
    assert cli.main(["animate", str(tmp_path), "--out", str(tmp_path / "a.avi")]) == 2
