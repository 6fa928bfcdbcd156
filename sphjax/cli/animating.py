"""``sphjax animate``: a run's snapshots as a GIF or MP4."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from sphjax.cli.exits import one_line
from sphjax.cli.options import DPI, FPS
from sphjax.cli.outputs import _outputs


def _animate_verb(sub, fmt) -> None:
    a = sub.add_parser(
        "animate",
        help="animate a run, one frame per snapshot (.gif, or .mp4 with ffmpeg)",
        formatter_class=fmt,
    )
    a.add_argument("source", help="a run directory or its trajectory.h5")
    a.add_argument(
        "--out",
        default=None,
        help="the animation to write, .gif or .mp4 (default: SOURCE's directory/animation.gif)",
    )
    a.add_argument("--fps", type=FPS, default=8.0, help="frames (snapshots) per second")
    a.add_argument("--dpi", type=DPI, default=100, help="resolution of the frames, dots per inch")
    a.add_argument("--overwrite", action="store_true", help="replace an --out sphjax wrote")
    a.add_argument("--quiet", action="store_true", help="no progress bar")
    a.set_defaults(func=cmd_animate)


def cmd_animate(args) -> int:
    from sphjax.analysis.animate import AnimationError, animate

    source = Path(args.source)
    out = Path(args.out or (source if source.is_dir() else source.parent) / "animation.gif")
    _outputs(args, ("--out", out))
    try:
        path = animate(source, out, fps=args.fps, dpi=args.dpi, progress=not args.quiet)
    except AnimationError as err:
        print(f"sphjax animate: {one_line(err)}", file=sys.stderr)
        return 2
    print(json.dumps({"out": str(path)}))
    return 0
