"""The members of a study as tasks on Dask distributed (the optional ``sphjax[cluster]``).

``connect(workers, scheduler)`` opens a ``dask.distributed.Client``: of the user's
cluster at ``scheduler`` (an address such as ``tcp://host:8786``, or a cluster object,
e.g. ``dask_jobqueue.SLURMCluster``), else of a ``LocalCluster`` of ``workers``
single-threaded worker processes, one per core by default. A member runs alone in its
process: every worker is started with ``worker_env()``, which keeps XLA's CPU code on one
thread (``XLA_FLAGS=--xla_cpu_multi_thread_eigen=false``, added to the flags already set)
and OpenMP, MKL and OpenBLAS to one thread each, so that N members on N cores do not
contend; ``prologue()`` sets the same in the jobs of a batch cluster. XLA's intra-op
pool, which the compiled pair pass shares, is not resized by any flag; the pass uses a
second thread only above 16,384 pairs (``sphjax.numerics.native``).

``submit(client, run, root, members)`` runs each member as one task (``study.task``) and
yields (member, outcome) as they end. A worker that dies in a member (killed, out of
memory, its node lost) is replaced and the scheduler gives the task to another worker,
up to ``distributed.scheduler.allowed-failures`` times (Dask's default 3), where it
resumes from the member's newest snapshot. A task's own error is not retried by the
scheduler (a guard's stop is an outcome, ``study.task``); the next submission of the
study tries it again.
"""

from __future__ import annotations

import contextlib
import os
import shlex
from collections.abc import Callable, Iterator

from sphjax.scene import SceneError

INSTALL = 'pip install "sphjax[cluster]"  (or: pip install "dask[distributed]")'
WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}
EIGEN = "--xla_cpu_multi_thread_eigen=false"


def distributed():
    """The module ``dask.distributed``, else a SceneError saying what to install."""
    try:
        import dask.distributed
    except ImportError:
        raise SceneError(
            f"running an ensemble's members on several processes needs Dask: {INSTALL}"
        ) from None
    return dask.distributed


def worker_env() -> dict[str, str]:
    """The environment of a local worker: ``WORKER_ENV`` and XLA's flags with ``EIGEN``."""
    flags = os.environ.get("XLA_FLAGS", "")
    if EIGEN not in flags:
        flags = f"{flags} {EIGEN}".strip()
    return WORKER_ENV | {"XLA_FLAGS": flags}


def prologue() -> list[str]:
    """``worker_env`` as the shell lines of a batch job's script (``dask_jobqueue``'s
    ``job_script_prologue``): workers on a cluster set as the local ones are."""
    return [f"export {k}={shlex.quote(v)}" for k, v in worker_env().items()]


def where(workers: int | None = None, scheduler=None) -> tuple:
    """``dask.distributed`` and the number of local workers (``os.cpu_count()`` by
    default; None with a scheduler), else a SceneError: Dask missing, fewer than 1
    worker, or workers and a scheduler both given."""
    dd = distributed()
    if workers is not None and scheduler is not None:
        raise SceneError(
            "give the workers (a cluster on this machine) or a scheduler (your cluster's), "
            "not both: drop --workers or --scheduler"
        )
    if scheduler is not None:
        return dd, None
    count = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise SceneError(f"workers must be a whole number >= 1 (processes), got {workers!r}")
    return dd, count


@contextlib.contextmanager
def connect(workers: int | None = None, scheduler=None) -> Iterator:
    """``scheduler`` if it is a Client; a Client of ``scheduler`` (an address or a cluster
    object); else a Client of a new LocalCluster of ``workers`` single-threaded processes
    (default: ``os.cpu_count()``). Those made here are closed on leaving; what ``where``
    refuses is refused."""
    dd, count = where(workers, scheduler)
    if isinstance(scheduler, dd.Client):  # the caller's, left open
        yield scheduler
        return
    if scheduler is not None:
        with dd.Client(scheduler) as client:
            yield client
        return
    local = dd.LocalCluster(
        n_workers=count,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # any free port: studies side by side do not collide
        env=worker_env(),
    )
    with local, dd.Client(local) as client:
        yield client


def submit(client, run: Callable, root, members: list) -> Iterator[tuple]:
    """Run ``run(root, member)`` for each of ``members`` as one task (pure=False: each is
    run, never taken from a cache; retries=0: a task's error is returned, not retried);
    yield (member, outcome) as each ends, the outcome a failure {"state": "failed",
    "why", "guard": False} where the task raised. Interrupted (Ctrl-C), every task still
    running is cancelled."""
    dd = distributed()
    futures = {client.submit(run, root, m, pure=False, retries=0): m for m in members}
    try:
        for future in dd.as_completed(futures):
            member = futures[future]
            if future.status == "finished":
                yield member, future.result()
            else:
                why = f"{type(future.exception()).__name__}: {future.exception()}"
                yield member, {"state": "failed", "why": why, "guard": False}
    finally:
        client.cancel(list(futures))


def dashboard(client) -> str | None:
    """The address of the client's dashboard, where one can be served (it needs bokeh)."""
    import importlib.util

    if importlib.util.find_spec("bokeh") is None:
        return None
    return getattr(client, "dashboard_link", None)
