"""Running error statistics of one estimator against truth, in constant memory (offline replay).

Scores (:data:`SCORE_NAMES`; null where the log is too short or has no truth):

* ``rmse_*``: root mean square of the error over the ticks with finite truth and estimate;
* ``max_abs_theta_rad``: largest |theta error|;
* ``abs_theta_at_10s_rad`` / ``_60s``: |theta error| at the first accepted tick whose time
  since the first frame is at least 10 s / 60 s;
* ``abs_theta_at_end_rad``: |theta error| at the last tick with truth.
"""

from __future__ import annotations

import math

import numpy as np

#: Names of the per-estimator scores, in the order of the ``--json`` document.
SCORE_NAMES = (
    "rmse_theta_rad",
    "rmse_phi_rad",
    "rmse_theta_dot_rad_s",
    "rmse_phi_dot_rad_s",
    "max_abs_theta_rad",
    "abs_theta_at_10s_rad",
    "abs_theta_at_60s_rad",
    "abs_theta_at_end_rad",
)


class ErrorScore:
    """Running error statistics of one estimator (constant memory)."""

    def __init__(self) -> None:
        self.sum_sq = [0.0, 0.0, 0.0, 0.0]  # theta, theta_dot, phi, phi_dot
        self.count = [0, 0, 0, 0]
        self.max_abs_theta: float | None = None
        self.at: dict[float, float | None] = {}
        self.end: float | None = None
        self.nonfinite_estimates = 0

    def add_block(self, error: np.ndarray, elapsed_s: np.ndarray) -> None:
        """Add ticks' state errors, shape (n, 4) as [theta, theta_dot, phi, phi_dot].

        Parameters
        ----------
        error : ndarray, shape (n, 4)
            Estimate minus truth per tick (rad, rad/s).
        elapsed_s : ndarray, shape (n,)
            Time of each tick since the log's first frame, s (non-decreasing).
        """
        finite = np.isfinite(error)
        self.nonfinite_estimates += int(np.count_nonzero(~finite.all(axis=1)))
        squared = np.where(finite, error, 0.0) ** 2
        self.sum_sq = [a + float(b) for a, b in zip(self.sum_sq, squared.sum(axis=0), strict=True)]
        self.count = [a + int(b) for a, b in zip(self.count, finite.sum(axis=0), strict=True)]
        abs_theta = np.abs(error[:, 0])
        if finite[:, 0].any():
            block_max = float(abs_theta[finite[:, 0]].max())
            if self.max_abs_theta is None or block_max > self.max_abs_theta:
                self.max_abs_theta = block_max
        for mark in (10.0, 60.0):
            if mark not in self.at and len(elapsed_s) and elapsed_s[-1] >= mark:
                k = int(np.argmax(elapsed_s >= mark))
                self.at[mark] = float(abs_theta[k]) if finite[k, 0] else None
        if len(error):
            self.end = float(abs_theta[-1]) if finite[-1, 0] else None

    def scores(self) -> dict[str, float | None]:
        """The eight scores of :data:`SCORE_NAMES`."""

        def rms(k: int) -> float | None:
            return math.sqrt(self.sum_sq[k] / self.count[k]) if self.count[k] else None

        return {
            "rmse_theta_rad": rms(0),
            "rmse_phi_rad": rms(2),
            "rmse_theta_dot_rad_s": rms(1),
            "rmse_phi_dot_rad_s": rms(3),
            "max_abs_theta_rad": self.max_abs_theta,
            "abs_theta_at_10s_rad": self.at.get(10.0),
            "abs_theta_at_60s_rad": self.at.get(60.0),
            "abs_theta_at_end_rad": self.end,
        }
