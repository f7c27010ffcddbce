"""Paths as densely sampled curves, projection onto them, and the paper's path generation (§4.1).

A :class:`PathSamples` is an open polyline with, at every sample, the arc length ``s`` [m], the
heading [rad] and the signed curvature ``kappa`` [1/m] (positive = turning left). The paper's
target path is built by :func:`generate_target_path`: knots selected from the leader's track,
offset sideways by ``d1`` (positive = left of the leader's heading), and a smoothing cubic
spline through them (``scipy.interpolate.splprep``), which gives a curve with continuous
curvature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from platoon_env.control.spline import parcur_fit, sample_spline
from platoon_env.util.geometry import fillet_points, wrap, wrap_angle

__all__ = [
    "PathSamples",
    "Projection",
    "project_polyline",
    "project_pose",
    "interp_clamped",
    "fillet_polyline",
    "select_knots",
    "offset_knots",
    "fit_smoothing_spline",
    "generate_target_path",
]


@njit(cache=True)
def project_polyline(xs, ys, px, py, i0, i1):
    """Closest point to ``(px, py)`` on segments ``i0 .. i1-1`` of the polyline ``(xs, ys)``.

    Returns ``(segment index, fraction t in [0, 1] along it, squared distance)``.
    """
    best_i = i0
    best_t = 0.0
    best_d2 = 1e300
    for i in range(i0, i1):
        ax = xs[i]
        ay = ys[i]
        dx = xs[i + 1] - ax
        dy = ys[i + 1] - ay
        ll = dx * dx + dy * dy
        t = 0.0
        if ll > 0.0:
            t = ((px - ax) * dx + (py - ay) * dy) / ll
            if t < 0.0:
                t = 0.0
            elif t > 1.0:
                t = 1.0
        ex = ax + t * dx - px
        ey = ay + t * dy - py
        d2 = ex * ex + ey * ey
        if d2 < best_d2:
            best_d2 = d2
            best_i = i
            best_t = t
    return best_i, best_t, best_d2


@njit(cache=True)
def project_pose(xs, ys, ss, headings, curvatures, px, py, theta, i0, i1):
    """Project the pose ``(px, py, theta)`` on the sampled path ``(xs, ys, ss, headings,
    curvatures)``, searching segments ``i0 .. i1-1``.

    Returns ``(segment index, arc length s [m], lateral offset [m] (left +), heading error [rad]
    (pose heading minus path heading, wrapped), curvature [1/m] interpolated at the foot point,
    path heading [rad])``. The path heading is that of the foot point's segment (the sample heading
    where the segment has zero length)."""
    i, t, _ = project_polyline(xs, ys, px, py, i0, i1)
    x0 = xs[i]
    x1 = xs[i + 1]
    y0 = ys[i]
    y1 = ys[i + 1]
    s0 = ss[i]
    s1 = ss[i + 1]
    fx = x0 + t * (x1 - x0)
    fy = y0 + t * (y1 - y0)
    hd = math.atan2(y1 - y0, x1 - x0) if s1 > s0 else headings[i]
    lateral = -math.sin(hd) * (px - fx) + math.cos(hd) * (py - fy)
    s = s0 + t * (s1 - s0)
    k0 = curvatures[i]
    kappa = k0 + t * (curvatures[i + 1] - k0)
    return i, s, lateral, wrap(theta - hd), kappa, hd


@njit(cache=True)
def interp_clamped(x, xp, fp, n):
    """Linear interpolation of ``fp[:n]`` at ``x`` over the increasing ``xp[:n]``, clamped to the
    end values (``numpy.interp``'s arithmetic)."""
    if x >= xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    lo = 0
    hi = n - 1
    while hi - lo > 1:  # largest j with xp[j] <= x
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    if xp[lo] == x:
        return fp[lo]
    slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo])
    return slope * (x - xp[lo]) + fp[lo]


@dataclass(frozen=True)
class Projection:
    """A pose projected on a path.

    ``lateral_m`` is positive when the point is left of the path; ``heading_error_rad`` is the
    pose heading minus the path heading, wrapped to (-pi, pi].
    """

    index: int  # segment index of the foot point
    s_m: float  # arc length of the foot point
    lateral_m: float
    heading_error_rad: float
    curvature_per_m: float
    path_heading_rad: float


class PathSamples:
    """An open, densely sampled planar path (at least two distinct samples)."""

    __slots__ = ("x", "y", "heading", "curvature", "s")

    def __init__(self, x, y, heading=None, curvature=None) -> None:
        x = np.ascontiguousarray(x, dtype=float)
        y = np.ascontiguousarray(y, dtype=float)
        if x.ndim != 1 or x.shape != y.shape or x.size < 2:
            raise ValueError(f"PathSamples needs matching 1-D x and y with >= 2 samples, got {x.shape}, {y.shape}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("PathSamples x and y must be finite")
        seg = np.hypot(np.diff(x), np.diff(y))
        self.x, self.y = x, y
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        if heading is None:
            h = np.arctan2(np.diff(y), np.diff(x))
            heading = np.concatenate([h, h[-1:]])
        self.heading = np.ascontiguousarray(heading, dtype=float)
        if curvature is None:
            curvature = np.zeros_like(x)
            if x.size >= 3:
                dh = wrap_angle(np.diff(self.heading[:-1]))
                ds = 0.5 * (seg[1:] + seg[:-1])
                curvature[1:-1] = np.where(ds > 0, dh / np.maximum(ds, 1e-12), 0.0)
        self.curvature = np.ascontiguousarray(curvature, dtype=float)

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    def __len__(self) -> int:
        return int(self.x.size)

    def project(self, x: float, y: float, theta: float = 0.0, hint: int | None = None,
                window: int | None = None) -> Projection:
        """Project the pose ``(x, y, theta)``. With ``hint`` (a previous segment index) only the
        segments within ``window`` samples of it are searched (needed on self-crossing loops)."""
        n_seg = self.x.size - 1
        if hint is None or window is None:
            i0, i1 = 0, n_seg
        else:
            i0 = max(0, min(hint, n_seg - 1) - window)
            i1 = min(n_seg, hint + window + 1)
        i, s, lateral, dth, kappa, hd = project_pose(self.x, self.y, self.s, self.heading, self.curvature,
                                                     float(x), float(y), float(theta), i0, i1)
        return Projection(int(i), float(s), float(lateral), float(dth), float(kappa), float(hd))

    def point_at(self, s) -> np.ndarray:
        """Points ``(..., 2)`` at arc lengths ``s`` (clamped to the path)."""
        s = np.asarray(s, dtype=float)
        return np.stack([np.interp(s, self.s, self.x), np.interp(s, self.s, self.y)], axis=-1)

    def heading_at(self, s) -> np.ndarray:
        idx = np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, self.x.size - 2)
        return np.arctan2(self.y[idx + 1] - self.y[idx], self.x[idx + 1] - self.x[idx])

    def curvature_at(self, s) -> np.ndarray:
        return np.interp(np.asarray(s, dtype=float), self.s, self.curvature)


# ---------------------------------------------------------------------------- routes
def fillet_polyline(waypoints: np.ndarray, radius_m: float, spacing_m: float, closed: bool,
                    laps: int = 1) -> PathSamples:
    """The route through ``waypoints`` with its corners rounded, as a :class:`PathSamples` (see
    :func:`platoon_env.util.geometry.fillet_points` for the geometry)."""
    x, y, k = fillet_points(waypoints, radius_m, spacing_m, closed, laps)
    return PathSamples(x, y, np.arctan2(np.gradient(y), np.gradient(x)), k)


# ---------------------------------------------------------------------------- paper §4.1
def select_knots(track_s: np.ndarray, s_from: float, spacing_m: float) -> np.ndarray:
    """Indices of the track poses used as knots: the newest pose, then one every ``spacing_m`` of
    arc length going back until arc length ``s_from`` is covered. Returned oldest first."""
    s_last = float(track_s[-1])
    n_back = max(int(math.ceil((s_last - s_from) / spacing_m - 1e-9)), 1)
    targets = s_last - spacing_m * np.arange(n_back + 1)[::-1]
    idx = np.searchsorted(track_s, targets, side="left")
    idx = np.clip(idx, 0, track_s.size - 1)
    idx = np.unique(idx)
    if idx[-1] != track_s.size - 1:
        idx = np.append(idx, track_s.size - 1)
    return idx


def offset_knots(poses: np.ndarray, d1_m: float) -> np.ndarray:
    """Knot positions ``(m, 2)`` moved ``d1_m`` to the left of each pose's heading."""
    poses = np.asarray(poses, dtype=float)
    if d1_m == 0.0:
        return poses[:, :2].copy()
    return np.column_stack([poses[:, 0] - d1_m * np.sin(poses[:, 2]),
                            poses[:, 1] + d1_m * np.cos(poses[:, 2])])


def fit_smoothing_spline(knots: np.ndarray, smoothing_std_m: float, sample_spacing_m: float,
                         max_curvature_per_m: float) -> PathSamples:
    """Smoothing cubic spline through ``knots`` ``(m, 2)`` sampled every ``sample_spacing_m``.

    FITPACK's parametric smoothing spline (``parcur``, as ``scipy.interpolate.splprep``) with the
    chord-length parameter and smoothing ``s = m * std^2`` (the expected sum of squared knot
    residuals). Curvature comes from the spline's analytic derivatives, so it is continuous along
    the path. With fewer than 4 distinct knots the degree drops (to a straight segment for 2
    knots). See :mod:`platoon_env.control.spline`.
    """
    k = np.asarray(knots, dtype=float)
    keep = np.concatenate([[True], np.hypot(np.diff(k[:, 0]), np.diff(k[:, 1])) > 1e-6])
    k = k[keep]
    if k.shape[0] < 2:
        raise ValueError("fit_smoothing_spline needs at least 2 distinct knots")
    chord = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(k[:, 0]), np.diff(k[:, 1])))])
    total = chord[-1]
    n_samples = max(int(math.ceil(total / sample_spacing_m)) + 1, 2)
    degree = min(3, k.shape[0] - 1)
    if degree == 1:
        t = np.linspace(0.0, 1.0, n_samples)
        x = k[0, 0] + t * (k[-1, 0] - k[0, 0])
        y = k[0, 1] + t * (k[-1, 1] - k[0, 1])
        hd = math.atan2(k[-1, 1] - k[0, 1], k[-1, 0] - k[0, 0])
        return PathSamples(x, y, np.full(n_samples, hd), np.zeros(n_samples))
    t_knots, coeffs = parcur_fit(k, chord, k.shape[0] * smoothing_std_m ** 2, degree)
    x, y, heading, kappa = (np.empty(n_samples) for _ in range(4))
    sample_spline(t_knots, coeffs, degree, total, n_samples, max_curvature_per_m, x, y, heading, kappa)
    return PathSamples(x, y, heading, kappa)


def generate_target_path(track_poses: np.ndarray, track_s: np.ndarray, s_from: float, d1_m: float,
                         knot_spacing_m: float, smoothing_std_m: float, sample_spacing_m: float,
                         max_curvature_per_m: float) -> tuple[PathSamples, np.ndarray]:
    """The paper's target path: knots from the leader's track (from arc length ``s_from`` to the
    newest pose), offset by ``d1_m``, smoothed cubic spline. Returns the path and the knots."""
    idx = select_knots(track_s, s_from, knot_spacing_m)
    knots = offset_knots(track_poses[idx], d1_m)
    return fit_smoothing_spline(knots, smoothing_std_m, sample_spacing_m, max_curvature_per_m), knots
