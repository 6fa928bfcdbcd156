"""How a command ends: the refusals of its command line (``UsageError``, exit 2), its
messages on one line, SIGTERM raised as ``Terminated``, and what a stopped or failed
command says it kept."""

from __future__ import annotations

import contextlib
import sys

MESSAGE = 1000  # the most characters of a message (a guard's runs to ~600; an echoed input is cut)


def one_line(text: str, most: int = MESSAGE) -> str:
    """``text`` on one line, at most ``most`` characters (a longer one is cut in its middle,
    where an echoed input sits, keeping how it starts and what to do at its end)."""
    text = " ".join(str(text).split())
    if len(text) <= most:
        return text
    half = (most - 5) // 2
    return f"{text[:half]} ... {text[-half:]}"


class UsageError(ValueError):
    """Options of a command line that do not go together (a flag without its partner, two
    that exclude each other, one the verb or scene does not use): exit 2, as argparse's own
    errors. A scene's values that are refused are ``SceneError``, raised by the library."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (a scheduler's stop, ``kill``), raised where the program is, as Ctrl-C is."""


def _terminate(signum, frame):
    raise Terminated


@contextlib.contextmanager
def _terminable():
    """SIGTERM raises ``Terminated`` while the block runs (in the main thread only, where
    Python delivers signals; elsewhere nothing is changed).

    Python ignores an exception raised inside a finaliser or a weakref callback (it only
    prints "Exception ignored"), so a stop that lands in one would be lost and the run would
    go on: such a ``Terminated`` or Ctrl-C's ``KeyboardInterrupt`` is signalled again a
    moment later, from a timer thread so that it is not handled inside the hook itself.
    """
    import os
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    hook = sys.unraisablehook

    def redeliver(unraisable):
        stop = unraisable.exc_value
        if isinstance(stop, KeyboardInterrupt):  # Ctrl-C is lost there the same way
            again = signal.SIGTERM if isinstance(stop, Terminated) else signal.SIGINT
            threading.Timer(0.05, os.kill, (os.getpid(), again)).start()
        else:
            hook(unraisable)

    handler = signal.signal(signal.SIGTERM, _terminate)
    sys.unraisablehook = redeliver
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, handler)
        sys.unraisablehook = hook


def _resumable(args) -> str:
    """What a stopped command kept, and how a run goes on."""
    where = getattr(args, "out", None)
    kept = f"; what was written in {where} is kept" if where else ""
    again = {
        "run": " (sphjax run: continue it with --restart)",
        "ensemble run": " (the same command continues it)",
    }.get(args.verb, "")
    return kept + again


def _fault(args, err: OSError) -> str:
    """The message of a write or read the machine failed: the path, the cause, what next."""
    import errno

    path = err.filename or "a file"
    why = err.strerror or str(err)
    mend = "free some space" if err.errno in (errno.ENOSPC, errno.EDQUOT) else "mend the fault"
    return f"cannot write or read {path}: {why}: {mend}, then run again{_resumable(args)}"
