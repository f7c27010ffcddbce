"""The scans of every robot of every world in one kernel call, with the sensor's range noise.

:func:`scan_worlds` casts, for each active world and each robot that scans, one scan with the
caster of :mod:`platoon_env.sim.raycast` against that world's map and the other robots'
discs, then applies the range noise as :meth:`platoon_env.sim.lidar.Lidar.add_noise` does (Gaussian
noise on returns from pre-drawn standard normals; no-returns and returns closer than the minimum
range read the maximum range). Parallel over (world, robot) pairs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from platoon_env._kernels import world_kernel
from platoon_env.sim.raycast import cast_scan

__all__ = ["scan_worlds"]


@world_kernel
def scan_worlds(active, scans_robot, poses, radii, opaque, segments, family_start, dist, sweep_limit, res, ox, oy,
                mount_x_m, cos_b, sin_b, max_range_m, min_range_m, noise_std_m, normals, out_ranges, out_hits,
                out_poses):
    """Scans of robot ``r`` of world ``e`` for every ``active[e]`` and ``scans_robot[r]``.

    ``poses`` ``(E, R, 3)`` true poses, ``radii`` ``(E, R)`` disc radii; ``opaque``, ``segments``,
    ``family_start``, ``dist`` typed lists and ``sweep_limit``, ``res``, ``ox``, ``oy`` ``(E,)`` arrays
    of each world's :class:`~platoon_env.sim.raycast.Caster` fields; the sensor sits ``mount_x_m``
    ahead of the robot centre; beam directions ``cos_b``, ``sin_b`` ``(B,)`` in the sensor frame.
    ``normals`` ``(E, R, B)`` are standard normal draws (unused when ``noise_std_m == 0``). Writes
    the noisy ranges, the robot hit by each beam (-1: wall or nothing) and the true poses at the
    scan."""
    n_worlds, n_robots, n_beams = out_ranges.shape
    for idx in prange(n_worlds * n_robots):
        e = np.int64(idx) // n_robots  # typed-list index: signed
        r = np.int64(idx) % n_robots
        if not active[e]:
            continue
        for q in range(3):
            out_poses[e, r, q] = poses[e, r, q]
        if not scans_robot[r]:
            continue
        circles = np.empty((n_robots, 3))
        for m in range(n_robots):
            circles[m, 0] = poses[e, m, 0]
            circles[m, 1] = poses[e, m, 1]
            circles[m, 2] = radii[e, m]
        th = poses[e, r, 2]
        sx = poses[e, r, 0] + mount_x_m * math.cos(th)
        sy = poses[e, r, 1] + mount_x_m * math.sin(th)
        ranges = out_ranges[e, r]
        cast_scan(opaque[e], segments[e], family_start[e], dist[e], sweep_limit[e], res[e], ox[e], oy[e], sx, sy, th,
                  cos_b, sin_b, max_range_m, circles, r, ranges, out_hits[e, r])
        top = np.nextafter(max_range_m, 0.0)
        for k in range(n_beams):
            true_r = ranges[k]
            noisy = true_r + (0.0 + noise_std_m * normals[e, r, k]) if noise_std_m > 0.0 else true_r
            if true_r >= max_range_m or noisy < min_range_m:
                ranges[k] = max_range_m
            else:
                ranges[k] = min(max(noisy, 0.0), top)
