"""The true state as an "estimator" (the paper's Section 4 assumption), clearly labelled.

It cannot run on raw frames alone: it is fed truth records alongside, for the closed loop's
oracle controller and to prove the replay path. Registered as ``truth``.

The per-tick copy is :func:`truth_estimate`, registered with
:func:`numba.extending.register_jitable`: :meth:`TruthPassthrough.run_truth` runs it compiled over
a log, and the closed loop's compiled engine inlines it.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from ..jit import kernel
from ..records import FRAME_DTYPE, TRUTH_DTYPE
from .base import CompiledStep, Estimate, Estimates, Estimator, empty_estimates
from .registry import register

#: Truth fields the oracle reads.
_TRUTH_READ = ("theta_outer", "theta_inner", "theta_outer_dot", "theta_inner_dot", "stance")


@register_jitable
def truth_estimate(frames, truth, k, estimates):
    """Write ``estimates[k]`` from ``truth[k]``: the model state of the outer legs as stance (phi =
    theta_inner - theta_outer), the stance leg and its absolute angles, the frame's clock."""
    tr = truth[k]
    out = estimates[k]
    out["t_ms"] = frames[k]["t_ms"]
    out["theta"] = tr["theta_outer"]
    out["theta_dot"] = tr["theta_outer_dot"]
    out["phi"] = tr["theta_inner"] - tr["theta_outer"]
    out["phi_dot"] = tr["theta_inner_dot"] - tr["theta_outer_dot"]
    out["stance"] = tr["stance"]
    inner = tr["stance"] == 1
    out["stance_leg_angle"] = tr["theta_inner"] if inner else tr["theta_outer"]
    out["swing_leg_angle"] = tr["theta_outer"] if inner else tr["theta_inner"]


@register_jitable
def loop_step(frames, truth, k, estimates, state):
    """The compiled step the oracle publishes (``Estimator.kernel``): :func:`truth_estimate`."""
    truth_estimate(frames, truth, k, estimates)
    return True


@kernel
def _run_truth(frames, truth, estimates):  # pragma: no cover
    for k in range(truth.shape[0]):
        truth_estimate(frames, truth, k, estimates)


def _as_records(records: np.ndarray, dtype: np.dtype, needed: tuple[str, ...], what: str) -> np.ndarray:
    """``records`` as a C-contiguous array of ``dtype`` (one compiled signature); the fields the
    oracle reads must be present."""
    records = np.asarray(records)
    if records.dtype == dtype and records.flags.c_contiguous:
        return records
    missing = [n for n in needed if records.dtype.names is None or n not in records.dtype.names]
    if missing:
        raise ValueError(f"the 'truth' estimator needs the {what} field(s) {', '.join(missing)}")
    out = np.zeros(len(records), dtype=dtype)
    for name in needed:
        out[name] = records[name]
    return out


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

    def kernel(self) -> CompiledStep:
        """:func:`loop_step`, stateless."""
        return CompiledStep(loop_step, ())

    @staticmethod
    def run_truth(frames: np.ndarray, truth: np.ndarray) -> Estimates:
        """Copy the true model state into estimate records, tick by tick (:func:`truth_estimate`)."""
        if len(frames) != len(truth):
            raise ValueError(f"{len(frames)} frames but {len(truth)} truth records")
        out = empty_estimates(len(truth))
        _run_truth(_as_records(frames, FRAME_DTYPE, ("t_ms",), "frame"),
                   _as_records(truth, TRUTH_DTYPE, _TRUTH_READ, "truth"), out)
        return Estimates(out)


register("truth", lambda context: TruthPassthrough(), "oracle: the true state (needs truth)")
