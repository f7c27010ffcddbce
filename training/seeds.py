"""Seed ranges: training, validation (periodic evaluation during training) and test episodes are disjoint.

==========  ==========================  ===================================================
use         episode seeds               who
==========  ==========================  ===================================================
training    ``[0, 1_000_000)``          drawn by :class:`training.vec_env.PlatoonVecEnv` from
                                        ``numpy.random.default_rng(--seed)``
validation  ``1_000_000 + k``           the ``EvalCallback`` of ``platoon train`` (``k`` <
                                        ``--eval-episodes``), the same episodes at every evaluation
test        ``2_000_000 + k``           ``platoon evaluate`` (``k`` < ``--episodes``), every policy
                                        on the same seeds
==========  ==========================  ===================================================

A seed fixes the whole episode of the ``"random"`` scenario (map, route, speed, formation schedule)
and every noise draw of any scenario.
"""

from __future__ import annotations

__all__ = ["TRAIN_SEEDS", "VALIDATION_SEED_START", "TEST_SEED_START", "validation_seeds", "heldout_seeds"]

TRAIN_SEEDS = range(0, 1_000_000)
VALIDATION_SEED_START = 1_000_000
TEST_SEED_START = 2_000_000


def validation_seeds(n: int) -> list[int]:
    """The ``n`` episode seeds of the periodic evaluation during training."""
    return [VALIDATION_SEED_START + k for k in range(n)]


def heldout_seeds(n: int) -> list[int]:
    """The ``n`` episode seeds of ``platoon evaluate``."""
    return [TEST_SEED_START + k for k in range(n)]
