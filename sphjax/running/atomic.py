"""Files replaced whole: a reader sees the old file or the new one, never a part.

Each file is written under a temporary name beside it, flushed to disk, renamed onto its
name and the directory flushed (POSIX rename is atomic): a crash, a kill or a full disk
never leaves a half-written file, at worst a stray ``.tmp`` that a restart removes
(``rundir.remove_partial``).
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py


def durable_replace(tmp: Path, path: Path) -> None:
    """fsync ``tmp``, rename it onto ``path`` and fsync the directory (POSIX atomic rename)."""
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_h5(path: Path):
    """Open ``path`` for writing under a temporary name; close, sync and rename on success."""

    class _Atomic:
        def __enter__(self):
            self.tmp = Path(str(path) + ".tmp")
            self.f = h5py.File(self.tmp, "w")
            return self.f

        def __exit__(self, exc_type, exc, tb):
            try:
                self.f.close()
                if exc_type is None:
                    durable_replace(self.tmp, Path(path))
            except BaseException as err:
                self.tmp.unlink(missing_ok=True)
                _failed(err, self.tmp, Path(path))
                raise
            if exc_type is not None:
                self.tmp.unlink(missing_ok=True)
                _failed(exc, self.tmp, Path(path))

    return _Atomic()


def replace_with(path, write) -> Path:
    """Replace ``path`` atomically by what ``write(tmp)`` writes to a temporary file beside
    it (a reader sees the old or the new file, never a part); if writing fails (a full
    disk), the temporary file is removed and the error raised."""
    path = Path(path)
    tmp = Path(str(path) + ".tmp")
    try:
        write(tmp)
        durable_replace(tmp, path)
    except BaseException as err:
        tmp.unlink(missing_ok=True)
        _failed(err, tmp, path)
        raise
    return path


def _failed(err: BaseException, tmp: Path, path: Path) -> None:
    """Make ``err``, a failed write of ``path`` under the temporary name ``tmp``, name
    ``path`` if it is an OSError (a full disk): the file being written, not the removed
    ``tmp``."""
    if isinstance(err, OSError) and err.filename in (None, str(tmp)):
        err.filename = str(path)


def write_text(path, text: str) -> Path:
    """Replace a text file atomically (``replace_with``)."""
    return replace_with(path, lambda tmp: tmp.write_text(text))
