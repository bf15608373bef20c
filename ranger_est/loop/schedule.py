"""Seeded trials on a local process pool, each kernel compiled once, in parallel, while trials run.

A worker process compiles a trial loop the first time it runs one, unless another process has
already cached it on disk (:mod:`ranger_est.jit`); two workers starting the same loop at once
both compile it. :func:`run_on_pool` therefore schedules the compiling as tasks of its own, each
run once, before the trials that need it, and keeps the pool busy throughout:

* ``loop`` of one estimator (the ``truth`` oracle when the study has it: its step is the
  cheapest) compiles the pieces every loop shares — plant, truth record, sensors, controller
  (:mod:`.compiled`) — while ``step`` tasks compile the other estimators' steps on their own,
  without the plant (:func:`.compiled.compile_step`), the slowest first;
* ``loop`` of another estimator, once the shared pieces and its step are cached, only links them
  (a few CPU seconds);
* an estimator's trials start as soon as its loop is cached, while other workers still compile;
  compile tasks go first whenever a worker is free (at most one task per worker is queued until
  the last compile task is done, then every trial is).

With a warm cache every compile task only loads. The trials' results do not depend on the
schedule (each trial draws from its own seed: :class:`.config.TrialSeeds`); they come back in job
order. Before, every worker compiled the shared pieces again in a warm-up that all trials waited
for.
"""

from __future__ import annotations

import heapq
import multiprocessing
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import replace

import numba

from ..fusion import registry
from .compiled import compile_step
from .config import ClosedLoopConfig
from .engines import nominal_context, run_trial
from .results import TrialResult

Progress = Callable[[Iterable, int, str], Iterator]

#: Estimators by the time their step takes to compile, longest first (cold, CPU s on the shared
#: 2-core machine: ekf about 20, complementary 15, legacy 7, truth under 1); others after them.
COMPILE_ORDER = ("ekf", "complementary", "legacy", "truth")

#: A job: (config, estimator, controller, seed, trial).
Job = tuple[ClosedLoopConfig, str, str, int, int]


def trial_task(config: ClosedLoopConfig, estimator: str, controller: str, seed: int, trial: int,
               engine: str, plugins: tuple[str, ...] = ()) -> TrialResult:
    """One trial (module level, so that it pickles for process pools and Dask), after importing
    the plugin modules that register its estimator in a fresh worker."""
    registry.load_plugins(plugins)
    return run_trial(config, estimator, controller, seed, trial, engine=engine)


def _two_ticks(config: ClosedLoopConfig) -> ClosedLoopConfig:
    """``config`` with a hold and a balance mode of two ticks each: a trial that compiles (or
    loads) the loop and runs every piece of it once."""
    return replace(config, balance_s=2 * config.dt_s,
                   procedure=replace(config.procedure, calibration_s=2 * config.dt_s))


def compile_loop_task(config: ClosedLoopConfig, estimator: str, controller: str, engine: str,
                      plugins: tuple[str, ...]) -> None:
    """Compile (or load) the trial loop of ``estimator`` and every piece it calls."""
    registry.load_plugins(plugins)
    run_trial(_two_ticks(config), estimator, controller, 0, 0, engine=engine)


def compile_step_task(config: ClosedLoopConfig, estimator: str, plugins: tuple[str, ...]) -> None:
    """Compile (or load) ``estimator``'s published step on its own; nothing for an estimator
    without one, or one whose step does not compile (its loop task then falls back to the fused
    engine with a warning, as a trial would: :func:`.engines.run_trial`)."""
    registry.load_plugins(plugins)
    model = registry.create(estimator, nominal_context(config, estimator))
    model.reset()
    step = model.kernel()
    if step is None:
        return
    try:
        compile_step(step)
    except numba.core.errors.TypingError:
        return


def _order(estimator: str) -> int:
    return COMPILE_ORDER.index(estimator) if estimator in COMPILE_ORDER else -1


def run_on_pool(jobs: Sequence[Job], workers: int, *, engine: str = "auto", plugins: tuple[str, ...] = (),
                progress: Progress | None = None,
                on_result: Callable[[int, TrialResult], None] | None = None) -> list[TrialResult]:
    """Run ``jobs`` on a new pool of ``workers`` spawned processes (module docstring); returns
    their results in job order. ``progress`` sees the compile tasks (label ``warm-up``), then the
    trials (``balance``); ``on_result(index, result)`` is called in this process as each trial
    completes (once every trial is queued, while the workers run the rest)."""
    first: dict[str, tuple[ClosedLoopConfig, str]] = {}
    for config, estimator, controller, _, _ in jobs:
        first.setdefault(estimator, (config, controller))
    # Unknown estimators (plugins) first: their compile time is not known.
    estimators = sorted(first, key=_order)
    shared = "truth" if "truth" in first else estimators[-1]
    loops_ready = deque([shared])
    steps_ready = deque(e for e in estimators if e != shared)
    waiting = {e: {("loop", shared), ("step", e)} for e in estimators if e != shared}
    by_estimator: dict[str, list[int]] = {}
    for index, job in enumerate(jobs):
        by_estimator.setdefault(job[1], []).append(index)
    trials_ready: list[int] = []
    compiles_left = 2 * len(estimators) - 1
    results: list[TrialResult | None] = [None] * len(jobs)

    def next_task():
        if loops_ready:
            estimator = loops_ready.popleft()
            config, controller = first[estimator]
            return ("loop", estimator), (compile_loop_task, config, estimator, controller, engine, plugins)
        if steps_ready:
            estimator = steps_ready.popleft()
            return ("step", estimator), (compile_step_task, first[estimator][0], estimator, plugins)
        if trials_ready:
            index = heapq.heappop(trials_ready)
            return ("trial", index), (trial_task, *jobs[index], engine, plugins)
        return None

    def events(pool) -> Iterator[tuple]:
        nonlocal compiles_left
        in_flight = {}
        done_trials = 0
        while done_trials < len(jobs):
            while compiles_left == 0 or len(in_flight) < workers:
                task = next_task()
                if task is None:
                    break
                key, call = task
                in_flight[pool.submit(*call)] = key
            if not in_flight:  # every task waits for another: cannot happen (each needs done ones)
                raise RuntimeError("the trial schedule has no task to run")
            finished, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            for future in finished:
                key = in_flight.pop(future)
                value = future.result()
                if key[0] == "trial":
                    results[key[1]] = value
                    done_trials += 1
                    if on_result is not None:
                        on_result(key[1], value)
                    yield key
                    continue
                compiles_left -= 1
                if key[0] == "loop":
                    for index in by_estimator[key[1]]:
                        heapq.heappush(trials_ready, index)
                for estimator, needs in list(waiting.items()):
                    needs.discard(key)
                    if not needs:
                        del waiting[estimator]
                        loops_ready.append(estimator)
                yield key

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))
    try:
        stream = events(pool)
        early: list[tuple] = []

        def compiles() -> Iterator[tuple]:
            for key in stream:
                if key[0] == "trial":
                    early.append(key)
                    continue
                yield key
                if compiles_left == 0:
                    return

        def trials() -> Iterator[tuple]:
            yield from early
            yield from stream

        stage: Iterable = compiles()
        if progress is not None:
            stage = progress(stage, 2 * len(estimators) - 1, "warm-up")
        for _ in stage:
            pass
        stage = trials()
        if progress is not None:
            stage = progress(stage, len(jobs), "balance")
        for _ in stage:
            pass
    finally:
        pool.shutdown(cancel_futures=True)
    return results
