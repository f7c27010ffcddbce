"""Synthetic laser data for testing and benchmarking the SLAM estimator on its own.

A small, exact 2-D ray caster against line segments plus a procedural indoor world (a loop of 2 m
corridors with door niches and pillars). This is *not* the simulator (``platoon_env.sim``); it
exists so the SLAM tests and ``benchmarks/bench_slam.py`` need nothing outside this package.
"""

from __future__ import annotations

import math

import numpy as np

from platoon_env.slam.scan import ScanGeometry
from platoon_env.util.geometry import compose, relative, wrap_angle

__all__ = ["corridor_loop_world", "cast_scan", "loop_trajectory", "noisy_odometry", "sim_geometry",
           "box_world"]


def sim_geometry() -> ScanGeometry:
    """The simulator's laser: 1081 beams over 270° (0.25° apart), 30 m, 0.12 m ahead of the centre."""
    return ScanGeometry.uniform(1081, math.radians(270.0), 30.0, min_range_m=0.02, mount_xy_m=(0.12, 0.0))


def _rect(x0: float, y0: float, x1: float, y1: float) -> list[tuple[float, float, float, float]]:
    return [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]


def box_world(width_m: float, height_m: float) -> np.ndarray:
    """``(4, 4)`` segments ``x0 y0 x1 y1`` of an empty rectangular room ``[0, w] x [0, h]``."""
    return np.array(_rect(0.0, 0.0, width_m, height_m), dtype=np.float64)


def corridor_loop_world() -> np.ndarray:
    """Segments ``(n, 4)`` of an indoor loop: a 24 m x 16 m block with 2 m wide corridors around an
    inner block, door niches on the outer walls and a few pillars (so corridors are not featureless).
    The corridor centre line is the rectangle from (1, 1) to (23, 15)."""
    segs: list[tuple[float, float, float, float]] = []
    W, H = 24.0, 16.0
    # outer wall with door niches (0.9 m wide, 0.3 m deep) every few metres
    def wall_with_niches(x0, y0, x1, y1, niches, outward):
        # straight wall from (x0,y0) to (x1,y1); niche centres at fractions along it
        d = np.array([x1 - x0, y1 - y0])
        length = float(np.hypot(*d))
        t = d / length
        n = np.array(outward, dtype=float)
        pts = [np.array([x0, y0])]
        for c in sorted(niches):
            a = pts[0] + t * (c * length - 0.45)
            b = pts[0] + t * (c * length + 0.45)
            pts += [a, a + 0.3 * n, b + 0.3 * n, b]
        pts.append(np.array([x1, y1]))
        return [(float(p[0]), float(p[1]), float(q[0]), float(q[1])) for p, q in zip(pts[:-1], pts[1:])]

    segs += wall_with_niches(0, 0, W, 0, [0.15, 0.4, 0.55, 0.8], (0, -1))
    segs += wall_with_niches(W, 0, W, H, [0.3, 0.7], (1, 0))
    segs += wall_with_niches(W, H, 0, H, [0.2, 0.45, 0.7, 0.9], (0, 1))
    segs += wall_with_niches(0, H, 0, 0, [0.35, 0.65], (-1, 0))
    segs += _rect(2.0, 2.0, W - 2.0, H - 2.0)  # inner block
    for cx, cy in [(6.0, 1.7), (12.0, 14.3), (22.3, 8.0), (1.7, 5.0), (17.0, 1.7)]:
        segs += _rect(cx - 0.15, cy - 0.15, cx + 0.15, cy + 0.15)  # pillars
    return np.array(segs, dtype=np.float64)


def cast_scan(segments: np.ndarray, pose, geometry: ScanGeometry, rng: np.random.Generator | None = None,
              range_noise_std_m: float = 0.0) -> np.ndarray:
    """Exact ranges [m] of ``geometry``'s beams from robot ``pose`` against ``segments``; beams that
    hit nothing within max range read ``max_range_m``. Optional Gaussian range noise on returns."""
    sensor = compose(pose, [geometry.mount_x_m, geometry.mount_y_m, geometry.mount_yaw_rad])
    ang = sensor[2] + geometry.beam_angles_rad
    dx, dy = np.cos(ang)[:, None], np.sin(ang)[:, None]
    ax, ay = segments[:, 0][None], segments[:, 1][None]
    ex, ey = (segments[:, 2] - segments[:, 0])[None], (segments[:, 3] - segments[:, 1])[None]
    qx, qy = ax - sensor[0], ay - sensor[1]
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qx * ey - qy * ex) / den  # along the beam
        u = (qx * dy - qy * dx) / den  # along the segment
    ok = (np.abs(den) > 1e-12) & (t > 1e-9) & (u >= 0.0) & (u <= 1.0)
    t = np.where(ok, t, np.inf).min(axis=1)
    r = np.minimum(t, geometry.max_range_m)
    if rng is not None and range_noise_std_m > 0.0:
        hit = r < geometry.max_range_m
        r[hit] += rng.normal(0.0, range_noise_std_m, int(hit.sum()))
    return r


def loop_trajectory(step_m: float, n_laps: float = 1.0, corner_radius_m: float = 0.6) -> np.ndarray:
    """Poses ``(n, 3)`` every ``step_m`` along the corridor centre line of :func:`corridor_loop_world`
    (counter-clockwise, rounded corners), starting at (3, 1) heading +x."""
    x0, y0, x1, y1 = 1.0, 1.0, 23.0, 15.0
    r = corner_radius_m
    pieces = []  # (kind, params)
    # straight segments and quarter arcs, CCW
    corners = [(x1 - r, y0 + r, -math.pi / 2), (x1 - r, y1 - r, 0.0), (x0 + r, y1 - r, math.pi / 2),
               (x0 + r, y0 + r, math.pi)]
    starts = [(x0 + r, y0, 0.0), (x1, y0 + r, math.pi / 2), (x1 - r, y1, math.pi), (x0, y1 - r, -math.pi / 2)]
    lengths = [x1 - x0 - 2 * r, y1 - y0 - 2 * r, x1 - x0 - 2 * r, y1 - y0 - 2 * r]
    for (sx, sy, sh), L, (cx, cy, a0) in zip(starts, lengths, corners):
        pieces.append(("line", sx, sy, sh, L))
        pieces.append(("arc", cx, cy, a0, 0.5 * math.pi * r))
    total = sum(p[-1] for p in pieces)
    s_all = np.arange(0.0, n_laps * total, step_m) + 2.0
    out = np.empty((s_all.size, 3))
    for k, s in enumerate(s_all):
        s = s % total
        for p in pieces:
            if s <= p[-1]:
                if p[0] == "line":
                    _, sx, sy, sh, _ = p
                    out[k] = (sx + s * math.cos(sh), sy + s * math.sin(sh), sh)
                else:
                    _, cx, cy, a0, _ = p
                    a = a0 + s / r
                    out[k] = (cx + r * math.cos(a), cy + r * math.sin(a), a + math.pi / 2)
                break
            s -= p[-1]
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def noisy_odometry(true_poses: np.ndarray, rng: np.random.Generator, trans_noise_frac: float = 0.02,
                   rot_noise_frac: float = 0.02, rot_per_m_rad: float = 0.005, scale_bias: float = 0.0,
                   rot_bias_per_m_rad: float = 0.0) -> np.ndarray:
    """Cumulative dead-reckoning poses ``(n, 3)`` from ``true_poses``: each true increment is
    corrupted by Gaussian noise proportional to its size (fractions of the translation / rotation,
    plus ``rot_per_m_rad`` of heading noise per metre) and by systematic errors (translation scale
    ``1 + scale_bias``, heading drift ``rot_bias_per_m_rad`` per metre, as unequal wheel radii give),
    starting at ``true_poses[0]``."""
    inc = relative(true_poses[:-1], true_poses[1:])
    d = np.hypot(inc[:, 0], inc[:, 1])
    noisy = inc.copy()
    noisy[:, :2] *= 1.0 + scale_bias
    noisy[:, 2] += rot_bias_per_m_rad * d
    noisy[:, 0] += rng.normal(0.0, 1.0, d.size) * trans_noise_frac * d
    noisy[:, 1] += rng.normal(0.0, 1.0, d.size) * trans_noise_frac * d
    noisy[:, 2] += rng.normal(0.0, 1.0, d.size) * (rot_noise_frac * np.abs(inc[:, 2]) + rot_per_m_rad * d)
    out = np.empty_like(true_poses)
    out[0] = true_poses[0]
    for k in range(noisy.shape[0]):
        out[k + 1] = compose(out[k], noisy[k])
    return out
