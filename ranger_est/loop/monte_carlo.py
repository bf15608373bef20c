"""Monte Carlo over seeded closed-loop trials, on any ``concurrent.futures.Executor``.

A study runs ``trials`` trials of every (estimator, controller) pair on the same seeded draws
(trial ``i`` of seed ``s`` has the same hold pose and sensor realization for every pair: common
random numbers, so differences between pairs are not sampling noise of the draws). Each trial is
one task: a module-level function of picklable arguments, so it runs on a local process pool (the
default: one worker per core), on threads, or on a Dask cluster (``client.get_executor()``).
Results are put back in trial order, so the summary does not depend on the executor, the number
of workers or the completion order.

A worker process knows the built-in estimators and the installed plugins (entry points); every
task carries the modules that registered the others (``--plugin`` modules, ``plugins=``), which
the worker imports first (:func:`ranger_est.fusion.registry.worker_plugins`). An estimator
registered in ``__main__`` cannot travel: running it on a process pool or Dask raises
:class:`~ranger_est.errors.PluginError` before any work starts; threads share this process.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Executor, ThreadPoolExecutor, as_completed
from dataclasses import dataclass, replace

import numpy as np

from ..errors import ParameterError
from ..fusion import registry
from .config import ClosedLoopConfig
from .results import TrialResult
from .schedule import run_on_pool, trial_task

Progress = Callable[[Iterable, int, str], Iterator]


@dataclass(frozen=True)
class PairSummary:
    """Outcome of one (estimator, controller) pair over a study's trials.

    Attributes
    ----------
    estimator, controller : str
    trials : int
    balanced_fraction : float
        Fraction of trials that stayed up ``balance_s`` seconds after the release.
    balanced_ci95 : (float, float)
        Wilson 95 % interval of that fraction.
    median_time_to_fall_s : float or None
        Median time from release to fall over the trials that fell; None when none fell.
    fall_times_s : tuple of float
        Every fall time, in trial order (trials that balanced are left out).
    torque_rms_nm : float
        RMS of the applied hip command over all balance-mode ticks of all trials, N m.
    torque_peak_hz : float
        Median over trials of the dominant frequency of the command, Hz.
    torque_hf_rms_nm : float
        RMS of the command above ``SHAKE_BAND_HZ``, pooled like ``torque_rms_nm``, N m.
    torque_hf_peak_hz : float
        Median over trials of the dominant frequency above ``SHAKE_BAND_HZ``, Hz.
    theta_error_rms_rad : float
        RMS of the theta estimate error over all balance-mode ticks of all trials, rad.
    saturated_fraction : float
        Fraction of balance-mode ticks with the command at its limit.
    hip_swing_rms_rad : float
        RMS of the true hip angle over all balance-mode ticks of all trials, rad.
    nonfinite_estimates : int
        Balance-mode ticks, over all trials, whose estimate was not finite (the controller then
        commands no torque).
    trials_with_nonfinite : int
        Trials with at least one such tick.
    """

    estimator: str
    controller: str
    trials: int
    balanced_fraction: float
    balanced_ci95: tuple[float, float]
    median_time_to_fall_s: float | None
    fall_times_s: tuple[float, ...]
    torque_rms_nm: float
    torque_peak_hz: float
    torque_hf_rms_nm: float
    torque_hf_peak_hz: float
    theta_error_rms_rad: float
    saturated_fraction: float
    hip_swing_rms_rad: float = math.nan
    nonfinite_estimates: int = 0
    trials_with_nonfinite: int = 0

    def as_json(self) -> dict:
        """JSON-ready dict (the ``balance --json`` document's keys first)."""
        return {
            "estimator": self.estimator,
            "controller": self.controller,
            "trials": self.trials,
            "balanced_fraction": self.balanced_fraction,
            "median_time_to_fall_s": self.median_time_to_fall_s,
            "torque_rms_nm": self.torque_rms_nm,
            "theta_error_rms_rad": self.theta_error_rms_rad,
            "nonfinite_estimates": self.nonfinite_estimates,
            "trials_with_nonfinite": self.trials_with_nonfinite,
            "hip_swing_rms_rad": self.hip_swing_rms_rad,
            "balanced_ci95": list(self.balanced_ci95),
            "torque_peak_hz": self.torque_peak_hz,
            "torque_hf_rms_nm": self.torque_hf_rms_nm,
            "torque_hf_peak_hz": self.torque_hf_peak_hz,
            "saturated_fraction": self.saturated_fraction,
            "fall_times_s": list(self.fall_times_s),
        }


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for the default z)."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def summarize(results: Sequence[TrialResult]) -> PairSummary:
    """Pool the trials of one pair (module docstring of :class:`PairSummary`)."""
    if not results:
        raise ValueError("no trials to summarize")
    n = len(results)
    balanced = sum(r.balanced for r in results)
    falls = tuple(r.fall_time_s for r in results if not r.balanced)
    ticks = np.array([r.balance_ticks for r in results], dtype=float)

    def pooled_rms(values):
        v = np.array(values, dtype=float)
        ok = np.isfinite(v) & (ticks > 0)
        return float(np.sqrt(np.sum(ticks[ok] * v[ok] ** 2) / np.sum(ticks[ok]))) if ok.any() else math.nan

    def median(values):
        v = np.array(values, dtype=float)
        return float(np.nanmedian(v)) if np.isfinite(v).any() else math.nan

    sat = np.array([r.saturated_fraction for r in results], dtype=float)
    ok = np.isfinite(sat)
    return PairSummary(
        estimator=results[0].estimator,
        controller=results[0].controller,
        trials=n,
        balanced_fraction=balanced / n,
        balanced_ci95=wilson_interval(balanced, n),
        median_time_to_fall_s=float(np.median(falls)) if falls else None,
        fall_times_s=falls,
        torque_rms_nm=pooled_rms([r.torque_rms_nm for r in results]),
        torque_peak_hz=median([r.torque_peak_hz for r in results]),
        torque_hf_rms_nm=pooled_rms([r.torque_hf_rms_nm for r in results]),
        torque_hf_peak_hz=median([r.torque_hf_peak_hz for r in results]),
        theta_error_rms_rad=pooled_rms([r.theta_error_rms_rad for r in results]),
        saturated_fraction=float(np.sum(ticks[ok] * sat[ok]) / np.sum(ticks[ok])) if ok.any() else math.nan,
        hip_swing_rms_rad=pooled_rms([r.hip_swing_rms_rad for r in results]),
        nonfinite_estimates=int(sum(r.nonfinite_estimates for r in results)),
        trials_with_nonfinite=int(sum(r.nonfinite_estimates > 0 for r in results)),
    )


_NONFINITE_WARNED: set[str] = set()


def warn_nonfinite(results: dict[tuple[str, str], list[TrialResult]]) -> None:
    """Warn (once per estimator and process) when an estimator gave non-finite estimates: the
    controller then commanded no torque, so those trials measure a failed estimator."""
    for (estimator, controller), rs in results.items():
        bad = [r for r in rs if r.nonfinite_estimates > 0]
        if bad and estimator not in _NONFINITE_WARNED:
            _NONFINITE_WARNED.add(estimator)
            ticks = sum(r.nonfinite_estimates for r in bad)
            warnings.warn(f"the {estimator!r} estimator gave non-finite estimates in {len(bad)} of "
                          f"{len(rs)} trials with {controller!r} ({ticks} ticks); the controller "
                          "commanded no torque on those ticks", RuntimeWarning, stacklevel=3)


def _shipped_plugins(pairs: Sequence[tuple[str, str]], plugins: Sequence[str],
                     executor: Executor | None) -> tuple[str, ...]:
    """The plugin modules each task carries to ``executor`` (None: a new process pool)."""
    registry.load_plugins(plugins)
    if isinstance(executor, ThreadPoolExecutor):  # threads share this process's registry
        return ()
    needed = registry.worker_plugins(dict.fromkeys(est for est, _ in pairs))
    return tuple(dict.fromkeys([*plugins, *needed]))


def default_workers() -> int:
    """Worker processes of the default pool: the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - platforms without sched_getaffinity
        return max(1, os.cpu_count() or 1)


def run_study(
    config: ClosedLoopConfig,
    pairs: Sequence[tuple[str, str]],
    seed: int,
    trials: int,
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
    engine: str = "auto",
    plugins: Sequence[str] = (),
) -> dict[tuple[str, str], list[TrialResult]]:
    """Run ``trials`` seeded trials of every (estimator, controller) pair.

    Parameters
    ----------
    config : ClosedLoopConfig
    pairs : sequence of (estimator, controller)
    seed : int
        Study seed; trial ``i`` of every pair uses the draws of (seed, i).
    trials : int
        Trials per pair (>= 1).
    executor : concurrent.futures.Executor, optional
        Where the trials run (e.g. a Dask ``client.get_executor()``). Default: a process pool of
        ``workers`` processes, created and shut down here, which compiles each kernel once
        (:mod:`.schedule`).
    workers : int, optional
        Size of the default pool (default: the cores available); 1 runs in this process.
    progress : callable, optional
        ``progress(iterable, total, label)`` wrapper (``cli.common.progress``).
    engine : {"auto", "compiled", "fused", "plain"}
    plugins : sequence of str
        Modules that register estimators (``docs/extending.md``): imported here and in every
        worker before its trials. Those loaded by ``--plugin`` travel without being listed.

    Returns
    -------
    dict mapping (estimator, controller) to its list of TrialResult in trial order.

    Raises
    ------
    PluginError
        If a plugin cannot be imported, or an estimator registered in ``__main__`` would have to
        run in another process (see the module docs).
    """
    return run_studies([(config, pairs)], seed, trials, executor=executor, workers=workers,
                       progress=progress, engine=engine, plugins=plugins)[0]


def run_studies(
    studies: Sequence[tuple[ClosedLoopConfig, Sequence[tuple[str, str]]]],
    seed: int,
    trials: int,
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
    engine: str = "auto",
    plugins: Sequence[str] = (),
    on_study_done: Callable[[int, dict], None] | None = None,
) -> list[dict[tuple[str, str], list[TrialResult]]]:
    """:func:`run_study` for several (config, pairs) studies on one pool (the main job's two
    tables, a sweep's variants): every study's trials are tasks of one schedule, each kernel
    compiled once for all. Returns one :func:`run_study` result per study, in order.

    ``on_study_done(index, results)`` is called in this process as soon as study ``index``'s
    trials are done (its :func:`run_study` result), while the pool runs the later studies' trials
    (e.g. to draw a table's figures meanwhile)."""
    if not (isinstance(trials, int) and trials >= 1):
        raise ParameterError(f"trials must be a positive integer, got {trials!r}")
    if not isinstance(seed, int) or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    if workers is not None and not (isinstance(workers, int) and workers >= 1):
        raise ParameterError(f"workers must be a positive integer, got {workers!r}")
    studies = [(config, [tuple(p) for p in pairs]) for config, pairs in studies]
    for _, pairs in studies:
        if not pairs:
            raise ValueError("no (estimator, controller) pair to run")
        if len(set(pairs)) != len(pairs):
            raise ValueError("an (estimator, controller) pair is listed twice")
    jobs = [(config, est, ctrl, seed, i) for config, pairs in studies
            for i in range(trials) for est, ctrl in pairs]
    first_job = [0]
    for _, pairs in studies:
        first_job.append(first_job[-1] + trials * len(pairs))
    flat: list[TrialResult | None] = [None] * len(jobs)
    missing = [trials * len(pairs) for _, pairs in studies]
    out: list[dict | None] = [None] * len(studies)

    def study_results(index: int) -> dict:
        pairs = studies[index][1]
        results: dict[tuple[str, str], list[TrialResult]] = {p: [] for p in pairs}
        n = first_job[index]
        for _ in range(trials):
            for pair in pairs:
                results[pair].append(flat[n])
                n += 1
        warn_nonfinite(results)
        return results

    def take(n: int, result: TrialResult) -> None:
        flat[n] = result
        index = next(i for i in range(len(studies)) if n < first_job[i + 1])
        missing[index] -= 1
        if missing[index] == 0:
            out[index] = study_results(index)
            if on_study_done is not None:
                on_study_done(index, out[index])

    all_pairs = list(dict.fromkeys(p for _, pairs in studies for p in pairs))
    if executor is None and (workers or default_workers()) == 1:
        registry.load_plugins(plugins)
        done: Iterable = ((n, trial_task(*job, engine)) for n, job in enumerate(jobs))
        if progress is not None:
            done = progress(done, len(jobs), "balance")
        for n, result in done:
            take(n, result)
    elif executor is None:
        shipped = _shipped_plugins(all_pairs, plugins, None)
        run_on_pool(jobs, workers or default_workers(), engine=engine, plugins=shipped, progress=progress,
                    on_result=take)
    else:
        shipped = _shipped_plugins(all_pairs, plugins, executor)
        futures = {executor.submit(trial_task, *job, engine, shipped): n for n, job in enumerate(jobs)}
        finished: Iterable = as_completed(futures)
        if progress is not None:
            finished = progress(finished, len(jobs), "balance")
        for future in finished:
            take(futures[future], future.result())
    return out


def run_variants(
    variants: dict,
    pairs: Sequence[tuple[str, str]],
    seed: int,
    trials: int,
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
    plugins: Sequence[str] = (),
) -> dict:
    """:func:`run_study` for several loop configurations (a sweep), on one pool
    (:func:`run_studies`).

    Parameters
    ----------
    variants : dict key -> ClosedLoopConfig
        The configurations (e.g. one per gyro noise level); every one runs the same seeded
        trials of every pair.
    plugins : sequence of str
        As for :func:`run_study`.

    Returns
    -------
    dict key -> dict (estimator, controller) -> PairSummary
    """
    results = run_studies([(config, pairs) for config in variants.values()], seed, trials,
                          executor=executor, workers=workers, progress=progress, plugins=plugins)
    return {key: {pair: summarize(r) for pair, r in study.items()}
            for key, study in zip(variants, results, strict=True)}


def scaled_gyros(sensors, noise_scale: float, walk_scale: float):
    """The sensor suite with both gyros' white noise and bias random walk scaled.

    The sensor-requirement study: what gyro the legacy estimator would have needed. Turn-on
    offsets (removed by the calibration at rest) and gain errors are kept.
    """
    hw = sensors.hardware

    def scale(g):
        return replace(g, noise_density_rad_s_rthz=g.noise_density_rad_s_rthz * noise_scale,
                       bias_random_walk_rad_s_rts=g.bias_random_walk_rad_s_rts * walk_scale)

    return replace(sensors, hardware=replace(hw, gyro_outer=scale(hw.gyro_outer), gyro_inner=scale(hw.gyro_inner)))


# ---------------------------------------------------------------------------------------------
# every estimator x controller on the same trials (``ranger-est balance --compare``)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Comparison:
    """Every (estimator, controller) pair run on the same seeded trials.

    Attributes
    ----------
    config : ClosedLoopConfig
    seed, trials : int
    estimators, controllers : tuple of str
    summaries : dict (estimator, controller) -> PairSummary
    results : dict (estimator, controller) -> list of TrialResult (trial order)
    """

    config: ClosedLoopConfig
    seed: int
    trials: int
    estimators: tuple[str, ...]
    controllers: tuple[str, ...]
    summaries: dict
    results: dict

    def best_pair(self) -> tuple[str, str]:
        """The pair with the largest balanced fraction (ties: lowest torque RMS, then name),
        among real estimators (the ``truth`` oracle is the reference, not a candidate)."""
        candidates = [p for p in self.summaries if p[0] != "truth"] or list(self.summaries)

        def key(pair):
            s = self.summaries[pair]
            torque = s.torque_rms_nm if math.isfinite(s.torque_rms_nm) else math.inf
            return (-s.balanced_fraction, torque, pair)

        return min(candidates, key=key)

    def pairs(self) -> list[tuple[str, str]]:
        """Every (estimator, controller) pair, estimators outer, in the study's order."""
        return [(e, c) for e in self.estimators for c in self.controllers]


def compare(
    config: ClosedLoopConfig,
    estimators: Sequence[str],
    controllers: Sequence[str],
    seed: int,
    trials: int,
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
    plugins: Sequence[str] = (),
) -> Comparison:
    """Run every (estimator, controller) pair on the same seeded trials (:func:`run_study`)."""
    return compare_studies([(config, estimators, controllers)], seed, trials, executor=executor,
                           workers=workers, progress=progress, plugins=plugins)[0]


def compare_studies(
    studies: Sequence[tuple[ClosedLoopConfig, Sequence[str], Sequence[str]]],
    seed: int,
    trials: int,
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
    plugins: Sequence[str] = (),
    on_comparison: Callable[[int, Comparison], None] | None = None,
) -> list[Comparison]:
    """:func:`compare` for several (config, estimators, controllers) studies on one pool (the
    main job's nominal table and the robot as it is: :func:`run_studies`); ``on_comparison(index,
    comparison)`` is called as each is done, while the later ones run."""
    pairs = [[(e, c) for e in estimators for c in controllers] for _, estimators, controllers in studies]
    comparisons: list[Comparison | None] = [None] * len(studies)

    def done(index: int, study: dict) -> None:
        config, estimators, controllers = studies[index]
        comparisons[index] = Comparison(config, seed, trials, tuple(estimators), tuple(controllers),
                                        {p: summarize(r) for p, r in study.items()}, study)
        if on_comparison is not None:
            on_comparison(index, comparisons[index])

    run_studies([(config, p) for (config, _, _), p in zip(studies, pairs, strict=True)], seed, trials,
                executor=executor, workers=workers, progress=progress, plugins=plugins, on_study_done=done)
    return comparisons
