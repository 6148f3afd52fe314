"""The Dask client every dist entry point runs on.

`connect` yields a ``distributed.Client``: the one given, or one connected to
``scheduler`` (or ``DASK_SCHEDULER_ADDRESS``), or -- the embedded default --
an in-process ``LocalCluster`` of worker *processes* sized to this machine
(``n_workers`` = usable cores, one thread each: the work is CPU bound and
holds the GIL in NumPy/SciPy between kernel launches).  Clusters and clients
it created are closed on exit; a given client is left open.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import sys

from ..errors import NeusogaError
from . import require_dist


def usable_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def worker_env(n_workers: int) -> dict[str, str]:
    """Environment of LocalCluster workers: each kernel runtime gets its share of the cores.

    PoCL (the OpenCL CPU runtime) starts one thread per core in every
    process; ``n`` workers on ``c`` cores would run ``n * c`` threads.
    """
    share = max(1, usable_cores() // max(1, n_workers))
    env = {"POCL_MAX_PTHREAD_COUNT": str(share), "NEUSOGA_WORKERS": "1"}
    if os.environ.get("WARP_CACHE_PATH"):
        env["WARP_CACHE_PATH"] = os.environ["WARP_CACHE_PATH"]
    return env


def has_dashboard() -> bool:
    """The Dask dashboard needs bokeh; without it the scheduler serves no /status page."""
    return importlib.util.find_spec("bokeh") is not None


@contextlib.contextmanager
def connect(
    scheduler: str | None = None,
    *,
    workers: int | None = None,
    client=None,
    log=None,
    timeout: float = 60.0,
):
    """A ``distributed.Client`` for the duration of the ``with`` block.

    Parameters
    ----------
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``); default
        ``DASK_SCHEDULER_ADDRESS``, else an in-process LocalCluster.
    workers : int, optional
        Worker processes of the LocalCluster (default: usable cores).
        Ignored when connecting to a scheduler.
    client : distributed.Client, optional
        Use this client (left open).
    log : callable, optional
        Receives one line naming the cluster and its dashboard.
    """
    require_dist("running on Dask")
    from distributed import Client, LocalCluster

    if client is not None:
        _announce(client, log, "given client")
        yield client
        return
    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS") or None
    if address:
        try:
            c = Client(address, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise NeusogaError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        try:
            _announce(c, log, f"scheduler {address}")
            yield c
        finally:
            c.close()
        return
    n = usable_cores() if workers is None else int(workers)
    if n < 1:
        raise NeusogaError(f"--workers must be >= 1, got {workers}")
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # a free port: never clashes with another cluster
        silence_logs=logging.ERROR,
        env=worker_env(n),
    )
    try:
        c = Client(cluster, timeout=timeout)
        try:
            _announce(c, log, f"LocalCluster of {n} worker process{'es' if n > 1 else ''}")
            yield c
        finally:
            c.close()
    finally:
        cluster.close()


def _announce(client, log, what: str) -> None:
    if log is None:
        return
    n = len(client.nthreads())
    link = client.dashboard_link if has_dashboard() else None
    dash = f"dashboard {link}" if link else "no dashboard (pip install bokeh for one)"
    log(f"dask: {what}, {n} workers at {client.scheduler.address}; {dash}")


def stderr_log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
