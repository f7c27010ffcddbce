"""Single-robot SLAM with submaps, a correlative front end, a guard and loop closure (``"full"`` preset).

Per scan (:meth:`SubmapSLAM.update`):

1. **Predict** ``local ⊕ odometry increment`` and the odometry model's standard deviations
   (``SlamConfig.odom_*``: they grow with the distance rolled and the angle turned).
2. **Match** the scan against the older of the two active submaps with the exact multi-resolution
   correlative search of :mod:`platoon_env.slam.correlative` over ``±csm_window_sigmas`` standard
   deviations, the odometry prediction as prior; the estimate is the posterior mean of the local
   landscape, its covariance the match's uncertainty.
3. **Guard.** The match is taken only if its quality (mean likelihood-field value at the returns,
   0..1) is at least ``csm_min_quality`` and at least ``guard_lambda_ratio`` of the median quality of
   the recent taken matches. Otherwise the pose stays the prediction and the scan is not inserted;
   after ``guard_recover_after`` rejections in a row (a divergence, or a slip beyond the window) the
   search is repeated ``±csm_recover_xy_m`` / ``±csm_recover_theta_rad`` wide; after
   ``guard_merge_after`` rejections in a row scans are inserted at the prediction again (a place no
   earlier scan saw must still be mapped).
4. **Insert** the returns into both active submaps (likelihood field and its bound grids). A submap
   is finished after ``submap_travel_m`` of travel or ``submap_max_scans`` scans; the next one was
   started halfway through, so the matched submap is never empty.
5. **Loop closure** (``loop_closure``): every ``loop_every_scans`` scans the scan is searched, without
   the odometry prior, ``±loop_search_xy_m`` / ``±loop_search_theta_rad`` around its predicted pose
   in the finished submaps (not the two newest) whose centre lies within ``loop_max_distance_m``;
   a match of quality ``>= loop_min_quality`` becomes a robust (Cauchy) constraint of the pose graph
   (:mod:`platoon_env.slam.posegraph`, GTSAM iSAM2), which also holds the odometry and every
   scan-to-submap match. The front end runs in its own local frame (it never jumps); the graph's
   estimate of the newest scan gives the correction from the local to the common frame.

All poses in and out are in the common frame of :meth:`SubmapSLAM.reset`.
"""

from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from platoon_env.slam import correlative as csm
from platoon_env.slam._se2 import compose3, relative3, wrap
from platoon_env.slam.config import SlamConfig
from platoon_env.slam.scan import ScanGeometry

__all__ = ["SubmapSLAM", "SubmapStep", "odometry_sigmas"]


def odometry_sigmas(cfg: SlamConfig, inc) -> tuple[float, float]:
    """``(σ_xy [m], σ_θ [rad])`` of an odometry increment ``(dx, dy, dθ)`` under the odometry model."""
    d = math.hypot(inc[0], inc[1])
    a = abs(inc[2])
    return (cfg.odom_xy_base_m + cfg.odom_xy_per_m * d + cfg.odom_xy_per_rad * a,
            cfg.odom_theta_base_rad + cfg.odom_theta_per_rad * a + cfg.odom_theta_per_m * d)


def _inverse(p) -> np.ndarray:
    return relative3(np.asarray(p, dtype=float), np.zeros(3))


def _rotate_cov(cov: np.ndarray, angle: float) -> np.ndarray:
    """``cov`` (x, y, θ) expressed in a frame rotated by ``angle``."""
    c, s = math.cos(angle), math.sin(angle)
    r = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return r @ cov @ r.T


class _Submap:
    """One submap in the front end's local frame: likelihood field + bound grids, and the returns
    inserted (kept to rebuild the grids of a finished submap and to re-render the map)."""

    def __init__(self, index: int, anchor: int, anchor_local: np.ndarray, half_m: float, res: float,
                 n_levels: int) -> None:
        self.index = index
        self.res = res
        self.anchor = anchor
        self.anchor_local = anchor_local.copy()
        n = int(math.ceil(2.0 * half_m / res))
        self.x0 = anchor_local[0] - half_m
        self.y0 = anchor_local[1] - half_m
        self.levels: np.ndarray | None = np.zeros((n_levels, n, n), dtype=np.uint8)
        self.points: list[np.ndarray] = []  # (k, 2) returns in the local frame, per inserted scan
        self.nodes: list[int] = []
        self.travel_m = 0.0
        self.finished = False
        self._sum = np.zeros(2)

    @property
    def centre_local(self) -> np.ndarray:
        return self._sum / max(1, len(self.nodes))

    def insert(self, node: int, pose_local: np.ndarray, pts_xy: np.ndarray, kernels, r: int) -> None:
        c, s = math.cos(pose_local[2]), math.sin(pose_local[2])
        xs = pose_local[0] + c * pts_xy[:, 0] - s * pts_xy[:, 1]
        ys = pose_local[1] + s * pts_xy[:, 0] + c * pts_xy[:, 1]
        if self.levels is not None:
            for lv in range(self.levels.shape[0]):
                csm.stamp_points(self.levels[lv], xs, ys, self.x0, self.y0, self.res, kernels[lv], r,
                                 csm.LEVEL_WIDTHS[lv])
        self.points.append(np.stack([xs, ys], axis=1))
        self.nodes.append(node)
        self._sum += pose_local[:2]


class SubmapStep:
    """What :meth:`SubmapSLAM.update` did: ``pose`` (common frame), ``uncertainty_m`` (1 sigma),
    ``quality`` (0..1, NaN on the first scan), ``accepted`` / ``rejected`` / ``recovered``,
    ``loop_closures`` added with this scan."""

    __slots__ = ("pose", "uncertainty_m", "quality", "accepted", "rejected", "recovered", "loop_closures",
                 "prediction")

    def __init__(self, pose, uncertainty_m, quality, accepted, rejected, recovered, loop_closures, prediction):
        self.pose = pose
        self.uncertainty_m = uncertainty_m
        self.quality = quality
        self.accepted = accepted
        self.rejected = rejected
        self.recovered = recovered
        self.loop_closures = loop_closures
        self.prediction = prediction


class SubmapSLAM:
    """The ``"full"`` preset's single-robot estimator (module docstring).

    Args:
        config: a configuration with ``front_end == "correlative"``.
        geometry: the scanner.
    """

    def __init__(self, config: SlamConfig, geometry: ScanGeometry) -> None:
        self.config = config
        self.geometry = geometry
        self.res = config.csm_resolution_m
        self._kernels, self._r = csm.make_kernels(self.res, config.csm_sigma_m)
        self._lut = csm.log_table(config.csm_outlier_probability)
        self._half_m = config.csm_max_range_m + config.submap_travel_m + 2.0
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self.reset(np.zeros(3))

    # ------------------------------------------------------------------ state
    def reset(self, initial_pose=(0.0, 0.0, 0.0)) -> None:
        self._initial = np.asarray(initial_pose, dtype=np.float64).copy()
        self.local: list[np.ndarray] = []  # front-end pose of every scan (local frame)
        self._ranges_log: list[np.ndarray] = []
        self._path_m: list[float] = []  # distance travelled up to each scan (front end) [m]
        self.submaps: list[_Submap] = []
        self.active: list[_Submap] = []
        self._prev_odom: np.ndarray | None = None
        self._var_xy = 0.0
        self._rejects = 0
        self._recent: list[float] = []
        self._correction = np.zeros(3)  # common frame from local frame
        self._cache.clear()
        self.n_loop_closures = 0
        self.loop_constraints: list[tuple[int, int]] = []  # (submap anchor, scan)
        self.graph = None
        if self.config.loop_closure:
            from platoon_env.slam.posegraph import PoseGraph

            self.graph = PoseGraph(self.config.loop_robust_scale)
        self._since_loop = 0

    @property
    def pose(self) -> np.ndarray:
        if not self.local:
            return self._initial.copy()
        return compose3(self._correction, self.local[-1])

    def trajectory(self) -> np.ndarray:
        """``(n, 3)`` the estimate of every scan so far, common frame: the pose graph's (optimised
        with every loop closure) or, without loop closure, the front end's."""
        if self.graph is not None and self.local:
            return self.graph.poses()
        return np.array(self.local, dtype=np.float64).reshape(-1, 3)

    # ------------------------------------------------------------------ scan -> points
    def _points(self, ranges) -> np.ndarray:
        g = self.geometry
        r = np.asarray(ranges, dtype=np.float64)
        ok = np.isfinite(r) & (r > g.min_range_m) & (r < g.max_range_m) & (r <= self.config.csm_max_range_m)
        rr = r[ok]
        x = g.mount_xy_m[0] + rr * g.beam_cos[ok]
        y = g.mount_xy_m[1] + rr * g.beam_sin[ok]
        pts = np.stack([x, y], axis=1)
        step = int(math.ceil(pts.shape[0] / self.config.csm_max_points)) if pts.shape[0] else 1
        return np.ascontiguousarray(pts[::max(1, step)]), rr

    # ------------------------------------------------------------------ search
    def _levels_of(self, sm: _Submap) -> np.ndarray:
        """The 4-level grids of a submap (built for a finished one, cached)."""
        if sm.levels is not None and sm.levels.shape[0] == len(csm.LEVEL_WIDTHS):
            return sm.levels
        hit = self._cache.get(sm.index)
        if hit is not None:
            self._cache.move_to_end(sm.index)
            return hit
        n = int(math.ceil(2.0 * self._half_m / self.res))
        lv = np.zeros((len(csm.LEVEL_WIDTHS), n, n), dtype=np.uint8)
        for pts in sm.points:
            for k in range(lv.shape[0]):
                csm.stamp_points(lv[k], pts[:, 0].copy(), pts[:, 1].copy(), sm.x0, sm.y0, self.res, self._kernels[k],
                                 self._r, csm.LEVEL_WIDTHS[k])
        self._cache[sm.index] = lv
        while len(self._cache) > self.config.loop_cache_submaps:
            self._cache.popitem(last=False)
        return lv

    def _match(self, levels, x0, y0, pts, ranges, pred, win_xy, win_th, sig_xy, sig_th, use_prior):
        """``(found, x, y, th, cov, quality)`` of the best pose within the window (the landscape's
        posterior mean and covariance)."""
        res = self.res
        dth = csm.angular_step(ranges, res)
        win_cells = max(1, int(math.ceil(win_xy / res)))
        n_half = max(1, int(math.ceil(win_th / dth)))
        w = self.config.csm_effective_points / max(1, pts.shape[0])
        inv_xy = 1.0 / (sig_xy * sig_xy) if use_prior else 0.0
        inv_th = 1.0 / (sig_th * sig_th) if use_prior else 0.0
        px = np.ascontiguousarray(pts[:, 0])
        py = np.ascontiguousarray(pts[:, 1])
        found, _, bx, by, bth = csm.search(levels, x0, y0, res, px, py, pred[0], pred[1], pred[2], win_cells, n_half,
                                           dth, self._lut, w, inv_xy, inv_th, use_prior, -np.inf)
        if not found:
            return False, pred[0], pred[1], pred[2], None, 0.0
        cov = np.zeros((3, 3))
        x, y, th, q = csm.landscape(levels[0], x0, y0, res, px, py, bx, by, bth, 3, 3, dth, self._lut, w, pred[0],
                                    pred[1], pred[2], inv_xy, inv_th, use_prior, cov)
        return True, x, y, wrap(th), cov, q

    def _good(self, quality: float, ratio: float | None = None) -> bool:
        cfg = self.config
        if quality < cfg.csm_min_quality:
            return False
        if len(self._recent) >= cfg.recovery_min_history:
            r = cfg.guard_lambda_ratio if ratio is None else ratio
            return quality >= r * float(np.median(self._recent))
        return True

    # ------------------------------------------------------------------ update
    def update(self, ranges_m, odom_pose) -> SubmapStep:
        cfg = self.config
        odom = np.asarray(odom_pose, dtype=np.float64)
        self._ranges_log.append(np.array(ranges_m, dtype=np.float64))
        pts, rr = self._points(ranges_m)
        k = len(self.local)
        if k == 0:
            self._prev_odom = odom.copy()
            local = self._initial.copy()
            self.local.append(local)
            self._path_m.append(0.0)
            self._new_submap(0, local)
            self._insert(0, local, pts)
            if self.graph is not None:
                self.graph.add_node(0, local, prior_sigmas=(1e-3, 1e-3, 1e-4))
                self.graph.update()
            return SubmapStep(local.copy(), 0.0, math.nan, False, False, False, 0, local.copy())
        inc = relative3(self._prev_odom, odom)
        self._prev_odom = odom.copy()
        prev = self.local[-1]
        pred = compose3(prev, inc)
        sig_xy, sig_th = odometry_sigmas(cfg, inc)
        target = self.active[0]
        accepted = recovered = False
        quality = 0.0
        cov = None
        est = pred
        if pts.shape[0] >= max(1, cfg.min_valid_points):
            win_xy = max(cfg.csm_window_sigmas * sig_xy, 2.0 * self.res)
            win_th = cfg.csm_window_sigmas * sig_th
            found, x, y, th, cov, quality = self._match(target.levels, target.x0, target.y0, pts, rr, pred, win_xy,
                                                        win_th, sig_xy, sig_th, True)
            accepted = found and self._good(quality)
            if found and accepted:
                est = np.array([x, y, th])
            elif cfg.guard and self._rejects + 1 >= cfg.guard_recover_after:
                wx, wth = cfg.csm_recover_xy_m, cfg.csm_recover_theta_rad
                found, x, y, th, c2, q2 = self._match(target.levels, target.x0, target.y0, pts, rr, pred, wx, wth,
                                                      wx, wth, True)
                if found and self._good(q2, cfg.csm_recover_min_ratio):
                    est, cov, quality, accepted, recovered = np.array([x, y, th]), c2, q2, True, True
            if not cfg.guard and not accepted and found:  # no guard: every match is taken
                est, accepted = np.array([x, y, th]), True
        rejected = not accepted
        if accepted:
            self._rejects = 0
            self._recent.append(quality)
            if len(self._recent) > cfg.recovery_history:
                del self._recent[0]
            self._var_xy = float(np.linalg.eigvalsh(cov[:2, :2])[-1])
        else:
            self._rejects += 1
            self._var_xy += sig_xy * sig_xy
            cov = None
        local = est
        self._path_m.append(self._path_m[-1] + math.hypot(local[0] - prev[0], local[1] - prev[1]))
        self.local.append(local)
        if accepted or self._rejects >= cfg.guard_merge_after:
            self._insert(k, local, pts)
        n_loops = 0
        if self.graph is not None:
            n_loops = self._graph_step(k, inc, sig_xy, sig_th, local, cov if accepted else None, target, pts, rr)
        return SubmapStep(self.pose, math.sqrt(self._var_xy), quality, accepted, rejected, recovered, n_loops,
                          compose3(self._correction, pred))

    # ------------------------------------------------------------------ submaps
    def _new_submap(self, node: int, local: np.ndarray) -> None:
        sm = _Submap(len(self.submaps), node, local, self._half_m, self.res, len(csm.LEVEL_WIDTHS) - 1)
        self.submaps.append(sm)
        self.active.append(sm)

    def _insert(self, node: int, local: np.ndarray, pts: np.ndarray) -> None:
        cfg = self.config
        for sm in self.active:
            if sm.nodes:
                sm.travel_m += math.hypot(local[0] - self.local[sm.nodes[-1]][0], local[1] - self.local[sm.nodes[-1]][1])
            sm.insert(node, local, pts, self._kernels, self._r)
        a = self.active[0]
        full = a.travel_m >= cfg.submap_travel_m or len(a.nodes) >= cfg.submap_max_scans
        half = a.travel_m >= 0.5 * cfg.submap_travel_m or len(a.nodes) >= cfg.submap_max_scans // 2
        if len(self.active) == 1 and half:
            self._new_submap(node, local)
        elif full and len(self.active) == 2:
            a.finished = True
            self._finish(a)
            self.active.pop(0)
            self._new_submap(node, local)

    def _finish(self, sm: _Submap) -> None:
        """Free the front end's grids of a finished submap (rebuilt with the coarsest level when a
        loop-closure search needs them)."""
        sm.levels = None

    # ------------------------------------------------------------------ pose graph
    def _graph_step(self, k, inc, sig_xy, sig_th, local, cov, target, pts, rr) -> int:
        cfg = self.config
        g = self.graph
        floor_xy, floor_th = cfg.loop_min_sigma_xy_m, cfg.loop_min_sigma_theta_rad
        g.add_node(k, compose3(self._correction, local))
        g.add_between(k - 1, k, inc, np.array([max(sig_xy, floor_xy), max(sig_xy, floor_xy), max(sig_th, floor_th)]))
        if cov is not None and k != target.anchor:
            rel = relative3(target.anchor_local, local)
            c = _rotate_cov(cov, target.anchor_local[2])
            c[0, 0] += floor_xy ** 2
            c[1, 1] += floor_xy ** 2
            c[2, 2] += floor_th ** 2
            g.add_between(target.anchor, k, rel, c)
        g.update()
        n_loops = 0
        self._since_loop += 1
        if self._since_loop >= cfg.loop_every_scans and pts.shape[0] >= max(1, cfg.min_valid_points):
            self._since_loop = 0
            n_loops = self._search_loops(k, local, pts, rr)
            if n_loops:
                g.update(extra_iterations=cfg.loop_extra_iterations)
        glob = g.pose(k)
        self._correction = compose3(glob, _inverse(local))
        return n_loops

    def _search_loops(self, k, local, pts, rr) -> int:
        cfg = self.config
        g = self.graph
        here = compose3(self._correction, local)
        newest = self.active[0].index
        cands = []
        for sm in self.submaps:
            if not sm.finished or sm.index >= newest - 1 or not sm.nodes:
                continue
            if self._path_m[k] - self._path_m[sm.nodes[-1]] < cfg.loop_min_separation_m:
                continue  # a submap just left: the front end's own constraints hold it
            anchor_glob = g.pose(sm.anchor)
            corr = compose3(anchor_glob, _inverse(sm.anchor_local))  # common frame from this submap's frame
            centre = compose3(corr, np.array([*sm.centre_local, 0.0]))
            d = math.hypot(centre[0] - here[0], centre[1] - here[1])
            if d <= cfg.loop_max_distance_m:
                cands.append((d, sm, corr))
        cands.sort(key=lambda c: c[0])
        n = 0
        for _, sm, corr in cands[:cfg.loop_max_candidates]:
            pred = relative3(corr, here)  # the scan's pose in the submap's frame
            lv = self._levels_of(sm)
            found, x, y, th, cov, q = self._match(lv, sm.x0, sm.y0, pts, rr, pred, cfg.loop_search_xy_m,
                                                  cfg.loop_search_theta_rad, 1.0, 1.0, False)
            if not found or q < cfg.loop_min_quality:
                continue
            rel = relative3(sm.anchor_local, np.array([x, y, th]))
            c = _rotate_cov(cov, sm.anchor_local[2])
            c[0, 0] += cfg.loop_min_sigma_xy_m ** 2
            c[1, 1] += cfg.loop_min_sigma_xy_m ** 2
            c[2, 2] += cfg.loop_min_sigma_theta_rad ** 2
            # the Cauchy kernel's scale: the drift the chain between the two scans may have built up
            # (whitened by the closure's own position std), so that a true closure after a long
            # loop is not taken for an outlier, while one far beyond that drift is
            drift = cfg.loop_drift_base_m + cfg.loop_drift_per_m * (self._path_m[k] - self._path_m[sm.anchor])
            g.add_between(sm.anchor, k, rel, c, robust=True, scale=drift / math.sqrt(max(c[0, 0], c[1, 1])))
            self.loop_constraints.append((sm.anchor, k))
            self.n_loop_closures += 1
            n += 1
        return n

    # ------------------------------------------------------------------ map
    def render(self, config: SlamConfig | None = None):
        """The EM (:class:`~platoon_env.slam.envmap.EnvironmentalMap`, eqs. 1, 6-7) re-rendered from
        every inserted scan at its current estimate (the optimised poses with loop closure), on
        ``config``'s grid (default: 0.1 m cells, the improved preset's measurement model)."""
        from platoon_env.slam.envmap import EnvironmentalMap
        from platoon_env.slam.measurement import build_measurement_map, effective_p_add
        from platoon_env.slam.scan import scan_points

        cfg = config if config is not None else SlamConfig.improved()
        traj = self.trajectory()
        em = EnvironmentalMap(cfg, offset_m=0.0)
        p_add = effective_p_add(cfg, self.geometry)
        for k, ranges in enumerate(self._ranges_log):
            pts = scan_points(ranges, self.geometry, cfg)
            em.merge(build_measurement_map(pts, traj[k], cfg, p_add))
        return em
