"""The guard (``SlamConfig.guard``, beyond the paper): whether a match is taken, from its landscape.

With ``z_c`` the z-score the best of that many candidates reaches by chance (:func:`z_chance`), a
match is good if it was accepted and the scan is supported by the map at it (:func:`z_support` >=
z_c). The candidates lie within the odometry's spread of the prediction, which is no likelier a
priori than any of them, so the best supported one is taken even when it is only a little better
than the prediction (keeping the prediction then is what drifts, on real odometry). A scan the map
does not support anywhere near the prediction (a scan from elsewhere, a featureless place, a
prediction far outside the search) is not good; the tracker then searches wide and takes that
match only if it is supported and clearly better than the prediction (:func:`z_gain` >= z_c),
else keeps the prediction (:mod:`platoon_env.slam.fused.track`).
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["z_chance", "z_gain", "z_support", "guard_test", "wide_is_better"]


@njit(cache=True, inline="always")
def z_chance(n_scored):
    """The z-score the best of ``n_scored`` candidates reaches by chance alone: ``sqrt(2 ln n)``, the
    expected maximum of ``n`` standard normal scores (about 2.8 for 50, 3.6 for 600)."""
    return math.sqrt(2.0 * math.log(max(n_scored, 2.0)))


@njit(cache=True, inline="always")
def z_gain(land):
    """How much better the best candidate explains the scan than the prediction, in standard errors:
    the difference of their excess matched-cell counts (S_ME over a random placement's) over the
    Poisson standard error of the cells either one matches, ``sqrt(S_ME_best + S_ME_pred + 1)``."""
    return (land.excess - land.excess_pred) / math.sqrt(land.s_me + land.s_me_pred + 1.0)


@njit(cache=True, inline="always")
def z_support(land):
    """How well the scan at the best candidate agrees with the map, in standard errors: its excess
    matched-cell count over a random placement's, over the count's Poisson standard error,
    ``x / sqrt(S_ME + 1)`` (near 0 for a scan from somewhere else or a featureless place, 5-10 for
    a weak but real match on a cluttered real log, tens for a clean one)."""
    return land.excess / math.sqrt(land.s_me + 1.0)


@njit(cache=True, inline="always")
def guard_test(accepted, land):
    """``(good, quality)`` of a match from its :class:`~platoon_env.slam.fused.search.Landscape`
    (module docstring); ``quality``: the support's z over z_c (>= 1 for a good match)."""
    zc = z_chance(land.scored)
    z = z_support(land)
    return accepted and z >= zc, z / zc


@njit(cache=True, inline="always")
def wide_is_better(accepted, land):
    """``(take, quality)``: whether the wide search's match is taken (good, and clearly better than
    the prediction in its own landscape) and its quality."""
    good, quality = guard_test(accepted, land)
    return good and z_gain(land) >= z_chance(land.scored), quality
