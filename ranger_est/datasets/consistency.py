"""Consistency of an estimator over a log, with or without truth (replay and ``bench --log``).

Running statistics, constant memory, fed block by block (:meth:`ConsistencyScore.add_block`):

* **NIS** (normalised innovation squared, :data:`ranger_est.fusion.base.INNOVATION_FIELDS`): for a
  consistent filter chi-square with as many degrees of freedom as rows used at the tick.
  ``nis_in_band_fraction`` is the fraction of ticks with an update whose NIS lies in the
  two-sided 95 % chi-square band of its degrees of freedom (0.95 expected);
  ``mean_nis_per_dof`` = sum NIS / sum dof (1 expected).
* **Whiteness** per measurement row: the normalised innovation ``e = nu / sqrt(S)``, its mean,
  variance (1 expected) and lag-1 autocorrelation over consecutive ticks that both used the row
  (0 expected for white innovations, with a 95 % band of +-1.96 / sqrt(pairs)).
* **Updates and gating**: ``update_fraction`` (ticks with at least one row used), ticks with a
  gated row and rows gated.
* **NEES** of [theta, theta_dot, phi, phi_dot] against truth where the log has it and the
  estimator reports a covariance: ``nees_in_band_fraction`` in the 95 % chi-square(4) band,
  ``mean_nees`` (4 expected). Counted outside the calibration hold (:func:`outside_hold`): held
  still in ``cal_gyros`` an estimator reports its prior by design (the EKF's: 0.03 rad, 0.05
  rad/s against a robot at rest), which would read as overconfidence's opposite on short logs.

``flags`` names what is far from a consistent filter, by these thresholds (a consistent filter
sits at 0.95 and 1; the margins are wide so that tuning differences do not flag):

* ``nis_outside_band``: ``nis_in_band_fraction < 0.8`` or ``mean_nis_per_dof`` outside [0.5, 2];
* ``nees_outside_band``: ``nees_in_band_fraction < 0.8`` or ``mean_nees / 4`` outside [0.25, 4]
  (wider: a filter tuned conservatively for robustness sits below 1);
* ``holds_prior``: an estimator with innovations that updated on fewer than half of its ticks
  (every measurement missing or gated: it only propagates its prior).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from ..fusion.base import INNOVATION_ROWS
from ..records import ROBOT_MODES

#: Innovation and variance field of each measurement row.
ROW_FIELDS = tuple((row, f"innov_{row}_{u}", f"innov_var_{row}_{v}") for row, u, v in INNOVATION_ROWS)

#: Confidence of the chi-square bands.
BAND_CONFIDENCE = 0.95
#: Thresholds of the flags (module docstring).
MIN_IN_BAND_FRACTION = 0.8
NIS_PER_DOF_RANGE = (0.5, 2.0)
NEES_PER_DOF_RANGE = (0.25, 4.0)
MIN_UPDATE_FRACTION = 0.5

_TAIL = (1.0 - BAND_CONFIDENCE) / 2.0
_NIS_BAND = np.array([stats.chi2.ppf([_TAIL, 1.0 - _TAIL], d) if d else (np.nan, np.nan)
                      for d in range(len(INNOVATION_ROWS) + 1)])
_NEES_BAND = stats.chi2.ppf([_TAIL, 1.0 - _TAIL], 4)


def outside_hold(robot_mode: np.ndarray) -> np.ndarray:
    """Ticks whose frame is not in the calibration hold (``cal_gyros``): where NEES counts."""
    return np.asarray(robot_mode) != ROBOT_MODES["cal_gyros"]


class _RowWhiteness:
    """Running mean, variance and lag-1 products of one row's normalised innovation."""

    def __init__(self) -> None:
        self.n = 0
        self.sum = 0.0
        self.sum_sq = 0.0
        self.pairs = 0
        self.sum_lag = 0.0
        self.sum_a = self.sum_b = self.sum_a2 = self.sum_b2 = 0.0
        self.last = math.nan  # the previous tick's value (NaN: row not used)

    def add(self, e: np.ndarray) -> None:
        used = np.isfinite(e)
        v = e[used]
        self.n += len(v)
        self.sum += float(v.sum())
        self.sum_sq += float(np.dot(v, v))
        if len(e) == 0:
            return
        prev = np.concatenate([[self.last], e[:-1]])
        both = used & np.isfinite(prev)
        a, b = prev[both], e[both]
        self.pairs += len(a)
        self.sum_lag += float(np.dot(a, b))
        self.sum_a += float(a.sum())
        self.sum_b += float(b.sum())
        self.sum_a2 += float(np.dot(a, a))
        self.sum_b2 += float(np.dot(b, b))
        self.last = float(e[-1])

    def summary(self) -> dict:
        if self.n == 0:
            return {"samples": 0, "mean": None, "variance": None, "lag1_autocorrelation": None,
                    "white_band": None}
        mean = self.sum / self.n
        rho = None
        if self.pairs > 1:
            p = self.pairs
            cov = self.sum_lag / p - (self.sum_a / p) * (self.sum_b / p)
            va = self.sum_a2 / p - (self.sum_a / p) ** 2
            vb = self.sum_b2 / p - (self.sum_b / p) ** 2
            rho = cov / math.sqrt(va * vb) if va > 0 and vb > 0 else None
        return {
            "samples": self.n,
            "mean": mean,
            "variance": self.sum_sq / self.n - mean * mean,
            "lag1_autocorrelation": rho,
            "white_band": 1.96 / math.sqrt(self.pairs) if self.pairs else None,
        }


class ConsistencyScore:
    """NIS, whiteness, gating and NEES of one estimator over a log (module docstring)."""

    def __init__(self) -> None:
        self.ticks = 0
        self.has_innovations = False
        self.nis_ticks = 0
        self.nis_in_band = 0
        self.nis_sum = 0.0
        self.dof_sum = 0
        self.update_ticks = 0
        self.gated_ticks = 0
        self.gated_rows = 0
        self.rows = {row: _RowWhiteness() for row, _, _ in ROW_FIELDS}
        self.nees_ticks = 0
        self.nees_in_band = 0
        self.nees_sum = 0.0

    def add_block(self, gated: np.ndarray, innovations: np.ndarray | None = None,
                  state_error: np.ndarray | None = None, covariance: np.ndarray | None = None) -> None:
        """Add ticks of one block.

        Parameters
        ----------
        gated : (n,) int
            The estimate records' ``gated`` counts.
        innovations : (n,) INNOVATION_DTYPE, optional
            The estimator's innovations (None: it reports none).
        state_error : (m, 4) array, optional
            Estimate minus truth of [theta, theta_dot, phi, phi_dot] at the ticks with truth.
        covariance : (m, 4, 4) array, optional
            The estimator's covariance at those ticks.
        """
        gated = np.asarray(gated)
        self.ticks += len(gated)
        self.gated_ticks += int(np.count_nonzero(gated))
        self.gated_rows += int(gated.sum())
        if innovations is not None:
            self.has_innovations = True
            self._add_innovations(innovations)
        if state_error is not None and covariance is not None and len(state_error):
            self._add_nees(np.asarray(state_error, dtype=float), np.asarray(covariance, dtype=float))

    def _add_innovations(self, innovations: np.ndarray) -> None:
        dof = np.zeros(len(innovations), dtype=np.int64)
        for row, nu, var in ROW_FIELDS:
            n, s = innovations[nu], innovations[var]
            used = np.isfinite(n) & np.isfinite(s) & (s > 0)
            dof += used
            e = np.full(len(n), np.nan)
            e[used] = n[used] / np.sqrt(s[used])
            self.rows[row].add(e)
        nis = innovations["nis"]
        ok = (dof > 0) & np.isfinite(nis)
        self.update_ticks += int(np.count_nonzero(dof > 0))
        band = _NIS_BAND[dof[ok]]
        self.nis_ticks += int(np.count_nonzero(ok))
        self.nis_in_band += int(np.count_nonzero((nis[ok] >= band[:, 0]) & (nis[ok] <= band[:, 1])))
        self.nis_sum += float(nis[ok].sum())
        self.dof_sum += int(dof[ok].sum())

    def _add_nees(self, err: np.ndarray, P: np.ndarray) -> None:
        ok = np.isfinite(err).all(axis=1) & np.isfinite(P).all(axis=(1, 2))
        if not ok.any():
            return
        e, C = err[ok], P[ok]
        try:
            L = np.linalg.cholesky(C)
        except np.linalg.LinAlgError:
            pd = np.linalg.eigvalsh(C)[:, 0] > 0
            e, C = e[pd], C[pd]
            if not len(e):
                return
            L = np.linalg.cholesky(C)
        w = np.linalg.solve(L, e[:, :, None])[:, :, 0]  # e^T P^-1 e = |L^-1 e|^2
        nees = np.einsum("ij,ij->i", w, w)
        self.nees_ticks += len(nees)
        self.nees_in_band += int(np.count_nonzero((nees >= _NEES_BAND[0]) & (nees <= _NEES_BAND[1])))
        self.nees_sum += float(nees.sum())

    def summary(self) -> dict:
        """The consistency document of one estimator (module docstring); None where not
        measurable (no innovations, no truth or no covariance)."""
        nis_frac = self.nis_in_band / self.nis_ticks if self.nis_ticks else None
        nis_per_dof = self.nis_sum / self.dof_sum if self.dof_sum else None
        nees_frac = self.nees_in_band / self.nees_ticks if self.nees_ticks else None
        mean_nees = self.nees_sum / self.nees_ticks if self.nees_ticks else None
        update_fraction = self.update_ticks / self.ticks if self.has_innovations and self.ticks else None
        flags = []
        if nis_frac is not None and (nis_frac < MIN_IN_BAND_FRACTION
                                     or not NIS_PER_DOF_RANGE[0] <= nis_per_dof <= NIS_PER_DOF_RANGE[1]):
            flags.append("nis_outside_band")
        if nees_frac is not None and (nees_frac < MIN_IN_BAND_FRACTION
                                      or not NEES_PER_DOF_RANGE[0] <= mean_nees / 4 <= NEES_PER_DOF_RANGE[1]):
            flags.append("nees_outside_band")
        if update_fraction is not None and update_fraction < MIN_UPDATE_FRACTION:
            flags.append("holds_prior")
        return {
            "ticks": self.ticks,
            "nis_ticks": self.nis_ticks,
            "nis_in_band_fraction": nis_frac,
            "mean_nis_per_dof": nis_per_dof,
            "update_fraction": update_fraction,
            "gated_ticks": self.gated_ticks,
            "gated_rows": self.gated_rows,
            "whiteness": ({row: w.summary() for row, w in self.rows.items() if w.n}
                          if self.has_innovations else None),
            "nees_ticks": self.nees_ticks,
            "nees_in_band_fraction": nees_frac,
            "mean_nees": mean_nees,
            "flags": flags,
        }
