"""Dask for long sequences and parameter sweeps, on one machine or a cluster.

:func:`client` returns a ``distributed.Client``: on a ``LocalCluster`` sized
to this machine by default, or connected to a scheduler address you give (or
``$DYNLCD_SCHEDULER``), so the same call runs on a laptop, a workstation or a
cluster started with dask-jobqueue or on Kubernetes. :func:`map_ordered` runs
a function over items in order, serially without a client, and is what
``dynlcd run --workers`` and the experiments' sweeps use.

``distributed`` is imported inside the functions that need it, never at
import time; install it with ``pip install "dynlcd[scale]"``.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any, TypeVar

from dynlcd._checks import check_int

__all__ = ["SCHEDULER_ENV", "client", "map_ordered", "default_workers"]

log = logging.getLogger(__name__)

#: Environment variable holding a scheduler address (``tcp://host:8786``).
SCHEDULER_ENV = "DYNLCD_SCHEDULER"

T = TypeVar("T")
R = TypeVar("R")


def default_workers() -> int:
    """The cores this process may use (``os.sched_getaffinity``), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ImportError('dynlcd.parallel needs Dask: pip install "dynlcd[scale]" '
                          "(dask and distributed)") from None
    return distributed


def client(scheduler: str | None = None, workers: int | None = None, *, processes: bool = True,
           threads_per_worker: int = 1, policy=None, connect_timeout: float = 10.0, **cluster_kwargs: Any):
    """A Dask client: a remote scheduler if one is named, else a ``LocalCluster``.

    Parameters
    ----------
    scheduler : str, optional
        Scheduler address (``tcp://host:8786``); default ``$DYNLCD_SCHEDULER``
        unless ``workers`` is given (an explicit local cluster wins over the
        environment). When neither is set, a ``LocalCluster`` is started. A
        scheduler that does not answer within ``connect_timeout`` seconds is
        an ``OSError`` naming the address.
    workers : int, optional
        Local worker count; default :func:`default_workers`. Ignored with a
        scheduler (the cluster's size is the cluster's).
    processes : bool
        Local workers as processes (default; sidesteps the GIL) or threads.
    threads_per_worker : int
        Tasks a local worker runs at once (each in its own thread, under the
        thread policy).
    policy : ThreadPolicy or str, optional
        The thread policy of every worker (:mod:`dynlcd._threads`; default
        the one active here, else ``"reproducible"``: one BLAS, OpenMP, torch
        and OpenCV thread per task), applied by a worker plugin when a worker
        starts, on a local cluster and on a scheduler's.
    **cluster_kwargs
        Passed to ``distributed.LocalCluster``.

    Returns
    -------
    distributed.Client
        Close it (or use it as a context manager) to stop a local cluster.

    Raises
    ------
    ValueError
        ``workers`` or ``threads_per_worker`` is not a positive integer, or
        the scheduler address has no ``scheme://``.
    """
    if scheduler is not None:
        address: str | None = scheduler
    else:
        address = (os.environ.get(SCHEDULER_ENV) or None) if workers is None else None
    if address is not None and "://" not in str(address):
        raise ValueError(f"scheduler: expected an address like tcp://host:8786, got {address!r}")
    if workers is not None:
        check_int(workers, "workers", minimum=1)
    check_int(threads_per_worker, "threads_per_worker", minimum=1)
    distributed = _import_distributed()
    from dynlcd import _threads

    pol = _threads.current() if policy is None else _threads.resolve(policy)
    if address is not None:
        c = distributed.Client(address, timeout=f"{float(connect_timeout)}s")
        log.info("connected to Dask scheduler %s", address)
    else:
        n = workers or default_workers()
        # loopback only, and a free port for the dashboard (8787 may be taken)
        if processes:  # thread workers talk in-process
            cluster_kwargs.setdefault("host", "127.0.0.1")
        cluster_kwargs.setdefault("dashboard_address", "127.0.0.1:0")
        import dask

        # The workers' libraries start with the thread policy's counts (set before they spawn: BLAS reads
        # them when it loads). Dask's nanny writes its pre-spawn variables into this process's environment;
        # they are put back afterwards, so later children of this process are not changed.
        # Dask's nanny also sets MALLOC_TRIM_THRESHOLD_=65536 in workers, which turns off glibc's dynamic
        # mmap threshold: per-frame extraction (large short-lived arrays) then ran 1.7x slower in a
        # worker than in the main process. Workers keep glibc's default.
        env = _threads.worker_env(pol)
        saved = {k: os.environ.get(k) for k in (*env, "MALLOC_TRIM_THRESHOLD_", "PYTHONHASHSEED")}
        try:
            with dask.config.set({"distributed.nanny.pre-spawn-environ": {**env, "MALLOC_TRIM_THRESHOLD_": None}}):
                cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=threads_per_worker,
                                                   processes=processes, **cluster_kwargs)
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        c = distributed.Client(cluster)
        log.info("started a LocalCluster: %d %s worker(s)", n, "process" if processes else "thread")
    if address is not None or processes:
        # every worker process applies the policy when it starts (and any worker that joins later)
        c.register_plugin(_threads.worker_plugin(pol))
    link = getattr(c, "dashboard_link", None)
    if link:
        log.info("Dask dashboard: %s", link)
    return c


class _UnderPolicy:
    """``fn`` run under the thread policy (:func:`dynlcd._threads.policy`), picklable for Dask."""

    def __init__(self, fn: Callable):
        self.fn = fn

    def __call__(self, *args, **kwargs):
        from dynlcd._threads import policy

        with policy():
            return self.fn(*args, **kwargs)


def _task_name(fn: Callable) -> str:
    """The task-name prefix Dask would give ``fn`` (``functools.partial`` unwrapped)."""
    from dask.utils import funcname

    return funcname(fn)


def map_ordered(fn: Callable[..., R], items: Iterable[T], *, client=None, progress: bool = False,
                desc: str | None = None, batch: int | None = None,
                shared: Mapping[str, Any] | None = None, unit: str = "item", scatter: bool = False) -> list[R]:
    """``[fn(x, **shared) for x in items]``, on a Dask client when one is given.

    Results come back in the order of ``items`` whatever order the tasks
    finish in, so a causal consumer (retrieval over frames) sees them as a
    serial loop would.

    Parameters
    ----------
    fn : callable
        Must be picklable (a module-level function or a ``functools.partial``
        of one) when the client has process workers.
    items : iterable
    client : distributed.Client, optional
        ``None`` runs serially in this process.
    progress : bool
        A tqdm bar over finished items.
    desc : str, optional
        The bar's label.
    batch : int, optional
        Submit at most this many tasks at a time (bounded memory on long
        sequences); default all at once.
    unit : str
        The bar's unit (its rate reads "frame/s" with ``unit="frame"``).
    shared : mapping, optional
        Keyword arguments of every call (a dataset, a model), sent to the
        workers once (``client.scatter(..., broadcast=True)``), not per task.
    scatter : bool
        Send each batch's items straight to the workers (``client.scatter``)
        instead of inside the task graph, which goes through the scheduler:
        for large items (a query's features). The tasks run where their
        item is.
    """
    seq: Sequence[T] = list(items)
    kwargs = dict(shared or {})
    if batch is not None:
        check_int(batch, "batch", minimum=1)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(seq), desc=desc, unit=unit)
    try:
        if client is None:
            from dynlcd._threads import policy

            out: list[R] = []
            with policy():  # the counts the workers run with
                for x in seq:
                    out.append(fn(x, **kwargs))
                    if bar is not None:
                        bar.update()
            return out
        distributed = _import_distributed()
        step = batch or max(1, len(seq))
        remote = {k: client.scatter(v, broadcast=True) for k, v in kwargs.items()}
        results: list[R] = []
        for start in range(0, len(seq), step):
            chunk = seq[start:start + step]
            args = client.scatter(chunk, hash=False) if scatter else chunk  # no tokenizing of large items
            # every task under the thread policy, on the thread that runs it; tasks keep fn's name
            futures = client.map(_UnderPolicy(fn), args, pure=False, key=_task_name(fn), **remote)
            if bar is not None:
                for _ in distributed.as_completed(futures):
                    bar.update()
            results.extend(client.gather(futures))
        return results
    finally:
        if bar is not None:
            bar.close()
