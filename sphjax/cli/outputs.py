"""Where a verb writes: its directory or files, checked by the ownership rule before any
work, and the default of a new one."""

from __future__ import annotations

import time
from pathlib import Path

from sphjax.cli.exits import UsageError


def _directory(path: Path, option: str = "--out") -> Path:
    """A directory that can be created or written, else SceneError (before any work)."""
    from sphjax.running import owned

    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path} is a file: name a directory")
    owned.writable(path, option)
    return path


def _outputs(args, *named: tuple[str, Path]) -> list[Path]:
    """The files a verb writes, each (what names it, path) checked by the ownership rule
    (``owned.check``, with the verb's ``--overwrite``) before any work."""
    from sphjax.running import owned

    return [owned.check(path, option, args.overwrite) for option, path in named]


def _stamp(prefix: str) -> str:
    """The default output: runs/PREFIX-YYYYmmdd-HHMMSS, a new one for every command."""
    return f"runs/{prefix}-{time.strftime('%Y%m%d-%H%M%S')}"
