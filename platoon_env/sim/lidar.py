"""2-D laser range sensor: compiled ray casting against the occupancy grid and the robots' bodies.

:class:`Lidar` casts with :mod:`platoon_env.sim.raycast` (:func:`~platoon_env.sim.raycast.build_caster`
once per map, then :func:`~platoon_env.sim.raycast.cast_scan` per sensor): an angular sweep of the
map's wall segments that returns the exact distance to the first blocked cell *edge* each beam
enters and intersects the robots' discs (the same footprint the collision check uses) in closed
form.

The original per-beam marcher, :func:`cast_rays_reference` (alias :func:`cast_rays`, defined in
:mod:`~platoon_env.sim.marcher`; it also casts the scans of ragged maps), is kept behind
:func:`cast_scans` and :func:`distance_field`, unchanged: it is the reference the sweep is tested
against. It marches each beam with long, provably safe jumps through free space (the Euclidean
distance transform tells how far the nearest obstacle cell can be) and, near obstacles, steps
exactly from cell boundary to cell boundary (Amanatides-Woo), so it too returns the exact distance
to the first blocked cell edge (no sampling error).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from platoon_env.config import LaserSpec
from platoon_env.maps.grid import OccupancyMap
from platoon_env.sim.marcher import cast_rays_reference
from platoon_env.sim.raycast import build_caster, cast_scans_fast

__all__ = ["Lidar", "cast_rays", "cast_rays_reference", "cast_scans", "distance_field", "NO_ROBOT"]

NO_ROBOT = -1  # hit id of a beam that hit a wall or nothing


@njit(cache=True)
def cast_scans(caster, sensors, cos_b, sin_b, max_range_m, circles, out_ranges, out_hit_ids):
    """One scan per sensor pose ``sensors[n] = (x, y, theta)`` with beam directions given by
    ``cos_b, sin_b`` in the sensor frame, by the reference marcher on the grid and distance field
    of ``caster`` (a :class:`~platoon_env.sim.raycast.Caster`); sensor ``n`` ignores circle ``n``
    (its own body)."""
    nb = cos_b.shape[0]
    cos_a = np.empty(nb)
    sin_a = np.empty(nb)
    for n in range(sensors.shape[0]):
        ct = math.cos(sensors[n, 2])
        st = math.sin(sensors[n, 2])
        for k in range(nb):
            cos_a[k] = ct * cos_b[k] - st * sin_b[k]
            sin_a[k] = st * cos_b[k] + ct * sin_b[k]
        cast_rays_reference(caster, sensors[n, 0], sensors[n, 1], cos_a, sin_a, max_range_m, circles, n, out_ranges[n],
                            out_hit_ids[n])


cast_rays = cast_rays_reference  # the name this kernel had before the angular-sweep caster


def distance_field(occ_map: OccupancyMap) -> np.ndarray:
    """The ray caster's view of a map: uint8 distance [whole cells, rounded down, capped at 255]
    from each cell centre to the nearest blocked cell centre; 0 exactly on blocked cells."""
    d = np.floor(np.minimum(occ_map.free_distance_cells, 255.0)).astype(np.uint8)
    d[occ_map.blocked] = 0
    d[~occ_map.blocked & (d == 0)] = 1
    return np.ascontiguousarray(d)


class Lidar:
    """The laser range sensors of all robots in one world (thin wrapper around
    :func:`platoon_env.sim.raycast.cast_scan`).

    Args:
        occ_map: the static map.
        spec: beam geometry, range and noise.
    """

    def __init__(self, occ_map: OccupancyMap, spec: LaserSpec) -> None:
        self.spec = spec
        self.map = occ_map
        self.beam_angles_rad = spec.beam_angles_rad
        # the map's cached distance transform gives the caster's distance field (the same as
        # build_caster would compute from the blocked cells)
        self._caster = build_caster(occ_map.blocked, occ_map.resolution_m, occ_map.origin_xy_m,
                                    dist=distance_field(occ_map))
        self._cos_b = np.cos(self.beam_angles_rad)
        self._sin_b = np.sin(self.beam_angles_rad)

    def sensor_poses(self, robot_poses: np.ndarray) -> np.ndarray:
        """Sensor poses ``(n, 3)`` of robots at ``robot_poses`` ``(n, 3)`` (mounted ``mount_x_m`` ahead)."""
        p = np.array(robot_poses, dtype=float, copy=True)
        p[:, 0] += self.spec.mount_x_m * np.cos(p[:, 2])
        p[:, 1] += self.spec.mount_x_m * np.sin(p[:, 2])
        return p

    def scan_true(self, robot_poses: np.ndarray, radii_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free ranges ``(n, n_beams)`` [m] and the robot index each beam hit (-1: none)."""
        poses = np.asarray(robot_poses, dtype=float)
        n = poses.shape[0]
        circles = np.empty((n, 3))  # (x, y, radius) of every robot body
        circles[:, :2] = poses[:, :2]
        circles[:, 2] = radii_m
        ranges = np.empty((n, self.spec.n_beams))
        hits = np.empty((n, self.spec.n_beams), dtype=np.int64)
        cast_scans_fast(self._caster, self.sensor_poses(poses), self._cos_b, self._sin_b, self.spec.max_range_m,
                        circles, ranges, hits)
        return ranges, hits

    def add_noise(self, ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Gaussian range noise on returns; no-returns and too-short returns read ``max_range_m``."""
        spec = self.spec
        noisy = ranges + rng.normal(0.0, spec.range_noise_std_m, size=ranges.shape) \
            if spec.range_noise_std_m > 0 else ranges.copy()
        no_return = (ranges >= spec.max_range_m) | (noisy < spec.min_range_m)
        np.clip(noisy, 0.0, np.nextafter(spec.max_range_m, 0.0), out=noisy)
        noisy[no_return] = spec.max_range_m
        return noisy
