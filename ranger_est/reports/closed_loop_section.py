"""The report's closed-loop section: does the robot balance with each estimator in the loop?

Every estimator x controller pair runs the same seeded trials of the closed loop
(``ranger_est.loop.monte_carlo``), summarized as ``ranger-est balance`` summarizes them, on a
spawned process pool when :attr:`BenchSettings.workers` > 1; a pair that cannot run in the loop
is reported, not fatal. The traces figure re-runs trial 0 of each estimator with the first
controller, recorded.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from ..datasets.metadata import to_jsonable
from . import figures, metrics
from .report import BenchSettings, Progress


def closed_loop_section(settings: BenchSettings, names: list[str], progress: Progress | None) -> tuple[dict, dict]:
    """Closed-loop balance per estimator and controller (``ranger_est.loop.monte_carlo``).

    Every estimator x controller pair runs the same seeded trials (trial i of seed
    :attr:`BenchSettings.seed`: common hold pose and sensor realization), summarized by
    ``monte_carlo.summarize`` as ``ranger-est balance`` does; the traces figure re-runs trial 0
    of each estimator with the first controller, recorded.
    """
    if not settings.closed_loop_controllers:
        return {"status": "skipped", "reason": "no controller was asked for"}, {}
    from ..loop.config import ClosedLoopConfig  # imported when needed: slow to import
    from ..loop.engines import run_trial
    from ..loop.monte_carlo import run_study, summarize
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

