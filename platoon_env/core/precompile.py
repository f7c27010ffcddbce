"""Compile the SLAM kernel in a second process while this one compiles the others.

numba compiles a kernel the first time it is called and caches it on disk (``cache=True``); the
first episode with SLAM on a fresh install spends ~30 s compiling, half of it on one function, the
fused SLAM update (:func:`platoon_env.slam.fused.slam_update`). Compilation holds the GIL, so a
thread does not help, but a second process does: :func:`start_slam_compile` starts a child that
builds one :class:`~platoon_env.slam.FollowerSLAM` exactly as the env does and runs one update on
a synthetic scan, which compiles the kernel and writes it to the cache, while the caller compiles
the ground-truth kernels (``platoon demo`` steps a ground-truth copy of its env for that); after
:meth:`SlamCompile.wait`, the env loads the SLAM kernel from the cache. Nothing starts when the
kernel is already cached or the configuration does not use SLAM. If the child fails or compiles a
different signature, the caller compiles the kernel itself on first use, as without this module:
results never depend on it.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys

from platoon_env.config import EnvConfig

__all__ = ["SlamCompile", "start_slam_compile", "slam_kernel_cached"]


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
    proc = subprocess.Popen([sys.executable, "-c", "import platoon_env.core.precompile as p; p._child()"],
                            stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert proc.stdin is not None
    proc.stdin.write(pickle.dumps(config))
    proc.stdin.close()
    return SlamCompile(proc)


def compile_slam_kernel(config: EnvConfig) -> None:
    """One SLAM update of a follower built as the env builds it (compiles the fused kernel)."""
    import numpy as np

    from platoon_env.core.localization import slam_geometry
    from platoon_env.slam import FollowerSLAM

    geometry = slam_geometry(config.laser)
    slam = FollowerSLAM(config.slam, geometry, rng=np.random.default_rng(0))
    slam.reset(np.zeros(3), np.array([1.0, 0.0, 0.0]))
    ranges = np.full(geometry.angles_rad.shape[0], 0.5 * geometry.max_range_m)
    for step in range(2):
        odom = np.array([0.01 * step, 0.0, 0.0])
        slam.update(ranges, odom + np.array([1.0, 0.0, 0.0]), ranges, odom)


def _child() -> None:  # pragma: no cover (runs in the child process)
    compile_slam_kernel(pickle.loads(sys.stdin.buffer.read()))
