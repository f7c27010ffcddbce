"""Kernels over the worlds of a batch, compiled twice: serial and parallel over worlds.

A parallel region costs a few microseconds on an idle machine but up to milliseconds when the
machine's other core is busy (the worker threads wait to be scheduled), so one world, or a handful,
is faster stepped serially. :func:`world_kernel` compiles a function written with ``prange`` over
worlds both ways (``prange`` is plain ``range`` in the serial build) and the caller picks with
:func:`use_parallel`. Both builds do the same arithmetic per world, so results do not depend on
the choice.

Threading layer. Unless the user chose one (``NUMBA_THREADING_LAYER`` or
``numba.config.THREADING_LAYER`` set before this module is imported), parallel kernels run on
numba's ``workqueue`` layer, not its default OpenMP one: the env shares its process with torch in
every RL use, and torch's wheels bundle a libgomp of their own. Two OpenMP runtimes in one process
spin-wait against each other (pytorch/pytorch#98836): measured here, SB3's PPO updates ran 13x
slower next to the env's OpenMP workers (``benchmarks/bench_train.py``), and not at all slower with
``workqueue``, whose workers sleep between kernels. ``workqueue`` does not allow two threads in
parallel regions at once, so a kernel called while another thread is inside one runs its serial
build instead (same results): the env can be stepped from several Python threads.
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
    numba.config.THREADING_LAYER = "workqueue"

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
    return n_active >= PARALLEL_MIN_WORLDS and numba.get_num_threads() > 1
