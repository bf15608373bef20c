"""The standard benchmark: every registered estimator on every standard dataset, as paper tables.

:func:`bench` runs the seeded trials of each standard dataset
(:mod:`~ranger_est.reports.standard_datasets`), scores every estimator
(:mod:`~ranger_est.reports.scoring`), adds the rest noise study, the legacy estimator's figures
and the closed-loop section, and lays out the document (:mod:`~ranger_est.reports.document`).
Definitions of the numbers: :mod:`ranger_est.reports.report`. The helpers that describe a
dataset and draw its figures serve the log report (:mod:`~ranger_est.reports.log_report`) too.
"""

from __future__ import annotations

import platform
import time
from collections.abc import Iterable
from dataclasses import fields

import matplotlib
import numpy as np
import scipy

from .. import __version__
from ..datasets.dataset import Dataset
from ..datasets.metadata import to_jsonable
from ..fusion import registry
from ..sensors.gyro_noise import PAPER_TABLE3, PAPER_TABLE4
from . import figures, metrics
from .closed_loop_section import closed_loop_section
from .document import bench_document
from .legacy_section import legacy_section
from .noise_study import rest_noise_study
from .report import BenchSettings, Progress, Report
from .scoring import RATES, TrialScores, resolve_estimators, run_estimator, state_errors
from .standard_datasets import (
    DERIVED_DATASETS,
    available_datasets,
    frame_times_s,
    generate_dataset,
    resolve_datasets,
)


def bench(settings: BenchSettings = BenchSettings(), progress: Progress | None = None) -> Report:
    """Run the benchmark and assemble the report (see module docs).

    Parameters
    ----------
    settings : BenchSettings
        Datasets, estimators, trials, marks; :meth:`BenchSettings.quick` for ``--quick``.
    progress : callable, optional
        ``progress(items, total, label)`` wrapper (``ranger_est.cli.common.progress``).

    Returns
    -------
    Report
    """
    names, absent = resolve_estimators(settings.estimators)
    datasets = resolve_datasets(settings.datasets)
    _check_controllers(settings.closed_loop_controllers)
    seeds = [settings.seed + i for i in range(settings.trials)]
    results = report_header(settings, names, absent)
    results["datasets"] = {}
    walking_first: Dataset | None = None
    pngs: dict[str, bytes] = {}
    throughput: dict[str, dict] = {}
    jobs = [(d, seed) for d in datasets for seed in seeds]
    items = iter(progress(jobs, len(jobs), "bench") if progress is not None else jobs)
    for dataset_name in datasets:
        # One dataset at a time: its scores are summarized and freed before the next.
        scores = {n: TrialScores(settings) for n in names}
        plotted: dict[str, np.ndarray] = {}
        for _ in seeds:
            _, seed = next(items)
            data = generate_dataset(dataset_name, seed, settings.trial_seconds)
            t_s = frame_times_s(data.frames)
            first = seed == seeds[0]
            if first:
                provenance = dataset_provenance(data)
                shown = figures.plot_stride(len(t_s))
                plotted_t = t_s[shown]
                if dataset_name == "walking":
                    walking_first = data
            for name in names:
                sc = scores[name]
                if sc.failure is not None:
                    continue
                try:
                    started = time.perf_counter()
                    est = run_estimator(name, data)
                    elapsed = time.perf_counter() - started
                except Exception as exc:  # an estimator that cannot run here is reported, not fatal
                    sc.failure = f"{type(exc).__name__}: {exc}"
                    continue
                err = state_errors(est, data.truth)
                sc.add_trial(t_s, data.frames["robot_mode"], est, err)
                if first:
                    plotted[name] = err[shown, :4]
                    if settings.timing:
                        throughput.setdefault(name, {})[dataset_name] = {
                            "ticks": len(data.frames),
                            "seconds": elapsed,
                            "ticks_per_s": len(data.frames) / elapsed if elapsed > 0 else None,
                        }
        results["datasets"][dataset_name] = {
            "summary": available_datasets()[dataset_name],
            "seeds": seeds,
            "seconds": settings.trial_seconds,
            "provenance": provenance,
            "estimators": {n: scores[n].summary() for n in names},
        }
        pngs.update(dataset_figures(dataset_name, plotted_t, plotted, scores, settings))
    next(items, None)  # past the last job: a progress wrapper sees it finish
    if "rest-standby" in datasets:
        results["noise_study"] = _noise_study_section(settings)
    results["legacy_figures"], legacy_pngs = legacy_section(walking_first, names)
    pngs.update(legacy_pngs)
    results["closed_loop"], closed_pngs = closed_loop_section(settings, names, progress)
    pngs.update(closed_pngs)
    results["throughput"] = throughput if settings.timing else None
    results["figures"] = sorted(pngs)
    return Report.assemble(results, bench_document(results, settings), pngs)


def _check_controllers(names: Iterable[str]) -> None:
    """Refuse unknown closed-loop controllers before any work starts."""
    names = list(names)
    if not names:
        return
    from ..control.designs import available

    known = available()
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown controller(s) {', '.join(unknown)}; registered: {', '.join(known)}")


def report_header(settings: BenchSettings, names: list[str], absent: list[str]) -> dict:
    """The head of ``results.json``: library, environment, settings, estimators, paper values."""
    known = registry.available()
    return {
        "report": "ranger_est drift and noise benchmark",
        "library_version": __version__,
        "environment": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
            "matplotlib": matplotlib.__version__,
        },
        "settings": {f.name: _plain(getattr(settings, f.name)) for f in fields(settings)},
        "estimators": {n: known[n] for n in names},
        "absent_estimators": absent,
        "paper": {"table3_after_10s": PAPER_TABLE3, "table4": PAPER_TABLE4},
    }


def _plain(value):
    """A settings value as plain JSON data (tuples as lists)."""
    return [_plain(v) for v in value] if isinstance(value, tuple | list) else value


def dataset_provenance(data: Dataset) -> dict:
    """Where a dataset came from: scenario, source, mode, tick period, true and nominal parameters."""
    m = data.metadata
    return {
        "scenario": m.scenario,
        "source": m.source,
        "mode": m.mode,
        "tick_period_ms": m.tick_period_ms,
        "ticks_per_trial": len(data.frames),
        "robot": to_jsonable(m.robot),
        "sensors": to_jsonable(m.sensors),
        "nominal_robot": to_jsonable(m.nominal_robot),
        "nominal_sensors": to_jsonable(m.nominal_sensors),
        "scenario_parameters": to_jsonable(m.scenario_parameters),
    }


def dataset_figures(dataset_name: str, t_s, errors: dict, scores: dict, settings: BenchSettings,
                     title: str | None = None) -> dict:
    """Error vs time (``errors``: name -> (n, 4) at the times ``t_s``) and rate-noise histograms."""
    pngs = {}
    if not errors:
        return pngs
    title = title or f"{dataset_name}: estimate error vs time (seed {settings.seed})"
    fig = figures.error_vs_time(t_s, errors, title)
    pngs[f"error_{dataset_name}.png"] = figures.png_bytes(fig)
    rate_errors, bounds = {}, {}
    for name in errors:
        sc = scores[name]
        pooled = [np.concatenate(sc.rate_errors[r]) for r in RATES]
        rate_errors[name] = tuple(pooled)
        bounds[name] = tuple(metrics.abs_quantiles(p, settings.noise_fractions) for p in pooled)
    paper = tuple((PAPER_TABLE4[r]["p60_rad_s"], PAPER_TABLE4[r]["p90_rad_s"]) for r in RATES)
    fig = figures.rate_noise_histograms(
        rate_errors, bounds,
        f"{dataset_name}: rate errors in the first {settings.noise_window_s:g} s, all trials",
        paper_bounds=paper,
    )
    pngs[f"rate_noise_{dataset_name}.png"] = figures.png_bytes(fig)
    return pngs


def _noise_study_section(settings: BenchSettings) -> dict:
    """The rest noise study's Table 3/4 reproduction (:func:`~.noise_study.rest_noise_study`)."""
    calibration_s = DERIVED_DATASETS["rest-standby"].calibration_s
    seconds = 10.0  # Table 3: "after 10 s"
    r = rest_noise_study(trials=settings.trials, seconds=seconds, calibration_s=calibration_s, seed=settings.seed)
    s = r.summary()
    return {
        "status": "ok", "trials": r.trials, "seconds": seconds, "calibration_s": calibration_s,
        "seed": settings.seed,
        "table3": {"theta": {"mean_rad": s["drift_theta_mean_rad"], "max_rad": s["drift_theta_max_rad"]},
                   "phi": {"mean_rad": s["drift_phi_mean_rad"], "max_rad": s["drift_phi_max_rad"]}},
        "table4": {"theta_dot": {"p60_rad_s": s["rate_noise_theta_p60"], "p90_rad_s": s["rate_noise_theta_p90"]},
                   "phi_dot": {"p60_rad_s": s["rate_noise_phi_p60"], "p90_rad_s": s["rate_noise_phi_p90"]}},
    }

