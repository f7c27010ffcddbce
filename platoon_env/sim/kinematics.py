"""Differential-drive kinematics and wheel-encoder odometry, as small compiled kernels.

Body velocity ``(v, omega)`` and wheel rim speeds relate by ``v_l = v - omega*b/2`` and
``v_r = v + omega*b/2`` (``b`` the track width). Over an interval with constant ``(v, omega)``
the pose moves along an exact circular arc (a straight line when ``omega == 0``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from platoon_env.util.geometry import wrap

__all__ = ["arc_step", "limit_velocity", "odometry_step", "wrap"]


@njit(cache=True)
def arc_step(x, y, th, v, omega, dt):
    """Exact pose after moving ``dt`` [s] at constant ``v`` [m/s], ``omega`` [rad/s]."""
    if abs(omega) < 1e-12:
        return x + v * dt * math.cos(th), y + v * dt * math.sin(th), th
    th1 = th + omega * dt
    r = v / omega
    return x + r * (math.sin(th1) - math.sin(th)), y - r * (math.cos(th1) - math.cos(th)), wrap(th1)


@njit(cache=True)
def limit_velocity(v, omega, v_cmd, omega_cmd, dt, max_speed, max_yaw_rate, max_accel,
                   max_yaw_accel, max_wheel_speed, half_track):
    """New body velocity after ``dt``. The command is clamped to the speed limits and scaled down
    (keeping its curvature) until neither wheel exceeds its rim-speed limit; the velocity then
    moves towards it within the acceleration limits."""
    v_t = min(max(v_cmd, -max_speed), max_speed)
    w_t = min(max(omega_cmd, -max_yaw_rate), max_yaw_rate)
    wheel = max(abs(v_t - w_t * half_track), abs(v_t + w_t * half_track))
    if wheel > max_wheel_speed:
        k = max_wheel_speed / wheel
        v_t *= k
        w_t *= k
    dv_max = max_accel * dt
    dw_max = max_yaw_accel * dt
    v_new = v + min(max(v_t - v, -dv_max), dv_max)
    w_new = omega + min(max(w_t - omega, -dw_max), dw_max)
    wheel = max(abs(v_new - w_new * half_track), abs(v_new + w_new * half_track))
    if wheel > max_wheel_speed:  # only while accelerating from an over-limit state
        k = max_wheel_speed / wheel
        v_new *= k
        w_new *= k
    return v_new, w_new


@njit(cache=True)
def odometry_step(ox, oy, oth, ds_left, ds_right, track_width):
    """Dead-reckoning update from measured wheel travels [m] (midpoint rule)."""
    ds = 0.5 * (ds_left + ds_right)
    dth = (ds_right - ds_left) / track_width
    mid = oth + 0.5 * dth
    return ox + ds * math.cos(mid), oy + ds * math.sin(mid), wrap(oth + dth)


def wheel_speeds(v: float, omega: float, track_width_m: float) -> np.ndarray:
    """``(v_left, v_right)`` rim speeds [m/s] for a body velocity."""
    return np.array([v - 0.5 * omega * track_width_m, v + 0.5 * omega * track_width_m])
