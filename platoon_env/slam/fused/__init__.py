"""One compiled call per SLAM update: predict, sample, score, read out, recover, guard, refine, merge.

:class:`~platoon_env.slam.estimators.FollowerSLAM` and
:class:`~platoon_env.slam.estimators.ScanMatcherSLAM` spend one call of :func:`slam_update` per
update, with the GIL released (``nogil=True``): the simulator can run the updates of different
followers in threads. The stages, one module each:

* :mod:`.state` — the named state of an estimator's update (:class:`KernelState`: parameters,
  scanners, EM, trackers, outputs, scratch) and its construction from a
  :class:`~platoon_env.slam.config.SlamConfig`; :mod:`.core` — its Python side (:class:`FusedCore`);
* :mod:`.search` — one match: Halton candidates around the prediction, rounds, read-out, the score
  landscape; :mod:`.score` — λ of eq. (2) for many candidates from the b_E bitmap;
* :mod:`.guard` — whether a match is taken; :mod:`.refine` — ICP against the hit centroids;
* :mod:`.merge` — EM ← EM ⊕ measurement map (eqs. 1, 6-7) with its bitmap and hit sums;
  :mod:`.emstore` — EM growth, the bitmap, the centroids;
* :mod:`.track` — one tracker's step composed of those; :mod:`.update` — the update of an
  estimator (leader step, merge, own step);
* :mod:`.exact` — the generator and ``ndtri`` called by address, Python's ``math.remainder`` and
  ``math.hypot`` bit for bit.

Its results are those of the plain step-by-step computation (``tests/_slam_oracle.py``) bit for bit:
the same floating-point operations in the same order (``tests/test_slam_fused.py``,
``tests/test_slam_golden.py``). What makes it faster than the many small kernels of that
computation, besides the Python between them:

* **b_E bitmap** (:mod:`.emstore`): S_E of a candidate's window is a difference of popcount prefix
  sums down its column strip instead of a summed-area table over the whole search region per
  match; b_E of a hit cell is one bit; the ICP finds the occupied cells around a return from it;
* **scoring** (:mod:`.score`): one vectorised pass maps every return to its window cell for a
  candidate; only the returns whose cell differs from the previous return's are then tagged and
  counted, found eight at a time;
* **merge** (:mod:`.merge`): the measurement map's hit and free cells are collected in lists
  (stamped scratch, never cleared) instead of two dense window arrays, and only they are updated;
  rays inside the window skip the segment clipping;
* **ICP** (:mod:`.refine`): hit centroids precomputed per cell (and kept with the sums), each
  return's neighbouring centroids reused while it stays in the same cell between iterations.
"""

from __future__ import annotations

from platoon_env.slam.fused.core import POSE, PREDICTION, TRACK, FusedCore, OutRow
from platoon_env.slam.fused.exact import NDTRI_ADDRESS, rng_addresses
from platoon_env.slam.fused.score import TAG_BORDER
from platoon_env.slam.fused.state import KernelState, scanner_of
from platoon_env.slam.fused.update import slam_update

__all__ = ["FusedCore", "OutRow", "POSE", "PREDICTION", "TRACK", "KernelState", "scanner_of", "slam_update",
           "NDTRI_ADDRESS", "rng_addresses", "TAG_BORDER"]
