"""Eqs. (6)-(7): the binary Bayes update of the EM, clamping, growth and alignment."""

from __future__ import annotations

import numpy as np
import pytest

from platoon_env.slam.config import SlamConfig
from platoon_env.slam.envmap import EnvironmentalMap
from platoon_env.slam.measurement import MeasurementMap

CFG = SlamConfig(cell_size_m=1.0, window_cells=4, em_margin_cells=2)


def _mm(row0, col0, hits, free, p_add=0.05, cfg=CFG):
    return MeasurementMap(row0, col0, np.asarray(hits, dtype=np.int32), np.asarray(free, dtype=bool), cfg, p_add)


def _bayes(p_m, p_e):
    s = p_m / (1 - p_m) * p_e / (1 - p_e)  # eq. (7)
    return s / (1 + s)  # eq. (6)


def test_bayes_update_by_hand():
    em = EnvironmentalMap(CFG)
    hits = np.zeros((4, 4), dtype=int)
    free = np.zeros((4, 4), dtype=bool)
    hits[1, 2] = 1  # p_M = 0.55
    hits[2, 2] = 3  # p_M = 0.65
    free[0, 0] = True  # p_M = 0.0001
    mm = _mm(10, 20, hits, free)
    em.merge(mm)
    p = em.window_probability(10, 20, 4)
    assert p[1, 2] == pytest.approx(_bayes(0.55, 0.5), rel=1e-6)
    assert p[2, 2] == pytest.approx(0.65, rel=1e-6)
    assert p[0, 0] == pytest.approx(1.0 / (1.0 + np.exp(-CFG.maps.logodds_min)), rel=1e-5)  # clamped
    assert p[3, 3] == 0.5  # p_M = 0.5 leaves the cell alone
    em.merge(mm)
    p = em.window_probability(10, 20, 4)
    assert p[1, 2] == pytest.approx(_bayes(0.55, 0.55), rel=1e-5)
    assert p[2, 2] == pytest.approx(_bayes(0.65, 0.65), rel=1e-5)


def test_free_evidence_against_an_occupied_cell():
    cfg = SlamConfig(cell_size_m=1.0, window_cells=4, em_margin_cells=0).replace(**{"maps.p_min": 0.3})
    em = EnvironmentalMap(cfg)
    hits = np.zeros((4, 4), dtype=int)
    hits[0, 0] = 4  # p_M = 0.7
    em.merge(_mm(0, 0, hits, np.zeros((4, 4)), cfg=cfg))
    free = np.zeros((4, 4), dtype=bool)
    free[0, 0] = True
    em.merge(_mm(0, 0, np.zeros((4, 4)), free, cfg=cfg))
    assert em.window_probability(0, 0, 4)[0, 0] == pytest.approx(_bayes(0.3, 0.7), rel=1e-5)  # = 0.5


def test_repeated_hits_saturate_at_the_clamp():
    em = EnvironmentalMap(CFG)
    hits = np.full((4, 4), 9)  # p_M = 0.95
    for _ in range(20):
        em.merge(_mm(0, 0, hits, np.zeros((4, 4))))
    lo = em.logodds
    assert lo.dtype == np.float32
    assert np.isclose(lo.max(), np.float32(CFG.maps.logodds_max))
    assert em.binary().sum() == 16
    # one strong free pass brings a saturated cell back below the b_E threshold
    free = np.zeros((4, 4), dtype=bool)
    free[0, 0] = True
    em.merge(_mm(0, 0, np.zeros((4, 4)), free))
    assert em.binary().sum() == 15


def test_hits_are_capped_below_one():
    em = EnvironmentalMap(CFG)
    hits = np.zeros((4, 4), dtype=int)
    hits[0, 0] = 1000
    em.merge(_mm(0, 0, hits, np.zeros((4, 4))))
    assert np.isfinite(em.logodds).all()
    assert em.logodds[em.logodds != 0].max() <= CFG.maps.logodds_max


def test_em_grows_and_keeps_cell_alignment():
    em = EnvironmentalMap(CFG)
    hits = np.zeros((4, 4), dtype=int)
    hits[1, 1] = 9
    em.merge(_mm(0, 0, hits, np.zeros((4, 4))))
    before = em.window_probability(0, 0, 4)
    em.merge(_mm(-300, 500, hits, np.zeros((4, 4))))  # far away: the array must grow
    em.merge(_mm(200, -70, hits, np.zeros((4, 4))))
    h, w = em.shape
    assert em.row0 <= -300 and em.row0 + h >= 204 and em.col0 <= -70 and em.col0 + w >= 504
    assert np.array_equal(em.window_probability(0, 0, 4), before)
    assert em.window_probability(-300, 500, 4)[1, 1] == pytest.approx(before[1, 1])
    xmin, xmax, ymin, ymax = em.extent_m
    assert xmin == em.col0 * CFG.cell_size_m and ymax == (em.row0 + h) * CFG.cell_size_m
    assert em.probability().shape == em.shape
    assert em.origin_xy_m == (xmin, ymin)


def test_offset_only_shifts_the_reported_extent():
    a, b = EnvironmentalMap(CFG), EnvironmentalMap(CFG, offset_m=0.125)
    hits = np.zeros((4, 4), dtype=int)
    hits[1, 1] = 9
    for em in (a, b):
        em.merge(_mm(3, -2, hits, np.zeros((4, 4))))
    assert np.array_equal(a.logodds, b.logodds) and (a.row0, a.col0) == (b.row0, b.col0)
    np.testing.assert_allclose(np.array(b.extent_m) - np.array(a.extent_m), 0.125)
    np.testing.assert_allclose(np.array(b.origin_xy_m) - np.array(a.origin_xy_m), 0.125)


def test_window_probability_outside_the_em_is_unknown():
    em = EnvironmentalMap(CFG)
    assert np.all(em.window_probability(5, 5, 3) == 0.5)
    assert em.is_empty
