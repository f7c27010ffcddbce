"""A process-wide thread pool for work that releases the GIL (numpy's random fills, nogil numba
calls) and is split into one contiguous chunk per numba thread.

Each job must touch only its own data (one world's generator and buffer, one follower's SLAM),
so the results do not depend on the split or the thread count. With fewer than ``min_jobs`` jobs
or one numba thread everything runs in the calling thread: the hand-off costs ~50 us.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

__all__ = ["run_chunked"]

_LOCK = threading.Lock()
_POOL: ThreadPoolExecutor | None = None
_POOL_KEY: tuple[int, int] | None = None  # (pid, workers): a forked child or a new thread count gets a new pool


def _pool(workers: int) -> ThreadPoolExecutor:
    global _POOL, _POOL_KEY
    key = (os.getpid(), workers)
    with _LOCK:
        if _POOL is None or _POOL_KEY != key:
            if _POOL is not None and _POOL_KEY is not None and _POOL_KEY[0] == key[0]:
                _POOL.shutdown(wait=False)
            _POOL = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="platoon")
            _POOL_KEY = key
        return _POOL


def run_chunked(fn: Callable[[Any], Any], jobs: Sequence, min_jobs: int) -> list:
    """``[fn(j) for j in jobs]``, split into one contiguous chunk per numba thread when there are
    at least ``min_jobs`` jobs and more than one thread (results in the order of ``jobs``)."""
    n = len(jobs)
    if n < max(min_jobs, 2) or threading.current_thread().name.startswith("platoon"):
        return [fn(j) for j in jobs]
    import numba

    threads = numba.get_num_threads()  # (starts numba's threading layer: not for a handful of jobs)
    if threads < 2:
        return [fn(j) for j in jobs]
    k = min(threads, n)
    bounds = [round(i * n / k) for i in range(k + 1)]
    chunks = [jobs[bounds[i]:bounds[i + 1]] for i in range(k)]
    parts = list(_pool(threads).map(lambda chunk: [fn(j) for j in chunk], chunks))
    return [r for part in parts for r in part]
