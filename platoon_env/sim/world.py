"""The true world: robots moving on a static map, their odometry, their laser scans, collisions.

This is the physics layer: numpy and numba only, no Gymnasium or PettingZoo. Robot 0 is the
leader, robots ``1..n`` the followers. All randomness comes from the ``np.random.Generator``
passed into :meth:`World.step` and :meth:`World.scan`.
"""

from __future__ import annotations

import math
from collections import namedtuple
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from platoon_env.config import LaserSpec, OdometryNoise, RobotSpec
from platoon_env.maps.grid import OccupancyMap
from platoon_env.sim.collision import disc_hits_circles, disc_hits_discs, disc_hits_grid
from platoon_env.sim.kinematics import arc_step, limit_velocity, odometry_step
from platoon_env.sim.lidar import Lidar

__all__ = ["World", "ScanRecord", "advance", "MotionState", "RobotLimits", "Encoders", "Grid", "Realism",
           "NO_REALISM", "robot_limits"]

#: one world's robots as the motion kernel moves them: ``poses, odom (R, 3)``, ``vels (R, 2)``,
#: ``collided (R,)``, ``radii (R,)`` [m]
MotionState = namedtuple("MotionState", ["poses", "vels", "odom", "collided", "radii"])
#: each robot's limits, ``(R,)`` arrays: track width [m], |v| [m/s], |omega| [rad/s], |dv/dt| [m/s^2],
#: |domega/dt| [rad/s^2], wheel rim speed [m/s]
RobotLimits = namedtuple("RobotLimits", ["track_width", "max_speed", "max_yaw_rate", "max_accel", "max_yaw_accel",
                                         "max_wheel_speed"])
#: the wheel encoders: standard normals ``noise (substeps, R, 2)`` and the model's variance per metre
#: and left/right scale errors (:class:`platoon_env.config.OdometryNoise`)
Encoders = namedtuple("Encoders", ["noise", "var_per_m", "scale_l", "scale_r"])
#: an occupancy grid: ``blocked (H, W) uint8``, cell size [m] and the origin of cell (0, 0) [m]
Grid = namedtuple("Grid", ["blocked", "res", "ox", "oy"])
#: the realism of one world's motion (:class:`platoon_env.config.MotionNoise`; the runtime in
#: :mod:`platoon_env.sim.faults`): actuation-noise normals ``act (substeps, R, 2)`` (no rows: off),
#: Gauss-Markov gains ``gains (R, 2)`` and their update ``gm = (decay, std of the step, 0)``; slip
#: uniforms ``slip_u (substeps, R, 2)`` (no rows: off), events ``slip (R, 2)`` = (time left [s],
#: wheel), ``slip_par`` = (probability per sub-step, duration [s], loss); ``people (P, 3)`` discs
Realism = namedtuple("Realism", ["act", "gains", "gm", "slip_u", "slip", "slip_par", "people"])
NO_REALISM = Realism(np.zeros((0, 0, 2)), np.zeros((0, 2)), np.zeros(3), np.zeros((0, 0, 2)), np.zeros((0, 2)),
                     np.zeros(3), np.zeros((0, 3)))


def robot_limits(specs) -> RobotLimits:
    """The :class:`RobotLimits` of a sequence of :class:`~platoon_env.config.RobotSpec` (one per robot)."""
    def col(name: str) -> np.ndarray:
        return np.array([getattr(s, name) for s in specs], dtype=np.float64)

    return RobotLimits(col("track_width_m"), col("max_speed_mps"), col("max_yaw_rate_radps"), col("max_accel_mps2"),
                       col("max_yaw_accel_radps2"), col("max_wheel_speed_mps"))


@njit(cache=True)
def _wheel_factors(k, sub, dt, rz):
    """Ground-speed factors of robot ``k``'s left and right wheels in sub-step ``sub`` (actuation
    noise and slip events; both 1 when off), updating the noise and slip state."""
    f_l = 1.0
    f_r = 1.0
    if rz.act.shape[0] > 0:
        rz.gains[k, 0] = rz.gm[0] * rz.gains[k, 0] + rz.gm[1] * rz.act[sub, k, 0]
        rz.gains[k, 1] = rz.gm[0] * rz.gains[k, 1] + rz.gm[1] * rz.act[sub, k, 1]
        f_l += rz.gains[k, 0]
        f_r += rz.gains[k, 1]
    if rz.slip_u.shape[0] > 0:
        slip = rz.slip
        if slip[k, 0] > 0.0:
            slip[k, 0] -= dt
        elif rz.slip_u[sub, k, 0] < rz.slip_par[0]:
            slip[k, 0] = rz.slip_par[1]
            slip[k, 1] = 0.0 if rz.slip_u[sub, k, 1] < 0.5 else 1.0
        if slip[k, 0] > 0.0:
            if slip[k, 1] == 0.0:
                f_l *= 1.0 - rz.slip_par[2]
            else:
                f_r *= 1.0 - rz.slip_par[2]
    return f_l, f_r


@njit(cache=True)
def _move(k, sub, st, cmds, dt, lim, rz):
    """Robot ``k`` over one sub-step: velocity towards its command within the limits, then an exact
    arc (with the wheels' ground-speed factors when actuation noise or slip is on)."""
    half = 0.5 * lim.track_width[k]
    v, w = limit_velocity(st.vels[k, 0], st.vels[k, 1], cmds[k, 0], cmds[k, 1], dt, lim.max_speed[k],
                          lim.max_yaw_rate[k], lim.max_accel[k], lim.max_yaw_accel[k], lim.max_wheel_speed[k], half)
    st.vels[k, 0] = v
    st.vels[k, 1] = w
    if rz.act.shape[0] > 0 or rz.slip_u.shape[0] > 0:
        f_l, f_r = _wheel_factors(k, sub, dt, rz)
        v_l = (v - w * half) * f_l
        v_r = (v + w * half) * f_r
        x, y, th = arc_step(st.poses[k, 0], st.poses[k, 1], st.poses[k, 2], 0.5 * (v_l + v_r),
                            (v_r - v_l) / lim.track_width[k], dt)
    else:
        x, y, th = arc_step(st.poses[k, 0], st.poses[k, 1], st.poses[k, 2], v, w, dt)
    st.poses[k, 0] = x
    st.poses[k, 1] = y
    st.poses[k, 2] = th


@njit(cache=True)
def _collisions(st, prev, moving, hit, grid, people):
    """Every moving robot whose disc now overlaps a wall, another robot or a person is an offender —
    both robots of a contact, whichever moved into whom (checked on the moved poses of all robots at
    once, so the result does not depend on robot numbering); the offenders go back to their pose
    before this sub-step and stop. Going back can make a new contact with a robot that moved into
    the freed space: repeat until none is new."""
    n = st.poses.shape[0]
    new_hit = np.zeros(n, dtype=np.bool_)
    for _ in range(n):
        any_new = False
        for k in range(n):
            new_hit[k] = False
            if hit[k] or not moving[k]:
                continue
            if disc_hits_grid(grid.blocked, grid.res, grid.ox, grid.oy, st.poses[k, 0], st.poses[k, 1], st.radii[k]) \
                    or disc_hits_discs(st.poses, st.radii, k) >= 0 \
                    or disc_hits_circles(people, st.poses[k, 0], st.poses[k, 1], st.radii[k]):
                new_hit[k] = True
                any_new = True
        if not any_new:
            break
        for k in range(n):
            if new_hit[k]:
                hit[k] = True
                for q in range(3):
                    st.poses[k, q] = prev[k, q]
                st.vels[k, 0] = 0.0
                st.vels[k, 1] = 0.0


@njit(cache=True)
def _odometry(k, sub, st, dt, enc, lim):
    """Robot ``k``'s encoders over one sub-step: the wheel travel of its rims with the model's scale
    error and distance-proportional noise, integrated into its odometry pose."""
    half = 0.5 * lim.track_width[k]
    ds_l = (st.vels[k, 0] - st.vels[k, 1] * half) * dt
    ds_r = (st.vels[k, 0] + st.vels[k, 1] * half) * dt
    m_l = (1.0 + enc.scale_l) * ds_l + math.sqrt(enc.var_per_m * abs(ds_l)) * enc.noise[sub, k, 0]
    m_r = (1.0 + enc.scale_r) * ds_r + math.sqrt(enc.var_per_m * abs(ds_r)) * enc.noise[sub, k, 1]
    a, b, c = odometry_step(st.odom[k, 0], st.odom[k, 1], st.odom[k, 2], m_l, m_r, lim.track_width[k])
    st.odom[k, 0] = a
    st.odom[k, 1] = b
    st.odom[k, 2] = c


@njit(cache=True)
def advance(st, cmds, moving, dt, enc, lim, grid, rz):
    """Integrate all robots of one world (:class:`MotionState` ``st``, in place) over
    ``enc.noise.shape[0]`` sub-steps of ``dt`` [s] with body-velocity commands ``cmds (R, 2)``:
    robots ``moving`` move (:func:`_move`), collisions stop the offenders for good (``moving`` and
    ``st.collided`` updated), the encoders integrate the rims' travel (:func:`_odometry`)."""
    n = st.poses.shape[0]
    prev = np.empty((n, 3))
    hit = np.zeros(n, dtype=np.bool_)
    for sub in range(enc.noise.shape[0]):
        for k in range(n):  # explicit loops: a slice assignment compiles a shape-error path with strings
            for q in range(3):
                prev[k, q] = st.poses[k, q]
        for k in range(n):
            if moving[k]:
                _move(k, sub, st, cmds, dt, lim, rz)
        _collisions(st, prev, moving, hit, grid, rz.people)
        for k in range(n):
            if not moving[k]:
                continue
            if hit[k]:
                moving[k] = False
                st.collided[k] = True
                continue
            _odometry(k, sub, st, dt, enc, lim)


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
    - ``beam_angles_rad``: ``(n_beams,)`` beam directions in the sensor frame (robot 0's laser;
      ``lasers[r].beam_angles_rad`` for robot ``r``).
    - ``time_s``: simulated time.

    ``robot`` and ``laser`` are one spec for every robot or one per robot (a heterogeneous platoon).
    A world alone scans every robot with its first laser (:meth:`scan`); in a batch
    (:class:`platoon_env.core.BatchSim`) its state arrays are views into the batch's arrays, each
    robot scans with its own laser, and the batch moves it with the same physics kernel
    (:func:`advance`) that :meth:`step` calls for a world alone.
    """

    def __init__(self, occ_map: OccupancyMap, n_robots: int, robot: RobotSpec | Sequence[RobotSpec] | None = None,
                 laser: LaserSpec | Sequence[LaserSpec] | None = None, odometry: OdometryNoise | None = None, *,
                 like: World | None = None) -> None:
        if n_robots < 1:
            raise ValueError(f"World.n_robots must be >= 1, got {n_robots!r}")
        self.map = occ_map
        self.n_robots = int(n_robots)
        self.robots = _per_robot("robot", robot, RobotSpec(), self.n_robots)
        self.lasers = _per_robot("laser", laser, LaserSpec(), self.n_robots)
        self.robot, self.laser = self.robots[0], self.lasers[0]
        self.limits = robot_limits(self.robots)
        self.odometry_noise = odometry or OdometryNoise()
        if like is not None and like.map is occ_map and like.laser == self.laser:
            # same map and sensor: share the caster's precomputed map (it is read-only)
            self.lidar, self._blocked = like.lidar, like._blocked
        else:
            self.lidar = Lidar(occ_map, self.laser)
            self._blocked = np.ascontiguousarray(occ_map.blocked, dtype=np.uint8)
        self.beam_angles_rad = self.lidar.beam_angles_rad
        n, b = self.n_robots, max(las.n_beams for las in self.lasers)
        radii = np.array([[r.radius_m for r in self.robots]])
        self._bind(np.zeros((1, n, 3)), np.zeros((1, n, 2)), np.zeros((1, n, 3)), np.zeros((1, n), dtype=bool),
                   radii, np.zeros((1, n, b)), np.full((1, n, b), -1, dtype=np.int64),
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
        o = self.odometry_noise
        ox, oy = self.map.origin_xy_m
        enc = Encoders(noise, o.wheel_noise_var_per_m, o.left_scale_error, o.right_scale_error)
        grid = Grid(self._blocked, self.map.resolution_m, float(ox), float(oy))
        advance(MotionState(poses, vels, odom, collided, radii), np.ascontiguousarray(cmds), ~collided,
                duration_s / substeps, enc, self.limits, grid, NO_REALISM)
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


def _per_robot(name: str, spec, default, n: int) -> tuple:
    """One spec per robot from one spec (or None: ``default``) or a sequence of ``n``."""
    if spec is None:
        return (default,) * n
    if isinstance(spec, (list, tuple)):
        if len(spec) != n:
            raise ValueError(f"World.{name} must be one spec or one per robot ({n}), got {len(spec)}")
        return tuple(spec)
    return (spec,) * n

