"""Checks of a configuration against the scenario it runs, when the env is built.

:class:`~platoon_env.config.EnvConfig` checks every field and the constraints between fields;
what needs the built scenario — its map, its start line, its formation schedule, its platoon
size — is checked here, so a configuration that cannot run fails when the env is made, with one
:class:`~platoon_env.config.ConfigError` naming the field and the value, never at a later reset:

- every kidnapped robot exists in the scenario's platoon;
- every robot's disc (``RobotSpec.radius_m``) is free of the map at its start pose (the test the
  world itself makes, :func:`platoon_env.sim.collision.disc_hits_grid`), and no two discs overlap
  there;
- the formation leaves room: at every instant of the schedule (the rate-limited set-points
  included) any two robots' set-points are at least ``2 * radius_m + FORMATION_MARGIN_M`` apart,
  measured in the formation's own coordinates (offset across the leader's track, gap along it).
  The ``"random"`` scenario draws a formation per episode; any of them puts consecutive robots as
  close as ``RANDOM_MIN_SPACING_M``, which the check assumes for it.
"""

from __future__ import annotations

import numpy as np

from platoon_env.config import ConfigError, EnvConfig
from platoon_env.config.faults import check_kidnapped_robots
from platoon_env.sim.collision import disc_hits_grid
from platoon_env.task.formation import FormationSchedule
from platoon_env.task.scenarios import Setup

__all__ = ["check_scenario_fits", "formation_min_distance", "formation_distances", "FORMATION_MARGIN_M",
           "RANDOM_MIN_SPACING_M"]

FORMATION_MARGIN_M = 0.1  # [m] free space left between two robots' discs at their set-points
RANDOM_MIN_SPACING_M = 1.3  # [m] closest two consecutive robots of any "random" formation (1.5 m first gap)


def check_scenario_fits(config: EnvConfig, scenario: Setup) -> None:
    """Raise :class:`ConfigError` if ``config`` cannot run ``scenario`` (see the module docstring);
    each robot with its own radius (``EnvConfig.robots``)."""
    n = scenario.n_followers
    check_kidnapped_robots(config.kidnappings, n, f"scenario {scenario.name!r} has {n} followers")
    radii = np.array([spec.radius_m for spec in config.robot_specs(1 + n)])
    poses = scenario.initial_poses()
    _check_start_free(radii, scenario, poses)
    _check_start_apart(radii, scenario, poses)
    _check_formation(radii, scenario)


def _misfit(radius: float, scenario: Setup, why: str) -> ConfigError:
    return ConfigError(f"RobotSpec.radius_m = {radius!r} does not fit scenario {scenario.name!r}: {why}")


def _check_formation(radii: np.ndarray, scenario: Setup) -> None:
    dmin, tmin = formation_distances(scenario.schedule)
    need = radii[:, None] + radii[None, :] + FORMATION_MARGIN_M
    slack = dmin - need
    i, j = sorted(int(k) for k in np.unravel_index(int(np.argmin(slack)), slack.shape))
    if slack[i, j] < 0:
        raise _misfit(float(max(radii[i], radii[j])), scenario,
                      f"its formation puts robots {i} and {j} (0 = the leader) {dmin[i, j]:.3f} m apart at t = "
                      f"{tmin[i, j]:.1f} s, less than their radii + {FORMATION_MARGIN_M} m = {need[i, j]:.3f} m")
    need_consecutive = float(np.max(radii[:-1] + radii[1:])) + FORMATION_MARGIN_M
    if scenario.name == "random" and RANDOM_MIN_SPACING_M < need_consecutive:
        raise _misfit(float(radii.max()), scenario,
                      f"its formations (drawn per episode) put consecutive robots as close as {RANDOM_MIN_SPACING_M} "
                      f"m, less than their radii + {FORMATION_MARGIN_M} m = {need_consecutive:.3f} m")


def _check_start_free(radii: np.ndarray, scenario: Setup, poses: np.ndarray) -> None:
    occ = scenario.occ_map
    blocked = np.ascontiguousarray(occ.blocked, dtype=np.uint8)
    ox, oy = occ.origin_xy_m
    res = occ.resolution_m

    def hits(x: float, y: float, r: float) -> bool:
        return bool(disc_hits_grid(blocked, res, ox, oy, x, y, r))

    for k, (x, y, _) in enumerate(poses):
        radius = float(radii[k])
        if hits(x, y, radius):
            lo, hi = 0.0, radius  # the largest disc that fits there, to 0.1 mm
            while hi - lo > 1e-4:
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if hits(x, y, mid) else (mid, hi)
            raise _misfit(radius, scenario, f"robot {k}'s start ({x:.2f}, {y:.2f}) m has room for a radius of "
                                            f"{lo:.3f} m only (0 = the leader)")


def _check_start_apart(radii: np.ndarray, scenario: Setup, poses: np.ndarray) -> None:
    xy = poses[:, :2]
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    slack = d - (radii[:, None] + radii[None, :])
    slack[np.diag_indices_from(slack)] = np.inf
    i, j = sorted(int(k) for k in np.unravel_index(int(np.argmin(slack)), slack.shape))
    if slack[i, j] < 0:
        raise _misfit(float(max(radii[i], radii[j])), scenario,
                      f"robots {i} and {j} (0 = the leader) start {d[i, j]:.3f} m apart, less than 2 radii")


def formation_min_distance(schedule: FormationSchedule) -> tuple[float, float, int, int]:
    """``(distance [m], t [s], i, j)``: the smallest distance between the set-points of two robots
    ``i < j`` (0 the leader at offset 0, gap 0) over the whole schedule (:func:`formation_distances`)."""
    dmin, tmin = formation_distances(schedule)
    i, j = sorted(int(k) for k in np.unravel_index(int(np.argmin(dmin)), dmin.shape))
    return float(dmin[i, j]), float(tmin[i, j]), i, j


def formation_distances(schedule: FormationSchedule) -> tuple[np.ndarray, np.ndarray]:
    """``(dmin, tmin)`` ``(R, R)``: for every pair of robots (0 the leader at offset 0, gap 0) the
    smallest distance between their set-points over the whole schedule, in formation coordinates
    (offset, gap), and when it occurs (the diagonal is infinite). Exact: between the phase starts
    and the instants a ramp ends, every set-point moves on a straight line (a step, at an infinite
    rate, is checked as a straight move from the old set-points to the new ones)."""
    times = _breakpoints(schedule)
    pts = np.stack([_setpoint_positions(schedule, t) for t in times])  # (T, R, 2)
    rel = pts[:, :, None, :] - pts[:, None, :, :]  # (T, R, R, 2)
    a, b = rel[:-1], rel[1:]
    ab = b - a
    denom = np.sum(ab * ab, axis=-1)
    u = np.clip(-np.sum(a * ab, axis=-1) / np.where(denom > 0, denom, 1.0), 0.0, 1.0)
    dist = np.linalg.norm(a + u[..., None] * ab, axis=-1) if len(times) > 1 else np.linalg.norm(rel, axis=-1)
    u = u if len(times) > 1 else np.zeros_like(dist)
    r = pts.shape[1]
    dist[..., np.arange(r), np.arange(r)] = np.inf
    seg = np.argmin(dist, axis=0)  # (R, R): the segment of each pair's closest approach
    dmin = np.take_along_axis(dist, seg[None], axis=0)[0]
    t = np.asarray(times)
    t0 = t[seg]
    t1 = t[np.minimum(seg + 1, len(times) - 1)]
    tmin = t0 + np.take_along_axis(u, seg[None], axis=0)[0] * (t1 - t0)
    return dmin, tmin


def _setpoint_positions(schedule: FormationSchedule, t_s: float) -> np.ndarray:
    """``(1 + F, 2)``: (offset, -gap) of the leader and every follower's set-point at ``t_s``."""
    d1, d2 = schedule.setpoints(t_s)
    return np.column_stack([np.concatenate([[0.0], d1]), np.concatenate([[0.0], -d2])])


def _breakpoints(schedule: FormationSchedule) -> list[float]:
    """Phase starts and the instants a set-point's ramp reaches its phase's target, sorted."""
    times = {0.0}
    starts = [p.start_s for p in schedule.phases]
    for i, ph in enumerate(schedule.phases[1:], start=1):
        end = starts[i + 1] if i + 1 < len(starts) else np.inf
        times.add(ph.start_s)
        d1, d2 = schedule.setpoints(ph.start_s)
        for now, target, rate in ((d1, ph.d1_m, schedule.d1_rate_mps), (d2, ph.d2_m, schedule.d2_rate_mps)):
            if np.isinf(rate):  # a step: the new set-points hold from just after the start
                times.add(float(np.nextafter(ph.start_s, np.inf)))
                continue
            reach = ph.start_s + np.abs(np.asarray(target) - now) / rate
            times.update(float(t) for t in reach if t < end)
    return sorted(times)
