"""First run on a fresh install: compile the SLAM kernel in a second process, and say what compiles.

numba compiles a kernel the first time it is called and caches it on disk (``cache=True``: in the
``__pycache__`` folders next to the sources, or under the user's cache folder, ``~/.cache/numba``,
where the install is read-only; ``NUMBA_CACHE_DIR`` overrides both). A first episode with SLAM
compiles two independent sets of kernels: the simulator's (motion, scans, localisation, paths,
record, task, and the smoothing-spline fit, a C function compiled when
:mod:`platoon_env.control.smoothing` is imported) and the fused SLAM update
(:func:`platoon_env.slam.fused.slam_update`). Compiling holds the GIL, so a thread does not help,
but a second process does: :func:`start_slam_compile` starts a child that builds one
:class:`~platoon_env.slam.FollowerSLAM` as the env does and runs two updates on a synthetic scan,
which compiles the SLAM kernel and writes it to the cache, while the caller compiles the simulator's
kernels (``platoon demo`` steps a ground-truth copy of its env for that); after
:meth:`SlamCompile.wait` the env loads the SLAM kernel from the cache. The child imports only
:mod:`platoon_env.slam` and :mod:`platoon_env.config` (not the simulator), so the two processes
compile nothing twice. Nothing starts when the kernel is already cached or the configuration does
not use SLAM. If the child fails or compiles a different signature, the caller compiles the kernel
itself on first use, as without this module: results never depend on it.

Progress while this compiles: :class:`platoon_env.util.kernels.CompileMonitor`.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import time

from platoon_env.config import EnvConfig

__all__ = ["SlamCompile", "start_slam_compile", "slam_kernel_cached", "compile_slam_kernel"]

# the child loads this file as a module of its own: ``import platoon_env.core...`` would import the
# whole simulator (and compile the smoothing fit a second time)
_CHILD = ("import importlib.util as u, sys; s = u.spec_from_file_location('_platoon_precompile', sys.argv[1]); "
          "m = u.module_from_spec(s); s.loader.exec_module(m); m._child()")


def slam_kernel_cached() -> bool:
    """Whether numba's on-disk cache has an index for the fused SLAM update (numba internals;
    False when they cannot be read)."""
    from platoon_env.slam import fused

    try:
        return os.path.exists(fused.slam_update._cache._cache_file._index_path)
    except AttributeError:
        return False


class SlamCompile:
    """A running child compiling the SLAM kernel (see the module docstring)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self._proc = proc
        self.started_s = time.perf_counter()

    def running(self) -> bool:
        """Whether the child is still compiling."""
        return self._proc.poll() is None

    def wait(self, timeout_s: float = 600.0) -> bool:
        """Wait for the child; True when it compiled and cached the kernel."""
        try:
            return self._proc.wait(timeout=timeout_s) == 0
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
            return False


def start_slam_compile(config: EnvConfig) -> SlamCompile | None:
    """Start compiling the SLAM kernel of ``config`` in a child process; None when ``config`` does
    not localise with SLAM or the kernel is already cached."""
    if config.localization != "slam" or slam_kernel_cached():
        return None
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, os.path.abspath(__file__)],
                            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert proc.stdin is not None
    proc.stdin.write(pickle.dumps(config))
    proc.stdin.close()
    return SlamCompile(proc)


def scan_geometry(laser):
    """The scan geometry of a ``LaserSpec`` as :func:`platoon_env.core.localization.slam_geometry`
    makes it, without importing :mod:`platoon_env.core` (which imports the simulator)."""
    from platoon_env.slam import ScanGeometry

    return ScanGeometry(angles_rad=laser.beam_angles_rad, max_range_m=laser.max_range_m,
                        min_range_m=laser.min_range_m, mount_xy_m=(laser.mount_x_m, 0.0))


def compile_slam_kernel(config: EnvConfig) -> None:
    """Two SLAM updates of a follower built as the env builds it (compiles the fused kernel).
    Imports only :mod:`platoon_env.slam`."""
    import numpy as np

    from platoon_env.slam import FollowerSLAM

    geometry = scan_geometry(config.laser)
    slam = FollowerSLAM(config.slam, geometry, rng=np.random.default_rng(0))
    slam.reset(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    ranges = np.full(geometry.angles_rad.shape[0], 0.5 * geometry.max_range_m)
    for step in range(2):
        odom = np.array([0.01 * step, 0.0, 0.0])
        slam.update(ranges, odom + np.array([1.0, 0.0, 0.0]), ranges, odom)


def _child() -> None:  # pragma: no cover (runs in the child process)
    compile_slam_kernel(pickle.loads(sys.stdin.buffer.read()))
