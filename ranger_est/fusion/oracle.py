"""The true state as an "estimator" (the paper's Section 4 assumption), clearly labelled.

It cannot run on raw frames alone: it is fed truth records alongside, for the closed loop's
oracle controller and to prove the replay path. Registered as ``truth``.
"""

from __future__ import annotations

import numpy as np

from ..records import model_state
from .base import Estimate, Estimates, Estimator, empty_estimates
from .registry import register


class TruthPassthrough(Estimator):
    """Reports the true state; ``step``/``run`` take the truth, not raw frames.

    This is the oracle: the estimate every real estimator is measured against. It needs the
    truth records, so :meth:`step` takes ``(frame, truth_record)``.
    """

    name = "truth"
    needs_truth = True
    stateless = True

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, frame: np.void, truth: np.void | None = None) -> Estimate:  # type: ignore[override]
        if truth is None:
            raise ValueError("the 'truth' estimator needs truth records; this log has none")
        return Estimate(self.run_truth(np.asarray([frame]), np.asarray([truth])).records[0])

    def run(self, frames: np.ndarray, truth: np.ndarray | None = None) -> Estimates:  # type: ignore[override]
        if truth is None:
            raise ValueError("the 'truth' estimator needs truth records; this log has none")
        return self.run_truth(frames, truth)

    @staticmethod
    def run_truth(frames: np.ndarray, truth: np.ndarray) -> Estimates:
        """Copy the true model state into estimate records, tick by tick."""
        if len(frames) != len(truth):
            raise ValueError(f"{len(frames)} frames but {len(truth)} truth records")
        out = empty_estimates(len(truth))
        out["t_ms"] = frames["t_ms"]
        x = model_state(truth)
        for i, name in enumerate(("theta", "theta_dot", "phi", "phi_dot")):
            out[name] = x[:, i]
        inner_stance = truth["stance"] == 1
        out["stance"] = truth["stance"]
        out["stance_leg_angle"] = np.where(inner_stance, truth["theta_inner"], truth["theta_outer"])
        out["swing_leg_angle"] = np.where(inner_stance, truth["theta_outer"], truth["theta_inner"])
        return Estimates(out)


register("truth", lambda context: TruthPassthrough(), "oracle: the true state (needs truth)")
