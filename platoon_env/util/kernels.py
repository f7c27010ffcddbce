"""Kernels over the worlds of a batch, compiled twice: serial and parallel over worlds.

A parallel region costs a few microseconds on an idle machine but up to milliseconds when the
machine's other core is busy (the worker threads wait to be scheduled), so one world, or a handful,
is faster stepped serially. :func:`world_kernel` compiles a function written with ``prange`` over
worlds both ways (``prange`` is plain ``range`` in the serial build) and the caller picks with
:func:`use_parallel`. Both builds do the same arithmetic per world, so results do not depend on
the choice.

Threading layer. Unless the user chose one (``NUMBA_THREADING_LAYER`` or
``numba.config.THREADING_LAYER`` set before this module is imported), parallel kernels run on
numba's OpenMP layer (``workqueue`` where OpenMP is missing), with ``OMP_WAIT_POLICY=PASSIVE``
unless the user set it: OpenMP's workers then sleep between kernels instead of spinning. Measured
with ``benchmarks/bench_vec.py`` (64 worlds x 2 followers, idle machine, same session; ground truth
/ SLAM follower-steps/s): OpenMP passive 26-30 k / 9.3-9.9 k; OpenMP spinning 33-38 k / 7.6-7.8 k
and 4.7-12 k for ground truth as soon as another process uses the second core; ``workqueue``
17-19 k / 7.2 k (its hand-off per parallel region costs more than the second core brings); serial
27-30 k / 6.6-6.8 k. Spinning workers also stole the CPU from torch's updates in the same process
(SB3's PPO 8 s instead of 6 s for 30k steps; pytorch/pytorch#98836 is the same fight between two
OpenMP runtimes); with ``PASSIVE`` PPO trains as fast as with ``workqueue``.

GNU OpenMP is not fork-safe: numba terminates a forked child that enters a parallel region its
parent's OpenMP had started. A child forked after the parent ran parallel kernels therefore runs
the serial builds (same results), so ``multiprocessing`` with ``fork`` keeps working. A kernel
called while another Python thread is inside a parallel region runs its serial build too.
"""

from __future__ import annotations

import os
import threading
import types

import numba
from numba import njit

__all__ = ["world_kernel", "use_parallel", "PARALLEL_MIN_WORLDS"]

PARALLEL_MIN_WORLDS = 4  # fewer active worlds than this are stepped serially

if "NUMBA_THREADING_LAYER" not in os.environ and numba.config.THREADING_LAYER == "default":
    numba.config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # read by an OpenMP runtime when it loads

_FORKED_AFTER_OMP = False  # this process was forked from one whose OpenMP threads were running


def _after_fork_in_child() -> None:
    global _FORKED_AFTER_OMP
    from numba.np.ufunc import parallel

    if parallel._is_initialized and numba.threading_layer() == "omp":
        _FORKED_AFTER_OMP = True


os.register_at_fork(after_in_child=_after_fork_in_child)

_PARALLEL_REGION = threading.Lock()  # held by the thread inside a parallel kernel


class WorldKernel:
    """The serial and the parallel build of one kernel; call ``k(parallel, *args)``."""

    def __init__(self, fn) -> None:
        # a renamed copy for the serial build: numba's on-disk cache is keyed by the function name
        serial_fn = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + "_serial", fn.__defaults__,
                                       fn.__closure__)
        serial_fn.__qualname__ = fn.__qualname__ + "_serial"
        serial_fn.__doc__ = fn.__doc__
        self.serial = njit(cache=True)(serial_fn)
        self.parallel = njit(cache=True, parallel=True)(fn)
        self.__doc__ = fn.__doc__
        self.__name__ = fn.__name__

    def __call__(self, parallel: bool, *args):
        if parallel and _PARALLEL_REGION.acquire(blocking=False):
            try:
                return self.parallel(*args)
            finally:
                _PARALLEL_REGION.release()
        return self.serial(*args)


def world_kernel(fn) -> WorldKernel:
    """Decorator: ``fn`` (written with ``prange`` over worlds) as a :class:`WorldKernel`."""
    return WorldKernel(fn)


def use_parallel(n_active: int) -> bool:
    """Whether ``n_active`` worlds are worth a parallel region (and there is more than one thread)."""
    return n_active >= PARALLEL_MIN_WORLDS and not _FORKED_AFTER_OMP and numba.get_num_threads() > 1
