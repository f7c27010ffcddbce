"""Optional EM grid alignment (SlamConfig.align_grid) and the scalar SE(2) helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from platoon_env.slam._se2 import compose3, relative3, wrap
from platoon_env.slam.alignment import GridFrame, dominant_orientation
from platoon_env.slam.config import SlamConfig
from platoon_env.slam.estimators import ScanMatcherSLAM
from platoon_env.slam.synthetic import box_world, cast_scan, sim_geometry
from platoon_env.util.geometry import compose, relative, transform_points, wrap_angle


@pytest.mark.parametrize("deg", [0.0, 7.0, -20.0, 44.0])
def test_dominant_orientation_of_a_rotated_room(deg):
    g = sim_geometry()
    room = box_world(8.0, 5.0) - np.array([4.0, 2.5, 4.0, 2.5])
    rot = np.array([0.0, 0.0, math.radians(deg)])
    room = np.c_[transform_points(rot, room[:, :2]), transform_points(rot, room[:, 2:])]
    pose = np.array([0.3, -0.2, 0.4])
    r = cast_scan(room, pose, g)
    hits = np.c_[g.mount_x_m + r * g.beam_cos, g.mount_y_m + r * g.beam_sin]
    phi = dominant_orientation(transform_points(pose, hits))
    assert abs(wrap_angle(4 * (phi - math.radians(deg)))) / 4 < math.radians(0.5)


def test_no_dominant_direction_gives_zero():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = np.c_[3 * np.cos(t), 3 * np.sin(t)]
    assert dominant_orientation(circle) == 0.0
    assert dominant_orientation(np.zeros((2, 2))) == 0.0


def test_grid_frame_round_trip():
    p = np.array([1.0, -2.0, 3.0])
    for f in (GridFrame(0.3), GridFrame(0.3, 0.125), GridFrame(0.0, 0.125)):
        np.testing.assert_allclose(f.to_world(f.to_grid(p)), [1.0, -2.0, wrap(3.0)], atol=1e-12)
        np.testing.assert_allclose(f.to_grid(p)[:2] + f.offset_m, f.to_map(p)[:2], atol=1e-12)
    np.testing.assert_array_equal(GridFrame(0.0).to_grid(p), p)
    np.testing.assert_allclose(GridFrame(0.0, 0.125).to_grid(p), [0.875, -2.125, 3.0], atol=1e-12)
    np.testing.assert_array_equal(GridFrame(0.0, 0.125).to_map(p), p)


def test_aligned_estimator_reports_poses_in_the_callers_frame():
    g = sim_geometry()
    off = SlamConfig().grid_offset_m  # walls kept at the same place relative to the (rotated) cells
    room = box_world(8.0, 5.0) + np.array([0.31, 0.17, 0.31, 0.17]) + off
    rot = np.array([0.0, 0.0, math.radians(12.0)])
    room = np.c_[transform_points(rot, room[:, :2]), transform_points(rot, room[:, 2:])]
    start = compose(rot, [3.0 + off, 2.5 + off, 0.2])
    slam = ScanMatcherSLAM(SlamConfig(align_grid=True), g, rng=np.random.default_rng(0))
    slam.reset(start)
    for k in range(20):
        truth = compose(start, [0.03 * k, 0.0, 0.0])
        step = slam.update(cast_scan(room, truth, g), compose(start, [0.03 * k, 0.0, 0.0]))
        assert np.hypot(*(step.pose[:2] - truth[:2])) < 0.15
    assert abs(wrap_angle(4 * (slam.grid_frame.yaw_rad - math.radians(12.0)))) / 4 < math.radians(1.0)


def test_scalar_se2_helpers_match_geometry():
    rng = np.random.default_rng(0)
    for _ in range(50):
        a, b = rng.normal(0, 3, 3), rng.normal(0, 3, 3)
        np.testing.assert_allclose(relative3(a, b), relative(a, b), atol=1e-12)
        np.testing.assert_allclose(compose3(a, b), compose(a, b), atol=1e-12)
    assert wrap(-math.pi) == math.pi and wrap(3 * math.pi) == pytest.approx(math.pi)
