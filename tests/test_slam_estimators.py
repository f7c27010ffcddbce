"""ScanMatcherSLAM and FollowerSLAM: the five steps, degenerate scans, validation, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from _slam_oracle import FollowerOracle

from platoon_env.slam.config import SlamConfig, preset
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.estimators import FollowerSLAM, ScanMatcherSLAM
from platoon_env.slam.measurement import build_measurement_map
from platoon_env.slam.scan import ScanGeometry, scan_points
from platoon_env.slam.synthetic import (
    box_world,
    cast_scan,
    corridor_loop_world,
    loop_trajectory,
    noisy_odometry,
    sim_geometry,
)
from platoon_env.util.geometry import compose, relative

GEOM = sim_geometry()
ROOM = box_world(10.0, 7.0) + np.array([0.37, 0.23, 0.37, 0.23])


def _rng(seed=0):
    return np.random.default_rng(seed)


def _room_scan(pose, noise=0.0, seed=0):
    return cast_scan(ROOM, pose, GEOM, np.random.default_rng(seed), noise)


# ---------------------------------------------------------------- degenerate input
def _degenerate_scans():
    n = GEOM.n_beams
    nan_neg = _room_scan((5.0, 3.5, 0.0))
    nan_neg[::3] = np.nan
    nan_neg[1::7] = -2.0
    nan_neg[2::11] = 0.0
    return {
        "all_max_range": np.full(n, GEOM.max_range_m),
        "all_inf": np.full(n, np.inf),
        "empty_all_nan": np.full(n, np.nan),
        "negative": np.full(n, -1.0),
        "nan_and_negative_mixed": nan_neg,
    }


@pytest.mark.parametrize("preset_name", ["paper", "improved"])
@pytest.mark.parametrize("name", list(_degenerate_scans()))
def test_degenerate_scans_keep_the_prediction(name, preset_name):
    scan = _degenerate_scans()[name]
    slam = ScanMatcherSLAM(preset(preset_name), GEOM, rng=_rng())
    start = np.array([5.0, 3.5, 0.1])
    slam.reset(start)
    odom = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.01], [0.1, 0.01, 0.02], [0.15, 0.01, 0.02]])
    for o in odom:
        step = slam.update(scan, o)
        assert np.all(np.isfinite(step.pose)) and np.all(np.isfinite(slam.env_map.logodds))
        expected = compose(start, relative(odom[0], o))
        if name != "nan_and_negative_mixed":
            assert not step.accepted
            np.testing.assert_allclose(step.pose, expected, atol=1e-12)


@pytest.mark.parametrize("preset_name", ["paper", "improved"])
def test_featureless_room_keeps_the_prediction(preset_name):
    # a room too large to see: every reading is a no-return, the EM only holds free space
    slam = ScanMatcherSLAM(preset(preset_name), GEOM, rng=_rng())
    big = box_world(200.0, 200.0) - 100.0
    pose = np.zeros(3)
    odom = np.zeros(3)
    for _ in range(5):
        step = slam.update(cast_scan(big, pose, GEOM), odom)
        assert not step.accepted and np.allclose(step.pose, compose(np.zeros(3), odom))
        assert np.isfinite(step.lam)
        odom = odom + np.array([0.05, 0.0, 0.0])
        pose = pose + np.array([0.05, 0.0, 0.0])
    assert not slam.env_map.binary().any()


@pytest.mark.parametrize("preset_name", ["paper", "improved"])
def test_a_single_straight_wall_does_not_make_the_estimate_jump(preset_name):
    # Only the lateral offset and the heading are observable. The estimate must stay finite, keep
    # heading and lateral position and never jump. (Along the wall it creeps backwards by up to the
    # candidate spread per scan -- the map-frontier bias of eq. (2), a known limitation.)
    wall = np.array([[-50.0, 1.37, 50.0, 1.37]])
    slam = ScanMatcherSLAM(preset(preset_name), GEOM, rng=_rng())
    prev = None
    for k in range(30):
        truth = np.array([0.045 * k, 0.0, 0.0])
        step = slam.update(cast_scan(wall, truth, GEOM), truth)
        assert np.all(np.isfinite(step.pose))
        assert abs(step.pose[1]) < 0.2 and abs(step.pose[2]) < math.radians(2.0)
        if prev is not None:
            assert np.hypot(*(step.pose[:2] - prev[:2] - [0.045, 0.0])) < 0.1
        prev = step.pose


# ---------------------------------------------------------------- single robot
def test_scan_matcher_corrects_biased_odometry_in_a_room():
    rng = _rng(3)
    truth = np.array([[2.0 + 0.045 * k, 3.5 + 0.3 * math.sin(0.05 * k), 0.3 * math.cos(0.05 * k)]
                      for k in range(120)])
    odom = noisy_odometry(truth, rng, 0.01, 0.02, 0.005, scale_bias=0.01, rot_bias_per_m_rad=-0.05)
    slam = ScanMatcherSLAM(SlamConfig.improved(), GEOM, rng=_rng(4))
    slam.reset(truth[0])
    est = np.array([slam.update(_room_scan(p, 0.01, k), o).pose for k, (p, o) in enumerate(zip(truth, odom))])
    err = np.hypot(*(est[:, :2] - truth[:, :2]).T)
    dr = np.hypot(*(compose(truth[0], relative(odom[0], odom))[:, :2] - truth[:, :2]).T)
    assert err.max() < 0.25 and err.max() < 0.5 * dr.max(), (err.max(), dr.max())


def test_scan_matcher_is_deterministic_for_a_seed():
    scans = [_room_scan((3.0 + 0.05 * k, 3.0, 0.0)) for k in range(15)]
    odom = np.array([[0.05 * k, 0.002 * k, 0.001 * k] for k in range(15)])

    def run(seed):
        s = ScanMatcherSLAM(None, GEOM, rng=_rng(seed))
        s.reset((3.0, 3.0, 0.0))
        return np.array([s.update(r, o).pose for r, o in zip(scans, odom)])

    assert np.array_equal(run(5), run(5))


def test_first_scan_initialises_the_em_at_the_initial_pose():
    slam = ScanMatcherSLAM(None, GEOM, rng=_rng())
    start = np.array([4.0, 2.0, 0.5])
    slam.reset(start)
    scan = _room_scan(start)
    step = slam.update(scan, (10.0, -3.0, 2.0))  # odometry frame is arbitrary
    assert step.match is None and np.array_equal(step.pose, start)
    # the EM lives in the grid frame: the common frame shifted by grid_offset_m
    em = EnvironmentalMap(slam.config)
    grid_start = start - [slam.config.grid_offset_m, slam.config.grid_offset_m, 0.0]
    np.testing.assert_allclose(slam.grid_frame.to_grid(start), grid_start, atol=1e-12)
    em.merge(build_measurement_map(scan_points(scan, GEOM, slam.config), grid_start, slam.config))
    assert np.array_equal(em.logodds, slam.env_map.logodds)


# ---------------------------------------------------------------- follower
def _corridor(cfg, n, seed):
    """``(world, lead, fol, lodo, fodo, rng)``: the corridor loop, the leader's and the follower's
    path (the leader 1.5 m ahead, 4.5 cm per scan) and odometry, and the generator for the scans.

    The corridor world's walls lie on whole metres. World and path are shifted with the EM grid
    (SlamConfig.grid_offset_m) so the walls keep their place relative to the cells whatever the
    offset: a world whose walls all share one sub-cell phase leaves λ flat over up to a cell and
    the result then depends on that phase (see the grid-offset test in test_slam_matching.py)."""
    off = cfg.grid_offset_m
    world = corridor_loop_world() + off
    rng = _rng(seed)
    path = loop_trajectory(0.045, 0.15) + np.array([off, off, 0.0])
    gap = int(round(1.5 / 0.045))
    lead, fol = path[gap:gap + n], path[:n]
    lodo = noisy_odometry(lead, rng, 0.01, 0.02, 0.005, 0.001, -0.015)
    fodo = noisy_odometry(fol, rng, 0.01, 0.02, 0.005, -0.001, 0.01)
    return world, lead, fol, lodo, fodo, rng


def _follower_run(n=120, cfg=None, seed=0):
    world, lead, fol, lodo, fodo, rng = _corridor(cfg or SlamConfig(), n, seed)
    f = FollowerSLAM(cfg, GEOM, rng=_rng(seed + 1))
    f.reset(fol[0], lead[0])
    out = [f.update(cast_scan(world, a, GEOM, rng, 0.01), b, cast_scan(world, c, GEOM, rng, 0.01), d)
           for a, b, c, d in zip(lead, lodo, fol, fodo)]
    return f, out, lead, fol


def test_follower_first_update_returns_the_known_poses():
    f = FollowerSLAM(None, GEOM, rng=_rng())
    own0, lead0 = np.array([3.0, 3.5, 0.0]), np.array([4.5, 3.5, 0.0])
    f.reset(own0, lead0)
    res = f.update(_room_scan(lead0), (1.0, 2.0, 3.0), _room_scan(own0), (0.0, 0.0, 0.0))
    assert np.array_equal(res.leader_pose, lead0) and np.array_equal(res.own_pose, own0)
    assert res.leader_match is None and res.own_match is None
    assert not res.leader_accepted and not res.own_accepted and res.leader_lambda == 0.0


def test_a_late_first_leader_message_is_placed_by_the_leaders_odometry():
    """With the first leader messages lost, the first to arrive was sent after the leader set off:
    given the leader's odometry at its known start, it starts the map where that odometry says."""
    f = FollowerSLAM(None, GEOM, rng=_rng())
    own0, lead0 = np.array([3.0, 3.5, 0.0]), np.array([4.5, 3.5, 0.0])
    f.reset(own0, lead0, leader_odom0=(10.0, 20.0, math.pi / 2))
    moved = np.array([5.0, 3.5, 0.0])  # 0.5 m ahead: in the leader's odometry frame, +y
    res = f.update(_room_scan(moved), (10.0, 20.5, math.pi / 2), _room_scan(own0), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(res.leader_pose, moved, atol=1e-9)
    f.reset(own0, lead0)  # without it: the known start, as before
    res = f.update(_room_scan(moved), (10.0, 20.5, math.pi / 2), _room_scan(own0), (0.0, 0.0, 0.0))
    np.testing.assert_allclose(res.leader_pose, lead0, atol=1e-9)


def test_em_extent_is_in_the_common_frame():
    # the EM grid lines lie at grid_offset_m + j * cell in the common frame
    f = FollowerSLAM(None, GEOM, rng=_rng())
    own0, lead0 = np.array([3.0, 3.5, 0.0]), np.array([4.5, 3.5, 0.0])
    f.reset(own0, lead0)
    f.update(_room_scan(lead0), (0, 0, 0), _room_scan(own0), (0, 0, 0))
    cfg = f.config
    xmin, xmax, ymin, ymax = f.env_map.extent_m
    for v in (xmin, ymin):
        assert math.remainder(v - cfg.grid_offset_m, cfg.cell_size_m) == pytest.approx(0.0, abs=1e-9)
    assert xmin < lead0[0] < xmax and ymin < lead0[1] < ymax
    # the cell holding the leader's start in the grid frame is the centre of its first LMM window
    row = math.floor((lead0[1] - cfg.grid_offset_m) / cfg.cell_size_m)
    col = math.floor((lead0[0] - cfg.grid_offset_m) / cfg.cell_size_m)
    lmm = build_measurement_map(scan_points(_room_scan(lead0), GEOM, cfg), f.grid_frame.to_grid(lead0), cfg)
    assert (lmm.row0 + cfg.window_cells // 2, lmm.col0 + cfg.window_cells // 2) == (row, col)


def test_follower_merges_only_the_leader_scan():
    # (with seed_own_scan, the default, the follower's first own scan is merged too, at its known pose)
    f = FollowerSLAM(SlamConfig(seed_own_scan=False), GEOM, rng=_rng())
    own0, lead0 = np.array([3.0, 3.5, 0.0]), np.array([4.5, 3.5, 0.0])
    f.reset(own0, lead0)
    lscan = _room_scan(lead0)
    fscan = np.full(GEOM.n_beams, 1.0)  # the follower sees a ring of phantom returns at 1 m
    f.update(lscan, (0, 0, 0), fscan, (0, 0, 0))
    f.update(lscan, (0, 0, 0), fscan, (0, 0, 0))
    ref = EnvironmentalMap(f.config)
    pts = scan_points(lscan, GEOM, f.config)
    for pose in f.leader_track:  # the LMM merged at each estimated leader pose, in the grid frame
        ref.merge(build_measurement_map(pts, f.grid_frame.to_grid(pose), f.config))
    assert np.array_equal(ref.logodds, f.env_map.logodds)


def test_follower_tracks_leader_and_itself_in_a_corridor():
    f, out, lead, fol = _follower_run()
    el = np.hypot(*(np.array([r.leader_pose for r in out])[:, :2] - lead[:, :2]).T)
    ef = np.hypot(*(np.array([r.own_pose for r in out])[:, :2] - fol[:, :2]).T)
    assert el.max() < 0.3 and ef.max() < 0.3
    assert all(r.leader_accepted and r.own_accepted for r in out[1:])
    assert all(0.0 < r.leader_lambda <= 1.0 and 0.0 < r.own_lambda <= 1.0 for r in out[1:])
    assert f.leader_track.shape == (len(out), 3)


def test_follower_survives_a_lost_leader_message():
    f = FollowerSLAM(None, GEOM, rng=_rng())
    own0, lead0 = np.array([3.0, 3.5, 0.0]), np.array([4.5, 3.5, 0.0])
    f.reset(own0, lead0)
    f.update(_room_scan(lead0), (0, 0, 0), _room_scan(own0), (0, 0, 0))
    res = f.update(None, None, _room_scan(own0 + [0.05, 0, 0]), (0.05, 0.0, 0.0))
    assert res.leader_match is None and np.array_equal(res.leader_pose, lead0)
    assert res.own_match is not None and np.all(np.isfinite(res.own_pose))
    own = f.update_own(_room_scan(own0 + [0.1, 0, 0]), (0.1, 0.0, 0.0))
    assert own.shape == (3,) and np.array_equal(own, f.last_update.own_pose)
    assert f.leader_track.shape == (1, 3)
    with pytest.raises(ValueError, match="together"):
        f.update(_room_scan(lead0), None, _room_scan(own0), (0, 0, 0))


#: a follower with another laser than its leader's: 180° / 361 beams, 20 m, mounted 5 cm ahead and
#: 2 cm to the left, turned by 2° (the leader's: sim_geometry(), 270° / 1081 beams, 30 m)
OWN_LASER = ScanGeometry.uniform(361, math.radians(180.0), 20.0, min_range_m=0.05, mount_xy_m=(0.05, 0.02),
                                 mount_yaw_rad=math.radians(2.0))


def _two_laser_run(cfg, n=150, seed=0):
    world, lead, fol, lodo, fodo, rng = _corridor(cfg, n, seed)
    scans = [(cast_scan(world, a, GEOM, rng, 0.01), cast_scan(world, c, OWN_LASER, rng, 0.01))
             for a, c in zip(lead, fol)]
    return lead, fol, lodo, fodo, scans


@pytest.mark.parametrize("preset_name", ["paper", "improved"])
def test_a_follower_with_another_laser_localises_itself_and_the_leader(preset_name):
    cfg = preset(preset_name)
    lead, fol, lodo, fodo, scans = _two_laser_run(cfg)
    f = FollowerSLAM(cfg, GEOM, rng=_rng(1), own_geometry=OWN_LASER)
    assert f.own_geometry is OWN_LASER and f.leader_geometry is GEOM
    f.reset(fol[0], lead[0])
    out = [f.update(ls, lo, fs, fo) for (ls, fs), lo, fo in zip(scans, lodo, fodo)]
    el = np.hypot(*(np.array([r.leader_pose for r in out])[:, :2] - lead[:, :2]).T)
    ef = np.hypot(*(np.array([r.own_pose for r in out])[:, :2] - fol[:, :2]).T)
    dr = np.hypot(*(compose(fol[0], relative(fodo[0], fodo))[:, :2] - fol[:, :2]).T)
    assert el.max() < 0.15 and ef.max() < 0.15 and ef.max() < 0.5 * dr.max(), (el.max(), ef.max(), dr.max())
    assert sum(r.own_accepted for r in out[1:]) >= 0.95 * (len(out) - 1)
    assert all(r.own_match.n_points <= OWN_LASER.n_beams for r in out[1:])


def test_a_follower_with_another_laser_equals_the_oracle():
    # the kernel reads each scan with its own laser (beams, range limits, mount, p_add of eq. 1)
    cfg = SlamConfig().replace(seed_own_scan=False, **{"guard.enabled": False})
    lead, fol, lodo, fodo, scans = _two_laser_run(cfg, n=40, seed=2)
    runs = []
    for make in (FollowerSLAM, FollowerOracle):
        f = make(cfg, GEOM, rng=_rng(3), own_geometry=OWN_LASER)
        f.reset(fol[0], lead[0])
        rows = []
        for k, ((ls, fs), lo, fo) in enumerate(zip(scans, lodo, fodo)):
            r = f.update(None, None, fs, fo) if k % 9 == 4 else f.update(ls, lo, fs, fo)
            rows.append(np.concatenate([r.leader_pose, r.own_pose] + [
                [m.lam, m.accepted, m.n_points, *m.pose] for m in (r.leader_match, r.own_match) if m is not None]))
        runs.append((rows, f.env_map.logodds.copy()))
    assert all(np.array_equal(a, b) for a, b in zip(runs[0][0], runs[1][0]))
    assert np.array_equal(runs[0][1], runs[1][1])


def test_separate_follower_geometry():
    narrow = ScanGeometry.uniform(181, math.radians(180.0), 20.0)
    f = FollowerSLAM(None, GEOM, rng=_rng(), own_geometry=narrow)
    f.reset((3.0, 3.5, 0.0), (4.5, 3.5, 0.0))
    f.update(_room_scan((4.5, 3.5, 0.0)), (0, 0, 0), cast_scan(ROOM, (3.0, 3.5, 0.0), narrow), (0, 0, 0))
    with pytest.raises(ValueError, match=r"shape \(181,\)"):
        f.update(_room_scan((4.5, 3.5, 0.0)), (0, 0, 0), _room_scan((3.0, 3.5, 0.0)), (0, 0, 0))


# ---------------------------------------------------------------- validation
def test_inputs_are_validated():
    with pytest.raises(TypeError, match="Generator"):
        ScanMatcherSLAM(None, GEOM, rng=np.random.RandomState(0))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="ScanGeometry"):
        FollowerSLAM(GEOM, SlamConfig(), rng=_rng())  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="SlamConfig"):
        ScanMatcherSLAM({"cell_size_m": 0.1}, GEOM, rng=_rng())  # type: ignore[arg-type]
    slam = ScanMatcherSLAM(None, GEOM, rng=_rng())
    with pytest.raises(ValueError, match="odometry pose"):
        slam.update(_room_scan((5, 3, 0)), (0.0, np.nan, 0.0))
    with pytest.raises(ValueError, match="initial_pose"):
        slam.reset((0.0, 0.0))
    with pytest.raises(ValueError, match="shape"):
        slam.update(np.ones(10), (0.0, 0.0, 0.0))
