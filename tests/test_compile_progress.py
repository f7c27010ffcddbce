"""What a first run reports while numba compiles, and the SLAM child's view of the env's config."""

import io
import threading
import time

import numpy as np
from numba import njit

from platoon_env.config import EnvConfig
from platoon_env.core import precompile
from platoon_env.core.localization import slam_geometry
from platoon_env.util.kernels import CompileMonitor


class _Child:
    """Stands for the SLAM compile child: running until ``done`` is set."""

    def __init__(self) -> None:
        self.done = threading.Event()

    def running(self) -> bool:
        return not self.done.is_set()


def _wait_for(predicate, timeout_s: float = 30.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


def test_monitor_counts_compiles_and_reports_the_child_while_it_runs():
    @njit(cache=False)
    def twice(x):
        return 2.0 * x

    stream = io.StringIO()
    child = _Child()
    monitor = CompileMonitor(stream=stream, interval_s=0.01, delay_s=0.0)
    monitor.slam = child
    with monitor:
        assert twice(1.5) == 3.0  # compiles here: one new function
        assert _wait_for(lambda: "SLAM kernel in a second process: compiling" in stream.getvalue())
        child.done.set()
        assert _wait_for(lambda: "SLAM kernel in a second process: done" in stream.getvalue())
    assert monitor.compiled == 1
    last = stream.getvalue().splitlines()[-1]
    assert last.startswith("compiled 1 functions in ") and last.endswith("(cached: the next runs start at once)")


def test_monitor_prints_nothing_when_everything_is_compiled_already():
    @njit(cache=False)
    def plus_one(x):
        return x + 1

    plus_one(1)
    stream = io.StringIO()
    with CompileMonitor(stream=stream, interval_s=0.01, delay_s=0.0) as monitor:
        assert plus_one(2) == 3
        time.sleep(0.1)  # several report intervals
    assert monitor.compiled == 0
    assert stream.getvalue() == ""


def test_slam_child_builds_the_scan_geometry_the_env_uses():
    laser = EnvConfig(localization="slam").laser
    mine, env = precompile.scan_geometry(laser), slam_geometry(laser)
    np.testing.assert_array_equal(mine.angles_rad, env.angles_rad)
    assert mine.angles_rad.dtype == env.angles_rad.dtype
    assert (mine.max_range_m, mine.min_range_m, mine.mount_xy_m, mine.mount_yaw_rad) == \
        (env.max_range_m, env.min_range_m, env.mount_xy_m, env.mount_yaw_rad)
