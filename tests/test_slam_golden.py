"""Bit-for-bit regression of the SLAM estimators against traces recorded before the fused kernels.

``tests/data/slam_golden.npz`` holds, for a few hundred updates of :class:`FollowerSLAM` on the
synthetic corridor loop of ``benchmarks/bench_slam.py`` (lost leader messages, ``update_own`` and a
mid-run ``reset`` included) and for :class:`ScanMatcherSLAM` over the first 150 scans of two real
CARMEN logs, every pose estimate, every :class:`MatchResult` field and a hash of the EM log-odds
(and of the hit sums) after every update, for the ``paper`` and ``improved`` presets and two
configurations that exercise the remaining options (argmax read-out, 2 rounds, range and
known-cell point selection, grid alignment, and i.i.d. Gaussian candidates, which only the test
oracle draws: ``tests/_slam_oracle.py``). The test asserts exact equality (``array_equal``), not
closeness.

The EM hash is taken over the bounding box of its non-zero cells together with that box's global
cell index, so it does not depend on how far the stored array extends (cells outside it are 0).

Regenerate (only on purpose, when results are meant to change)::

    PYTHONPATH=. python tests/test_slam_golden.py --write
"""

from __future__ import annotations

import hashlib
import sys
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from _data import SHARED_DATA
from _slam_oracle import FollowerOracle, ScanMatcherOracle

from platoon_env.slam.config import SlamConfig
from platoon_env.slam.estimators import FollowerSLAM, ScanMatcherSLAM
from platoon_env.slam.synthetic import cast_scan, corridor_loop_world, loop_trajectory, noisy_odometry, sim_geometry

GOLDEN = Path(__file__).parent / "data" / "slam_golden.npz"
DATA = SHARED_DATA
LOG_SCANS = 150


#: the estimator as the traces were recorded: without the guard and the own-scan seeding
BEFORE_GUARD = SlamConfig().replace(seed_own_scan=False, **{"guard.enabled": False})


def config_named(name: str) -> SlamConfig:
    """The configurations the traces are recorded with: the two presets as they were then (guard and
    own-scan seeding off) and two option mixes."""
    if name == "paper":
        return BEFORE_GUARD
    if name == "improved":
        return BEFORE_GUARD.replace(window_cells=200, search={"rounds": 3}, maps={"p_add": 0.1, "p_min": 0.3},
                                    recovery={"lambda_ratio": 0.5}, refine={"iterations": 10}).with_cell_size(0.1)
    if name == "options":
        return BEFORE_GUARD.replace(align_grid=True, maps={"free_on_no_return": False, "free_margin_m": 0.05},
                                    search={"rounds": 2, "readout": "argmax", "match_range_m": 12.0,
                                            "match_known_only": True})
    if name == "gaussian":  # drawn by the oracle (the package draws Halton candidates)
        return BEFORE_GUARD.replace(search={"readout_k": 5}, recovery={"lambda_ratio": 0.6},
                                    refine={"iterations": 4})
    raise KeyError(name)


def follower_maker(name: str):
    """The estimator class a follower trace is recorded with."""
    return partial(FollowerOracle, sampling="gaussian") if name == "gaussian" else FollowerSLAM


def matcher_maker(name: str):
    return partial(ScanMatcherOracle, sampling="gaussian") if name == "gaussian" else ScanMatcherSLAM


FOLLOWER_RUNS = {"paper": 300, "improved": 240, "options": 120, "gaussian": 120}
MATCHER_RUNS = [("aces", "paper"), ("aces", "improved"), ("csail", "paper"), ("csail", "improved"),
                ("aces", "options"), ("csail", "gaussian")]


def _em_hash(em) -> np.ndarray:
    """First 12 bytes of the sha256 of the EM log-odds (and hit sums) over the bounding box of their
    non-zero cells, as ``(12,)`` uint8."""
    h = hashlib.sha256()
    for arr in (em.logodds, em.hit_sums):
        if arr is None:
            h.update(b"none")
            continue
        nz = arr != 0 if arr.ndim == 2 else arr[..., 2] != 0
        if not nz.any():
            h.update(b"empty")
            continue
        rows, cols = np.nonzero(nz.any(axis=1))[0], np.nonzero(nz.any(axis=0))[0]
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        h.update(np.array([em.row0 + r0, em.col0 + c0, r1 - r0, c1 - c0], dtype=np.int64).tobytes())
        h.update(np.ascontiguousarray(arr[r0:r1, c0:c1]).tobytes())
    return np.frombuffer(h.digest()[:12], dtype=np.uint8)


def _match_fields(m) -> tuple[np.ndarray, np.ndarray]:
    """``(pose + prediction (6,), scalars (7,))`` of a MatchResult; NaN when there is none."""
    if m is None:
        return np.full(6, np.nan), np.full(7, np.nan)
    return (np.concatenate([m.pose, m.prediction]),
            np.array([m.lam, m.lam_prediction, m.accepted, m.n_points, m.n_scored, m.recovered, m.refined],
                     dtype=np.float64))


class _Recorder:
    def __init__(self) -> None:
        self.rows: dict[str, list] = {}

    def add(self, **kw) -> None:
        for k, v in kw.items():
            self.rows.setdefault(k, []).append(v)

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {f"{prefix}/{k}": np.array(v) for k, v in self.rows.items()}


def synthetic_run(n: int):
    """Scans and odometry of ``benchmarks/bench_slam.py`` (leader 1.5 m ahead, 4.5 cm per scan)."""
    geometry = sim_geometry()
    world = corridor_loop_world()
    rng = np.random.default_rng(0)
    path = loop_trajectory(0.045, 0.6)
    gap = int(round(1.5 / 0.045))
    lead, fol = path[gap:gap + n], path[:n]
    lodo = noisy_odometry(lead, rng, 0.01, 0.02, 0.005, 0.001, -0.015)
    fodo = noisy_odometry(fol, rng, 0.01, 0.02, 0.005, -0.001, 0.01)
    lscans = np.array([cast_scan(world, p, geometry, rng, 0.01) for p in lead])
    fscans = np.array([cast_scan(world, p, geometry, rng, 0.01) for p in fol])
    return geometry, lead, fol, lodo, fodo, lscans, fscans


def _leader_lost(k: int) -> bool:
    return k % 23 == 7 or 100 <= k < 104


def follower_trace(name: str, n: int) -> dict[str, np.ndarray]:
    """Every output of ``n`` updates of one follower; lost leader messages at :func:`_leader_lost`,
    every other one through ``update_own``; a ``reset`` (with a new generator) half-way."""
    geometry, lead, fol, lodo, fodo, lscans, fscans = synthetic_run(n)
    f = follower_maker(name)(config_named(name), geometry, rng=np.random.default_rng(1))
    f.reset(fol[0], lead[0])
    rec = _Recorder()
    for k in range(n):
        if k == n // 2:
            f.reset(fol[k], lead[k], rng=np.random.default_rng(7))
        if _leader_lost(k) and k != n // 2:
            if k % 2:
                own = f.update_own(fscans[k], fodo[k])
                res = f.last_update
                assert np.array_equal(own, res.own_pose)
            else:
                res = f.update(None, None, fscans[k], fodo[k])
        else:
            res = f.update(lscans[k], lodo[k], fscans[k], fodo[k])
        lp, ls = _match_fields(res.leader_match)
        op, os_ = _match_fields(res.own_match)
        assert np.array_equal(f.leader_pose, res.leader_pose) and np.array_equal(f.own_pose, res.own_pose)
        rec.add(leader_pose=res.leader_pose, own_pose=res.own_pose, leader_match_pose=lp, leader_match=ls,
                own_match_pose=op, own_match=os_, em_hash=_em_hash(f.env_map))
    out = rec.arrays(f"follower/{name}")
    out[f"follower/{name}/leader_track"] = f.leader_track
    out[f"follower/{name}/grid_yaw"] = np.array([f.grid_frame.yaw_rad, f.grid_frame.offset_m])
    return out


def matcher_trace(log: str, name: str) -> dict[str, np.ndarray]:
    """Every output of :class:`ScanMatcherSLAM` over the first :data:`LOG_SCANS` scans of a log."""
    from platoon_env.slam.carmen import read_carmen_log

    data = read_carmen_log(DATA / f"{log}.log.gz")
    geometry = data.scan_geometry(max_range_m=50.0)  # as recorded
    slam = matcher_maker(name)(config_named(name), geometry, rng=np.random.default_rng(3))
    slam.reset(data.odom_poses[0])
    rec = _Recorder()
    for k in range(min(LOG_SCANS, data.n_scans)):
        step = slam.update(data.ranges_m[k], data.odom_poses[k])
        mp, ms = _match_fields(step.match)
        assert np.array_equal(slam.pose, step.pose)
        assert step.lam == (0.0 if step.match is None else step.match.lam)
        assert step.accepted == (False if step.match is None else step.match.accepted)
        rec.add(pose=step.pose, match_pose=mp, match=ms, em_hash=_em_hash(slam.env_map))
    return rec.arrays(f"matcher/{log}/{name}")


def all_traces() -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name, n in FOLLOWER_RUNS.items():
        out.update(follower_trace(name, n))
    for log, name in MATCHER_RUNS:
        out.update(matcher_trace(log, name))
    return out


@pytest.fixture(scope="module")
def golden():
    with np.load(GOLDEN) as z:
        return {k: z[k] for k in z.files}


def _assert_same(golden, got: dict[str, np.ndarray]) -> None:
    for key, value in got.items():
        ref = golden[key]
        assert ref.shape == value.shape, key
        if ref.dtype.kind == "f":
            bad = ~((ref == value) | (np.isnan(ref) & np.isnan(value)))
        else:
            bad = ref != value
        if bad.any():
            first = np.argwhere(bad)[0]
            raise AssertionError(f"{key}: {int(bad.sum())} entries differ, first at {tuple(first)}: "
                                 f"{value[tuple(first)]!r} != golden {ref[tuple(first)]!r}")


@pytest.mark.parametrize("name", list(FOLLOWER_RUNS))
def test_follower_reproduces_the_golden_trace(golden, name):
    _assert_same(golden, follower_trace(name, FOLLOWER_RUNS[name]))


@pytest.mark.skipif(not (DATA / "aces.log.gz").is_file(), reason="shared CARMEN logs not available")
@pytest.mark.parametrize("log, name", MATCHER_RUNS)
def test_scan_matcher_reproduces_the_golden_trace(golden, log, name):
    _assert_same(golden, matcher_trace(log, name))


if __name__ == "__main__":
    if "--write" not in sys.argv[1:]:
        sys.exit("usage: PYTHONPATH=. python tests/test_slam_golden.py --write")
    traces = all_traces()
    np.savez_compressed(GOLDEN, **traces)
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size / 1024:.0f} KiB, {len(traces)} arrays)")
