"""SE(2) poses and vectorised transforms; polylines with rounded corners.

A pose is ``(x, y, theta)`` in metres and radians, expressed in the map frame; ``theta`` is the
heading, counter-clockwise from the +x axis, wrapped to ``(-pi, pi]``. Arrays of poses have shape
``(..., 3)``. Every function here is pure numpy and broadcasts over leading dimensions.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "wrap",
    "compose1",
    "inverse1",
    "relative1",
    "wrap_angle",
    "compose",
    "inverse",
    "relative",
    "transform_points",
    "to_frame",
    "fillet_points",
]


@njit(cache=True, inline="always")
def wrap(a):
    """One angle [rad] wrapped to (-pi, pi], compiled (for kernels): ``pi - ((pi - a) mod 2 pi)``,
    the same arithmetic as :func:`wrap_angle`."""
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@njit(cache=True)
def inverse1(x, y, th):
    """:func:`inverse` of one pose, compiled: returns the inverse pose as a tuple."""
    c = math.cos(th)
    s = math.sin(th)
    return -c * x - s * y, s * x - c * y, wrap(-th)


@njit(cache=True)
def compose1(ax, ay, ath, bx, by, bth):
    """:func:`compose` of two poses, compiled (same arithmetic): ``a ⊕ b`` as a tuple."""
    c = math.cos(ath)
    s = math.sin(ath)
    return ax + c * bx - s * by, ay + s * bx + c * by, wrap(ath + bth)


@njit(cache=True)
def relative1(ax, ay, ath, bx, by, bth):
    """:func:`relative` of two poses, compiled: ``⊖a ⊕ b`` as a tuple."""
    ix, iy, ith = inverse1(ax, ay, ath)
    return compose1(ix, iy, ith, bx, by, bth)


def wrap_angle(angle):
    """Wrap angles [rad] to ``(-pi, pi]``. Works on scalars and arrays."""
    if isinstance(angle, float):
        return math.pi - ((math.pi - angle) % (2.0 * math.pi))
    wrapped = np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2.0 * np.pi)
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return wrapped


def compose(a, b) -> np.ndarray:
    """Pose composition ``a ⊕ b``: pose ``b`` given in frame ``a``, expressed in ``a``'s parent."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim == 1 and b.ndim == 1:  # fast path for single poses (hot in the env loop)
        c, s = math.cos(a[2]), math.sin(a[2])
        bx, by = float(b[0]), float(b[1])
        return np.array([a[0] + c * bx - s * by, a[1] + s * bx + c * by, wrap_angle(float(a[2] + b[2]))])
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    th = wrap_angle(a[..., 2] + b[..., 2])
    return np.stack([x, y, np.asarray(th)], axis=-1)


def inverse(a) -> np.ndarray:
    """Inverse pose ``⊖a`` such that ``compose(a, inverse(a)) == 0``."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        c, s = math.cos(a[2]), math.sin(a[2])
        return np.array([-c * a[0] - s * a[1], s * a[0] - c * a[1], wrap_angle(float(-a[2]))])
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -c * a[..., 0] - s * a[..., 1]
    y = s * a[..., 0] - c * a[..., 1]
    return np.stack([x, y, np.asarray(wrap_angle(-a[..., 2]))], axis=-1)


def relative(a, b) -> np.ndarray:
    """``⊖a ⊕ b``: pose ``b`` expressed in the frame of pose ``a`` (e.g. an odometry increment)."""
    return compose(inverse(a), b)


def transform_points(pose, points) -> np.ndarray:
    """Map points ``(..., 2)`` given in the frame of ``pose`` into the parent frame."""
    pose = np.asarray(pose, dtype=float)
    pts = np.asarray(points, dtype=float)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    out = np.empty_like(pts)
    out[..., 0] = pose[0] + c * pts[..., 0] - s * pts[..., 1]
    out[..., 1] = pose[1] + s * pts[..., 0] + c * pts[..., 1]
    return out


def to_frame(pose, points) -> np.ndarray:
    """Inverse of :func:`transform_points`: parent-frame points expressed in the frame of ``pose``."""
    pose = np.asarray(pose, dtype=float)
    pts = np.asarray(points, dtype=float)
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx = pts[..., 0] - pose[0]
    dy = pts[..., 1] - pose[1]
    out = np.empty_like(pts)
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    return out


def _corner(a: np.ndarray, b: np.ndarray, c: np.ndarray, radius_m: float):
    """Fillet of the corner ``a -> b -> c``: (tangent-in, tangent-out, centre, r, start angle,
    turn angle) or ``None`` for a straight-through corner. The radius shrinks so the arc's
    tangent points stay within half of each adjacent segment."""
    la, lc = float(np.hypot(*(b - a))), float(np.hypot(*(c - b)))
    u0 = (b - a) / max(la, 1e-12)
    u1 = (c - b) / max(lc, 1e-12)
    turn = math.atan2(u0[0] * u1[1] - u0[1] * u1[0], float(u0 @ u1))
    if abs(turn) < 1e-9 or radius_m <= 0.0:
        return None
    half_tan = math.tan(abs(turn) / 2.0)
    r = min(radius_m, 0.5 * min(la, lc) / half_tan)
    d = r * half_tan
    t_in, t_out = b - u0 * d, b + u1 * d
    sign = 1.0 if turn > 0 else -1.0
    centre = t_in + np.array([-u0[1], u0[0]]) * sign * r
    a0 = math.atan2(t_in[1] - centre[1], t_in[0] - centre[0])
    return t_in, t_out, centre, r, a0, turn


def fillet_points(waypoints: np.ndarray, radius_m: float, spacing_m: float, closed: bool,
                  laps: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Round the corners of a polyline with circular arcs of ``radius_m`` (smaller where the
    adjacent segments are too short) and sample it about every ``spacing_m``: ``(x, y, curvature)``
    arrays [m, m, 1/m] (signed, positive turning left; 0 on straights).

    An open route runs from the first to the last waypoint. A closed route (the last waypoint
    connects back to the first) starts where the arc of corner 0 ends, on the straight from
    waypoint 0 to waypoint 1, and goes round ``laps`` times back to that point.
    """
    p = np.asarray(waypoints, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2 or not np.all(np.isfinite(p)):
        raise ValueError(f"route waypoints must be a finite (N>=2, 2) array, got shape {p.shape}")
    if closed and p.shape[0] < 3:
        raise ValueError("a closed route needs at least 3 waypoints")
    if closed:
        q = np.vstack([p[-1:], np.tile(p, (laps, 1)), p[:2]])
        corners = range(2, q.shape[0] - 1)  # corner 0 of the first lap is where we start
        first = _corner(q[0], q[1], q[2], radius_m)
        cur = first[1] if first is not None else q[1]
    else:
        q = p
        corners = range(1, q.shape[0] - 1)
        cur = q[0]
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    ks: list[np.ndarray] = []

    def line(a: np.ndarray, b: np.ndarray) -> None:
        m = max(int(math.ceil(float(np.hypot(*(b - a))) / spacing_m)), 1)
        t = np.arange(m) / m
        xs.append(a[0] + t * (b[0] - a[0]))
        ys.append(a[1] + t * (b[1] - a[1]))
        ks.append(np.zeros(m))

    for i in corners:
        g = _corner(q[i - 1], q[i], q[i + 1], radius_m)
        if g is None:
            line(cur, q[i])
            cur = q[i]
            continue
        t_in, t_out, centre, r, a0, turn = g
        line(cur, t_in)
        m = max(int(math.ceil(r * abs(turn) / spacing_m)), 1)
        ang = a0 + np.arange(m) / m * turn
        xs.append(centre[0] + r * np.cos(ang))
        ys.append(centre[1] + r * np.sin(ang))
        ks.append(np.full(m, math.copysign(1.0 / r, turn)))
        cur = t_out
    if not closed:
        line(cur, q[-1])
        cur = q[-1]
    x = np.concatenate(xs + [np.array([cur[0]])])
    y = np.concatenate(ys + [np.array([cur[1]])])
    k = np.concatenate(ks + [np.zeros(1)])
    keep = np.concatenate([[True], np.hypot(np.diff(x), np.diff(y)) > 1e-9])
    return x[keep], y[keep], k[keep]
