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
import shutil
import sys
import threading
import time
import types
from typing import Protocol, TextIO

import numba
from numba import njit

__all__ = ["world_kernel", "use_parallel", "PARALLEL_MIN_WORLDS", "CompileMonitor"]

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


class _Child(Protocol):
    def running(self) -> bool: ...


class CompileMonitor:
    """Progress of numba's compiles in this process, printed on ``stream`` while they run.

    Counts the functions numba compiles (its ``numba:compile`` events; loads from the cache are not
    compiles) and remembers the outermost one being compiled. A thread prints a status line every
    ``interval_s`` once compiling has gone on for ``delay_s`` (rewritten in place on a terminal, one
    line per report otherwise); with :attr:`slam` set to a
    :class:`~platoon_env.core.precompile.SlamCompile` it reports that child's state too. Use as a
    context manager or :meth:`start` / :meth:`stop`; :meth:`stop` prints the totals if anything was
    reported, nothing when every kernel came from the cache."""

    def __init__(self, stream: TextIO | None = None, interval_s: float | None = None, delay_s: float = 1.0) -> None:
        self.stream = sys.stderr if stream is None else stream
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval_s = interval_s if interval_s is not None else (0.5 if self._tty else 10.0)
        self.delay_s = delay_s
        self.compiled = 0  # functions compiled (not loaded from the cache) since start()
        self.current = ""  # the outermost function being compiled
        self.slam: _Child | None = None
        self._depth = 0
        self._t0 = 0.0
        self._first_s: float | None = None  # when the first compile started
        self._reported = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._listener = None

    # numba's event listener interface (numba.core.event.Listener)
    def _on_start(self, ev) -> None:
        if self._depth == 0:
            fn = ev.data["dispatcher"].py_func
            self.current = f"{fn.__module__}.{fn.__qualname__}"
        if self._first_s is None:
            self._first_s = time.perf_counter()
        self._depth += 1

    def _on_end(self, ev) -> None:
        self._depth -= 1
        self.compiled += 1

    def start(self) -> CompileMonitor:
        from numba.core import event

        monitor = self

        class _Listener(event.Listener):
            def on_start(self, ev):
                monitor._on_start(ev)

            def on_end(self, ev):
                monitor._on_end(ev)

        self._listener = _Listener()
        event.register("numba:compile", self._listener)
        self._t0 = time.perf_counter()
        self._thread = threading.Thread(target=self._run, name="platoon-compile-monitor", daemon=True)
        self._thread.start()
        return self

    def status(self) -> str:
        """The status line: elapsed time, functions compiled, what is compiling."""
        t = time.perf_counter() - self._t0
        parts = [f"compiling kernels (first run only, cached afterwards): {t:.0f} s, {self.compiled} functions"]
        if self.current and self._depth:
            parts.append(f"now {self.current.removeprefix('platoon_env.')}")
        if self.slam is not None:
            parts.append("SLAM kernel in a second process: " + ("compiling" if self.slam.running() else "done"))
        return "; ".join(parts)

    def _busy(self) -> bool:
        return self._depth > 0 or (self.slam is not None and self.slam.running())

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s if self._reported else min(self.interval_s, self.delay_s)):
            if self._first_s is None and self.slam is None:
                continue
            if not self._reported and time.perf_counter() - self._t0 < self.delay_s:
                continue
            if self._busy() or self._reported:
                self._write(self.status())

    def _write(self, line: str) -> None:
        self._reported = True
        if self._tty:
            width = shutil.get_terminal_size().columns
            self.stream.write("\r\033[K" + line[:max(width - 1, 20)])
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def stop(self) -> None:
        """Stop reporting; print the totals when a status was printed."""
        from numba.core import event

        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if self._listener is not None:
            event.unregister("numba:compile", self._listener)
            self._listener = None
        if self._reported:
            end = "\r\033[K" if self._tty else ""
            self.stream.write(f"{end}compiled {self.compiled} functions in {time.perf_counter() - self._t0:.0f} s "
                              "(cached: the next runs start at once)\n")
            self.stream.flush()

    def __enter__(self) -> CompileMonitor:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

