"""BLAS threads: ebm's linear algebra is small, and one thread does it fastest.

The filter's matrices are 38 x 38 and the regressions a few thousand rows by a dozen columns.  A
multithreaded BLAS (OpenBLAS starts one thread per core) spends more time waking and synchronising its
threads than computing on such matrices, and on a machine whose cores are busy, far more: measured on
the 2-core development machine with both cores loaded, an economic QR of 1500 x 12 took 100 ms with
OpenBLAS's 2 threads and 0.11 ms with one, and identifying the 15-maneuver model took 6.3 s against
4.0 s.  ebm's own processes (the ``ebm`` command, the service's worker) therefore run BLAS on one
thread, and :func:`one_blas_thread` limits it for a block of work in a library caller's process
(threadpoolctl; the limit is the process's, restored on exit).  Parallel work goes to processes
(a campaign's maneuvers are independent), not BLAS threads.
"""
from __future__ import annotations

from threadpoolctl import threadpool_limits

__all__ = ["one_blas_thread"]


def one_blas_thread():
    """A context manager limiting BLAS to one thread inside a ``with`` block; entering costs about a
    millisecond, so it belongs around whole runs, not inner loops."""
    return threadpool_limits(limits=1, user_api="blas")
