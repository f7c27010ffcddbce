"""Observation layout and action scaling (defined in :mod:`platoon_env.observation`; re-exported here
for the envs)."""

from platoon_env.observation import BASE_FIELDS, MIN_GAP_BOUND_M, MIN_LOOKAHEAD_BOUND_M, ActionScaler, ObservationLayout

__all__ = ["ObservationLayout", "ActionScaler", "BASE_FIELDS", "MIN_GAP_BOUND_M", "MIN_LOOKAHEAD_BOUND_M"]
