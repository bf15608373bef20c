"""Scoring estimates: an estimator run on a dataset, its errors against truth, per-trial scores.

With truth, :class:`TrialScores` accumulates a dataset's trials (drift at the marks, rate noise
in the window after the start of integration, RMSE, max |error|, NEES, gating, resets) and
summarizes them as the ``results.json`` entry of one estimator on one dataset. Without truth,
:func:`no_truth_summary` gives what can be measured on one log, and :func:`agreement` the RMS
difference between every pair of estimators. Definitions: :mod:`ranger_est.reports.report`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from ..datasets.dataset import Dataset
from ..datasets.replay import estimator_context
from ..fusion import registry
from ..fusion.base import STATE_NAMES, Estimates, EstimatorContext
from ..model.truth_record import model_state
from . import metrics
from .report import EXPECTED_ESTIMATORS, BenchSettings

#: The angles whose drift is scored, and the rates whose noise is, in state order.
ANGLES = ("theta", "phi")
RATES = ("theta_dot", "phi_dot")
#: Unit suffix of each state in results keys (``theta_rad``, ``theta_dot_rad_s``).
STATE_UNIT = {"theta": "rad", "theta_dot": "rad_s", "phi": "rad", "phi_dot": "rad_s"}
#: The absolute leg angles scored besides the state (errors columns 4 and 5).
LEG_ANGLES = ("stance_leg_angle", "swing_leg_angle")


def resolve_estimators(names: Iterable[str] = ()) -> tuple[list[str], list[str]]:
    """The estimators to report (given names checked, or all registered) and the absent ones.

    Returns
    -------
    (names, absent) : lists of str
        ``absent`` are the :data:`EXPECTED_ESTIMATORS` not registered in this library.
    """
    known = registry.available()
    names = list(names)
    if names:
        registry.parse_names(",".join(names))
    else:
        names = list(known)
    return names, [n for n in EXPECTED_ESTIMATORS if n not in known]


def run_estimator(name: str, dataset: Dataset, context: EstimatorContext | None = None) -> Estimates:
    """Run the estimator ``name`` over a dataset's frames (the truth oracle gets the truth), in
    ``context`` (default: the dataset's, :func:`~ranger_est.datasets.replay.estimator_context`)."""
    model = registry.create(name, context or estimator_context(dataset.metadata))
    if getattr(model, "needs_truth", False):
        if dataset.truth is None:
            raise ValueError(f"the {name!r} estimator needs truth records; this log has none")
        return model.run(dataset.frames, dataset.truth)
    return model.run(dataset.frames)


def state_errors(estimates: Estimates, truth: np.ndarray) -> np.ndarray:
    """Estimate minus truth, (n, 6): [theta, theta_dot, phi, phi_dot, stance, swing leg angle]."""
    x = model_state(truth)
    inner = truth["stance"] == 1
    stance = np.where(inner, truth["theta_inner"], truth["theta_outer"])
    swing = np.where(inner, truth["theta_outer"], truth["theta_inner"])
    est = np.column_stack([estimates.states, estimates["stance_leg_angle"], estimates["swing_leg_angle"]])
    return est - np.column_stack([x, stance, swing])


class TrialScores:
    """Per dataset and estimator: the per-trial numbers, summed and pooled over trials."""

    def __init__(self, settings: BenchSettings) -> None:
        self.settings = settings
        self.drift = {(a, m): [] for a in ANGLES for m in settings.drift_marks_s}
        self.change = {(a, m): [] for a in ANGLES for m in settings.drift_marks_s}
        self.rate_errors: dict[str, list[np.ndarray]] = {r: [] for r in RATES}
        self.sum_sq = np.zeros(6)
        self.count = np.zeros(6, dtype=np.int64)
        self.max_abs = np.full(6, np.nan)
        self.nees_runs: list[np.ndarray] = []
        self.gated = {"gated_measurements": 0, "ticks_with_gating": 0}
        self.resets = 0
        self.input_missing = 0
        self.no_ground_reference = 0
        self.starts: list[float] = []
        self.ticks = 0
        self.failure: str | None = None

    def add_trial(self, t_s: np.ndarray, robot_mode: np.ndarray, est: Estimates, err: np.ndarray) -> None:
        """Score one trial: times ``t_s`` (n,), s; frames' ``robot_mode`` (n,); its estimates and
        their :func:`state_errors` ``err`` (n, 6)."""
        s = self.settings
        finite = np.isfinite(est["theta"]) & np.isfinite(est["phi"])
        start = metrics.integration_start_s(t_s, finite, robot_mode)
        self.starts.append(start)
        self.ticks += len(t_s)
        after = t_s >= start if math.isfinite(start) else np.zeros(len(t_s), bool)
        for mark in s.drift_marks_s:
            for a, k in (("theta", 0), ("phi", 2)):
                self.drift[(a, mark)].append(metrics.error_after(t_s, err[:, k], mark, start_s=start))
                self.change[(a, mark)].append(
                    metrics.error_after(t_s, err[:, k], mark, start_s=start, relative_to_start=True))
        window = after & (t_s < start + s.noise_window_s)
        self.rate_errors["theta_dot"].append(err[window, 1])
        self.rate_errors["phi_dot"].append(err[window, 3])
        e = err[after]
        finite_e = np.isfinite(e)
        self.sum_sq += (np.where(finite_e, e, 0.0) ** 2).sum(axis=0)
        self.count += finite_e.sum(axis=0)
        self.max_abs = np.fmax(self.max_abs, metrics.max_abs(e) if len(e) else np.full(6, np.nan))
        if est.covariance is not None:
            run = metrics.nees(err[:, :4], est.covariance)
            run[~after] = np.nan
            self.nees_runs.append(run)
        g = metrics.gated_counts(est["gated"])
        for k in self.gated:
            self.gated[k] += g[k]
        self.resets += int(np.count_nonzero(est["reset_applied"]))
        self.input_missing += int(np.count_nonzero(est["input_missing"]))
        self.no_ground_reference += int(np.count_nonzero(est["no_ground_reference"]))

    def summary(self) -> dict:
        """The estimator's ``results.json`` entry on this dataset (``status`` failed or ok)."""
        if self.failure is not None:
            return {"status": "failed", "message": self.failure}
        s = self.settings
        drift = {}
        for a in ANGLES:
            drift[a] = {}
            for mark in s.drift_marks_s:
                values = np.array(self.drift[(a, mark)], dtype=float)
                mean, mx = metrics.mean_and_max(values)
                change_mean, change_max = metrics.mean_and_max(self.change[(a, mark)])
                drift[a][mark_key(mark)] = {
                    "mean_rad": mean,
                    "max_rad": mx,
                    "trials": int(np.isfinite(values).sum()),
                    "change_mean_rad": change_mean,
                    "change_max_rad": change_max,
                }
        noise = {}
        for r in RATES:
            pooled = np.concatenate(self.rate_errors[r]) if self.rate_errors[r] else np.zeros(0)
            lo, hi = metrics.abs_quantiles(pooled, s.noise_fractions)
            noise[r] = {"p60_rad_s": float(lo), "p90_rad_s": float(hi), "samples": int(np.isfinite(pooled).sum())}
        with np.errstate(invalid="ignore", divide="ignore"):
            rms = np.where(self.count > 0, np.sqrt(self.sum_sq / np.maximum(self.count, 1)), np.nan)
        names = [f"{n}_{STATE_UNIT[n]}" for n in STATE_NAMES] + [f"{n}_rad" for n in LEG_ANGLES]
        nees = None
        if self.nees_runs:
            n = min(len(r) for r in self.nees_runs)
            nees = metrics.nees_summary(np.stack([r[:n] for r in self.nees_runs]), dof=4)
        starts = np.array(self.starts, dtype=float)
        return {
            "status": "ok",
            "trials": len(self.starts),
            "ticks": self.ticks,
            "integration_start_s": {"min": _nanmin(starts), "max": _nanmax(starts)},
            "drift": drift,
            "rate_noise": noise,
            "rmse": dict(zip(names, rms.tolist(), strict=True)),
            "max_abs_error": dict(zip(names, self.max_abs.tolist(), strict=True)),
            "nees": nees,
            "gated": dict(self.gated),
            "resets": self.resets,
            "input_missing_ticks": self.input_missing,
            "no_ground_reference_ticks": self.no_ground_reference,
        }


def _nanmin(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.min()) if a.size else math.nan


def _nanmax(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else math.nan


def mark_key(mark_s: float) -> str:
    """The results key of a drift mark: ``10.0`` -> ``"10s"``."""
    return f"{mark_s:g}s"


def rate_noise_at_readings(t_s, rate, readings, window_s: float, settings: BenchSettings) -> dict:
    """High-passed noise of a rate series over the ticks with a new reading of its source only.

    A rate held between readings (a channel slower than the loop) would count each reading many
    times and its holds as zero noise; so the series is taken at its ``readings`` ticks and the
    centred moving mean spans ``window_s`` of them at their median interval (at least 3, odd):
    on a log with a reading every tick this is the moving mean over ``window_s`` of ticks.
    Returns ``p60_rad_s``, ``p90_rad_s``, ``samples`` and ``window_samples``.
    """
    t = np.asarray(t_s, dtype=float)[readings]
    x = np.asarray(rate, dtype=float)[readings]
    interval = float(np.median(np.diff(t))) if t.size > 1 else math.nan
    window = max(3, int(round(window_s / interval)) | 1) if interval > 0.0 else 3
    resid = metrics.high_pass_residual(x, window)
    lo, hi = metrics.abs_quantiles(resid, settings.noise_fractions)
    return {"p60_rad_s": float(lo), "p90_rad_s": float(hi), "samples": int(np.isfinite(resid).sum()),
            "window_samples": window}


def no_truth_summary(t_s, est: Estimates, window_s: float, settings: BenchSettings,
                     readings: dict[str, np.ndarray] | None = None) -> dict:
    """What one log's estimates show without truth: high-passed rate noise over the ticks with
    a new reading of each rate's source (:func:`rate_noise_at_readings`; ``readings`` maps
    ``theta_dot`` / ``phi_dot`` to (n,) bool, default every tick), reset corrections, gating and
    missing input (``docs/reports.md``)."""
    finite = np.isfinite(est["theta"]) & np.isfinite(est["phi"])
    start = metrics.integration_start_s(t_s, finite)
    after = t_s >= start if math.isfinite(start) else np.zeros(len(t_s), bool)
    noise = {}
    for r in RATES:
        at = after & (readings[r] if readings is not None else True)
        noise[r] = rate_noise_at_readings(t_s, est[r], at, window_s, settings)
    innovations = {}
    reset = est["reset_applied"].astype(bool)
    for angle, rate in (("theta", "theta_dot"), ("stance_leg_angle", None), ("swing_leg_angle", None)):
        rate_values = est[rate] if rate else np.zeros(len(est))
        if rate is None:
            # A leg angle's own rate is not in the estimate; the jump itself is the correction.
            corrections = est[angle][1:][reset[1:]] - est[angle][:-1][reset[1:]]
        else:
            corrections = metrics.reset_corrections(t_s, est[angle], rate_values, reset)
        corrections = corrections[np.isfinite(corrections)]
        innovations[angle] = {
            "resets": int(corrections.size),
            "rms_correction_rad": metrics.rmse(corrections) if corrections.size else None,
            "max_abs_correction_rad": metrics.max_abs(corrections) if corrections.size else None,
        }
    return {
        "status": "ok",
        "integration_start_s": start,
        "rate_noise_highpass": noise,
        "reset_corrections": innovations,
        "gated": metrics.gated_counts(est["gated"]),
        "resets": int(np.count_nonzero(reset)),
        "input_missing_ticks": int(np.count_nonzero(est["input_missing"])),
        "no_ground_reference_ticks": int(np.count_nonzero(est["no_ground_reference"])),
    }


def agreement(runs: dict[str, Estimates]) -> dict:
    """RMS difference of the four states between every pair of estimators (``"a vs b"`` keys)."""
    out = {}
    names = list(runs)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            rms = metrics.agreement_rms(runs[a].states, runs[b].states)
            out[f"{a} vs {b}"] = {f"{n}_{STATE_UNIT[n]}": v for n, v in zip(STATE_NAMES, rms.tolist(), strict=True)}
    return out

