"""The batched simulation core: ``E`` worlds x ``F`` followers as arrays, stepped by compiled kernels
(:class:`BatchSim`). Every env of the package is a view of it."""

from platoon_env.core.batch import BatchSim, StepArrays, make_generator
from platoon_env.task.record import FLAG_FIELDS, INFO_FIELDS

__all__ = ["BatchSim", "StepArrays", "make_generator", "INFO_FIELDS", "FLAG_FIELDS"]
