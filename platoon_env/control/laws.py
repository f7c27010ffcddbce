"""The paper's tracking law, eq. (8), and gap law, eq. (9), as pure functions.

Sign conventions: the lateral error ``y_d`` is positive when the robot is *left* of the target
path, the heading error ``theta_d`` is robot heading minus path heading, and the path curvature
``kappa = 1/rho_d`` is positive for a left turn. Eq. (8) is written with the curvature instead of
the radius: ``cos(theta_d)/(rho_d - y_d) = kappa*cos(theta_d)/(1 - kappa*y_d)``, which is exact and
goes smoothly to 0 on a straight path (``rho_d -> inf``).

Both laws are compiled (numba) so the batched simulator and the batched controller call them from
their kernels; from Python they are called like any function.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["tracking_yaw_rate", "gap_speed", "MIN_COS_HEADING", "MIN_CURVATURE_DENOM"]

MIN_COS_HEADING = 0.2  # cos(theta_d) is floored here: the law is singular at |theta_d| = pi/2
MIN_CURVATURE_DENOM = 0.1  # 1 - kappa*y_d is floored here: robot at the path's centre of curvature


@njit(cache=True)
def tracking_yaw_rate(v_mps: float, y_d_m: float, theta_d_rad: float, curvature_per_m: float,
                      k1_per_m2: float, k2_per_m: float) -> float:
    """Eq. (8): target yaw rate [rad/s]

    ``theta_dot* = v* [ -(K1 y_d + K2 sin theta_d) / cos theta_d + cos theta_d / (rho_d - y_d) ]``.

    With it the lateral error obeys ``y'' + K2 y' + K1 y = 0`` in arc length. ``cos theta_d`` is
    floored at ``MIN_COS_HEADING`` (keeping the sign of the correction, so a robot facing across
    or against the path still turns back towards it) and ``1 - kappa*y_d`` at
    ``MIN_CURVATURE_DENOM``.
    """
    c = math.cos(theta_d_rad)
    c_safe = max(c, MIN_COS_HEADING)
    denom = max(1.0 - curvature_per_m * y_d_m, MIN_CURVATURE_DENOM)
    feedback = -(k1_per_m2 * y_d_m + k2_per_m * math.sin(theta_d_rad)) / c_safe
    feedforward = curvature_per_m * max(c, 0.0) / denom
    return v_mps * (feedback + feedforward)


@njit(cache=True)
def gap_speed(v_leader_mps: float, gap_error_m: float, gap_error_integral_m_s: float,
              k3_per_s: float, k4_per_s2: float) -> float:
    """Eq. (9): target speed [m/s] ``v* = v_t + K3 (l_t - d2) + K4 sum (l_t - d2)``.

    The paper's sum over control steps is written as the time integral ``∫(l_t - d2) dt`` (the
    caller accumulates ``e * dt``), so ``K4`` has units 1/s^2 and does not depend on the control
    period.
    """
    return v_leader_mps + k3_per_s * gap_error_m + k4_per_s2 * gap_error_integral_m_s
