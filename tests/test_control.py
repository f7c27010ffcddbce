"""The paper's control (§4): tracking law eq. (8), gap law eq. (9), path generation."""

import math

import numpy as np
import pytest

from platoon_env.control.laws import MIN_COS_HEADING, gap_speed, tracking_yaw_rate
from platoon_env.control.path import (
    PathSamples,
    fillet_polyline,
    fit_smoothing_spline,
    generate_target_path,
    offset_knots,
    select_knots,
)


# ------------------------------------------------------------------ eq. (8)
def test_eq8_by_hand():
    v, y, th, kappa, k1, k2 = 0.2, 0.1, 0.05, 0.5, 2.0, 3.0
    rho = 1 / kappa
    expected = v * (-(k1 * y + k2 * math.sin(th)) / math.cos(th) + math.cos(th) / (rho - y))
    assert tracking_yaw_rate(v, y, th, kappa, k1, k2) == pytest.approx(expected, rel=1e-12)


def test_eq8_on_the_path_follows_the_curvature():
    assert tracking_yaw_rate(0.3, 0.0, 0.0, 0.25, 1.0, 1.0) == pytest.approx(0.3 * 0.25)
    assert tracking_yaw_rate(0.3, 0.0, 0.0, -0.25, 1.0, 1.0) == pytest.approx(-0.3 * 0.25)


def test_eq8_straight_path_limit_is_smooth():
    """rho_d -> infinity: the curvature form gives exactly the limit, no division by zero."""
    on_straight = tracking_yaw_rate(0.2, 0.3, 0.1, 0.0, 2.0, 3.0)
    assert on_straight == pytest.approx(0.2 * -(2.0 * 0.3 + 3.0 * math.sin(0.1)) / math.cos(0.1))
    for kappa in (1e-6, 1e-9, -1e-9):
        assert tracking_yaw_rate(0.2, 0.3, 0.1, kappa, 2.0, 3.0) == pytest.approx(on_straight, abs=1e-6)


def test_eq8_singular_heading_is_bounded_and_turns_back():
    for th in (math.pi / 2, -math.pi / 2, 0.99 * math.pi, -0.99 * math.pi):
        w = tracking_yaw_rate(0.2, 0.0, th, 0.0, 2.0, 3.0)
        assert math.isfinite(w)
        assert abs(w) <= 0.2 * 3.0 / MIN_COS_HEADING + 1e-12
        assert math.copysign(1, w) == -math.copysign(1, math.sin(th))  # turns back towards the path
    # robot at the centre of curvature: finite
    assert math.isfinite(tracking_yaw_rate(0.2, 2.0, 0.0, 0.5, 2.0, 3.0))


def test_eq8_closed_loop_converges_like_second_order_in_arc_length():
    """Kinematic simulation along a straight line: y'' + K2 y' + K1 y = 0 in arc length."""
    k1, k2, v, ds = 1.0, 2.0, 0.3, 1e-3
    y, th = 0.5, 0.0
    for _ in range(int(8.0 / ds)):
        w = tracking_yaw_rate(v, y, th, 0.0, k1, k2)
        dt = ds / (v * math.cos(th))
        y += v * math.sin(th) * dt
        th += w * dt
    # critically damped, s = 8 m: y(s) = y0 (1 + s) e^{-s}
    assert y == pytest.approx(0.5 * 9 * math.exp(-8), abs=2e-3)


# ------------------------------------------------------------------ eq. (9)
def test_eq9_by_hand():
    assert gap_speed(0.15, 0.2, 1.5, 0.8, 0.1) == pytest.approx(0.15 + 0.8 * 0.2 + 0.1 * 1.5)
    assert gap_speed(0.15, 0.0, 0.0, 0.8, 0.1) == 0.15  # pure feed-forward at zero error


def test_eq9_pi_removes_constant_disturbance():
    """A follower whose wheels under-deliver by 10 %: P alone leaves an offset, PI does not."""
    def run(k4):
        gap, integ, dt = 2.0, 0.0, 0.1
        for _ in range(3000):
            e = gap - 1.5
            integ += e * dt
            v = 0.9 * gap_speed(0.2, e, integ, 0.8, k4)
            gap += (0.2 - v) * dt
        return gap - 1.5
    assert abs(run(0.0)) > 0.02
    assert abs(run(0.12)) < 1e-3


# ------------------------------------------------------------------ path
def test_fillet_polyline_square_loop():
    sq = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    r = 2.0
    path = fillet_polyline(sq, r, 0.01, closed=True)
    expected = 4 * (10 - 2 * r) + 2 * math.pi * r
    assert path.length_m == pytest.approx(expected, rel=1e-3)
    np.testing.assert_allclose([path.x[0], path.y[0]], [r, 0.0], atol=1e-9)
    np.testing.assert_allclose([path.x[-1], path.y[-1]], [r, 0.0], atol=1e-9)
    assert path.curvature.max() == pytest.approx(1 / r)
    two = fillet_polyline(sq, r, 0.01, closed=True, laps=2)
    assert two.length_m == pytest.approx(2 * expected, rel=1e-3)


def test_projection_signs():
    p = PathSamples(np.linspace(0, 10, 101), np.zeros(101))
    pr = p.project(3.3, 0.4, 0.2)
    assert pr.s_m == pytest.approx(3.3) and pr.lateral_m == pytest.approx(0.4)
    assert pr.heading_error_rad == pytest.approx(0.2)
    assert p.project(3.3, -0.4, -3.0).lateral_m == pytest.approx(-0.4)


def test_offset_knots_left_is_positive():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, math.pi / 2]])
    k = offset_knots(poses, 1.0)
    np.testing.assert_allclose(k, [[0.0, 1.0], [0.0, 0.0]], atol=1e-12)


def test_select_knots_spacing_and_newest_included():
    s = np.linspace(0.0, 10.0, 201)
    idx = select_knots(s, 4.0, 0.5)
    assert idx[-1] == 200
    assert s[idx[0]] == pytest.approx(4.0, abs=0.05)
    np.testing.assert_allclose(np.diff(s[idx]), 0.5, atol=0.051)


def test_spline_recovers_circle_curvature_and_smooths_noise():
    r = 4.0
    a = np.linspace(0, 1.5, 40)
    knots = np.column_stack([r * np.sin(a), r - r * np.cos(a)])
    path = fit_smoothing_spline(knots, 0.0, 0.05, 5.0)
    mid = slice(len(path) // 4, 3 * len(path) // 4)
    np.testing.assert_allclose(path.curvature[mid], 1 / r, rtol=2e-3)
    rng = np.random.default_rng(0)
    noisy = knots + rng.normal(0, 0.03, knots.shape)
    smooth = fit_smoothing_spline(noisy, 0.03, 0.05, 5.0)
    dist = np.abs(np.hypot(smooth.x, smooth.y - r) - r)
    assert dist[5:-5].max() < 0.04  # the smoothed path stays near the true circle
    assert np.all(np.isfinite(smooth.curvature))
    # curvature is continuous: no jumps between neighbouring samples
    assert np.abs(np.diff(smooth.curvature)).max() < 0.2


def test_generate_target_path_offsets_a_straight_track():
    xs = np.linspace(0.0, 6.0, 121)
    track = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    s = xs.copy()
    path, knots = generate_target_path(track, s, 1.0, -1.0, 0.4, 0.02, 0.05, 5.0)
    np.testing.assert_allclose(knots[:, 1], -1.0)
    np.testing.assert_allclose(path.y, -1.0, atol=1e-6)
    assert 0.6 <= path.x[0] <= 1.0 and path.x[-1] == pytest.approx(6.0)
    np.testing.assert_allclose(path.curvature, 0.0, atol=1e-6)


def test_degenerate_knots():
    two = fit_smoothing_spline(np.array([[0.0, 0.0], [1.0, 1.0]]), 0.02, 0.05, 5.0)
    assert two.length_m == pytest.approx(math.sqrt(2))
    with pytest.raises(ValueError):
        fit_smoothing_spline(np.array([[0.0, 0.0], [0.0, 0.0]]), 0.02, 0.05, 5.0)
