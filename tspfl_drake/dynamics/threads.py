"""Running a row worker over a batch on several threads.

A row worker (:mod:`~tspfl_drake.dynamics.rows`) computes rows [lo, hi) of a batch and releases
the GIL, so Python threads can run it on different parts of one batch at the same time. This
module hands the parts out: the batch is cut into chunks, and each thread (the caller's among
them) takes the next chunk when it finishes one, so a thread slowed down by another process
does not hold up the batch. Rows are independent, so the result is the same for any number of
threads and any order of the chunks.

Why threads and not numba's ``prange``: a ``prange`` loop is compiled by numba's parallel
pipeline, which costs more compile time than the rest of the kernel together on the first run;
and numba's worker threads spin while they wait, which on a machine shared with other processes
can make a small batch slower on two threads than on one. The thread count is numba's
(``numba.get_num_threads()``, ``NUMBA_NUM_THREADS``), so ``numba.set_num_threads`` still sets it.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numba

#: Below this many rows per thread a batch runs on the calling thread alone: handing a chunk to
#: another thread costs about as much as computing a few dozen rows.
MIN_ROWS_PER_THREAD = 64
#: Chunks per thread: enough that a thread that is slowed down gets fewer of them.
_CHUNKS_PER_THREAD = 4

#: A compile job started ahead (:func:`tspfl_drake.dynamics.warmup.start_compiling`): the first
#: call waits for it, then loads the kernel from numba's cache instead of compiling it again.
pending = None

_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_pool_lock = threading.Lock()


def _workers(n: int) -> ThreadPoolExecutor:
    """The shared pool, with at least ``n`` threads (created, or grown, on first use)."""
    global _pool, _pool_size
    with _pool_lock:
        if _pool is None or _pool_size < n:
            old = _pool
            _pool = ThreadPoolExecutor(max_workers=n, thread_name_prefix="tspfl-dynamics")
            _pool_size = n
            if old is not None:
                old.shutdown(wait=False)
        return _pool


def wait_for_compile() -> None:
    """Waits for the compile job started ahead, if there is one (see :data:`pending`)."""
    if pending is not None:
        pending.wait()


def run_rows(worker, rows: int, *args) -> None:
    """Calls ``worker(lo, hi, *args)`` over chunks covering rows [0, ``rows``)."""
    if pending is not None:
        pending.wait()
    threads = min(numba.get_num_threads(), rows // MIN_ROWS_PER_THREAD)
    if threads <= 1:
        worker(0, rows, *args)
        return
    size = -(-rows // (threads * _CHUNKS_PER_THREAD))
    chunks = iter(range(0, rows, size))  # next() is atomic: each chunk is taken once

    def work():
        for lo in chunks:
            worker(lo, min(rows, lo + size), *args)

    helpers = [_workers(threads - 1).submit(work) for _ in range(threads - 1)]
    try:
        work()
    finally:
        for f in helpers:
            f.result()


__all__ = ["MIN_ROWS_PER_THREAD", "run_rows", "wait_for_compile"]
