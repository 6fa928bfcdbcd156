"""``animate``: a GIF or MP4 of a run, one frame per snapshot, drawn like ``plot.snapshot``.

GIFs use matplotlib's Pillow writer (always available); MP4 needs the ``ffmpeg`` program.
The scene stored in the trajectory is rebuilt to know which wall particles are injured.
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from sphjax.analysis import plot
from sphjax.numerics.lattice import layout
from sphjax.running import atomic, config, io, owned
from sphjax.state import RESERVE

FRAME = ("x", "kind", "platelet", "activation")  # what a frame draws of a snapshot


class AnimationError(RuntimeError):
    """An animation that cannot be written as asked; the message says what to change."""


def _writer(out: Path, fps: float):
    """The writer of ``out``'s format, which marks the file as sphjax's (``owned``)."""
    from matplotlib import animation

    class MarkedGif(animation.PillowWriter):
        """Pillow's GIF writer, with sphjax's mark as the GIF's comment."""

        def finish(self):
            self._frames[0].save(
                self.outfile,
                save_all=True,
                append_images=self._frames[1:],
                duration=int(1000 / self.fps),
                loop=0,
                comment=owned.comment(),
                format="GIF",  # written under a temporary name: not told by the suffix
            )

    suffix = out.suffix.lower()
    if suffix == ".gif":
        return MarkedGif(fps=fps)
    if suffix == ".mp4":
        if not animation.FFMpegWriter.isAvailable():
            raise AnimationError(
                "writing .mp4 needs the ffmpeg program, which is not on PATH: install it "
                "(apt install ffmpeg, brew install ffmpeg or conda install ffmpeg) or write "
                "a .gif instead"
            )
        return animation.FFMpegWriter(
            fps=fps, metadata={"comment": owned.comment()}, extra_args=["-f", "mp4"]
        )
    raise AnimationError(f"cannot write {out.name!r}: the file name must end in .gif or .mp4")


def animate(source, out, fps: float = 8.0, dpi: int = 100, progress: bool = True) -> Path:
    """Write an animation of the run in ``source`` (a run directory or its trajectory.h5)
    to ``out`` (.gif or .mp4) at ``fps`` frames (snapshots) per second; returns ``out``."""
    import matplotlib.pyplot as plt
    from tqdm import tqdm

    out = Path(out)
    writer = _writer(out, fps)
    traj = io.load(source)
    if not traj["snapshots"]:
        raise AnimationError(f"{source} holds no snapshot: there is nothing to animate")
    lay = layout(config.from_dict(traj["scene"]))
    for snap in traj["snapshots"]:
        if any(k not in snap for k in FRAME) or len(snap["x"]) != len(lay.x):
            raise AnimationError(
                f"{source}: a snapshot at t = {snap['t']} lacks {', '.join(FRAME)} or has "
                f"another number of particles than its scene's {len(lay.x)}"
            )
    shown = lay.kind != RESERVE
    lo = lay.x[shown].min(0) * 1e6 - 1.0
    hi = lay.x[shown].max(0) * 1e6 + 1.0
    extent = hi - lo
    fig, ax = plt.subplots(figsize=(10, 10 * extent[1] / extent[0] + 0.8))
    frames = tqdm(
        traj["snapshots"],
        desc=f"animate {out.name}",
        unit="frame",
        disable=not progress or not sys.stderr.isatty(),
    )

    def write(tmp: Path) -> None:
        with writer.saving(fig, str(tmp), dpi):
            for k, snap in enumerate(frames):
                ax.clear()
                state = SimpleNamespace(
                    **{k: snap[k] for k in FRAME},
                    body=snap.get("body"),
                    t=np.float64(snap["t"]),
                )
                plot.snapshot(state, lay, ax=ax)
                ax.set_xlim(lo[0], hi[0])
                ax.set_ylim(lo[1], hi[1])
                if k == 0:
                    fig.tight_layout()
                writer.grab_frame()

    try:  # under a temporary name, renamed when whole: a full disk leaves no half file
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic.replace_with(out, write)
    finally:
        plt.close(fig)
    return out
