"""The report on one user log: errors with truth; noise, innovations and agreement without.

The log's frames pass the replay's bad-input checks (:class:`~ranger_est.datasets.quality.
InputMonitor`) first; estimators get the nominal parameters the log recorded, as in
``ranger-est replay``. Definitions: ``docs/reports.md``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable

import numpy as np

from ..datasets.calibration_file import CalibrationFile, calibrated_context
from ..datasets.dataset import Dataset, read_dataset
from ..datasets.log_reader import LogReader
from ..datasets.quality import InputMonitor
from ..datasets.replay import estimator_context, robot_estimates
from ..datasets.sparse import ReadingIntervals, sparsity
from ..fusion import registry
from ..fusion.frontend import M_GYRO_INNER, M_GYRO_OUTER, FrontEnd
from ..records import new_readings
from . import figures
from .bench import dataset_figures, dataset_provenance, report_header
from .consistency_section import log_consistency
from .document import log_document
from .report import BenchSettings, Report
from .scoring import (
    TrialScores,
    agreement,
    no_truth_summary,
    rate_noise_at_readings,
    resolve_estimators,
    run_estimator,
    state_errors,
)
from .standard_datasets import frame_times_s


def rate_readings(frames: np.ndarray, context) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The ticks with a new reading behind each rate estimate, and the raw gyro rates.

    theta_dot comes from the outer gyro (raw or firmware-filtered code), phi_dot from the inner
    gyro or the hip encoder (:func:`ranger_est.records.new_readings`). The raw rates are the
    gyros' new readings in rad/s (nominal zero, model convention), NaN between readings.
    """
    def new(*names):
        return np.logical_or.reduce([new_readings(frames, n) for n in names])

    readings = {"theta_dot": new("gyro_outer_adc", "gyro_outer_filtered"),
                "phi_dot": new("gyro_inner_adc", "gyro_inner_filtered", "hip_counts", "hip_rate_counts_s")}
    z = FrontEnd(context.sensors).convert(frames)
    raw = {"gyro_outer_rad_s": z[:, M_GYRO_OUTER], "gyro_inner_rad_s": z[:, M_GYRO_INNER]}
    return readings, {k: v for k, v in raw.items() if np.isfinite(v).sum() > 3}


#: The settings a log report uses (trials, datasets and the closed loop do not apply to a log).
_LOG_SETTINGS = ("estimators", "drift_marks_s", "settle_s", "noise_window_s", "noise_fractions")


def bench_log(
    path: str | os.PathLike,
    estimators: Iterable[str] = (),
    settings: BenchSettings = BenchSettings(),
    *,
    highpass_window_s: float = 0.05,
    calibration: CalibrationFile | None = None,
) -> Report:
    """The report for one log: errors with truth; noise, innovations and agreement without.

    Parameters
    ----------
    path : path-like
        MCAP log (``ranger-est dataset`` format).
    estimators : names, optional
        Default: every registered estimator (the truth oracle only when the log has truth).
    settings : BenchSettings
        Drift marks, noise window and fractions; ``trials`` and ``datasets`` are not used.
    highpass_window_s : float
        Without truth, rate noise is the rate estimate minus its centred moving mean over this
        window, s (assumption: 50 ms keeps the gyro noise, which the 20 Hz firmware filter
        leaves correlated over about 10 ms, and removes leg motion below about 20 Hz).
    calibration : CalibrationFile, optional
        Start the estimators from it (``ranger-est calibrate``); ``log.calibration`` records it.
    """
    names, absent = resolve_estimators(estimators)
    data = read_dataset(path)
    monitor = InputMonitor()
    verdict = monitor.check(data.frames)
    frames = verdict.frames[verdict.accept]
    truth = data.truth[verdict.accept] if data.truth is not None else None
    if truth is not None and not np.isfinite(truth["t_s"]).all():
        keep = np.isfinite(truth["t_s"])
        frames, truth = frames[keep], truth[keep]
    if len(frames) < 2:
        raise ValueError(f"{path} has {len(frames)} usable frames; a report needs at least 2")
    data = Dataset(truth, frames, data.metadata)
    has_truth = truth is not None
    results = report_header(settings, names, absent)
    results["settings"] = {k: results["settings"][k] for k in _LOG_SETTINGS}
    results["settings"]["highpass_window_s"] = highpass_window_s
    results["log"] = {
        "path": os.path.basename(os.fspath(path)),
        "ticks": len(frames),
        "has_truth": has_truth,
        "input": monitor.summary(),
        "provenance": dataset_provenance(data),
    }
    t_s = frame_times_s(frames)
    runs, per_estimator, skipped = {}, {}, {}
    context = calibrated_context(estimator_context(data.metadata), calibration)
    results["log"]["calibration"] = None if calibration is None else calibration.provenance()
    models = {name: registry.create(name, context) for name in names}
    intervals = ReadingIntervals(float(getattr(context.sensors, "nominal", context.sensors).contact.threshold_raw))
    intervals.add(frames)
    sparse = sparsity(models, intervals, context.robot)
    too_sparse = {n: v["reason"] for n, v in sparse.items() if v["too_sparse"]}
    results["log"]["sparse"] = sparse
    results["log"]["too_sparse"] = too_sparse
    results["log"]["log_shows"] = (
        {"contacts": intervals.contacts(), "robot_estimates": robot_estimates(LogReader(path))}
        if too_sparse else None
    )
    for name, model in models.items():
        if getattr(model, "needs_truth", False) and not has_truth:
            skipped[name] = "needs truth; this log has none"
            continue
        if name in too_sparse:
            skipped[name] = too_sparse[name]
            continue
        try:
            runs[name] = run_estimator(name, data, context)
        except Exception as exc:  # reported, not fatal
            per_estimator[name] = {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}
    pngs = {}
    if has_truth:
        plotted, scores = {}, {}
        shown = figures.plot_stride(len(t_s))
        for name, est in runs.items():
            scores[name] = TrialScores(settings)
            err = state_errors(est, truth)
            scores[name].add_trial(t_s, frames["robot_mode"], est, err)
            per_estimator[name] = scores[name].summary()
            plotted[name] = err[shown, :4]
        pngs.update(dataset_figures("log", t_s[shown], plotted, scores, settings, "log: estimate error vs time"))
    else:
        tick_s = float(np.median(np.diff(t_s)))
        window = max(3, int(round(highpass_window_s / tick_s)) | 1)
        readings, raw = rate_readings(frames, context)
        for name, est in runs.items():
            per_estimator[name] = no_truth_summary(t_s, est, highpass_window_s, settings, readings)
        results["log"]["raw_rate_noise_highpass"] = {
            name: rate_noise_at_readings(t_s, rate, np.isfinite(rate), highpass_window_s, settings)
            for name, rate in raw.items()
        }
        results["agreement"] = agreement(runs)
        if runs:
            k = figures.plot_stride(len(t_s))
            fig = figures.error_vs_time(
                t_s[k], {n: est.states[k] for n, est in runs.items()}, "log: estimates vs time",
                quantity="estimate",
            )
            pngs["estimates_log.png"] = figures.png_bytes(fig)
        results["log"]["highpass_window_ticks"] = window
    results["log"]["estimators"] = {n: per_estimator[n] for n in names if n in per_estimator}
    results["log"]["consistency"] = log_consistency(runs, frames["robot_mode"], truth)
    results["log"]["skipped"] = skipped
    results["figures"] = sorted(pngs)
    results["legacy_figures"] = None
    results["closed_loop"] = None
    results["throughput"] = None
    return Report.assemble(results, log_document(results, settings), pngs)

