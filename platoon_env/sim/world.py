"""The true world: robots moving on a static map, their odometry, their laser scans, collisions.

This is the physics layer: numpy and numba only, no Gymnasium or PettingZoo. Robot 0 is the
leader, robots ``1..n`` the followers. All randomness comes from the ``np.random.Generator``
passed into :meth:`World.step` and :meth:`World.scan`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from platoon_env.config import LaserSpec, OdometryNoise, RobotSpec
from platoon_env.maps.grid import OccupancyMap
from platoon_env.sim.collision import disc_hits_circles, disc_hits_discs, disc_hits_grid
from platoon_env.sim.kinematics import arc_step, limit_velocity, odometry_step
from platoon_env.sim.lidar import Lidar

__all__ = ["World", "ScanRecord"]

# empty defaults of _advance's realism arguments (no actuation noise, no slip, no people)
NO_DRAWS = np.zeros((0, 0, 2))
NO_STATE = np.zeros((0, 2))
NO_PARAMS = np.zeros(3)
NO_DISCS = np.zeros((0, 3))


@njit(cache=True)
def _advance(poses, vels, odom, cmds, moving, collided, dt, noise, var_per_m, scale_l, scale_r, track,
             max_speed, max_yaw_rate, max_accel, max_yaw_accel, max_wheel_speed, blocked, res, ox, oy,
             radii, act=NO_DRAWS, gains=NO_STATE, gm=NO_PARAMS, slip_u=NO_DRAWS, slip=NO_STATE, slip_par=NO_PARAMS,
             people=NO_DISCS):
    """Integrate all robots over ``noise.shape[0]`` sub-steps of ``dt`` [s] (in place).

    Encoders: ``noise (substeps, n, 2)`` standard normals of the wheel-encoder noise. Actuation
    noise (:class:`platoon_env.config.MotionNoise`), used when ``act`` has rows: each wheel's ground
    speed is its rim speed times ``1 + g``, ``g`` the Gauss-Markov gains ``gains (n, 2)`` updated
    ``g <- gm[0] g + gm[1] z`` per sub-step with the normals ``act (substeps, n, 2)``. Slip, used
    when ``slip_u`` has rows: with uniforms ``slip_u (substeps, n, 2)`` an event starts with
    probability ``slip_par[0]`` per sub-step and lasts ``slip_par[1]`` s, one wheel (chosen by the
    second uniform) losing ``slip_par[2]`` of its travel; ``slip (n, 2)`` = (time left [s], wheel).
    ``people (P, 3)`` are discs ``(x, y, r)`` the robots collide with."""
    n = poses.shape[0]
    prev = np.empty((n, 3))
    hit = np.zeros(n, dtype=np.bool_)
    half = 0.5 * track
    noisy = act.shape[0] > 0
    slipping = slip_u.shape[0] > 0
    for sub in range(noise.shape[0]):
        for k in range(n):  # explicit loops: a slice assignment compiles a shape-error path with strings
            for q in range(3):
                prev[k, q] = poses[k, q]
        for k in range(n):
            if not moving[k]:
                continue
            v, w = limit_velocity(vels[k, 0], vels[k, 1], cmds[k, 0], cmds[k, 1], dt, max_speed,
                                  max_yaw_rate, max_accel, max_yaw_accel, max_wheel_speed, half)
            vels[k, 0] = v
            vels[k, 1] = w
            if noisy or slipping:
                f_l = 1.0
                f_r = 1.0
                if noisy:
                    gains[k, 0] = gm[0] * gains[k, 0] + gm[1] * act[sub, k, 0]
                    gains[k, 1] = gm[0] * gains[k, 1] + gm[1] * act[sub, k, 1]
                    f_l += gains[k, 0]
                    f_r += gains[k, 1]
                if slipping:
                    if slip[k, 0] > 0.0:
                        slip[k, 0] -= dt
                    elif slip_u[sub, k, 0] < slip_par[0]:
                        slip[k, 0] = slip_par[1]
                        slip[k, 1] = 0.0 if slip_u[sub, k, 1] < 0.5 else 1.0
                    if slip[k, 0] > 0.0:
                        if slip[k, 1] == 0.0:
                            f_l *= 1.0 - slip_par[2]
                        else:
                            f_r *= 1.0 - slip_par[2]
                v_l = (v - w * half) * f_l
                v_r = (v + w * half) * f_r
                x, y, th = arc_step(poses[k, 0], poses[k, 1], poses[k, 2], 0.5 * (v_l + v_r), (v_r - v_l) / track,
                                    dt)
            else:
                x, y, th = arc_step(poses[k, 0], poses[k, 1], poses[k, 2], v, w, dt)
            poses[k, 0] = x
            poses[k, 1] = y
            poses[k, 2] = th
        # collisions: every moving robot whose disc now overlaps a wall, another robot or a person
        # is an offender — both robots of a contact, whichever moved into whom (checked on the
        # moved poses of all robots at once, so the result does not depend on robot numbering);
        # the offenders go back to their pose before this sub-step and stop. Going back can make a
        # new contact with a robot that moved into the freed space: repeat until none is new.
        new_hit = np.zeros(n, dtype=np.bool_)
        for _ in range(n):
            any_new = False
            for k in range(n):
                new_hit[k] = False
                if hit[k] or not moving[k]:
                    continue
                if disc_hits_grid(blocked, res, ox, oy, poses[k, 0], poses[k, 1], radii[k]) \
                        or disc_hits_discs(poses, radii, k) >= 0 \
                        or disc_hits_circles(people, poses[k, 0], poses[k, 1], radii[k]):
                    new_hit[k] = True
                    any_new = True
            if not any_new:
                break
            for k in range(n):
                if new_hit[k]:
                    hit[k] = True
                    for q in range(3):
                        poses[k, q] = prev[k, q]
                    vels[k, 0] = 0.0
                    vels[k, 1] = 0.0
        for k in range(n):
            if not moving[k]:
                continue
            if hit[k]:
                moving[k] = False
                collided[k] = True
                continue
            ds_l = (vels[k, 0] - vels[k, 1] * half) * dt
            ds_r = (vels[k, 0] + vels[k, 1] * half) * dt
            m_l = (1.0 + scale_l) * ds_l + math.sqrt(var_per_m * abs(ds_l)) * noise[sub, k, 0]
            m_r = (1.0 + scale_r) * ds_r + math.sqrt(var_per_m * abs(ds_r)) * noise[sub, k, 1]
            a, b, c = odometry_step(odom[k, 0], odom[k, 1], odom[k, 2], m_l, m_r, track)
            odom[k, 0] = a
            odom[k, 1] = b
            odom[k, 2] = c


@dataclass(frozen=True)
class ScanRecord:
    """The latest scan of every robot: noisy ranges ``(n, n_beams)`` [m], the robot index each beam
    hit (-1 for a wall or no return), the time it was taken [s] and the true robot poses then."""

    ranges_m: np.ndarray
    hit_robot: np.ndarray
    time_s: float
    poses: np.ndarray


class World:
    """Robots (discs) on an :class:`OccupancyMap` with odometry and lasers.

    Public, documented state (read it; change it only through the methods):

    - ``poses``: ``(n, 3)`` true poses ``(x, y, theta)`` [m, m, rad]; row 0 is the leader.
    - ``velocities``: ``(n, 2)`` true body velocities ``(v [m/s], omega [rad/s])``.
    - ``odometry``: ``(n, 3)`` each robot's dead-reckoning pose, started at its true initial pose.
    - ``collided``: ``(n,)`` bool, sticky: a robot that collided has stopped for good.
    - ``last_scan``: :class:`ScanRecord` of the latest scans, ``None`` before the first one.
    - ``beam_angles_rad``: ``(n_beams,)`` beam directions in the sensor frame.
    - ``time_s``: simulated time.

    A world stands alone, or is one world of a batch (:class:`platoon_env.core.BatchSim`): then its
    state arrays are views into the batch's arrays, and the batch moves it with the same physics
    kernel (:func:`_advance`) that :meth:`step` calls for a world alone.
    """

    def __init__(self, occ_map: OccupancyMap, n_robots: int, robot: RobotSpec | None = None,
                 laser: LaserSpec | None = None, odometry: OdometryNoise | None = None, *,
                 like: World | None = None) -> None:
        if n_robots < 1:
            raise ValueError(f"World.n_robots must be >= 1, got {n_robots!r}")
        self.map = occ_map
        self.n_robots = int(n_robots)
        self.robot = robot or RobotSpec()
        self.laser = laser or LaserSpec()
        self.odometry_noise = odometry or OdometryNoise()
        if like is not None and like.map is occ_map and like.laser == self.laser:
            # same map and sensor: share the caster's precomputed map (it is read-only)
            self.lidar, self._blocked = like.lidar, like._blocked
        else:
            self.lidar = Lidar(occ_map, self.laser)
            self._blocked = np.ascontiguousarray(occ_map.blocked, dtype=np.uint8)
        self.beam_angles_rad = self.lidar.beam_angles_rad
        n, b = self.n_robots, self.laser.n_beams
        self._bind(np.zeros((1, n, 3)), np.zeros((1, n, 2)), np.zeros((1, n, 3)), np.zeros((1, n), dtype=bool),
                   np.full((1, n), self.robot.radius_m), np.zeros((1, n, b)), np.full((1, n, b), -1, dtype=np.int64),
                   np.zeros((1, n, 3)), np.zeros(1), np.zeros(1, dtype=bool), 0)

    def _bind(self, poses, velocities, odometry, collided, radii, scan_ranges, scan_hits, scan_poses, scan_time,
              has_scan, index: int) -> None:
        """Use world ``index`` of batch arrays (leading world axis) as this world's state."""
        self._batch = (poses, velocities, odometry, collided, radii, scan_ranges, scan_hits, scan_poses, scan_time,
                       has_scan)
        self._index = index
        e = index
        self.poses, self.velocities, self.odometry = poses[e], velocities[e], odometry[e]
        self.collided, self.radii_m = collided[e], radii[e]
        self._scan_ranges, self._scan_hits, self._scan_poses = scan_ranges[e], scan_hits[e], scan_poses[e]
        self._scan_time, self._has_scan = scan_time, has_scan
        self.time_s = 0.0

    _VIEWS = ("poses", "velocities", "odometry", "collided", "radii_m", "_scan_ranges", "_scan_hits", "_scan_poses",
              "_scan_time", "_has_scan")

    def __getstate__(self) -> dict:
        """The state without the views (numpy pickles a view as a copy): they are re-made from the
        batch arrays on unpickling, so the world stays a view of its (unpickled) batch."""
        return {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        time_s = self.time_s
        self._bind(*self._batch, self._index)
        self.time_s = time_s

    @property
    def last_scan(self) -> ScanRecord | None:
        e = self._index
        if not self._has_scan[e]:
            return None
        return ScanRecord(self._scan_ranges, self._scan_hits, float(self._scan_time[e]), self._scan_poses)

    # ------------------------------------------------------------------ state
    def reset(self, poses: np.ndarray, velocities: np.ndarray | None = None) -> None:
        """Place the robots (true pose = odometry pose), at rest unless ``velocities`` given."""
        poses = np.array(poses, dtype=float)
        if poses.shape != (self.n_robots, 3) or not np.all(np.isfinite(poses)):
            raise ValueError(f"World.reset poses must be a finite ({self.n_robots}, 3) array, got {poses!r}")
        self.poses[:] = poses
        self.odometry[:] = poses
        self.velocities[:] = 0.0 if velocities is None else np.array(velocities, dtype=float).reshape(self.n_robots, 2)
        self.collided[:] = False
        self._has_scan[self._index] = False
        self.time_s = 0.0
        for k in range(self.n_robots):
            if self.footprint_blocked(k):
                raise ValueError(f"World.reset: robot {k} at {poses[k].tolist()} overlaps a wall or robot")

    def footprint_blocked(self, k: int) -> bool:
        """True if robot ``k``'s disc overlaps a blocked cell, leaves the map or overlaps another robot."""
        ox, oy = self.map.origin_xy_m
        x, y = self.poses[k, 0], self.poses[k, 1]
        return bool(disc_hits_grid(self._blocked, self.map.resolution_m, ox, oy, x, y, self.radii_m[k])
                    or disc_hits_discs(self.poses, self.radii_m, k) >= 0)

    # ------------------------------------------------------------------ dynamics
    def step(self, commands: np.ndarray, duration_s: float, substeps: int, rng: np.random.Generator) -> np.ndarray:
        """Advance ``duration_s`` in ``substeps`` exact arc sub-steps with body-velocity commands
        ``(n, 2)`` ``(v [m/s], omega [rad/s])``. Returns the mask of robots that collided now."""
        cmds = np.asarray(commands, dtype=float)
        if cmds.shape != (self.n_robots, 2) or not np.all(np.isfinite(cmds)):
            raise ValueError(f"World.step commands must be a finite ({self.n_robots}, 2) array, got {cmds!r}")
        noise = rng.standard_normal((substeps, self.n_robots, 2))
        before = self.collided.copy()
        e = self._index
        poses, vels, odom, collided, radii = (a[e] for a in self._batch[:5])
        r, o = self.robot, self.odometry_noise
        ox, oy = self.map.origin_xy_m
        _advance(poses, vels, odom, np.ascontiguousarray(cmds), ~collided, collided, duration_s / substeps, noise,
                 o.wheel_noise_var_per_m, o.left_scale_error, o.right_scale_error, r.track_width_m, r.max_speed_mps,
                 r.max_yaw_rate_radps, r.max_accel_mps2, r.max_yaw_accel_radps2, r.max_wheel_speed_mps, self._blocked,
                 self.map.resolution_m, float(ox), float(oy), radii)
        self.time_s += duration_s
        return self.collided & ~before

    # ------------------------------------------------------------------ sensing
    def scan(self, rng: np.random.Generator) -> ScanRecord:
        """Every robot takes a scan now (noisy); stored in ``last_scan`` and returned."""
        true_ranges, hits = self.lidar.scan_true(self.poses, self.radii_m)
        self._scan_ranges[:] = self.lidar.add_noise(true_ranges, rng)
        self._scan_hits[:] = hits
        self._scan_poses[:] = self.poses
        self._scan_time[self._index] = self.time_s
        self._has_scan[self._index] = True
        return self.last_scan

    def sees(self, observer: int, target: int) -> bool:
        """Whether robot ``observer``'s latest scan has a beam on robot ``target``'s body."""
        if not self._has_scan[self._index]:
            return False
        return bool(np.any(self._scan_hits[observer] == target))
