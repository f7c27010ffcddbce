"""The SLAM compile child's view of the env's config."""

import numpy as np

from platoon_env.config import EnvConfig
from platoon_env.core import precompile
from platoon_env.core.localization import slam_geometry


def test_slam_child_builds_the_scan_geometry_the_env_uses():
    laser = EnvConfig(localization="slam").laser
    mine, env = precompile.scan_geometry(laser), slam_geometry(laser)
    np.testing.assert_array_equal(mine.angles_rad, env.angles_rad)
    assert mine.angles_rad.dtype == env.angles_rad.dtype
    assert (mine.max_range_m, mine.min_range_m, mine.mount_xy_m, mine.mount_yaw_rad) == \
        (env.max_range_m, env.min_range_m, env.mount_xy_m, env.mount_yaw_rad)
