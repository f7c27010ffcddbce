"""The ``"full"`` preset's pose graph: GTSAM (``gtsam`` package, the ``slam`` extra), incremental iSAM2.

One ``Pose2`` variable per scan; ``BetweenFactorPose2`` factors for the odometry between consecutive
scans, for each scan's match against its submap (relative to the submap's first scan, its anchor) and
for loop closures against older submaps; loop closures carry a robust noise model, so a false
closure that contradicts the rest of the graph is down-weighted to almost nothing instead of bending
the trajectory (``tests/test_slam_guard.py``). A prior fixes the first pose.

The kernel (``SlamConfig.loop.robust_kernel``): ``"geman_mcclure"`` (default) is redescending —
the pull of a residual far beyond the scale falls as ``1/r³`` — so a closure many scales off pulls
with almost nothing. ``"cauchy"`` is not: its pull falls only as ``1/r``, and on a long, compliant
chain of odometry factors a closure 5 m off (scale 0.3 m) still bent the trajectory by 2.9 m in
that test.

GTSAM is used as a library: no optimiser is hand-written here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PoseGraph", "require_gtsam"]


def require_gtsam():
    """The ``gtsam`` module, or ImportError naming the extra that installs it."""
    try:
        import gtsam
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("SlamConfig.loop.enabled needs the gtsam package: pip install 'platoon_env[slam]' "
                          "(or pip install gtsam)") from exc
    return gtsam


class PoseGraph:
    """An incremental pose graph over scan poses (metres, radians)."""

    def __init__(self, robust_scale: float, kernel: str = "geman_mcclure") -> None:
        self._g = require_gtsam()
        est = self._g.noiseModel.mEstimator
        kernels = {"geman_mcclure": est.GemanMcClure, "cauchy": est.Cauchy}
        if kernel not in kernels:
            raise ValueError(f"kernel must be one of {tuple(kernels)}, got {kernel!r}")
        self._kernel = kernels[kernel]
        params = self._g.ISAM2Params()
        params.setRelinearizeThreshold(0.01)
        params.relinearizeSkip = 1
        self._isam = self._g.ISAM2(params)
        self._factors = self._g.NonlinearFactorGraph()
        self._values = self._g.Values()
        self._robust_scale = float(robust_scale)
        self._n = 0
        self._estimate = None

    @staticmethod
    def _pose(p):
        import gtsam

        return gtsam.Pose2(float(p[0]), float(p[1]), float(p[2]))

    def add_node(self, k: int, initial, prior_sigmas=None) -> None:
        """Variable ``k`` with initial value ``initial``; with ``prior_sigmas`` a prior at it."""
        g = self._g
        self._values.insert(k, self._pose(initial))
        if prior_sigmas is not None:
            noise = g.noiseModel.Diagonal.Sigmas(np.asarray(prior_sigmas, dtype=float))
            self._factors.add(g.PriorFactorPose2(k, self._pose(initial), noise))
        self._n = max(self._n, k + 1)

    def add_between(self, a: int, b: int, relative, cov, robust: bool = False, scale: float = 1.0) -> None:
        """``pose_a⁻¹ ⊕ pose_b = relative`` with covariance ``cov`` ``(3, 3)`` (or sigmas ``(3,)``);
        ``robust``: the robust kernel with scale ``robust_scale x scale`` (whitened units)."""
        g = self._g
        c = np.asarray(cov, dtype=float)
        noise = g.noiseModel.Diagonal.Sigmas(c) if c.ndim == 1 else g.noiseModel.Gaussian.Covariance(c)
        if robust:
            k = self._robust_scale * max(1.0, float(scale))
            noise = g.noiseModel.Robust.Create(self._kernel.Create(k), noise)
        self._factors.add(g.BetweenFactorPose2(a, b, self._pose(relative), noise))

    def update(self, extra_iterations: int = 0) -> None:
        """Hand the new factors and values to iSAM2 (and relinearise ``extra_iterations`` more times)."""
        self._isam.update(self._factors, self._values)
        for _ in range(extra_iterations):
            self._isam.update()
        self._factors = self._g.NonlinearFactorGraph()
        self._values = self._g.Values()
        self._estimate = None

    def position_variance(self, k: int) -> float:
        """Larger eigenvalue [m²] of the marginal covariance of variable ``k``'s position (iSAM2's
        marginal, in the pose's own frame: the eigenvalue does not depend on it)."""
        c = np.asarray(self._isam.marginalCovariance(k))[:2, :2]
        return float(np.linalg.eigvalsh(0.5 * (c + c.T))[-1])

    def pose(self, k: int) -> np.ndarray:
        p = self._isam.calculateEstimatePose2(k)
        return np.array([p.x(), p.y(), p.theta()])

    def poses(self) -> np.ndarray:
        """``(n, 3)`` current estimate of every variable."""
        est = self._isam.calculateEstimate()
        out = np.empty((self._n, 3))
        for k in range(self._n):
            p = est.atPose2(k)
            out[k] = (p.x(), p.y(), p.theta())
        return out
