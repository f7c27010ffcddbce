"""Compiled kernels never index out of bounds, whatever pose or value reaches them.

Regression of a segmentation fault: ``LaserSpec(mount_x_m=2**62)`` put the sensor ~4.6e18 m away;
``int()`` of that cell coordinate wrapped to a negative int64 that passed the "inside the grid"
test, and the caster read and wrote outside the map. The spec now rejects such a mount, and the
kernels compare coordinates as floats before any conversion to an index. Run under numba's bounds
checking, so an out-of-bounds access fails here instead of corrupting memory.
"""

from __future__ import annotations

import math

import pytest
from _boundscheck import run_checked

from platoon_env.config import ConfigError, EnvConfig, LaserSpec

KERNEL_CODE = r"""
import math
import numpy as np
from platoon_env.maps.builtin import builtin_map
from platoon_env.sim.collision import disc_hits_grid
from platoon_env.sim.lidar import distance_field
from platoon_env.sim.marcher import cast_rays_reference
from platoon_env.sim.raycast import build_caster, cast_scan

occ = builtin_map("lab")
caster = build_caster(occ.blocked, occ.resolution_m, occ.origin_xy_m)
angles = np.linspace(-2.35, 2.35, 181)
cos_b, sin_b = np.cos(angles), np.sin(angles)
dist = distance_field(occ)
ranges = np.zeros(181)
hits = np.zeros(181, dtype=np.int64)
circles = np.array([[5.0, 5.0, 0.25]])
blocked = np.ascontiguousarray(occ.blocked, dtype=np.uint8)
ox, oy = occ.origin_xy_m
for x in (2.0 ** 62, -2.0 ** 62, 1e300, -1e300, math.nan, math.inf, -math.inf, 9.2e18 * occ.resolution_m):
    for sx, sy in ((x, 5.0), (5.0, x), (x, x)):
        cast_scan(caster, sx, sy, 0.3, cos_b, sin_b, 30.0, circles, -1, ranges, hits)
        assert np.all(ranges <= 30.0) or np.isnan(x), (sx, sy)
        cast_rays_reference(caster._replace(dist=dist), sx, sy, cos_b, sin_b, 30.0, circles, -1, ranges, hits)
        assert disc_hits_grid(blocked, occ.resolution_m, ox, oy, sx, sy, 0.25), (sx, sy)
print("OK")
"""


def test_caster_and_collision_kernels_are_safe_for_any_sensor_position():
    """Sensors and discs at +-2**62 m, 1e300 m, infinities and NaN: no out-of-bounds access, walls
    outside the grid are not seen, and a disc outside the grid counts as leaving it."""
    proc = run_checked(KERNEL_CODE)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("OK"), proc.stderr[-3000:]


SEGFAULT_SEQUENCE = r"""
import platoon_env
from baselines import PaperController
from platoon_env.config import ConfigError, EnvConfig, LaserSpec
try:
    LaserSpec(mount_x_m=2 ** 62)
except ConfigError as exc:
    print("rejected:", exc)
# the fuzz sequence that crashed: the largest mount accepted now, then a fresh env's reset and steps
for mount in (0.25, -0.25, 0.0):
    env = platoon_env.parallel_env(laser=LaserSpec(mount_x_m=mount))
    obs, _ = env.reset(seed=1)
    pol = PaperController.for_env(env)
    for _ in range(10):
        obs, *_ = env.step(pol.act(obs))
env = platoon_env.parallel_env()
env.reset(seed=1)
print("OK")
"""


def test_the_segfault_sequence_is_rejected_and_the_next_env_runs():
    proc = run_checked(SEGFAULT_SEQUENCE)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "rejected: LaserSpec.mount_x_m must be in [-2.0, 2.0], got 4611686018427387904" in proc.stdout
    assert proc.stdout.strip().endswith("OK")


@pytest.mark.parametrize("kwargs, message", [
    (dict(mount_x_m=2 ** 62), "LaserSpec.mount_x_m must be in [-2.0, 2.0], got 4611686018427387904"),
    (dict(mount_x_m=1e12), "LaserSpec.mount_x_m must be in [-2.0, 2.0], got 1000000000000.0"),
    (dict(range_noise_std_m=2 ** 62), "LaserSpec.range_noise_std_m must be in [0.0, 1.0], got 4611686018427387904"),
    (dict(fov_rad=1e-12), "LaserSpec.fov_rad must be in [0.017453292519943295, 6.283185307179586], got 1e-12"),
    (dict(fov_rad=math.radians(2.0), n_beams=1081), "LaserSpec.n_beams must space the beams >= 0.0001 rad apart"),
])
def test_physically_meaningless_laser_values_are_rejected(kwargs, message):
    with pytest.raises(ConfigError) as err:
        LaserSpec(**kwargs)
    assert message in str(err.value)


def test_the_sensor_must_sit_on_the_robot():
    with pytest.raises(ConfigError, match=r"LaserSpec.mount_x_m must put the sensor on the robot .* got 0.3"):
        EnvConfig(laser=LaserSpec(mount_x_m=0.3))
