"""What a researcher changes: the per-step record, the observation, reward terms, termination
rules (together a :class:`Task`), the formation schedules and the scenarios.

======================  ==================================================================
:mod:`.record`          the per-step record: every per-follower quantity by name, with unit
:mod:`.observation`     observation terms and the layout the policies read by name
:mod:`.reward`          named, weighted reward terms (reported in ``info["reward_terms"]``)
:mod:`.termination`     termination and truncation rules
:mod:`.task`            :class:`Task`, composing them
:mod:`.scenarios`       map, leader route, speed, formation schedule per episode
:mod:`.formation`       formation schedules (the paper's Table 1)
======================  ==================================================================
"""

from platoon_env.task.observation import ObservationLayout, ObservationTerm, observation_term
from platoon_env.task.record import INFO_FIELDS, RECORD_FIELDS, Record
from platoon_env.task.reward import RewardTerm, reward_term
from platoon_env.task.task import DefaultObservation, Task, resolve_task
from platoon_env.task.termination import TerminationRule, termination, truncation

__all__ = ["Task", "DefaultObservation", "resolve_task", "ObservationTerm", "observation_term", "ObservationLayout",
           "RewardTerm", "reward_term", "TerminationRule", "termination", "truncation", "Record", "RECORD_FIELDS",
           "INFO_FIELDS"]
