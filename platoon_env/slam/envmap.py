"""The environmental map (EM): an unbounded, cell-aligned, Bayes-filtered occupancy grid (eqs. 6-7)."""

from __future__ import annotations

import numpy as np

from platoon_env.slam.config import SlamConfig
from platoon_env.slam.kernels import merge_window
from platoon_env.slam.measurement import MeasurementMap

__all__ = ["EnvironmentalMap"]


class EnvironmentalMap:
    """Occupancy probabilities stored as clamped float32 log-odds ``l = log(p/(1-p))``.

    The array covers the global cells ``[row0, row0 + H) x [col0, col0 + W)`` (see
    :mod:`platoon_env.slam.kernels` for the grid convention); it grows automatically, in whole
    cells, whenever a measurement map reaches past its edge, so no world size is needed. Cells never
    observed have l = 0 (p = 0.5).

    ``offset_m`` only changes what :attr:`origin_xy_m` and :attr:`extent_m` report: the estimators
    work in a grid frame shifted by ``-offset_m`` (``SlamConfig.grid_offset_m``) and pass the offset
    so that these are in the map frame. Cell indices, windows and poses given to the kernels are in
    the grid frame.

    With ``config.refine.iterations > 0`` it also keeps, per cell, the sum of the coordinates of
    the returns merged into it and their count (:attr:`hit_sums`, filled by the compiled update,
    :mod:`platoon_env.slam.fused`): where inside an occupied cell its surface lies, for the ICP
    refinement (:mod:`platoon_env.slam.fused.refine`).
    """

    def __init__(self, config: SlamConfig, offset_m: float = 0.0) -> None:
        self.config = config
        self.offset_m = float(offset_m)
        self._logodds = np.zeros((0, 0), dtype=np.float32)
        self._sums: np.ndarray | None = np.zeros((0, 0, 3)) if config.refine.iterations > 0 else None
        self._origin = np.zeros(2, dtype=np.int64)  # global (row, col) of array cell (0, 0)
        self._version = 0  # bumped by every change made from Python (the fused kernel tracks its own)

    # ------------------------------------------------------------------ state
    @property
    def is_empty(self) -> bool:
        return self._logodds.size == 0

    @property
    def logodds(self) -> np.ndarray:
        """``(H, W)`` float32 log-odds (row 0 = smallest y). A live view: do not modify."""
        return self._logodds

    @property
    def hit_sums(self) -> np.ndarray | None:
        """``(H, W, 3)`` float64 per-cell ``(Σx, Σy, n)`` of the returns merged into each cell (grid
        frame [m]), aligned with :attr:`logodds`; None unless ``config.refine.iterations > 0``.
        A live view: do not modify."""
        return self._sums

    @property
    def row0(self) -> int:
        return int(self._origin[0])

    @property
    def col0(self) -> int:
        return int(self._origin[1])

    @property
    def shape(self) -> tuple[int, int]:
        return self._logodds.shape

    @property
    def origin_xy_m(self) -> tuple[float, float]:
        """Position [m] (map frame) of the lower-left corner of array cell ``(0, 0)``."""
        r, o = self.config.cell_size_m, self.offset_m
        return (self.col0 * r + o, self.row0 * r + o)

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` [m] (map frame) of the stored array (for
        ``imshow(origin="lower")``)."""
        r, o = self.config.cell_size_m, self.offset_m
        h, w = self._logodds.shape
        c0, r0 = self.col0, self.row0
        return (c0 * r + o, (c0 + w) * r + o, r0 * r + o, (r0 + h) * r + o)

    def probability(self) -> np.ndarray:
        """``(H, W)`` float64 occupancy probability p_E (0.5 = unknown)."""
        return 1.0 / (1.0 + np.exp(-self._logodds.astype(np.float64)))

    def binary(self) -> np.ndarray:
        """Eq. (4): ``b_E = [p_E > occupied_threshold]`` over the stored array."""
        return self._logodds > np.float32(self.config.maps.logodds_occupied)

    def window_probability(self, row0: int, col0: int, size: int) -> np.ndarray:
        """p_E on the ``size x size`` global cells from ``(row0, col0)`` (0.5 outside the array)."""
        out = np.zeros((size, size), dtype=np.float32)
        h, w = self._logodds.shape
        er0, ec0 = self.row0, self.col0
        i0, i1 = max(row0, er0), min(row0 + size, er0 + h)
        j0, j1 = max(col0, ec0), min(col0 + size, ec0 + w)
        if i0 < i1 and j0 < j1:
            out[i0 - row0:i1 - row0, j0 - col0:j1 - col0] = self._logodds[i0 - er0:i1 - er0, j0 - ec0:j1 - ec0]
        return 1.0 / (1.0 + np.exp(-out.astype(np.float64)))

    # ------------------------------------------------------------------ update
    def ensure(self, row0: int, col0: int, height: int, width: int) -> None:
        """Grow the array (keeping cell alignment) so it covers the given global cell rectangle."""
        h, w = self._logodds.shape
        er0, ec0 = self.row0, self.col0
        if not self.is_empty and row0 >= er0 and col0 >= ec0 and row0 + height <= er0 + h \
                and col0 + width <= ec0 + w:
            return
        m = self.config.em_margin_cells
        if self.is_empty:
            new_r0, new_c0 = row0 - m, col0 - m
            new_r1, new_c1 = row0 + height + m, col0 + width + m
        else:
            new_r0 = min(er0, row0 - m) if row0 < er0 else er0
            new_c0 = min(ec0, col0 - m) if col0 < ec0 else ec0
            new_r1 = max(er0 + h, row0 + height + m) if row0 + height > er0 + h else er0 + h
            new_c1 = max(ec0 + w, col0 + width + m) if col0 + width > ec0 + w else ec0 + w
        grown = np.zeros((new_r1 - new_r0, new_c1 - new_c0), dtype=np.float32)
        sums = None if self._sums is None else np.zeros((new_r1 - new_r0, new_c1 - new_c0, 3))
        if not self.is_empty:
            oi, oj = er0 - new_r0, ec0 - new_c0
            grown[oi:oi + h, oj:oj + w] = self._logodds
            if sums is not None:
                sums[oi:oi + h, oj:oj + w] = self._sums
        self._logodds = grown
        self._sums = sums
        self._origin[0], self._origin[1] = new_r0, new_c0
        self._version += 1

    def _adopt(self, logodds: np.ndarray, sums: np.ndarray) -> None:
        """Take over the arrays of a map grown by the fused kernel (:mod:`platoon_env.slam.fused`),
        which has already updated the origin in place."""
        self._logodds = logodds
        if self._sums is not None:
            self._sums = sums

    def merge(self, mm: MeasurementMap) -> None:
        """EM ← EM ⊕ measurement map by the binary Bayes filter, eqs. (6)-(7), on the overlapping
        cells only, in clamped log-odds (``logit(p_new) = logit(p_M) + logit(p_E)``)."""
        size_i, size_j = mm.hits.shape
        self.ensure(mm.row0, mm.col0, size_i, size_j)
        cfg = self.config
        self._version += 1
        merge_window(self._logodds, self.row0, self.col0, mm.row0, mm.col0, mm.hits, mm.free,
                     mm.p_add, cfg.maps.p_hit_max, cfg.maps.p_min, np.float32(cfg.maps.logodds_min),
                     np.float32(cfg.maps.logodds_max))
