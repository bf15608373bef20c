"""The benchmark report: every registered estimator on every standard dataset, as a paper table.

:func:`bench` generates each standard dataset (every registered scenario, and the
:data:`DERIVED_DATASETS`) for a number of seeded trials, runs every
registered estimator on the raw frames, scores the estimates against the truth with
:mod:`ranger_est.reports.metrics`, draws :mod:`ranger_est.reports.figures` and returns a
:class:`Report`; :func:`bench_log` does the same for one user log (with truth: errors; without:
noise, innovation statistics and agreement between estimators). :func:`write_report` writes
``report.md``, ``report.html`` (self-contained, figures as base64), ``results.json`` (every number
in the tables) and the PNGs, each atomically, never replacing a file without ``force``.

The same settings give the same bytes: nothing in the outputs depends on the clock or the
machine, except the throughput section, which is measured only with ``timing=True``.

Definitions (see ``docs/reports.md``):

* **start of integration**: the estimate's first finite tick after the frames' leading
  calibration ticks (:func:`metrics.integration_start_s`);
* **drift** |delta theta|, |delta phi| after T: |estimate - truth| at the first tick at least T
  after the start (Table 3 uses T = 10 s), per trial; the table gives mean and max over trials;
* **rate noise**: 60 % / 90 % quantiles of |rate error| pooled over the first
  :attr:`BenchSettings.noise_window_s` after the start of every trial (Table 4, measured "immediately
  after calibration" in the paper, Figures C-5, C-6);
* RMSE and max |error| over every tick after the start; NEES (4 states) for estimators with a
  covariance, with its chi-square band over the trials.
"""

from __future__ import annotations

import base64
import html
import json
import math
import multiprocessing
import os
import platform
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import matplotlib
import numpy as np
import scipy

from .. import __version__
from ..datasets import scenarios
from ..datasets.atomic import atomic_output, check_output
from ..datasets.dataset import Dataset, read_dataset
from ..datasets.metadata import to_jsonable
from ..datasets.quality import InputMonitor
from ..datasets.replay import estimator_context
from ..fusion import registry
from ..fusion.base import STATE_NAMES, Estimates
from ..records import ROBOT_MODES, model_state
from . import figures, metrics

#: The paper's Table 3: magnitude of the angle error after 10 s of integration drift, rad.
PAPER_TABLE3 = {"theta": {"mean_rad": 0.02, "max_rad": 0.075}, "phi": {"mean_rad": 0.035, "max_rad": 0.04}}
#: The paper's Table 4: bounds holding 60 % and 90 % of the rate-gyro noise samples, rad/s.
PAPER_TABLE4 = {
    "theta_dot": {"p60_rad_s": 0.004, "p90_rad_s": 0.007},
    "phi_dot": {"p60_rad_s": 0.012, "p90_rad_s": 0.0175},
}
#: Estimators the library's issues call for; those not registered are listed as absent.
EXPECTED_ESTIMATORS = ("legacy", "complementary", "ekf")
#: Name of the paper's estimator, whose rows carry the paper's values beside them.
LEGACY = "legacy"


@dataclass(frozen=True)
class DerivedDataset:
    """A dataset the report derives from a registered scenario by the operator's mode timeline.

    The frames and truth are the scenario's own; only ``robot_mode`` (the firmware state an
    operator sets with the buttons, not a sensor reading) is rewritten: ``cal_gyros`` for the
    first ``calibration_s`` seconds, ``standby`` after.

    Attributes
    ----------
    scenario : str
        The registered scenario generated.
    calibration_s : float
        Length of the gyro calibration, s.
    summary : str
    """

    scenario: str
    calibration_s: float
    summary: str

    def generate(self, seed: int, seconds: float) -> Dataset:
        """``seconds`` of integration after the calibration (ticks from 0 to calibration + seconds)."""
        data = scenarios.generate(self.scenario, seed, seconds + self.calibration_s)
        frames = data.frames.copy()
        t_s = _t_s(frames)
        frames["robot_mode"] = np.where(
            t_s < self.calibration_s - 1e-9, ROBOT_MODES["cal_gyros"], ROBOT_MODES["standby"]
        )
        notes = dict(data.metadata.notes, derived_by="ranger_est.reports.report",
                     robot_mode=f"cal_gyros for {self.calibration_s:g} s, then standby")
        return Dataset(data.truth, frames, replace(data.metadata, notes=notes))


#: The paper's Table 3 and 4 conditions: the robot at rest, gyro calibration, then balance
#: standby, where the estimator integrates (Section 5). 2 s of calibration is the closed loop's
#: ``HandlingProcedure.calibration_s`` default (assumption).
DERIVED_DATASETS = {
    "rest-standby": DerivedDataset(
        "rest", 2.0, "rest, gyro calibration for 2 s, then standby (the paper's Table 3/4 conditions)"
    ),
}

_ANGLES = ("theta", "phi")
_RATES = ("theta_dot", "phi_dot")
_STATE_UNIT = {"theta": "rad", "theta_dot": "rad_s", "phi": "rad", "phi_dot": "rad_s"}
_LEG_ANGLES = ("stance_leg_angle", "swing_leg_angle")
_PLOT_POINTS = 4000  # points per line in time plots (every k-th tick)
C13_SECONDS_SHOWN = 60.0  # the Figure C-13 plot shows the first minute: convergence takes steps

Progress = Callable[[Iterable, int, str], Iterator]


@dataclass(frozen=True)
class BenchSettings:
    """What :func:`bench` measures, and how much of it.

    Attributes
    ----------
    datasets : tuple of str
        Scenario names (:func:`ranger_est.datasets.scenarios.available`); empty means all.
    estimators : tuple of str
        Estimator names (:func:`ranger_est.fusion.available`); empty means all registered.
    trials : int
        Seeded trials per dataset; trial i uses seed ``seed + i``. Default 10 (assumption: the
        paper does not say over how many trials Table 3 averages; 10 keeps a full run in minutes).
    seed : int
        Seed of the first trial.
    seconds : float or None
        Length of each trial, s. None: the last drift mark plus :attr:`settle_s`.
    drift_marks_s : tuple of float
        Times after the start of integration at which drift is taken, s (Table 3: 10 s; the
        issue adds 60 s and 10 minutes).
    settle_s : float
        Extra length beyond the last mark, s (assumption: covers an estimator that starts
        integrating up to 2 s after the first frame).
    noise_window_s : float
        Window after the start of integration whose rate errors make Table 4, s (assumption:
        the paper's noise samples come from 10 s trials right after calibration).
    noise_fractions : tuple of float
        Table 4's fractions, 60 % and 90 %.
    closed_loop_trials, closed_loop_seconds : int, float
        Trials per estimator and controller, and the time after the release a trial must stay up
        to count as balanced, s (issue 7: 60 s; 10 trials keep a full report within minutes).
    closed_loop_controllers : tuple of str
        Controllers of the comparison (:func:`ranger_est.control.designs.available`): the
        paper's final LQR and the robust design by default; empty skips the closed loop.
    workers : int
        Processes for the closed-loop trials (1: in this process). The numbers do not depend on
        it (trials are seeded and put back in order).
    timing : bool
        Measure estimator throughput (wall clock: the only machine-dependent numbers).
    """

    datasets: tuple[str, ...] = ()
    estimators: tuple[str, ...] = ()
    trials: int = 10
    seed: int = 0
    seconds: float | None = None
    drift_marks_s: tuple[float, ...] = (10.0, 60.0, 600.0)
    settle_s: float = 2.0
    noise_window_s: float = 10.0
    noise_fractions: tuple[float, ...] = (0.6, 0.9)
    closed_loop_trials: int = 10
    closed_loop_seconds: float = 60.0
    closed_loop_controllers: tuple[str, ...] = ("lqr", "robust")
    workers: int = 1
    timing: bool = False

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError(f"BenchSettings.trials must be at least 1, got {self.trials}")
        if self.workers < 1:
            raise ValueError(f"BenchSettings.workers must be at least 1, got {self.workers}")
        if self.seed < 0:
            raise ValueError(f"BenchSettings.seed must be non-negative, got {self.seed}")
        if self.seconds is not None and not (0.0 < self.seconds < math.inf):
            raise ValueError(f"BenchSettings.seconds must be a positive duration, got {self.seconds}")
        if not self.drift_marks_s or min(self.drift_marks_s) <= 0:
            raise ValueError(f"BenchSettings.drift_marks_s must be positive times, got {self.drift_marks_s}")
        if tuple(self.noise_fractions) != tuple(sorted(self.noise_fractions)) or len(self.noise_fractions) != 2:
            raise ValueError("BenchSettings.noise_fractions must be two increasing fractions (Table 4: 0.6, 0.9)")

    @property
    def trial_seconds(self) -> float:
        """Length of each trial, s."""
        return self.seconds if self.seconds is not None else max(self.drift_marks_s) + self.settle_s

    @classmethod
    def quick(cls, **changes) -> BenchSettings:
        """Settings for ``--quick`` (under a minute): 3 trials of 12 s; closed loop: the LQR, 2
        trials of 5 s."""
        base = cls(trials=3, seconds=12.0, closed_loop_trials=2, closed_loop_seconds=5.0,
                   closed_loop_controllers=("lqr",))
        return replace(base, **changes)


@dataclass(frozen=True)
class Report:
    """A finished report: the numbers, the document and the figures.

    Attributes
    ----------
    results : dict
        Every number in the tables, JSON-ready (``results.json``).
    blocks : list of tuple
        The document as blocks (``("h1", text)``, ``("p", text)``, ``("table", header, rows)``,
        ``("img", file name, caption)``), rendered by :func:`render_markdown` / :func:`render_html`.
    pngs : dict
        File name -> PNG bytes.
    """

    results: dict
    blocks: list
    pngs: dict[str, bytes] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# running estimators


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


def available_datasets() -> dict[str, str]:
    """Standard datasets: every registered scenario, each derived one after its scenario."""
    out = {}
    for name, summary in scenarios.available().items():
        out[name] = summary
        out.update({d: v.summary for d, v in DERIVED_DATASETS.items() if v.scenario == name})
    return out


def generate_dataset(name: str, seed: int, seconds: float) -> Dataset:
    """A standard dataset: a registered scenario or a :data:`DERIVED_DATASETS` entry."""
    if name in DERIVED_DATASETS:
        return DERIVED_DATASETS[name].generate(seed, seconds)
    return scenarios.generate(name, seed, seconds)


def resolve_datasets(names: Iterable[str] = ()) -> list[str]:
    """Dataset names to report (given ones checked, or all of :func:`available_datasets`)."""
    known = available_datasets()
    names = list(names) or list(known)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown dataset(s) {', '.join(unknown)}; registered: {', '.join(known)}")
    return names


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


def run_estimator(name: str, dataset: Dataset) -> Estimates:
    """Run the estimator ``name`` over a dataset's frames (the truth oracle gets the truth)."""
    model = registry.create(name, estimator_context(dataset.metadata))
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


def _t_s(frames: np.ndarray) -> np.ndarray:
    t_ms = frames["t_ms"].astype(np.int64)
    return (t_ms - t_ms[0]) / 1000.0 if len(t_ms) else np.zeros(0)


class _Scores:
    """Per dataset and estimator: the per-trial numbers, summed and pooled over trials."""

    def __init__(self, settings: BenchSettings) -> None:
        self.settings = settings
        self.drift = {(a, m): [] for a in _ANGLES for m in settings.drift_marks_s}
        self.change = {(a, m): [] for a in _ANGLES for m in settings.drift_marks_s}
        self.rate_errors: dict[str, list[np.ndarray]] = {r: [] for r in _RATES}
        self.sum_sq = np.zeros(6)
        self.count = np.zeros(6, dtype=np.int64)
        self.max_abs = np.full(6, np.nan)
        self.nees_runs: list[np.ndarray] = []
        self.gated = {"gated_measurements": 0, "ticks_with_gating": 0}
        self.resets = 0
        self.input_missing = 0
        self.starts: list[float] = []
        self.ticks = 0
        self.failure: str | None = None

    def add_trial(self, t_s: np.ndarray, robot_mode: np.ndarray, est: Estimates, err: np.ndarray) -> None:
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

    def summary(self) -> dict:
        if self.failure is not None:
            return {"status": "failed", "message": self.failure}
        s = self.settings
        drift = {}
        for a in _ANGLES:
            drift[a] = {}
            for mark in s.drift_marks_s:
                values = np.array(self.drift[(a, mark)], dtype=float)
                mean, mx = metrics.mean_and_max(values)
                change_mean, change_max = metrics.mean_and_max(self.change[(a, mark)])
                drift[a][_mark_key(mark)] = {
                    "mean_rad": mean,
                    "max_rad": mx,
                    "trials": int(np.isfinite(values).sum()),
                    "change_mean_rad": change_mean,
                    "change_max_rad": change_max,
                }
        noise = {}
        for r in _RATES:
            pooled = np.concatenate(self.rate_errors[r]) if self.rate_errors[r] else np.zeros(0)
            lo, hi = metrics.abs_quantiles(pooled, s.noise_fractions)
            noise[r] = {"p60_rad_s": float(lo), "p90_rad_s": float(hi), "samples": int(np.isfinite(pooled).sum())}
        with np.errstate(invalid="ignore", divide="ignore"):
            rms = np.where(self.count > 0, np.sqrt(self.sum_sq / np.maximum(self.count, 1)), np.nan)
        names = [f"{n}_{_STATE_UNIT[n]}" for n in STATE_NAMES] + [f"{n}_rad" for n in _LEG_ANGLES]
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
        }


def _nanmin(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.min()) if a.size else math.nan


def _nanmax(a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else math.nan


def _percent(fraction: float) -> str:
    return f"{100 * fraction:g} %"


def _mark_key(mark_s: float) -> str:
    return f"{mark_s:g}s"


def _mark_label(mark_s: float) -> str:
    if mark_s >= 60 and mark_s % 60 == 0:
        minutes = int(mark_s // 60)
        return f"{minutes} min"
    return f"{mark_s:g} s"


# --------------------------------------------------------------------------------------------
# the standard benchmark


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
    results = _header(settings, names, absent)
    results["datasets"] = {}
    walking_first: Dataset | None = None
    pngs: dict[str, bytes] = {}
    throughput: dict[str, dict] = {}
    jobs = [(d, seed) for d in datasets for seed in seeds]
    items = iter(progress(jobs, len(jobs), "bench") if progress is not None else jobs)
    for dataset_name in datasets:
        # One dataset at a time: its scores are summarized and freed before the next.
        scores = {n: _Scores(settings) for n in names}
        plotted: dict[str, np.ndarray] = {}
        for _ in seeds:
            _, seed = next(items)
            data = generate_dataset(dataset_name, seed, settings.trial_seconds)
            t_s = _t_s(data.frames)
            first = seed == seeds[0]
            if first:
                provenance = _dataset_provenance(data)
                shown = _every(len(t_s))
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
        pngs.update(_dataset_figures(dataset_name, plotted_t, plotted, scores, settings))
    if "rest-standby" in datasets:
        results["noise_study"] = _noise_study(settings)
    results["legacy_figures"], legacy_pngs = _legacy_figures(walking_first, names)
    pngs.update(legacy_pngs)
    results["closed_loop"], closed_pngs = _closed_loop(settings, names, progress)
    pngs.update(closed_pngs)
    results["throughput"] = throughput if settings.timing else None
    results["figures"] = sorted(pngs)
    return _report(results, _document(results, settings), pngs)


def _header(settings: BenchSettings, names: list[str], absent: list[str]) -> dict:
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


#: The settings a log report uses (trials, datasets and the closed loop do not apply to a log).
_LOG_SETTINGS = ("estimators", "drift_marks_s", "settle_s", "noise_window_s", "noise_fractions")


def _dataset_provenance(data: Dataset) -> dict:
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


def _every(n: int) -> slice:
    return slice(None, None, max(1, -(-n // _PLOT_POINTS)))


def _dataset_figures(dataset_name: str, t_s, errors: dict, scores: dict, settings: BenchSettings,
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
        pooled = [np.concatenate(sc.rate_errors[r]) for r in _RATES]
        rate_errors[name] = tuple(pooled)
        bounds[name] = tuple(metrics.abs_quantiles(p, settings.noise_fractions) for p in pooled)
    paper = tuple((PAPER_TABLE4[r]["p60_rad_s"], PAPER_TABLE4[r]["p90_rad_s"]) for r in _RATES)
    fig = figures.rate_noise_histograms(
        rate_errors, bounds,
        f"{dataset_name}: rate errors in the first {settings.noise_window_s:g} s, all trials",
        paper_bounds=paper,
    )
    pngs[f"rate_noise_{dataset_name}.png"] = figures.png_bytes(fig)
    return pngs


def _closed_loop(settings: BenchSettings, names: list[str], progress: Progress | None) -> tuple[dict, dict]:
    """Closed-loop balance per estimator and controller (``ranger_est.sim.monte_carlo``).

    Every estimator x controller pair runs the same seeded trials (trial i of seed
    :attr:`BenchSettings.seed`: common hold pose and sensor realization), summarized by
    ``monte_carlo.summarize`` as ``ranger-est balance`` does; the traces figure re-runs trial 0
    of each estimator with the first controller, recorded.
    """
    if not settings.closed_loop_controllers:
        return {"status": "skipped", "reason": "no controller was asked for"}, {}
    try:
        from ..sim.closed_loop import ClosedLoopConfig, run_trial
        from ..sim.monte_carlo import run_study, summarize
    except ImportError as exc:
        return {"status": "absent", "reason": f"the closed loop is not in this library ({exc})"}, {}
    config = replace(ClosedLoopConfig(), balance_s=settings.closed_loop_seconds)
    pairs = [(e, c) for e in names for c in settings.closed_loop_controllers]
    rows, failures = [], {}
    pool = None
    if settings.workers > 1:
        pool = ProcessPoolExecutor(max_workers=settings.workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        items = progress(pairs, len(pairs), "closed loop") if progress is not None else pairs
        for pair in items:
            row = {"estimator": pair[0], "controller": pair[1]}
            try:
                trials = run_study(config, [pair], settings.seed, settings.closed_loop_trials,
                                   executor=pool, workers=1)[pair]
            except Exception as exc:  # a pair that cannot run in the loop is reported, not fatal
                failures[pair] = f"{type(exc).__name__}: {exc}"
                row.update(status="failed", message=failures[pair])
                rows.append(row)
                continue
            fall = np.array([r.fall_time_s for r in trials], dtype=float)
            falls = metrics.time_to_fall_summary(fall, config.balance_s)
            row.update(status="ok", **summarize(trials).as_json(), falls=falls["falls"],
                       p10_time_to_fall_s=falls["p10_time_to_fall_s"],
                       p90_time_to_fall_s=falls["p90_time_to_fall_s"],
                       min_time_to_fall_s=falls["min_time_to_fall_s"])
            rows.append(row)
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    traces = {}
    first = settings.closed_loop_controllers[0]
    for estimator in names:
        if (estimator, first) in failures:
            continue
        series = run_trial(config, estimator, first, settings.seed, 0, record=True).series
        t = (np.arange(len(series.applied_nm)) - series.release_tick) * config.dt_s
        traces[estimator] = (t, series.truth["theta_outer"], series.applied_nm)
    closed = {
        "status": "ok",
        "trials": settings.closed_loop_trials,
        "balance_s": config.balance_s,
        "seed": settings.seed,
        "controllers": list(settings.closed_loop_controllers),
        "config": to_jsonable(config),
        "results": rows,
    }
    pngs = {}
    if traces:
        fig = figures.closed_loop_traces(
            traces, f"closed loop, controller {first}, trial 0 (t = 0 at the release)",
            saturation_nm=config.actuator.saturation_nm,
        )
        pngs["closed_loop.png"] = figures.png_bytes(fig)
    return closed, pngs


def _noise_study(settings: BenchSettings) -> dict:
    """The sensor package's Table 3/4 reproduction (``sensors.noise_study.rest_noise_study``)."""
    try:
        from ..sensors.noise_study import rest_noise_study
    except ImportError as exc:
        return {"status": "absent", "reason": f"ranger_est.sensors.noise_study is not in this library ({exc})"}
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


def _legacy_figures(data: Dataset | None, names: list[str]) -> tuple[dict, dict]:
    """Figures C-12 and C-13 from the legacy estimator's own variables on the first walking trial."""
    if LEGACY not in names:
        return {"status": "absent", "reason": "the legacy estimator is not in this report"}, {}
    if data is None:
        return {"status": "absent", "reason": "the walking dataset is not in this report"}, {}
    t_s = _t_s(data.frames)
    context = estimator_context(data.metadata)
    model = registry.create(LEGACY, context)
    if not hasattr(model, "run_variables"):
        return {"status": "absent", "reason": "the legacy estimator does not expose its variables"}, {}
    run = model.run_variables(data.frames)
    v, est = run.variables, run.estimates
    resets = np.flatnonzero(est["reset_applied"])
    pngs = {}
    info = {"status": "ok", "seed": data.metadata.seed, "resets": int(resets.size)}
    late = resets[t_s[resets] >= 2.0]
    if late.size >= 3:
        lo, hi = late[0] - 50, late[2] + 50
        window = slice(max(lo, 0), min(hi, len(t_s)))
        inner = data.truth["stance"][window] == 1
        tr = data.truth[window]
        fig = figures.leg_angle_overlay(
            t_s[window],
            {name: v[name][window] for name in ("AngleStanceLeg", "AngleSwingLeg", "AngleGyroInner", "AngleGyroOuter")},
            t_s[late[:3]],
            "Figure C-12 style: legacy leg angles through heel-strike resets (walking, + from vertical to back)",
            truth={
                "true stance leg": -np.where(inner, tr["theta_inner"], tr["theta_outer"]),
                "true swing leg": -np.where(inner, tr["theta_outer"], tr["theta_inner"]),
            },
        )
        pngs["c12_leg_angles.png"] = figures.png_bytes(fig)
        info["c12_window_s"] = [float(t_s[window][0]), float(t_s[window][-1])]
    options = {"auto_gyro_calibration": True, "gyro_gain_scale_inner": 0.5}
    calibrating = registry.create(LEGACY, replace(context, options=options)).run_variables(data.frames)
    cv, ce = calibrating.variables, calibrating.estimates
    nominal_gain = v["GyroGainInner"][0], v["GyroGainOuter"][0]
    shown = int(np.searchsorted(t_s, C13_SECONDS_SHOWN, side="right"))
    k = slice(0, shown, _every(shown).step)
    gain = {"inner": cv["GyroGainInner"][k] / nominal_gain[0], "outer": cv["GyroGainOuter"][k] / nominal_gain[1]}
    offset = {
        "inner": (cv["OffsetGyroInner"][k] - cv["OffsetGyroInner"][0]) * abs(nominal_gain[0]),
        "outer": (cv["OffsetGyroOuter"][k] - cv["OffsetGyroOuter"][0]) * abs(nominal_gain[1]),
    }
    reset = ce["reset_applied"].astype(bool)
    ticks = np.flatnonzero(reset)
    ticks = ticks[ticks > 0]
    agreement = {}
    for leg, stance_code in (("Inner", 1), ("Outer", 0)):
        # The struck foot's leg becomes the stance leg and only its gyro angle is reset (C-2.2.2);
        # integrated minus kinematic is the reset's correction with the sign flipped.
        c = -metrics.reset_corrections(t_s, cv[f"AngleGyro{leg}"], cv[f"AngleRateGyro{leg}"], reset)
        struck = (cv["StanceLeg"][ticks] == stance_code) & (ticks < shown)
        agreement[f"AngleGyro{leg}"] = (t_s[ticks][struck], c[struck])
    fig = figures.gyro_calibration(
        t_s[k], gain, offset,
        "Figure C-13 style: automatic gyro calibration from an inner gain of half its nominal value (walking)",
        heel_strike_error_rad=agreement,
        gain_label="GyroGain / nominal", offset_label="offset change (rad/s)",
    )
    pngs["c13_gyro_calibration.png"] = figures.png_bytes(fig)
    final = {g: float(cv[f"GyroGain{g.title()}"][-1] / nominal_gain[i]) for i, g in enumerate(("inner", "outer"))}
    info.update(c13_options=options, c13_final_gain_over_nominal=final,
                c13_resets=int(np.count_nonzero(ce["reset_applied"])))
    return info, pngs


# --------------------------------------------------------------------------------------------
# a user's log


def bench_log(
    path: str | os.PathLike,
    estimators: Iterable[str] = (),
    settings: BenchSettings = BenchSettings(),
    *,
    highpass_window_s: float = 0.05,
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
    results = _header(settings, names, absent)
    results["settings"] = {k: results["settings"][k] for k in _LOG_SETTINGS}
    results["settings"]["highpass_window_s"] = highpass_window_s
    results["log"] = {
        "path": os.path.basename(os.fspath(path)),
        "ticks": len(frames),
        "has_truth": has_truth,
        "input": monitor.summary(),
        "provenance": _dataset_provenance(data),
    }
    t_s = _t_s(frames)
    runs, per_estimator, skipped = {}, {}, {}
    for name in names:
        model = registry.create(name, estimator_context(data.metadata))
        if getattr(model, "needs_truth", False) and not has_truth:
            skipped[name] = "needs truth; this log has none"
            continue
        try:
            runs[name] = run_estimator(name, data)
        except Exception as exc:  # reported, not fatal
            per_estimator[name] = {"status": "failed", "message": f"{type(exc).__name__}: {exc}"}
    pngs = {}
    if has_truth:
        plotted, scores = {}, {}
        shown = _every(len(t_s))
        for name, est in runs.items():
            scores[name] = _Scores(settings)
            err = state_errors(est, truth)
            scores[name].add_trial(t_s, frames["robot_mode"], est, err)
            per_estimator[name] = scores[name].summary()
            plotted[name] = err[shown, :4]
        pngs.update(_dataset_figures("log", t_s[shown], plotted, scores, settings, "log: estimate error vs time"))
    else:
        tick_s = float(np.median(np.diff(t_s)))
        window = max(3, int(round(highpass_window_s / tick_s)) | 1)
        for name, est in runs.items():
            per_estimator[name] = _no_truth_summary(t_s, est, window, settings)
        results["agreement"] = _agreement(runs)
        if runs:
            k = _every(len(t_s))
            fig = figures.error_vs_time(
                t_s[k], {n: est.states[k] for n, est in runs.items()}, "log: estimates vs time",
                quantity="estimate",
            )
            pngs["estimates_log.png"] = figures.png_bytes(fig)
        results["log"]["highpass_window_ticks"] = window
    results["log"]["estimators"] = {n: per_estimator[n] for n in names if n in per_estimator}
    results["log"]["skipped"] = skipped
    results["figures"] = sorted(pngs)
    results["legacy_figures"] = None
    results["closed_loop"] = None
    results["throughput"] = None
    return _report(results, _log_document(results, settings), pngs)


def _report(results: dict, blocks: list, pngs: dict[str, bytes]) -> Report:
    """A Report whose image blocks all name a drawn figure."""
    blocks = [b for b in blocks if b[0] != "img" or b[1] in pngs]
    return Report(results, blocks, dict(sorted(pngs.items())))


def _no_truth_summary(t_s, est: Estimates, window: int, settings: BenchSettings) -> dict:
    finite = np.isfinite(est["theta"]) & np.isfinite(est["phi"])
    start = metrics.integration_start_s(t_s, finite)
    after = t_s >= start if math.isfinite(start) else np.zeros(len(t_s), bool)
    noise = {}
    for r in _RATES:
        resid = metrics.high_pass_residual(np.where(after, est[r], np.nan), window)
        lo, hi = metrics.abs_quantiles(resid, settings.noise_fractions)
        noise[r] = {"p60_rad_s": float(lo), "p90_rad_s": float(hi), "samples": int(np.isfinite(resid).sum())}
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
    }


def _agreement(runs: dict[str, Estimates]) -> dict:
    out = {}
    names = list(runs)
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            rms = metrics.agreement_rms(runs[a].states, runs[b].states)
            out[f"{a} vs {b}"] = {f"{n}_{_STATE_UNIT[n]}": v for n, v in zip(STATE_NAMES, rms.tolist(), strict=True)}
    return out


# --------------------------------------------------------------------------------------------
# the document


def _fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, int):
        return str(x)
    return f"{x:.{digits}g}"


def _document(results: dict, settings: BenchSettings) -> list:
    marks = settings.drift_marks_s
    b: list = [("h1", "ranger_est: drift and noise benchmark")]
    b.append(("p", (
        f"Every registered estimator on every standard dataset: {settings.trials} seeded trials of "
        f"{settings.trial_seconds:g} s per dataset (seeds {settings.seed} to "
        f"{settings.seed + settings.trials - 1}). Library version {results['library_version']}. "
        "Errors are estimate minus truth; times count from each estimate's start of integration."
    )))
    b.extend(_estimator_list(results))
    for name, d in results["datasets"].items():
        b.append(("h2", f"Dataset `{name}`"))
        b.append(("p", f"{d['summary']}; {d['provenance']['ticks_per_trial']} ticks per trial."))
        study = results.get("noise_study") if name == "rest-standby" else None
        b.extend(_dataset_blocks(name, d["estimators"], marks, settings, study))
    b.extend(_legacy_blocks(results.get("legacy_figures")))
    b.extend(_closed_loop_blocks(results["closed_loop"]))
    b.extend(_throughput_blocks(results["throughput"]))
    b.extend(_provenance_blocks(results))
    return b


def _estimator_list(results: dict) -> list:
    rows = [[f"`{n}`", s] for n, s in results["estimators"].items()]
    rows += [[f"`{n}`", "absent: not registered in this library"] for n in results["absent_estimators"]]
    return [("h2", "Estimators"), ("table", ["estimator", "summary"], rows)]


def _ok(est: dict) -> dict:
    return {n: s for n, s in est.items() if s["status"] == "ok"}


def _failed_blocks(est: dict) -> list:
    failed = [[f"`{n}`", s["message"]] for n, s in est.items() if s["status"] == "failed"]
    return [("p", "Estimators that could not run on this dataset:"), ("table", ["estimator", "error"], failed)] if failed else []


def _with_references(est: dict, rows_of, references: list) -> list:
    """Each estimator's rows, with the reference rows right after the legacy estimator's."""
    rows = []
    for name, s in _ok(est).items():
        rows.extend(rows_of(name, s))
        if name == LEGACY:
            rows.extend(references)
    if LEGACY not in _ok(est):
        rows.extend(references)
    return rows


def _drift_table(est: dict, marks, references: list) -> tuple:
    header = ["estimator", "row"] + [f"|δ{'θ' if a == 'theta' else 'φ'}| {_mark_label(m)} (rad)" for m in marks for a in _ANGLES]

    def rows_of(name, s):
        return [[f"`{name}`", label] + [_fmt(s["drift"][a][_mark_key(m)][stat]) for m in marks for a in _ANGLES]
                for stat, label in (("mean_rad", "Average"), ("max_rad", "Max"))]

    return ("table", header, _with_references(est, rows_of, references))


def _table3_rows(source: str, values: dict, marks) -> list:
    """Reference rows: ``values[angle][stat]`` at 10 s (Table 3's time), dashes elsewhere."""
    return [[source, label] + [_fmt(values[a][stat]) if m == 10.0 else "—" for m in marks for a in _ANGLES]
            for stat, label in (("mean_rad", "Average"), ("max_rad", "Max"))]


def _noise_table(est: dict, references: list) -> tuple:
    header = ["estimator", "row", "|δθ̇| (rad/s)", "|δφ̇| (rad/s)"]

    def rows_of(name, s):
        return [[f"`{name}`", label, _fmt(s["rate_noise"]["theta_dot"][key]), _fmt(s["rate_noise"]["phi_dot"][key])]
                for key, label in (("p60_rad_s", "60 %"), ("p90_rad_s", "90 %"))]

    return ("table", header, _with_references(est, rows_of, references))


def _table4_rows(source: str, values: dict) -> list:
    return [[source, label, _fmt(values["theta_dot"][key]), _fmt(values["phi_dot"][key])]
            for key, label in (("p60_rad_s", "60 %"), ("p90_rad_s", "90 %"))]


_STUDY_LABEL = "sensors.noise_study"


def _dataset_blocks(name: str, est: dict, marks, settings: BenchSettings, study: dict | None = None) -> list:
    table3 = _table3_rows("paper, Table 3", PAPER_TABLE3, marks)
    table4 = _table4_rows("paper, Table 4", PAPER_TABLE4)
    if study is not None and study.get("status") == "ok":
        table3 += _table3_rows(_STUDY_LABEL, study["table3"], marks)
        table4 += _table4_rows(_STUDY_LABEL, study["table4"])
    b = []
    b.append(("h3", "Drift (the form of the paper's Table 3)"))
    b.append(("p", (
        "Mean and max over trials of |estimate − truth| at the first tick at least T after the start "
        "of integration. The paper's values (robot at rest right after gyro calibration, after 10 s: "
        "the conditions of `rest-standby`) stand beside the legacy row; a dash is a time the trials "
        "do not reach."
    )))
    b.append(_drift_table(est, marks, table3))
    b.append(("h3", "Rate noise (the form of the paper's Table 4)"))
    b.append(("p", (
        f"Bounds holding {_percent(settings.noise_fractions[0])} and {_percent(settings.noise_fractions[1])} of "
        f"|rate error| samples in the first {settings.noise_window_s:g} s after the start of "
        "integration, pooled over trials."
    )))
    b.append(_noise_table(est, table4))
    if study is not None:
        b.append(("p", _study_text(study)))
    b.append(("img", f"rate_noise_{name}.png", f"{name}: rate-error histograms with the 60 % / 90 % bounds"))
    b.extend(_accuracy_blocks(est))
    b.append(("img", f"error_{name}.png", f"{name}: estimate error vs time, first trial"))
    b.extend(_failed_blocks(est))
    return b


def _study_text(study: dict) -> str:
    if study.get("status") != "ok":
        return f"The sensor noise study is not in this report: {study.get('reason', 'unavailable')}."
    return (
        f"`{_STUDY_LABEL}` rows: the sensor package's own reproduction of Tables 3 and 4 "
        f"(`rest_noise_study`: GyroZero over {study['calibration_s']:g} s, then the Table 2 integration, "
        f"{study['trials']} trials of {study['seconds']:g} s from seed {study['seed']}; its drift is the "
        "change of the error since calibration and its noise uses every tick after calibration), a "
        "cross-check of the sensor model the estimators run on."
    )


def _accuracy_blocks(est: dict) -> list:
    ok = _ok(est)
    if not ok:
        return []
    header = ["estimator", "RMSE θ (rad)", "RMSE θ̇ (rad/s)", "RMSE φ (rad)", "RMSE φ̇ (rad/s)",
              "RMSE stance (rad)", "RMSE swing (rad)", "max |δθ| (rad)", "max |δφ| (rad)"]
    rows = []
    for name, s in ok.items():
        r, m = s["rmse"], s["max_abs_error"]
        rows.append([f"`{name}`", _fmt(r["theta_rad"]), _fmt(r["theta_dot_rad_s"]), _fmt(r["phi_rad"]),
                     _fmt(r["phi_dot_rad_s"]), _fmt(r["stance_leg_angle_rad"]), _fmt(r["swing_leg_angle_rad"]),
                     _fmt(m["theta_rad"]), _fmt(m["phi_rad"])])
    b = [("h3", "Accuracy over the whole trial"), ("table", header, rows)]
    health = [[f"`{n}`", _fmt(s["gated"]["gated_measurements"]), _fmt(s["gated"]["ticks_with_gating"]),
               _fmt(s["resets"]), _fmt(s["input_missing_ticks"]), _fmt(s["ticks"])] for n, s in ok.items()]
    b.append(("table", ["estimator", "gated measurements", "ticks with gating", "resets",
                        "ticks input missing", "ticks"], health))
    nees = [[f"`{n}`", _fmt(s["nees"]["mean_nees"]), f"{_fmt(s['nees']['band_lower'])} – {_fmt(s['nees']['band_upper'])}",
             _fmt(s["nees"]["fraction_in_band"]), _fmt(s["nees"]["n_runs"])] for n, s in ok.items() if s["nees"]]
    if nees:
        b.append(("p", "NEES of the 4 states for the estimators with a covariance (consistent: mean 4, "
                       "the trial-averaged NEES inside the 95 % chi-square band 95 % of the time)."))
        b.append(("table", ["estimator", "mean NEES", "95 % band", "fraction in band", "runs"], nees))
    no_cov = [n for n, s in ok.items() if not s["nees"]]
    if no_cov:
        b.append(("p", "No covariance (no NEES): " + ", ".join(f"`{n}`" for n in no_cov) + "."))
    return b


def _closed_loop_blocks(closed: dict | None) -> list:
    if closed is None:
        return []
    b = [("h2", "Closed loop: does the robot balance with this estimator?")]
    if closed.get("status") != "ok":
        b.append(("p", f"Not in this report: {closed.get('reason', 'unavailable')}."))
        return b
    b.append(("p", (
        f"{closed['trials']} seeded trials per estimator and controller (seed {closed['seed']}, common "
        "hold poses and sensor realizations): gyro calibration held near balance, then balance mode "
        f"and full release (paper, Section 5). Balanced: still up {closed['balance_s']:g} s after the "
        "release; Wilson 95 % interval. Times to fall are over the trials that fell; torque and θ "
        "error RMS pooled over the balance-mode ticks of all trials, torque peak the median "
        "dominant frequency (ranger_est.sim.monte_carlo.summarize, as ranger-est balance)."
    )))
    rows, failed = [], []
    for r in closed["results"]:
        if r["status"] != "ok":
            failed.append([f"`{r['estimator']}`", r["controller"], r["message"]])
            continue
        lo, hi = r["balanced_ci95"]
        rows.append([f"`{r['estimator']}`", r["controller"], _fmt(r["balanced_fraction"]),
                     f"{_fmt(lo, 2)} – {_fmt(hi, 2)}", _fmt(r["median_time_to_fall_s"]),
                     _fmt(r["min_time_to_fall_s"]), _fmt(r["torque_rms_nm"]), _fmt(r["torque_peak_hz"]),
                     _fmt(r["theta_error_rms_rad"]), _fmt(r["saturated_fraction"])])
    b.append(("table", ["estimator", "controller", "balanced fraction", "95 % interval",
                        "median time to fall (s)", "first fall (s)", "torque RMS (N m)",
                        "torque peak (Hz)", "θ error RMS (rad)", "saturated fraction"], rows))
    if failed:
        b.append(("p", "Pairs that could not run in the loop:"))
        b.append(("table", ["estimator", "controller", "error"], failed))
    b.append(("img", "closed_loop.png", "closed-loop θ and hip torque, trial 0, one line per estimator"))
    return b


def _legacy_blocks(info: dict | None) -> list:
    if info is None:
        return []
    b = [("h2", "The legacy estimator's own variables (Figures C-12 and C-13)")]
    if info.get("status") != "ok":
        b.append(("p", f"Not in this report: {info.get('reason', 'unavailable')}."))
        return b
    b.append(("p", (
        f"Walking dataset, seed {info['seed']}, in the legacy sign convention (+ from vertical to back). "
        "C-12: AngleStanceLeg, AngleSwingLeg, AngleGyroInner and AngleGyroOuter through heel-strike "
        "resets (dotted lines), true stance and swing angles dashed. C-13: the same walk with automatic "
        f"gyro calibration on and the inner GyroGain started at half its nominal value; after "
        f"{info['c13_resets']} resets GyroGain / nominal is "
        f"{_fmt(info['c13_final_gain_over_nominal']['inner'])} (inner) and "
        f"{_fmt(info['c13_final_gain_over_nominal']['outer'])} (outer; the simulated gyros' true gains "
        "differ from nominal by their gain errors)."
    )))
    b.append(("img", "c12_leg_angles.png", "Figure C-12 style: leg angles through heel-strikes"))
    b.append(("img", "c13_gyro_calibration.png", "Figure C-13 style: automatic gyro calibration"))
    return b


def _throughput_blocks(throughput: dict | None) -> list:
    b = [("h2", "Estimator throughput")]
    if throughput is None:
        b.append(("p", (
            "Not measured: wall-clock numbers differ between runs, so they are left out of the "
            "reproducible report. Run with --timing to add them, or see benchmarks/run.py."
        )))
        return b
    rows = []
    for name, per in throughput.items():
        for dataset, t in per.items():
            rows.append([f"`{name}`", dataset, _fmt(t["ticks"]), _fmt(t["ticks_per_s"])])
    b.append(("p", "Batch run over the first trial's frames (machine-dependent)."))
    b.append(("table", ["estimator", "dataset", "ticks", "ticks/s"], rows))
    return b


def _provenance_blocks(results: dict) -> list:
    env = results["environment"]
    s = results["settings"]
    return [
        ("h2", "Provenance"),
        ("p", (
            f"ranger_est {results['library_version']}; Python {env['python']}, numpy {env['numpy']}, "
            f"scipy {env['scipy']}, matplotlib {env['matplotlib']}. Settings: "
            + ", ".join(f"{k} = {json.dumps(v)}" for k, v in s.items())
            + ". Every number of the tables, each dataset's robot, sensor and scenario parameters "
            "and the seeds are in results.json."
        )),
    ]


def _log_document(results: dict, settings: BenchSettings) -> list:
    log = results["log"]
    b: list = [("h1", f"ranger_est: report on the log `{log['path']}`")]
    inp = log["input"]
    b.append(("p", (
        f"{log['ticks']} usable ticks; truth {'present' if log['has_truth'] else 'absent'}. "
        f"Input: {inp['duplicate_timestamps']} duplicate and {inp['out_of_order_timestamps']} "
        f"out-of-order timestamps dropped, {inp['gaps']} gaps, "
        f"{inp['ticks_flagged_input_missing']} ticks flagged input missing. "
        + ("The log is one trial, so each table's Average and Max coincide. " if log["has_truth"] else "")
        + f"Library version {results['library_version']}."
    )))
    b.extend(_estimator_list(results))
    if log["skipped"]:
        b.append(("table", ["estimator", "skipped"], [[f"`{n}`", r] for n, r in log["skipped"].items()]))
    est = log["estimators"]
    if log["has_truth"]:
        b.extend(_dataset_blocks("log", est, settings.drift_marks_s, settings)[:-1])
        b.append(("img", "error_log.png", "estimate error vs time"))
        b.extend(_failed_blocks(est))
    else:
        b.extend(_no_truth_blocks(results, settings))
        b.extend(_failed_blocks(est))
    b.extend(_provenance_blocks(results))
    return b


def _no_truth_blocks(results: dict, settings: BenchSettings) -> list:
    log = results["log"]
    ok = _ok(log["estimators"])
    b = [("h2", "Rate noise without truth")]
    b.append(("p", (
        f"|rate − centred moving mean over {log['highpass_window_ticks']} ticks|: the "
        f"{_percent(settings.noise_fractions[0])} and {_percent(settings.noise_fractions[1])} bounds. Motion faster "
        "than the window counts as noise, so on a moving robot these are upper bounds."
    )))
    rows = []
    for name, s in ok.items():
        for key, label in (("p60_rad_s", "60 %"), ("p90_rad_s", "90 %")):
            n = s["rate_noise_highpass"]
            rows.append([f"`{name}`", label, _fmt(n["theta_dot"][key]), _fmt(n["phi_dot"][key])])
    b.append(("table", ["estimator", "row", "θ̇ (rad/s)", "φ̇ (rad/s)"], rows))
    b.append(("h2", "Innovations: gating and resets"))
    rows = []
    for name, s in ok.items():
        c = s["reset_corrections"]
        rows.append([f"`{name}`", _fmt(s["gated"]["gated_measurements"]), _fmt(s["resets"]),
                     _fmt(c["theta"]["rms_correction_rad"]), _fmt(c["stance_leg_angle"]["rms_correction_rad"]),
                     _fmt(c["swing_leg_angle"]["rms_correction_rad"]), _fmt(s["input_missing_ticks"])])
    b.append(("table", ["estimator", "gated measurements", "resets", "RMS θ correction (rad)",
                        "RMS stance correction (rad)", "RMS swing correction (rad)", "ticks input missing"], rows))
    agreement = results.get("agreement") or {}
    if agreement:
        b.append(("h2", "Agreement between estimators"))
        rows = [[pair, _fmt(v["theta_rad"]), _fmt(v["theta_dot_rad_s"]), _fmt(v["phi_rad"]), _fmt(v["phi_dot_rad_s"])]
                for pair, v in agreement.items()]
        b.append(("table", ["pair", "RMS Δθ (rad)", "RMS Δθ̇ (rad/s)", "RMS Δφ (rad)", "RMS Δφ̇ (rad/s)"], rows))
    b.append(("img", "estimates_log.png", "estimates vs time"))
    return b


def render_markdown(blocks: list) -> str:
    """The document as GitHub-flavoured Markdown (images by relative file name)."""
    out = []
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + block[1])
        elif kind == "p":
            out.append(block[1])
        elif kind == "table":
            header, rows = block[1], block[2]
            lines = ["| " + " | ".join(_md_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
            lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
            out.append("\n".join(lines))
        elif kind == "img":
            out.append(f"![{block[2]}]({block[1]})")
    return "\n\n".join(out) + "\n"


def _md_cell(value) -> str:
    return str(value).replace("|", "\\|")


def _inline_code(text: str) -> str:
    parts = html.escape(text, quote=False).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def render_html(blocks: list, pngs: dict[str, bytes]) -> str:
    """The document as one self-contained HTML page (figures embedded as base64 PNG)."""
    body = []
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2", "h3"):
            body.append(f"<{kind}>{_inline_code(block[1])}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline_code(block[1])}</p>")
        elif kind == "table":
            head = "".join(f"<th>{_inline_code(h)}</th>" for h in block[1])
            rows = "".join("<tr>" + "".join(f"<td>{_inline_code(str(c))}</td>" for c in r) + "</tr>" for r in block[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "img" and block[1] in pngs:
            data = base64.b64encode(pngs[block[1]]).decode("ascii")
            caption = html.escape(block[2])
            body.append(f'<figure><img alt="{caption}" src="data:image/png;base64,{data}">'
                        f"<figcaption>{caption}</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:72em;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.2em .5em;"
             "text-align:right}td:first-child,th:first-child{text-align:left}img{max-width:100%}"
             "figcaption{font-size:90%;color:#444}")
    title = html.escape(next((b[1] for b in blocks if b[0] == "h1"), "report"))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{title}</title><style>{style}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def _json_text(results: dict) -> str:
    return json.dumps(_finite_or_null(results), indent=2, ensure_ascii=False) + "\n"


def _finite_or_null(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, np.generic):
        return _finite_or_null(value.item())
    if isinstance(value, dict):
        return {str(k): _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_null(v) for v in value]
    return value


def output_paths(out_dir: str | os.PathLike, png_names: Iterable[str] = ()) -> list[Path]:
    """The files a report writes into ``out_dir``."""
    out = Path(out_dir)
    return [out / "report.md", out / "report.html", out / "results.json"] + [out / n for n in png_names]


def check_outputs(out_dir: str | os.PathLike, *, force: bool) -> None:
    """Refuse an output directory that already holds a report, unless ``force`` (checked early)."""
    for path in output_paths(out_dir):
        check_output(path, force)


def write_report(report: Report, out_dir: str | os.PathLike, *, force: bool = False) -> list[Path]:
    """Write the report's files into ``out_dir`` (created if missing), each atomically.

    Returns
    -------
    list of Path
        The files written: report.md, report.html, results.json, then the PNGs by name.
    """
    paths = output_paths(out_dir, report.pngs)
    for path in paths:
        check_output(path, force)
    contents = [
        render_markdown(report.blocks).encode("utf-8"),
        render_html(report.blocks, report.pngs).encode("utf-8"),
        _json_text(report.results).encode("utf-8"),
    ] + list(report.pngs.values())
    for path, data in zip(paths, contents, strict=True):
        with atomic_output(path, force=force) as f:
            f.write(data)
    return paths
