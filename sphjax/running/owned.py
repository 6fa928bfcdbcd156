"""Ownership of the single files sphjax writes: nothing it did not write is ever replaced.

A run directory is owned through its manifest (``rundir.claim``). A single file outside one,
such as ``validate --json``, ``fit --out`` and its ``.history.json``, ``ensemble --out``
and its figure or ``animate --out``, carries its own mark, which travels with the file
when it is copied or moved:

- JSON: a top-level key ``"sphjax"`` holding the version that wrote it;
- PNG: a text chunk ``sphjax`` (matplotlib's ``savefig(metadata=...)``);
- GIF: the comment ``sphjax VERSION``; MP4: the same as its ``comment`` metadata.

``check`` is the one rule every verb applies to each output, before any work: a missing
file is written; an existing one without the mark is refused with what to do; one with
the mark is replaced only with ``overwrite``. ``write_json`` and ``save_figure`` put the
mark in as they write.
"""

from __future__ import annotations

import json
import mmap
import tempfile
from pathlib import Path

from sphjax.scene import SceneError

KEY = "sphjax"  # the JSON key and PNG text chunk of the mark


def version() -> str:
    """The version the mark records (``rundir.version``: the installed distribution's)."""
    from sphjax.running import rundir

    return rundir.version()


def comment() -> str:
    """The mark as a GIF or MP4 comment."""
    return f"{KEY} {version()}"


def marked(path) -> bool:
    """Whether the file at ``path`` carries sphjax's mark, read by its content's format
    (PNG, GIF, MP4 or JSON, whatever its name ends in)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(12)
        if head.startswith((b"\x89PNG", b"GIF8")):
            from PIL import Image

            with Image.open(path) as image:
                info = image.info
            if head.startswith(b"\x89PNG"):
                return KEY in info
            found = info.get("comment", b"")
            return isinstance(found, bytes) and found.startswith(f"{KEY} ".encode())
        if head[4:8] == b"ftyp":  # MP4: the comment sits in its metadata atoms
            with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as m:
                return m.find(f"{KEY} ".encode()) >= 0
        data = json.loads(Path(path).read_text())
        return isinstance(data, dict) and isinstance(data.get(KEY), str)
    except (OSError, ValueError, SyntaxError):  # unreadable, of no format that is marked
        return False


def check(path, option: str, overwrite: bool) -> Path:
    """``path`` as an output that may be written, else SceneError saying what to do.

    Refused: a directory; an existing file sphjax did not write (no mark); an existing file
    it wrote unless ``overwrite``; a path whose folder takes no file. ``option`` names
    where the path came from (``--out``, ``the figure beside --json``).
    """
    path = Path(path)
    if path.is_dir():
        raise SceneError(f"{option} {path} is a directory: name a file")
    if path.exists() and not marked(path):
        raise SceneError(
            f"{option} {path} exists and was not written by sphjax: move it away or name "
            f"another file (sphjax replaces only files it wrote)"
        )
    if path.exists() and not overwrite:
        raise SceneError(f"{option} {path} exists: pass --overwrite to replace it or name another")
    writable(path, option, path.parent)
    return path


def beside(path, suffix: str, option: str) -> Path:
    """The side file of the output ``path`` with ``suffix`` (its figure, its history); a
    path that names no file (a folder, an empty name) is refused."""
    path = Path(path)
    if not path.name or path.is_dir():
        raise SceneError(f"{option} {path} is a directory: name a file")
    return path.with_suffix(suffix)


def writable(path: Path, option: str, start: Path | None = None) -> None:
    """Refuse ``path`` unless its nearest existing folder (from ``start``) takes a file."""
    existing = (Path(path) if start is None else start).absolute()
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise SceneError(f"{option} {path}: {existing} is a file, not a folder: choose another")
    try:  # an unnamed file, gone when closed: the test leaves nothing behind
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError:
        raise SceneError(
            f"{option} {path}: {existing} is not writable: choose another path"
        ) from None


def write_json(path, record: dict) -> Path:
    """Write ``record`` with the mark as JSON to ``path`` (atomically, ``atomic.write_text``)."""
    from sphjax.running import atomic

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return atomic.write_text(path, json.dumps({KEY: version(), **record}, indent=1))


def save_figure(fig, path, **options) -> Path:
    """``fig.savefig(path)`` with the mark in a PNG (a text chunk), atomically (written under
    a temporary name, then renamed: a full disk leaves no half figure)."""
    from sphjax.running import atomic

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    kind = path.suffix.lower().lstrip(".") or "png"
    meta = {KEY: version()} if kind == "png" else None
    return atomic.replace_with(
        path, lambda tmp: fig.savefig(tmp, format=kind, metadata=meta, **options)
    )
