"""Single-robot SLAM with a correlative front end, a guard, submaps and loop closure (``"full"`` preset).

Per scan (:meth:`SubmapSLAM.update`):

1. **Predict** ``pose ⊕ odometry increment`` and the odometry model's standard deviations
   (``SlamConfig.odometry``: they grow with the distance rolled and the angle turned).
2. **Match** the scan against the map of every scan so far (a likelihood field and its bound grids,
   :mod:`platoon_env.slam.correlative`) with the exact multi-resolution search over
   ``±csm.window_sigmas`` odometry standard deviations, the prediction as Gaussian prior; the
   estimate is the posterior mean of the landscape around the best pose, its covariance the
   match's uncertainty. Matching against the whole map rather than the newest submap keeps the
   estimate from drifting while the robot moves in places it has seen (a hall seen from everywhere;
   measured on edmonton: max error 2.2 m against the newest submap, see ``SlamConfig.full``).
3. **Guard.** The match is taken only if its quality (mean likelihood-field value at the returns,
   0..1) is at least ``csm.min_quality`` and at least ``guard.lambda_ratio`` of the median quality of
   the recent taken matches. Otherwise the pose stays the prediction and the scan is not inserted;
   after ``guard.recover_after`` rejections in a row (a divergence, or a wheel slip beyond the
   window) the search is repeated ``±csm.recover_xy_m`` / ``±csm.recover_theta_rad`` wide and taken
   at ``csm.recover_min_ratio`` of the median quality; after ``guard.merge_after`` rejections in a
   row scans are inserted at the prediction again (a place no earlier scan saw must still be mapped).
4. **Insert** the returns into the map. Scans are grouped into submaps of ``csm.submap_travel_m``
   of travel (or ``csm.submap_max_scans`` scans), the units of the loop-closure search.
5. **Loop closure** (``loop.enabled``): every ``loop.every_m`` of travel the scan is searched,
   without the odometry prior, ``±loop.search_xy_m`` / ``±loop.search_theta_rad`` around its
   predicted pose in the nearest ``loop.max_candidates`` submaps that were left at least
   ``loop.min_separation_m`` back along the path and whose centre lies within
   ``loop.max_distance_m``. A match of quality ``>= loop.min_quality`` becomes a constraint of the
   pose graph (:mod:`platoon_env.slam.posegraph`, GTSAM iSAM2; besides it the graph holds the
   odometry and every taken match as between-factors of consecutive scans) with a Cauchy kernel
   whose scale is the drift the path between the two scans may have built up
   (``loop.drift_base_m + loop.drift_per_m x path``): a true closure after a long loop pulls, a
   false one far beyond that drift is down-weighted to nothing. When the optimised poses move by
   more than ``loop.rerender_m``, the map is re-rendered from every scan at its optimised pose.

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

_FRONT_LEVELS = 3  # bound grids of the front end's map: widths 1, 4, 16 cells (its windows are small)


def odometry_sigmas(cfg: SlamConfig, inc) -> tuple[float, float]:
    """``(σ_xy [m], σ_θ [rad])`` of an odometry increment ``(dx, dy, dθ)`` under the odometry model."""
    d = math.hypot(inc[0], inc[1])
    a = abs(inc[2])
    return (cfg.odometry.xy_base_m + cfg.odometry.xy_per_m * d + cfg.odometry.xy_per_rad * a,
            cfg.odometry.theta_base_rad + cfg.odometry.theta_per_rad * a + cfg.odometry.theta_per_m * d)


def _rotate_cov(cov: np.ndarray, angle: float) -> np.ndarray:
    """``cov`` (x, y, θ) expressed in a frame rotated by ``angle``."""
    c, s = math.cos(angle), math.sin(angle)
    r = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
    return r @ cov @ r.T


class _Grid:
    """A growing stack of likelihood-field levels (``(L, H, W)`` uint8), cell ``(i, j)`` starting at
    ``(x0 + j·res, y0 + i·res)``."""

    def __init__(self, res: float, n_levels: int) -> None:
        self.res = res
        self.levels = np.zeros((n_levels, 0, 0), dtype=np.uint8)
        self.x0 = 0.0
        self.y0 = 0.0

    def ensure(self, xmin: float, ymin: float, xmax: float, ymax: float, margin_m: float) -> None:
        res = self.res
        _, h, w = self.levels.shape
        if h and xmin >= self.x0 and ymin >= self.y0 and xmax < self.x0 + w * res and ymax < self.y0 + h * res:
            return
        if h:
            xmin, ymin = min(xmin, self.x0), min(ymin, self.y0)
            xmax, ymax = max(xmax, self.x0 + w * res), max(ymax, self.y0 + h * res)
        # new origin on the old lattice, so the old cells copy over unchanged
        nx0 = self.x0 - math.ceil((self.x0 - (xmin - margin_m)) / res) * res if h else xmin - margin_m
        ny0 = self.y0 - math.ceil((self.y0 - (ymin - margin_m)) / res) * res if h else ymin - margin_m
        nw = int(math.ceil((xmax + margin_m - nx0) / res))
        nh = int(math.ceil((ymax + margin_m - ny0) / res))
        new = np.zeros((self.levels.shape[0], nh, nw), dtype=np.uint8)
        if h:
            oj = int(round((self.x0 - nx0) / res))
            oi = int(round((self.y0 - ny0) / res))
            new[:, oi:oi + h, oj:oj + w] = self.levels
        self.levels, self.x0, self.y0 = new, nx0, ny0

    def insert(self, xs: np.ndarray, ys: np.ndarray, kernels, r: int) -> None:
        for lv in range(self.levels.shape[0]):
            csm.stamp_points(self.levels[lv], xs, ys, self.x0, self.y0, self.res, kernels[lv], r, csm.LEVEL_WIDTHS[lv])

    def rebuild_bounds(self) -> None:
        """Levels 1.. from level 0 (:func:`correlative.dilate4`)."""
        for lv in range(1, self.levels.shape[0]):
            csm.dilate4(self.levels[lv - 1], self.levels[lv], csm.LEVEL_WIDTHS[lv - 1])


class _Submap:
    """The scans of one stretch of the path: the unit of the loop-closure search."""

    def __init__(self, index: int, anchor: int) -> None:
        self.index = index
        self.anchor = anchor
        self.nodes: list[int] = [anchor]
        self.travel_m = 0.0
        self.finished = False


class SubmapStep:
    """What :meth:`SubmapSLAM.update` did: ``pose`` (common frame), ``uncertainty_m`` (1 sigma),
    ``quality`` (0..1, NaN on the first scan), ``accepted`` / ``rejected`` / ``recovered``,
    ``loop_closures`` added with this scan, ``prediction``."""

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
        self.res = config.csm.resolution_m
        self._kernels, self._r = csm.make_kernels(self.res, config.csm.sigma_m)
        self._lut = csm.log_table(config.csm.outlier_probability)
        self._cache: OrderedDict[int, tuple[np.ndarray, float, float]] = OrderedDict()
        self.reset(np.zeros(3))

    # ------------------------------------------------------------------ state
    def reset(self, initial_pose=(0.0, 0.0, 0.0)) -> None:
        self._initial = np.asarray(initial_pose, dtype=np.float64).copy()
        self.poses: list[np.ndarray] = []  # estimate of every scan (common frame)
        self.inserted: list[bool] = []
        self._pts: list[np.ndarray] = []  # robot-frame returns of every scan
        self._ranges_log: list[np.ndarray] = []
        self._path_m: list[float] = []  # distance travelled up to each scan [m]
        self.grid = _Grid(self.res, _FRONT_LEVELS)
        self.submaps: list[_Submap] = []
        self._prev_odom: np.ndarray | None = None
        self._var_xy = 0.0
        self._rejects = 0
        self._recent: list[float] = []
        self._odo_res: list[tuple[float, float]] = []
        self._cache.clear()
        self.n_loop_closures = 0
        self.n_gated_closures = 0  # closures the innovation gate kept out of the graph
        self.n_rerenders = 0
        self.loop_constraints: list[tuple[int, int]] = []  # (submap anchor, scan)
        self.graph = None
        if self.config.loop.enabled:
            from platoon_env.slam.posegraph import PoseGraph

            self.graph = PoseGraph(self.config.loop.robust_scale, self.config.loop.robust_kernel)
        self._loop_at_m = 0.0  # path length at the last loop-closure search
        self._last_taken = 0

    @property
    def pose(self) -> np.ndarray:
        return self._initial.copy() if not self.poses else self.poses[-1].copy()

    def trajectory(self) -> np.ndarray:
        """``(n, 3)`` the estimate of every scan so far, common frame: the pose graph's (optimised
        with every loop closure) or, without loop closure, the front end's."""
        if self.graph is not None and self.poses:
            return self.graph.poses()
        return np.array(self.poses, dtype=np.float64).reshape(-1, 3)

    # ------------------------------------------------------------------ scan -> points
    def _points(self, ranges) -> tuple[np.ndarray, np.ndarray]:
        g = self.geometry
        r = np.asarray(ranges, dtype=np.float64)
        ok = np.isfinite(r) & (r > g.min_range_m) & (r < g.max_range_m) & (r <= self.config.csm.max_range_m)
        rr = r[ok]
        pts = np.stack([g.mount_xy_m[0] + rr * g.beam_cos[ok], g.mount_xy_m[1] + rr * g.beam_sin[ok]], axis=1)
        step = max(1, int(math.ceil(pts.shape[0] / self.config.csm.max_points)))
        return np.ascontiguousarray(pts[::step]), rr

    def _insert(self, k: int) -> None:
        pose = self.poses[k]
        xs, ys = csm.transform_points(self._pts[k], pose[0], pose[1], pose[2])
        reach = self.config.csm.max_range_m + 4.0 * self.config.csm.sigma_m + 1.0
        self.grid.ensure(pose[0] - reach, pose[1] - reach, pose[0] + reach, pose[1] + reach, 20.0)
        self.grid.insert(xs, ys, self._kernels, self._r)

    def _rerender(self) -> None:
        """The map from every inserted scan at its current estimate (after the graph moved them)."""
        g = self.grid
        g.levels[:] = 0
        for k, pose in enumerate(self.poses):
            if self.inserted[k]:
                reach = self.config.csm.max_range_m + 4.0 * self.config.csm.sigma_m + 1.0
                g.ensure(pose[0] - reach, pose[1] - reach, pose[0] + reach, pose[1] + reach, 20.0)
        for k, pose in enumerate(self.poses):
            if self.inserted[k]:
                xs, ys = csm.transform_points(self._pts[k], pose[0], pose[1], pose[2])
                csm.stamp_points(g.levels[0], xs, ys, g.x0, g.y0, self.res, self._kernels[0], self._r, 1)
        g.rebuild_bounds()
        self._cache.clear()
        self.n_rerenders += 1

    # ------------------------------------------------------------------ search
    def _match(self, field: csm.Field, pts, ranges, pred, half_widths, sigmas, use_prior: bool,
               unique_margin: float = -1.0, min_dth: float = 0.0):
        """``(found, x, y, th, cov, quality)`` of the best pose within ``half_widths = (xy [m], θ
        [rad])`` of ``pred`` (the landscape's posterior mean and covariance), with the prior of
        ``sigmas = (σ_xy, σ_θ)`` if ``use_prior``. With ``unique_margin >= 0`` the match is found only
        if no pose farther than ``3 csm.sigma_m`` / 3° from it scores within that margin of it."""
        res = self.res
        dth = max(csm.angular_step(ranges, res, lo_rad=self.config.csm.min_angle_step_rad), min_dth)
        self._last_dth = dth
        window = csm.Window(max(1, int(math.ceil(half_widths[0] / res))), max(1, int(math.ceil(half_widths[1] / dth))),
                            dth)
        model = csm.Model(self._lut, self.config.csm.effective_points / max(1, pts.shape[0]),
                          1.0 / (sigmas[0] * sigmas[0]) if use_prior else 0.0,
                          1.0 / (sigmas[1] * sigmas[1]) if use_prior else 0.0, bool(use_prior))
        px = np.ascontiguousarray(pts[:, 0])
        py = np.ascontiguousarray(pts[:, 1])
        p3 = (float(pred[0]), float(pred[1]), float(pred[2]))
        found, best, bx, by, bth, bk, bi, bj = csm.search(field, px, py, p3, window, model,
                                                          csm.Exclusion(-np.inf, 0, 0, 0, -1, 0))
        if not found:
            return False, pred[0], pred[1], pred[2], None, 0.0
        self.last_margin = math.inf
        if unique_margin >= 0.0:
            excl = csm.Exclusion(best - unique_margin, bk, bi, bj, int(math.ceil(3.0 * self.config.csm.sigma_m / res)),
                                 int(math.ceil(math.radians(3.0) / dth)))
            other, second = csm.search(field, px, py, p3, window, model, excl)[:2]
            if other:
                self.last_margin = best - second
                return False, pred[0], pred[1], pred[2], None, 0.0
        cov = np.zeros((3, 3))
        x, y, th, q = csm.landscape(field, px, py, (bx, by, bth), csm.Lattice(3, 3, dth, 1), model, p3, cov)
        if self._degenerate(field, px, py, p3, (bx, by, bth), window, model, cov):
            # a corridor: correct only across the flat direction, keep the prediction along it
            v = self._flat_direction
            d = v[0] * (x - pred[0]) + v[1] * (y - pred[1])
            x, y = pred[0] + d * v[0], pred[1] + d * v[1]
        return True, x, y, wrap(th), cov, q

    def _degenerate(self, field, px, py, pred, best, window, model, cov) -> bool:
        """Whether the landscape over the whole window, on a 2-cell lattice (about the prediction
        with the prior, else about the best pose), spreads farther than ``csm.degenerate_sigma_m``: a
        flat direction (a corridor) or a second peak (aliasing). Only with the guard and the prior;
        then ``cov`` takes that position spread and ``_flat_direction`` is set."""
        wide = np.zeros((3, 3))
        centre = (pred[0], pred[1], best[2]) if model.use_prior else best
        csm.landscape(field, px, py, centre, csm.Lattice(max(1, window.cells // 2), 1, window.dth, 2), model, pred,
                      wide)
        evals, evecs = np.linalg.eigh(wide[:2, :2])
        self.last_spread_m = float(math.sqrt(max(evals[1], 0.0)))
        if model.use_prior and self.config.guard.enabled \
                and math.sqrt(max(evals[1], 0.0)) > self.config.csm.degenerate_sigma_m:
            self._flat_direction = evecs[:, 0]
            cov[:2, :2] = wide[:2, :2]
            return True
        return False

    def _odometry_scale(self) -> tuple[float, float]:
        """Factors on the odometry model's ``(σ_xy, σ_θ)`` that fit this robot: from the taken
        matches' corrections of the prediction, in units of the model's sigma, their 75th
        percentile over that of a Gaussian (``|z|``: 1.15 for θ, Rayleigh 1.67 for xy), clamped to
        ``[odometry.adapt_min, odometry.adapt_max]`` (1 until ``odometry.adapt_min_samples`` exist)."""
        cfg = self.config
        if not cfg.odometry.adapt or len(self._odo_res) < cfg.odometry.adapt_min_samples:
            return 1.0, 1.0
        r = np.asarray(self._odo_res)
        lo, hi = cfg.odometry.adapt_min, cfg.odometry.adapt_max
        return (float(np.clip(np.percentile(r[:, 0], 75.0) / 1.67, lo, hi)),
                float(np.clip(np.percentile(r[:, 1], 75.0) / 1.15, lo, hi)))

    def _good(self, quality: float, ratio: float | None = None) -> bool:
        cfg = self.config
        if quality < cfg.csm.min_quality:
            return False
        if len(self._recent) >= cfg.recovery.min_history:
            r = cfg.guard.lambda_ratio if ratio is None else ratio
            return quality >= r * float(np.median(self._recent))
        return True

    # ------------------------------------------------------------------ update
    def update(self, ranges_m, odom_pose, odometry_known: bool = True) -> SubmapStep:
        """One scan (module docstring). ``odometry_known=False``: the odometry step since the previous
        scan is unknown: the prediction is the previous pose and the search spans the recovery
        window (``csm.recover_xy_m``, ``csm.recover_theta_rad``), a third of it the prior's sigma."""
        cfg = self.config
        odom = np.asarray(odom_pose, dtype=np.float64)
        self._ranges_log.append(np.array(ranges_m, dtype=np.float64))
        pts, rr = self._points(ranges_m)
        self._pts.append(pts)
        k = len(self.poses)
        if k == 0:
            return self._first_scan(odom)
        inc = relative3(self._prev_odom, odom) if odometry_known else np.zeros(3)
        self._prev_odom = odom.copy()
        prev = self.poses[-1]
        pred = compose3(prev, inc)
        model_xy, model_th = odometry_sigmas(cfg, inc)
        sxy, sth = self._odometry_scale()
        sig_xy, sig_th = model_xy * sxy, model_th * sth
        if not odometry_known:
            sig_xy = cfg.csm.recover_xy_m / cfg.csm.window_sigmas
            sig_th = cfg.csm.recover_theta_rad / cfg.csm.window_sigmas
        accepted = recovered = False
        quality = 0.0
        cov = None
        est = pred
        if pts.shape[0] >= max(1, cfg.search.min_valid_points):
            est, cov, quality, accepted, recovered = self._front_end(pts, rr, pred, sig_xy, sig_th)
        if accepted:
            # the odometry's error on this step, in units of the model's sigmas (none without a step)
            self._taken(est, pred, cov, quality, (model_xy, model_th) if not recovered and odometry_known else None)
        else:
            self._rejects += 1
            self._var_xy += sig_xy * sig_xy
        self.poses.append(est)
        self._path_m.append(self._path_m[-1] + math.hypot(est[0] - prev[0], est[1] - prev[1]))
        insert = accepted or self._rejects >= cfg.guard.merge_after
        self.inserted.append(insert)
        if insert:
            self._insert(k)
        self._group(k)
        n_loops = 0
        if self.graph is not None:
            n_loops = self._graph_step(k, inc, sig_xy, sig_th, est, prev, cov if accepted else None, pts, rr)
        if accepted:
            self._last_taken = k
        return SubmapStep(self.poses[-1].copy(), math.sqrt(self._var_xy), quality, accepted, not accepted, recovered,
                          n_loops, pred)

    def _first_scan(self, odom: np.ndarray) -> SubmapStep:
        """The first scan: taken at the initial pose, inserted, the first submap and graph node."""
        self._prev_odom = odom.copy()
        pose = self._initial.copy()
        self.poses.append(pose)
        self._path_m.append(0.0)
        self.inserted.append(True)
        self._insert(0)
        self.submaps.append(_Submap(0, 0))
        if self.graph is not None:
            self.graph.add_node(0, pose, prior_sigmas=(1e-3, 1e-3, 1e-4))
            self.graph.update()
        return SubmapStep(pose.copy(), 0.0, math.nan, False, False, False, 0, pose.copy())

    def _front_end(self, pts, rr, pred, sig_xy: float, sig_th: float):
        """``(estimate, cov, quality, accepted, recovered)`` of the front end's match of a scan
        (steps 2-3 of the module docstring), the prediction when not accepted."""
        cfg = self.config
        g = self.grid
        field = csm.Field(g.levels, g.x0, g.y0, self.res)
        win_xy = max(cfg.csm.window_sigmas * sig_xy, 2.0 * self.res)
        win_th = cfg.csm.window_sigmas * sig_th
        found, x, y, th, cov, quality = self._match(field, pts, rr, pred, (win_xy, win_th), (sig_xy, sig_th), True)
        # a best pose on the window's border is no peak: the true one may lie outside (or the
        # map holds an alias there); the guard does not take it
        on_border = abs(wrap(th - pred[2])) > win_th - self._last_dth \
            or max(abs(x - pred[0]), abs(y - pred[1])) > win_xy - 2.0 * self.res
        if found and ((self._good(quality) and not on_border) or not cfg.guard.enabled):
            return np.array([x, y, th]), cov, quality, True, False
        if cfg.guard.enabled and self._rejects + 1 >= cfg.guard.recover_after:
            wide = (cfg.csm.recover_xy_m, cfg.csm.recover_theta_rad)
            found, x, y, th, c2, q2 = self._match(field, pts, rr, pred, wide, wide, True)
            if found and self._good(q2, cfg.csm.recover_min_ratio):
                return np.array([x, y, th]), c2, q2, True, True
        return pred, cov, quality, False, False

    def _taken(self, est, pred, cov, quality: float, model_sigmas) -> None:
        """Bookkeeping of a taken match: the rejections in a row reset, the odometry's error on this
        step in units of the model's sigmas (``model_sigmas``; None for a recovered match), the recent
        qualities, the position variance."""
        cfg = self.config
        self._rejects = 0
        if model_sigmas is not None:
            self._odo_res.append((math.hypot(est[0] - pred[0], est[1] - pred[1]) / model_sigmas[0],
                                  abs(wrap(est[2] - pred[2])) / model_sigmas[1]))
            if len(self._odo_res) > cfg.odometry.adapt_history:
                del self._odo_res[0]
        self._recent.append(quality)
        if len(self._recent) > cfg.recovery.history:
            del self._recent[0]
        self._var_xy = float(np.linalg.eigvalsh(cov[:2, :2])[-1])

    def _group(self, k: int) -> None:
        cfg = self.config
        sm = self.submaps[-1]
        last = self.poses[sm.nodes[-1]]
        sm.travel_m += math.hypot(self.poses[k][0] - last[0], self.poses[k][1] - last[1])
        sm.nodes.append(k)
        if sm.travel_m >= cfg.csm.submap_travel_m or len(sm.nodes) >= cfg.csm.submap_max_scans:
            sm.finished = True
            self.submaps.append(_Submap(len(self.submaps), k))

    # ------------------------------------------------------------------ pose graph
    def _graph_step(self, k, inc, sig_xy, sig_th, est, prev, cov, pts, rr) -> int:
        cfg = self.config
        g = self.graph
        fxy, fth = cfg.loop.min_sigma_xy_m, cfg.loop.min_sigma_theta_rad
        g.add_node(k, est)
        # odometry: robust (a wheel slip is an outlier of the odometry model, not a 30-sigma truth).
        # Also beside a taken match, which already holds the odometry as its prior: leaving it out
        # there (no double count) was tried and made the long corridor worse (infinite-corridor max
        # 20.1 m vs 8.7 m): along a corridor the match's covariance does not carry what odometry knows
        g.add_between(k - 1, k, inc, np.array([sig_xy, sig_xy, sig_th]), robust=True,
                      scale=cfg.odometry.robust_sigmas)
        if cov is not None:
            # the match, as the motion from the newest scan whose match was taken (a rejected scan's
            # pose is only its prediction); its covariance twice (both ends)
            j = self._last_taken
            c = _rotate_cov(2.0 * cov, self.poses[j][2])
            c[0, 0] += fxy ** 2
            c[1, 1] += fxy ** 2
            c[2, 2] += fth ** 2
            g.add_between(j, k, relative3(self.poses[j], est), c)
        g.update()
        n_loops = 0
        if self._path_m[k] - self._loop_at_m >= cfg.loop.every_m \
                and pts.shape[0] >= max(1, cfg.search.min_valid_points):
            self._loop_at_m = self._path_m[k]
            n_loops = self._search_loops(k, pts, rr)
            if n_loops:
                g.update(extra_iterations=cfg.loop.extra_iterations)
                opt = g.poses()
                cur = np.array(self.poses)
                moved = np.hypot(opt[:, 0] - cur[:, 0], opt[:, 1] - cur[:, 1]).max()
                turned = np.abs((opt[:, 2] - cur[:, 2] + math.pi) % (2 * math.pi) - math.pi).max()
                if moved > cfg.loop.rerender_m or turned * cfg.csm.max_range_m > cfg.loop.rerender_m:
                    self.poses = [p.copy() for p in opt]
                    self._rerender()
                else:
                    self.poses[k] = opt[k].copy()
        return n_loops

    def _levels_of(self, sm: _Submap) -> tuple[np.ndarray, float, float]:
        """The 4-level grids of a submap's scans, in the frame of its anchor scan (cached)."""
        hit = self._cache.get(sm.index)
        if hit is not None:
            self._cache.move_to_end(sm.index)
            return hit
        anchor = self.poses[sm.anchor]
        grid = _Grid(self.res, len(csm.LEVEL_WIDTHS))
        clouds = []
        for j in sm.nodes:
            if not self.inserted[j]:
                continue
            rel = relative3(anchor, self.poses[j])
            xs, ys = csm.transform_points(self._pts[j], rel[0], rel[1], rel[2])
            if xs.size:
                clouds.append((xs, ys))
        if clouds:
            allx = np.concatenate([c[0] for c in clouds])
            ally = np.concatenate([c[1] for c in clouds])
            grid.ensure(allx.min(), ally.min(), allx.max(), ally.max(), 4.0 * self.config.csm.sigma_m + 0.5)
            for xs, ys in clouds:
                csm.stamp_points(grid.levels[0], xs, ys, grid.x0, grid.y0, self.res, self._kernels[0], self._r, 1)
            grid.rebuild_bounds()
        out = (grid.levels, grid.x0, grid.y0)
        self._cache[sm.index] = out
        while len(self._cache) > self.config.loop.cache_submaps:
            self._cache.popitem(last=False)
        return out

    def _search_loops(self, k, pts, rr) -> int:
        cfg = self.config
        g = self.graph
        here = self.poses[k]
        cands = []
        for sm in self.submaps:
            if not sm.finished or self._path_m[k] - self._path_m[sm.nodes[-1]] < cfg.loop.min_separation_m:
                continue  # a submap just left: the front end's own matches hold it
            xy = np.array([self.poses[j][:2] for j in sm.nodes]).mean(axis=0)
            d = math.hypot(xy[0] - here[0], xy[1] - here[1])
            if d <= cfg.loop.max_distance_m:
                cands.append((d, sm))
        cands.sort(key=lambda c: c[0])
        n = 0
        for _, sm in cands[:cfg.loop.max_candidates]:
            levels, x0, y0 = self._levels_of(sm)
            if levels.shape[1] == 0:
                continue
            anchor = self.poses[sm.anchor]
            pred = relative3(anchor, here)  # the scan's pose in the anchor's frame
            found, x, y, th, cov, q = self._match(csm.Field(levels, x0, y0, self.res), pts, rr, pred,
                                                  (cfg.loop.search_xy_m, cfg.loop.search_theta_rad), (1.0, 1.0),
                                                  False, cfg.loop.unique_margin, cfg.loop.angle_step_rad)
            self.last_loop_quality = q
            if not found or q < cfg.loop.min_quality or self.last_spread_m > cfg.loop.max_spread_m:
                continue  # poor, or ambiguous (a corridor, a repeated structure)
            # a best pose on the window's border is no peak: the true one may lie outside
            edge = cfg.loop.search_xy_m - 3.0 * cfg.csm.sigma_m
            if abs(x - pred[0]) > edge or abs(y - pred[1]) > edge \
                    or abs(wrap(th - pred[2])) > cfg.loop.search_theta_rad - math.radians(3.0):
                continue
            c = cov.copy()
            c[0, 0] += cfg.loop.min_sigma_xy_m ** 2
            c[1, 1] += cfg.loop.min_sigma_xy_m ** 2
            c[2, 2] += cfg.loop.min_sigma_theta_rad ** 2
            # innovation gate: the closure must agree with the graph's current estimate of the two
            # poses within loop.gate_sigmas of their marginal position uncertainties plus its own
            # (after a first closure the graph knows where the robot is; an aliased second one many
            # sigmas off is not added at all, which no kernel scaled by the path's drift can ensure)
            rel_now = relative3(g.pose(sm.anchor), g.pose(k))
            innov = math.hypot(x - rel_now[0], y - rel_now[1])
            gate_var = g.position_variance(sm.anchor) + g.position_variance(k) + max(c[0, 0], c[1, 1])
            if innov > cfg.loop.gate_sigmas * math.sqrt(gate_var):
                self.n_gated_closures += 1
                continue
            # the Cauchy kernel's scale: the drift the path between the two scans may have built up
            # (whitened by the closure's own position std), so that a true closure after a long
            # loop is not taken for an outlier, while one far beyond that drift is
            drift = cfg.loop.drift_base_m + cfg.loop.drift_per_m * (self._path_m[k] - self._path_m[sm.anchor])
            g.add_between(sm.anchor, k, np.array([x, y, th]), c, robust=True,
                          scale=drift / math.sqrt(max(c[0, 0], c[1, 1])))
            self.loop_constraints.append((sm.anchor, k))
            self.n_loop_closures += 1
            n += 1
        return n

    # ------------------------------------------------------------------ map
    def render(self, config: SlamConfig | None = None):
        """The EM (:class:`~platoon_env.slam.envmap.EnvironmentalMap`, eqs. 1, 6-7) re-rendered from
        every inserted scan at its current estimate (the optimised poses with loop closure), on
        ``config``'s grid (default: the improved preset's 0.1 m cells and measurement model)."""
        from platoon_env.slam.envmap import EnvironmentalMap
        from platoon_env.slam.measurement import build_measurement_map, effective_p_add
        from platoon_env.slam.scan import scan_points

        cfg = config if config is not None else SlamConfig.improved()
        traj = self.trajectory()
        em = EnvironmentalMap(cfg, offset_m=0.0)
        p_add = effective_p_add(cfg, self.geometry)
        for k, ranges in enumerate(self._ranges_log):
            if self.inserted[k]:
                em.merge(build_measurement_map(scan_points(ranges, self.geometry, cfg), traj[k], cfg, p_add))
        return em
