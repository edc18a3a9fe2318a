"""Batch estimation: a folder's maneuvers estimated in parallel, on local processes or a Dask cluster.

Estimation is most of the work and each maneuver's is independent, so :func:`ebm.pipeline.run` takes a
``mapper`` that runs :func:`ebm.pipeline.estimate_one` over the maneuvers; modeling and validation then
run in the calling process as for ``ebm run``.  The estimates are the same computation wherever they
run, so the results are those of ``ebm run`` (to the last bit on the same machine; across machines
whose CPUs round differently, to rounding).

* :func:`process_mapper`: a pool of local processes (``concurrent.futures``, started by *spawn*: no
  forked threads or locks), ``workers`` of them, each running BLAS on one thread (:mod:`ebm.threads`).
* :func:`dask_mapper`: a Dask distributed ``Client`` (a scheduler's address, or a ``LocalCluster`` of
  ``workers`` processes); the maneuvers travel to the workers with the tasks, so the workers need no
  shared folder.

A maneuver whose estimation raises anything at all (not only :class:`~ebm.estimation.EstimationError`)
comes back as a failure with the error's type and message: one bad maneuver never stops a batch.
Results are gathered in the maneuvers' order.
"""
from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

from .threads import one_blas_thread

__all__ = ["guarded", "process_mapper", "dask_mapper", "default_workers"]


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class _Guarded:
    """``fn(item)`` on one BLAS thread, an exception returned as its message (picklable, unlike a closure)."""

    def __init__(self, fn: Callable):
        self.fn = fn

    def __call__(self, item):
        try:
            with one_blas_thread():
                return self.fn(item)
        except Exception as e:  # noqa: BLE001 - a batch reports every failure and goes on
            return f"{type(e).__name__}: {e}"


def guarded(fn: Callable) -> Callable:
    """``fn`` as a batch task: one BLAS thread, and any exception returned as ``'Type: message'``."""
    return _Guarded(fn)


@contextmanager
def process_mapper(workers: int | None = None) -> Iterator[Callable]:
    """``with process_mapper(4) as mapper:`` a mapper on a pool of ``workers`` local processes (default
    :func:`default_workers`); the pool is shut down when the block ends."""
    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise ValueError(f"workers must be at least 1, got {n}")
    with ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("spawn")) as pool:
        def mapper(fn: Callable, items: Iterable):
            return pool.map(guarded(fn), list(items), chunksize=1)

        yield mapper


@contextmanager
def dask_mapper(scheduler: str | None = None, workers: int | None = None) -> Iterator[Callable]:
    """``with dask_mapper("tcp://host:8786") as mapper:`` a mapper on a Dask distributed cluster; without
    an address, on a ``LocalCluster`` of ``workers`` processes of one thread each (default
    :func:`default_workers`), closed when the block ends.

    Raises
    ------
    ImportError
        Dask's ``distributed`` is not installed.
    OSError
        The scheduler cannot be reached (distributed's own message, with the address).
    """
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler is None:
        n = default_workers() if workers is None else int(workers)
        if n < 1:
            raise ValueError(f"workers must be at least 1, got {n}")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout="20s")
    try:
        def mapper(fn: Callable, items: Iterable):
            task = guarded(fn)
            futures = client.map(task, list(items), pure=False)
            for future in futures:  # in order, each as soon as it is done
                yield future.result()

        yield mapper
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
