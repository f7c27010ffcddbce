"""Runtime state of the realism and fault models of :mod:`platoon_env.config` for a batch of worlds.

:class:`WorldFaults` keeps, per world, the actuation-noise gains and slip events of every robot,
the pedestrians, the glass of the map, the pending kidnappings and the per-beam draws of the laser
faults, and draws their random numbers from each world's own streams (children of the episode's
motion, laser and scenario streams, so a fault that is off draws nothing and changes nothing).
The physics, lidar and pedestrian kernels read these arrays; :class:`platoon_env.core.BatchSim`
calls the methods here at the right point of its step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from platoon_env.config import EnvConfig
from platoon_env.config.faults import check_kidnapped_robots
from platoon_env.maps.grid import OccupancyMap
from platoon_env.util.kernels import world_kernel

__all__ = ["WorldFaults", "glass_cells", "people_kernel"]

_PEOPLE_MARGIN_M = 0.1  # [m] clearance a pedestrian keeps from walls
_GOAL_TRIES = 30  # attempts at a free, visible waypoint before a pedestrian waits where it is
PATIENCE_S = 3.0  # [s] a pedestrian kept waiting by a robot this long walks elsewhere


def glass_cells(blocked: np.ndarray, resolution_m: float, fraction: float, seed: int,
                patch_m: float = 1.0) -> np.ndarray:
    """Cells made of glass: round patches of ``patch_m`` radius on the walls (every blocked cell of
    the patch, so beams pass through the whole wall), added in an order fixed by ``seed`` until
    ``fraction`` of the wall surface (blocked cells next to a free one) is glass."""
    glass = np.zeros(blocked.shape, dtype=bool)
    if fraction <= 0.0:
        return glass
    free = ~blocked
    surface = blocked & (np.roll(free, 1, 0) | np.roll(free, -1, 0) | np.roll(free, 1, 1) | np.roll(free, -1, 1))
    cells = np.argwhere(surface)
    if cells.shape[0] == 0:
        return glass
    rng = np.random.default_rng(seed)
    order = rng.permutation(cells.shape[0])
    r = max(int(round(patch_m / resolution_m)), 1)
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    disc = (yy * yy + xx * xx) <= r * r
    target = fraction * cells.shape[0]
    h, w = blocked.shape
    for idx in order:
        if np.count_nonzero(glass & surface) >= target:
            break
        i, j = cells[idx]
        i0, i1, j0, j1 = max(i - r, 0), min(i + r + 1, h), max(j - r, 0), min(j + r + 1, w)
        patch = disc[i0 - i + r:i1 - i + r, j0 - j + r:j1 - j + r]
        glass[i0:i1, j0:j1] |= patch & blocked[i0:i1, j0:j1]
    return glass


@world_kernel
def people_kernel(active, people, goal, pause, waited, need_goal, speed_mps, dt, keep_clear_m, poses, radii):
    """Move every pedestrian of the active worlds for ``dt``: a pausing one counts down, one with a
    robot within ``keep_clear_m`` in front of it waits (and after ``PATIENCE_S`` of waiting picks
    another way: ``need_goal``), the others walk towards their waypoint at ``speed_mps``;
    ``need_goal`` is set for those that arrived. ``people (E, P, 3)`` = (x, y, r)."""
    for e in prange(people.shape[0]):
        if not active[e]:
            continue
        for p in range(people.shape[1]):
            if pause[e, p] > 0.0:
                pause[e, p] -= dt
                continue
            dx = goal[e, p, 0] - people[e, p, 0]
            dy = goal[e, p, 1] - people[e, p, 1]
            dist = math.hypot(dx, dy)
            if dist < 1e-6:
                need_goal[e, p] = True
                continue
            ux = dx / dist
            uy = dy / dist
            blocked = False
            for r in range(poses.shape[1]):
                rx = poses[e, r, 0] - people[e, p, 0]
                ry = poses[e, r, 1] - people[e, p, 1]
                ahead = rx * ux + ry * uy
                if ahead > 0.0 and math.hypot(rx, ry) < keep_clear_m + radii[e, r] + people[e, p, 2]:
                    blocked = True
                    break
            if blocked:
                waited[e, p] += dt
                if waited[e, p] > PATIENCE_S:
                    waited[e, p] = 0.0
                    need_goal[e, p] = True
                continue
            waited[e, p] = 0.0
            step = min(speed_mps * dt, dist)
            people[e, p, 0] += ux * step
            people[e, p, 1] += uy * step
            if step >= dist:
                need_goal[e, p] = True


@njit(cache=True)
def _segment_clear(clearance, res, ox, oy, x0, y0, x1, y1, min_cells):
    """Whether the straight segment keeps at least ``min_cells`` from every blocked cell."""
    h, w = clearance.shape
    length = math.hypot(x1 - x0, y1 - y0)
    n = max(int(length / (0.5 * res)), 1)
    for q in range(n + 1):
        t = q / n
        j = int(math.floor((x0 + t * (x1 - x0) - ox) / res))
        i = int(math.floor((y0 + t * (y1 - y0) - oy) / res))
        if i < 0 or j < 0 or i >= h or j >= w or clearance[i, j] < min_cells:
            return False
    return True


def _segment_distance(a: np.ndarray, b: np.ndarray, points: np.ndarray) -> float:
    """Smallest distance [m] from the segment ``a -> b`` to ``points (n, 2)``."""
    d = b - a
    ll = float(d @ d)
    t = np.clip(((points - a) @ d) / ll, 0.0, 1.0) if ll > 0 else np.zeros(points.shape[0])
    foot = a + t[:, None] * d
    return float(np.min(np.hypot(*(points - foot).T)))


class WorldFaults:
    """Realism and fault state of ``n_worlds`` worlds of one configuration (see the module docstring)."""

    def __init__(self, config: EnvConfig, n_worlds: int, n_robots: int, lasers) -> None:
        cfg = self.config = config
        check_kidnapped_robots(cfg.kidnappings, n_robots - 1, f"the platoon has {n_robots - 1} followers")
        e, r, b = n_worlds, n_robots, max(las.n_beams for las in lasers)
        sub = cfg.physics_substeps
        mn = cfg.motion
        dt_sub = cfg.control_period_s / sub
        # actuation noise (Gauss-Markov gains per wheel) and slip events
        self.act = np.zeros((e, sub if mn.wheel_speed_noise > 0 else 0, r, 2))
        self.gains = np.zeros((e, r, 2))
        a = math.exp(-dt_sub / mn.noise_correlation_s)
        self.gm = np.array([a, mn.wheel_speed_noise * math.sqrt(1.0 - a * a), 0.0])
        self.slip_u = np.zeros((e, sub if mn.slip_rate_per_s > 0 else 0, r, 2))
        self.slip = np.zeros((e, r, 2))
        self.slip_par = np.array([1.0 - math.exp(-mn.slip_rate_per_s * dt_sub), mn.slip_duration_s, mn.slip_loss])
        # pedestrians
        ps = cfg.people
        self.people = np.zeros((e, ps.count, 3))
        self.people[:, :, 2] = ps.radius_m
        self.people_goal = np.zeros((e, ps.count, 2))
        self.people_pause = np.zeros((e, ps.count))
        self.people_waited = np.zeros((e, ps.count))
        self._need_goal = np.zeros((e, ps.count), dtype=bool)
        # laser faults: per-beam uniforms (dropout, spurious, spurious range)
        lf = cfg.laser_faults
        self.beam_u = np.zeros((e, r, b, 3) if lf.per_beam else (e, r, 0, 3))
        self.dead = np.zeros((r, b), dtype=bool)  # each robot's beams in the dead sector
        if lf.dead_sector_width_rad > 0:
            for k, las in enumerate(lasers):
                dev = np.abs((las.beam_angles_rad - lf.dead_sector_center_rad + math.pi) % (2 * math.pi) - math.pi)
                self.dead[k, :las.n_beams] = dev <= 0.5 * lf.dead_sector_width_rad
        self.laser_params = np.array([lf.dropout_probability, lf.spurious_probability, lf.spurious_max_range_m])
        # kidnappings not yet applied, per world
        self._pending: list[list] = [[] for _ in range(e)]
        self._rng: list[dict | None] = [None] * e
        self._maps: list[OccupancyMap | None] = [None] * e
        self._routes: list[np.ndarray | None] = [None] * e

    @property
    def motion_active(self) -> bool:
        return self.act.shape[1] > 0 or self.slip_u.shape[1] > 0

    # ------------------------------------------------------------------ episodes
    def reset_world(self, e: int, streams: dict, occ_map: OccupancyMap, route_xy: np.ndarray, poses0: np.ndarray,
                    n_robots: int) -> None:
        """Start world ``e``'s episode: ``streams`` holds its generators ``motion``, ``laser``,
        ``people``; the pedestrians start at free points near the route, away from the robots."""
        cfg = self.config
        self._rng[e] = streams
        self._maps[e] = occ_map
        self._routes[e] = route_xy
        mn = cfg.motion
        self.gains[e] = mn.wheel_speed_noise * streams["motion"].standard_normal((n_robots, 2)) \
            if mn.wheel_speed_noise > 0 else 0.0
        self.slip[e] = 0.0
        self._pending[e] = sorted(cfg.kidnappings, key=lambda k: k.time_s)
        ps = cfg.people
        for p in range(ps.count):
            xy = self._free_point(e, away_from=poses0, min_dist_m=3.0)
            self.people[e, p, :2] = xy if xy is not None else (np.nan, np.nan)
            self.people_goal[e, p] = self.people[e, p, :2]
            self.people_pause[e, p] = 0.0
            self.people_waited[e, p] = 0.0
            self._need_goal[e, p] = True
        self._pick_goals(e, poses0)

    def _free_point(self, e: int, away_from: np.ndarray | None = None, min_dist_m: float = 0.0,
                    visible_from: np.ndarray | None = None, robots: np.ndarray | None = None) -> np.ndarray | None:
        """A random point within ``spread_m`` of the route with room for a pedestrian (and, if given,
        at least ``min_dist_m`` from every pose of ``away_from``, in sight of ``visible_from`` and
        reachable from there without passing a robot of ``robots`` closer than ``keep_clear_m``)."""
        occ, route, rng, ps = self._maps[e], self._routes[e], self._rng[e]["people"], self.config.people
        clearance = occ.free_distance_cells
        min_cells = (ps.radius_m + _PEOPLE_MARGIN_M) / occ.resolution_m
        ox, oy = occ.origin_xy_m
        for _ in range(_GOAL_TRIES):
            i = int(rng.integers(route.shape[0]))
            ang = rng.uniform(-math.pi, math.pi)
            rad = ps.spread_m * math.sqrt(rng.uniform())
            x, y = route[i, 0] + rad * math.cos(ang), route[i, 1] + rad * math.sin(ang)
            ci, cj = int(math.floor((y - oy) / occ.resolution_m)), int(math.floor((x - ox) / occ.resolution_m))
            if not (0 <= ci < clearance.shape[0] and 0 <= cj < clearance.shape[1]) or clearance[ci, cj] < min_cells:
                continue
            if away_from is not None and np.min(np.hypot(away_from[:, 0] - x, away_from[:, 1] - y)) < min_dist_m:
                continue
            if visible_from is not None and not _segment_clear(clearance, occ.resolution_m, ox, oy, visible_from[0],
                                                               visible_from[1], x, y, min_cells):
                continue
            if visible_from is not None and robots is not None and robots.shape[0]:
                # keep clear of the robots; one already closer than that (it stood still, waiting for
                # the robot that waits for it) may walk anywhere that does not bring it closer still
                near = ps.keep_clear_m + 2 * ps.radius_m
                here_m = float(np.min(np.hypot(robots[:, 0] - visible_from[0], robots[:, 1] - visible_from[1])))
                if _segment_distance(visible_from, np.array([x, y]), robots[:, :2]) < min(near, here_m - 1e-9):
                    continue
            return np.array([x, y])
        return None

    def _pick_goals(self, e: int, robots: np.ndarray | None = None) -> None:
        ps = self.config.people
        rng = self._rng[e]["people"]
        for p in np.flatnonzero(self._need_goal[e]):
            here = self.people[e, p, :2]
            if not np.isfinite(here).all():
                continue
            goal = self._free_point(e, visible_from=here, robots=robots)
            self._need_goal[e, p] = False
            if goal is None:
                self.people_pause[e, p] = ps.pause_s + 1.0
                self._need_goal[e, p] = True
                continue
            self.people_goal[e, p] = goal
            self.people_pause[e, p] = rng.exponential(ps.pause_s) if ps.pause_s > 0 else 0.0

    # ------------------------------------------------------------------ per step
    def before_motion(self, parallel: bool, active_idx: np.ndarray, active: np.ndarray, time_s: np.ndarray,
                      dt: float, poses: np.ndarray, radii: np.ndarray, worlds) -> None:
        """Draw the motion noise of the active worlds, move the pedestrians, apply due kidnappings."""
        mn = self.config.motion
        for e in active_idx:
            rng = self._rng[e]["motion"]
            if mn.wheel_speed_noise > 0:
                self.act[e] = rng.standard_normal(self.act.shape[1:])
            if mn.slip_rate_per_s > 0:
                self.slip_u[e] = rng.random(self.slip_u.shape[1:])
        if self.people.shape[1]:
            ps = self.config.people
            people_kernel(parallel, active, self.people, self.people_goal, self.people_pause, self.people_waited,
                          self._need_goal, ps.speed_mps, dt, ps.keep_clear_m, poses, radii)
            for e in active_idx:
                if self._need_goal[e].any():
                    self._pick_goals(e, poses[e])
        for e in active_idx:
            due = self._pending[e]
            while due and due[0].time_s <= time_s[e] + dt + 1e-9:  # during the step that reaches it
                self._kidnap(due.pop(0), worlds[e])

    def _kidnap(self, k, world) -> None:
        """Displace robot ``k.robot``'s true pose, shortening the displacement until it is free."""
        r = k.robot
        start = world.poses[r].copy()
        for frac in (1.0, 0.75, 0.5, 0.25, 0.0):
            world.poses[r] = (start[0] + frac * k.dx_m, start[1] + frac * k.dy_m,
                              math.remainder(start[2] + frac * k.dtheta_rad, 2.0 * math.pi))
            if not world.footprint_blocked(r):
                return
        world.poses[r] = start

    def draw_laser(self, worlds: np.ndarray) -> None:
        """Per-beam uniforms of the laser faults for the worlds that scan now."""
        if self.beam_u.shape[2] == 0:
            return
        shape = self.beam_u.shape[1:]
        for e in worlds:
            self.beam_u[e] = self._rng[e]["laser"].random(shape)
