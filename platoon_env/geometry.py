"""SE(2) poses and vectorised transforms.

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
