"""Simulation: linear (Section 4.1) and nonlinear (Section 4.2) closed-loop responses, the batch
engine every sweep runs on, and the balance truth generator. Owns no estimator."""

from .balance_truth import (
    DEFAULT_DISTURBANCE,
    QUIET,
    BalanceDisturbance,
    BalanceTrajectory,
    disturbance_signals,
    generate_balance_truth,
    push_events,
    push_force,
    simulate_balance,
)
from .batch import (
    DEFAULT_CRITERION,
    ENGINES,
    BalanceCriterion,
    BatchResult,
    simulate_batch,
)
from .linear import closed_loop_matrix, simulate_linear
from .nonlinear import Response, closed_loop_rhs, simulate_nonlinear

__all__ = [
    "DEFAULT_DISTURBANCE",
    "QUIET",
    "BalanceDisturbance",
    "BalanceTrajectory",
    "disturbance_signals",
    "generate_balance_truth",
    "push_events",
    "push_force",
    "simulate_balance",
    "DEFAULT_CRITERION",
    "ENGINES",
    "BalanceCriterion",
    "BatchResult",
    "Response",
    "closed_loop_matrix",
    "closed_loop_rhs",
    "simulate_batch",
    "simulate_linear",
    "simulate_nonlinear",
]
