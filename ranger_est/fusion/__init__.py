"""How we estimate the robot's state from raw frames: estimators behind one interface.

See :mod:`ranger_est.fusion.base` for the interface and :mod:`ranger_est.fusion.registry` for
the names ``replay``, ``balance`` and ``bench`` accept.
"""

from .base import (
    ESTIMATE_DTYPE,
    STATE_NAMES,
    CompiledStep,
    Estimate,
    Estimates,
    Estimator,
    EstimatorContext,
    empty_estimates,
)
from .registry import available, create, parse_names, register

__all__ = [
    "ESTIMATE_DTYPE",
    "STATE_NAMES",
    "CompiledStep",
    "Estimate",
    "Estimates",
    "Estimator",
    "EstimatorContext",
    "available",
    "create",
    "empty_estimates",
    "parse_names",
    "register",
]
