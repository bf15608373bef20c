"""Metrics of estimate quality: pure functions of numpy arrays, no estimator or file access.

Every function takes time-major arrays in SI units (angles rad, rates rad/s, times s) and
returns plain floats or arrays. Errors are *estimate minus truth*. Samples that are NaN (no
estimate, no truth) are left out of every statistic; a statistic with no sample left is NaN.

============================  ===============================================================
quantity                      function
============================  ===============================================================
start of integration          :func:`integration_start_s`
|error| after T seconds       :func:`error_after` (Table 3 drift: T = 10 s, 60 s, 600 s)
mean and max over trials      :func:`mean_and_max`
rate-noise bounds             :func:`abs_quantiles` (Table 4: 60 % and 90 % of |rate error|)
RMSE, max |error|             :func:`rmse`, :func:`max_abs`
NEES and its chi-square band  :func:`nees`, :func:`nees_band`, :func:`nees_summary`
gated measurements            :func:`gated_counts`
time to fall                  :func:`time_to_fall_summary`
without truth                 :func:`high_pass_residual`, :func:`reset_corrections`,
                              :func:`agreement_rms`
============================  ===============================================================
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from ..errors import ParameterError

#: ``robot_mode`` values during which an estimator calibrates rather than integrates
#: (:data:`ranger_est.records.ROBOT_MODES`: ``cal_gyros`` and ``cal_encoders``).
CALIBRATION_MODES = (1, 2)


def integration_start_s(
    t_s: np.ndarray,
    estimate_finite: np.ndarray,
    robot_mode: np.ndarray | None = None,
) -> float:
    """Time at which an estimate starts integrating: its first usable tick after calibration.

    Parameters
    ----------
    t_s : (n,) array, s
        Tick times.
    estimate_finite : (n,) bool array
        True where the estimate of the angle in question is finite.
    robot_mode : (n,) array, optional
        The frames' ``robot_mode`` (:data:`ranger_est.records.ROBOT_MODES`). A leading run of
        calibration ticks (:data:`CALIBRATION_MODES`) is skipped when the log leaves
        calibration afterwards; a log that stays in calibration throughout (the ``rest``
        scenario: the robot held in the calibration pose) is integrating from its first finite
        tick. NaN means unknown and is not calibration.

    Returns
    -------
    float
        ``t_s`` of the first finite tick after the leading calibration; NaN when there is none.
    """
    t_s = np.asarray(t_s, dtype=float)
    usable = np.asarray(estimate_finite, dtype=bool).copy()
    if robot_mode is not None:
        calibrating = np.isin(np.asarray(robot_mode, dtype=float), CALIBRATION_MODES)
        if not calibrating.all():
            usable[: int(np.argmax(~calibrating))] = False
    if not usable.any():
        return math.nan
    return float(t_s[int(np.argmax(usable))])


def error_after(
    t_s: np.ndarray,
    error: np.ndarray,
    after_s: float,
    *,
    start_s: float,
    relative_to_start: bool = False,
) -> float:
    """|error| at the first tick at least ``after_s`` seconds after ``start_s`` (Table 3 drift).

    Parameters
    ----------
    t_s : (n,) array, s
        Tick times, non-decreasing.
    error : (n,) array
        Estimate minus truth of one angle, rad.
    after_s : float
        Time since the start of integration, s (the paper's Table 3 uses 10 s).
    start_s : float
        Start of integration, s (:func:`integration_start_s`).
    relative_to_start : bool
        Subtract the error at ``start_s`` first, giving the change of the error since the start
        (pure integration drift, without the initial reference error). Default: the error itself.

    Returns
    -------
    float
        rad; NaN when the series ends before ``start_s + after_s`` or the error there is NaN.
    """
    t_s = np.asarray(t_s, dtype=float)
    error = np.asarray(error, dtype=float)
    if not math.isfinite(start_s):
        return math.nan
    k = _first_at_or_after(t_s, start_s + after_s)
    if k is None:
        return math.nan
    value = error[k]
    if relative_to_start:
        value = value - error[_first_at_or_after(t_s, start_s)]
    return float(abs(value))


def _first_at_or_after(t_s: np.ndarray, t: float) -> int | None:
    # A tolerance of 1e-9 s keeps t = 10.0 from missing the tick stored as 9.999999999999998.
    k = int(np.searchsorted(t_s, t - 1e-9, side="left"))
    return k if k < len(t_s) else None


def mean_and_max(values: np.ndarray) -> tuple[float, float]:
    """Mean and maximum of per-trial values (Table 3's "Average" and "Max"), NaNs left out."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.max())


def abs_quantiles(error: np.ndarray, fractions=(0.6, 0.9)) -> np.ndarray:
    """Bounds within which the given fractions of |error| samples lie (Table 4).

    Parameters
    ----------
    error : array of any shape
        Error samples (rate errors in rad/s for Table 4), pooled; NaNs are left out.
    fractions : sequence of float in [0, 1]
        Table 4 uses 0.6 and 0.9.

    Returns
    -------
    (len(fractions),) array
        The linearly interpolated quantiles of |error| (numpy's default ``"linear"`` method:
        for sorted samples x_0..x_{n-1} the q-quantile is x at index q (n - 1)), same unit as
        ``error``; NaN when there is no finite sample.
    """
    a = np.abs(np.asarray(error, dtype=float)).ravel()
    a = a[np.isfinite(a)]
    q = np.asarray(fractions, dtype=float)
    if np.any((q < 0) | (q > 1)):
        raise ParameterError(f"fractions must lie in [0, 1], got {fractions!r}")
    if a.size == 0:
        return np.full(q.shape, math.nan)
    return np.quantile(a, q)


def rmse(error: np.ndarray) -> np.ndarray | float:
    """Root mean square of the error over time (axis 0), NaN samples left out.

    Parameters
    ----------
    error : (n,) or (n, k) array
        Errors, e.g. (n, 4) for [theta, theta_dot, phi, phi_dot] (rad, rad/s).

    Returns
    -------
    float or (k,) array, same unit as ``error``.
    """
    e = np.asarray(error, dtype=float)
    finite = np.isfinite(e)
    count = finite.sum(axis=0)
    total = np.where(finite, e, 0.0) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sqrt(total.sum(axis=0) / count)
    out = np.where(count > 0, out, np.nan)
    return float(out) if out.ndim == 0 else out


def max_abs(error: np.ndarray) -> np.ndarray | float:
    """Largest |error| over time (axis 0), NaNs left out; NaN where no sample is finite."""
    a = np.abs(np.asarray(error, dtype=float))
    finite = np.isfinite(a)
    out = np.where(finite, a, -np.inf).max(axis=0, initial=-np.inf)
    out = np.where(finite.any(axis=0), out, np.nan)
    return float(out) if np.ndim(out) == 0 else out


def nees(error: np.ndarray, covariance: np.ndarray) -> np.ndarray:
    """Normalised estimation error squared per tick, e_k^T P_k^{-1} e_k.

    Parameters
    ----------
    error : (n, k) array
        Estimate minus truth of the k states covered by the covariance.
    covariance : (n, k, k) array
        The estimator's covariance of those states, symmetric positive definite.

    Returns
    -------
    (n,) array
        Dimensionless; chi-square with k degrees of freedom for a consistent estimator. NaN
        where the error or covariance is not finite or the covariance is not positive definite.
    """
    e = np.asarray(error, dtype=float)
    P = np.asarray(covariance, dtype=float)
    if e.ndim != 2 or P.shape != (e.shape[0], e.shape[1], e.shape[1]):
        raise ValueError(f"error (n, k) and covariance (n, k, k) expected, got {e.shape} and {P.shape}")
    out = np.full(e.shape[0], np.nan)
    ok = np.isfinite(e).all(axis=1) & np.isfinite(P).all(axis=(1, 2))
    if not ok.any():
        return out
    idx = np.flatnonzero(ok)
    # Cholesky, not inv(P): with P = L L^T, e^T P^{-1} e = |L^{-1} e|^2 (and it tests PD).
    eig_min = np.linalg.eigvalsh(P[idx])[:, 0]
    pd = eig_min > 0
    idx = idx[pd]
    if idx.size:
        L = np.linalg.cholesky(P[idx])
        z = np.linalg.solve(L, e[idx][..., None])[..., 0]
        out[idx] = np.sum(z * z, axis=1)
    return out


def nees_band(dof: int, n_runs: int = 1, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square band of the NEES averaged over ``n_runs`` independent runs.

    If each run's NEES at a tick is chi-square with ``dof`` degrees of freedom, the average of
    ``n_runs`` of them is chi2(n_runs * dof) / n_runs (Bar-Shalom, Li and Kirubarajan,
    *Estimation with Applications to Tracking and Navigation*, Sec. 5.4.2).

    Returns
    -------
    (lower, upper) : floats
        Quantiles (1 - confidence) / 2 and (1 + confidence) / 2 of that distribution.
    """
    if dof < 1 or n_runs < 1 or not (0.0 < confidence < 1.0):
        raise ParameterError(f"need dof >= 1, n_runs >= 1, 0 < confidence < 1; got {dof}, {n_runs}, {confidence}")
    tail = (1.0 - confidence) / 2.0
    k = dof * n_runs
    return float(stats.chi2.ppf(tail, k) / n_runs), float(stats.chi2.ppf(1.0 - tail, k) / n_runs)


def nees_summary(nees_runs: np.ndarray, dof: int, confidence: float = 0.95) -> dict[str, float]:
    """Consistency summary of the NEES of one or more runs over the same ticks.

    Parameters
    ----------
    nees_runs : (n_runs, n) or (n,) array
        Per-tick NEES of each run (:func:`nees`); ticks with NaN in any run are left out.
    dof : int
        State dimension k.
    confidence : float
        Band probability (default 95 %).

    Returns
    -------
    dict
        ``mean_nees`` (over runs and ticks; equals ``dof`` for a consistent estimator),
        ``band_lower``/``band_upper`` (:func:`nees_band` for ``n_runs``), ``fraction_in_band``
        (share of ticks whose run-averaged NEES lies in the band; ``confidence`` when
        consistent), ``n_runs`` and ``ticks``.
    """
    a = np.atleast_2d(np.asarray(nees_runs, dtype=float))
    n_runs = a.shape[0]
    lo, hi = nees_band(dof, n_runs, confidence)
    keep = np.isfinite(a).all(axis=0)
    avg = a[:, keep].mean(axis=0)
    ticks = int(keep.sum())
    return {
        "mean_nees": float(avg.mean()) if ticks else math.nan,
        "band_lower": lo,
        "band_upper": hi,
        "fraction_in_band": float(np.mean((avg >= lo) & (avg <= hi))) if ticks else math.nan,
        "n_runs": n_runs,
        "ticks": ticks,
    }


def gated_counts(gated: np.ndarray) -> dict[str, int]:
    """Counts of gated measurements from the estimates' per-tick ``gated`` field.

    Returns
    -------
    dict
        ``gated_measurements`` (sum of the per-tick counts) and ``ticks_with_gating``.
    """
    g = np.asarray(gated, dtype=np.int64)
    return {"gated_measurements": int(g.sum()), "ticks_with_gating": int(np.count_nonzero(g))}


def time_to_fall_summary(time_to_fall_s: np.ndarray, horizon_s: float) -> dict[str, float | int | None]:
    """Balance fraction and time-to-fall statistics of closed-loop trials.

    Parameters
    ----------
    time_to_fall_s : (n_trials,) array, s
        Time of the fall of each trial; NaN or +inf for a trial that did not fall within the
        horizon.
    horizon_s : float
        Trial length, s; a trial that falls at or after it counts as balanced.

    Returns
    -------
    dict
        ``trials``, ``falls``, ``balanced_fraction``, and over the trials that fell
        ``median_time_to_fall_s``, ``p10_time_to_fall_s``, ``p90_time_to_fall_s`` and
        ``min_time_to_fall_s`` (None when none fell).
    """
    t = np.asarray(time_to_fall_s, dtype=float).ravel()
    fell = np.isfinite(t) & (t < horizon_s)
    n = int(t.size)
    times = t[fell]
    out: dict[str, float | int | None] = {
        "trials": n,
        "falls": int(fell.sum()),
        "balanced_fraction": float(1.0 - fell.mean()) if n else None,
    }
    for key, q in (("median", 0.5), ("p10", 0.1), ("p90", 0.9)):
        out[f"{key}_time_to_fall_s"] = float(np.quantile(times, q)) if times.size else None
    out["min_time_to_fall_s"] = float(times.min()) if times.size else None
    return out


def high_pass_residual(signal: np.ndarray, window_ticks: int) -> np.ndarray:
    """Signal minus its centred moving mean: the noise estimate of a log without truth.

    Parameters
    ----------
    signal : (n,) array
        A rate estimate, rad/s.
    window_ticks : int
        Odd window length of the moving mean (>= 3); the mean uses only the finite samples in
        the window. Motion slower than about ``1 / (window * tick)`` is removed, faster motion
        stays in the residual and counts as noise.

    Returns
    -------
    (n,) array
        Residual; NaN where the signal is NaN and within half a window of either end.
    """
    x = np.asarray(signal, dtype=float)
    if window_ticks < 3 or window_ticks % 2 == 0:
        raise ParameterError(f"window_ticks must be odd and at least 3, got {window_ticks}")
    n = x.size
    out = np.full(n, np.nan)
    if n < window_ticks:
        return out
    finite = np.isfinite(x)
    csum = np.concatenate([[0.0], np.cumsum(np.where(finite, x, 0.0))])
    ccnt = np.concatenate([[0], np.cumsum(finite)])
    half = window_ticks // 2
    centre = np.arange(half, n - half)
    total = csum[centre + half + 1] - csum[centre - half]
    count = ccnt[centre + half + 1] - ccnt[centre - half]
    with np.errstate(invalid="ignore", divide="ignore"):
        out[centre] = x[centre] - total / count
    return out


def reset_corrections(
    t_s: np.ndarray,
    angle: np.ndarray,
    rate: np.ndarray,
    reset_applied: np.ndarray,
) -> np.ndarray:
    """Size of each absolute-angle reset: the innovation of a heel-strike correction.

    At a tick k with ``reset_applied``, the correction is the angle the estimator reported minus
    the angle it would have had by integrating its own rate from the tick before (trapezoid):
    angle_k - angle_{k-1} - (rate_{k-1} + rate_k) (t_k - t_{k-1}) / 2.

    Parameters
    ----------
    t_s : (n,) array, s
    angle, rate : (n,) arrays, rad and rad/s
        The estimate of one angle and its rate.
    reset_applied : (n,) bool array

    Returns
    -------
    (m,) array, rad
        One correction per reset tick after the first tick (NaN where a value is missing).
    """
    t = np.asarray(t_s, dtype=float)
    a = np.asarray(angle, dtype=float)
    r = np.asarray(rate, dtype=float)
    k = np.flatnonzero(np.asarray(reset_applied, dtype=bool))
    k = k[k > 0]
    predicted = a[k - 1] + 0.5 * (r[k - 1] + r[k]) * (t[k] - t[k - 1])
    return a[k] - predicted


def agreement_rms(a: np.ndarray, b: np.ndarray) -> np.ndarray | float:
    """RMS difference of two estimators' estimates of the same quantity (axis 0), NaNs left out."""
    return rmse(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))
