"""The pool schedule of a study (ranger_est.loop.schedule): each kernel compiled once, the shared
pieces beside the slowest estimator step, trials as soon as their loop is cached, results in job
order. The tasks are replaced by recording ones on a thread pool, so the order is checked without
compiling; tests/test_closed_loop_monte_carlo.py checks the real pool's numbers against one
process."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from ranger_est.loop import ClosedLoopConfig, schedule

CONFIG = ClosedLoopConfig(balance_s=1.0)
#: Simulated compile times, s (the measured order: ekf slowest, the shared loop about as slow).
COMPILE_S = {("loop", "truth"): 0.20, ("step", "ekf"): 0.20, ("step", "complementary"): 0.12,
             ("step", "legacy"): 0.06}


@pytest.fixture
def recorded(monkeypatch):
    log: list[tuple] = []
    lock = threading.Lock()

    def note(event):
        with lock:
            log.append((time.monotonic(), *event))

    def compile_loop(config, estimator, controller, engine, plugins):
        note(("start", "loop", estimator))
        time.sleep(COMPILE_S.get(("loop", estimator), 0.02))
        note(("end", "loop", estimator))

    def compile_step(config, estimator, plugins):
        note(("start", "step", estimator))
        time.sleep(COMPILE_S[("step", estimator)])
        note(("end", "step", estimator))

    def trial(config, estimator, controller, seed, trial, engine, plugins):
        note(("start", "trial", estimator))
        time.sleep(0.005)
        return (estimator, controller, seed, trial)

    monkeypatch.setattr(schedule, "compile_loop_task", compile_loop)
    monkeypatch.setattr(schedule, "compile_step_task", compile_step)
    monkeypatch.setattr(schedule, "trial_task", trial)
    monkeypatch.setattr(schedule, "ProcessPoolExecutor",
                        lambda max_workers, mp_context: ThreadPoolExecutor(max_workers=max_workers))
    return log


def _time(log, *event):
    (t,) = [e[0] for e in log if e[1:] == event]
    return t


def test_each_kernel_compiles_once_and_trials_wait_for_their_loop(recorded):
    estimators = ("truth", "legacy", "complementary", "ekf")
    jobs = [(CONFIG, e, c, 7, i) for i in range(3) for e in estimators for c in ("lqr", "robust")]
    results = schedule.run_on_pool(jobs, 2)
    assert results == [(e, c, s, i) for _, e, c, s, i in jobs]  # job order
    starts = [e[1:] for e in sorted(recorded) if e[1] == "start" and e[2] != "trial"]
    # One task per compiled piece: the shared loop (the oracle's) and each other step, then loops.
    assert sorted(starts) == sorted([("start", "loop", e) for e in estimators]
                                    + [("start", "step", e) for e in estimators if e != "truth"])
    # The two workers start on the shared pieces and the slowest step.
    assert set(starts[:2]) == {("start", "loop", "truth"), ("start", "step", "ekf")}
    for e in estimators:
        loop_end = _time(recorded, "end", "loop", e)
        if e != "truth":  # a loop links the shared pieces and its step: after both
            start = _time(recorded, "start", "loop", e)
            assert start >= _time(recorded, "end", "loop", "truth") and start >= _time(recorded, "end", "step", e)
        trials = [t for t, kind, what, est in recorded if (kind, what, est) == ("start", "trial", e)]
        assert len(trials) == 6 and min(trials) >= loop_end
    # Trials run while another worker still compiles (no barrier before the trials): a worker
    # with no compile task ready takes a trial of an estimator whose loop is cached.
    first_trial = min(t for t, kind, what, _ in recorded if (kind, what) == ("start", "trial"))
    assert first_trial < max(t for t, kind, what, _ in recorded if (kind, what) != ("start", "trial"))


def test_a_study_without_the_oracle_compiles_the_shared_pieces_with_its_cheapest_estimator(recorded):
    jobs = [(CONFIG, e, "lqr", 0, i) for i in range(2) for e in ("ekf", "legacy")]
    assert schedule.run_on_pool(jobs, 2) == [(e, "lqr", 0, i) for _, e, _, _, i in jobs]
    starts = [e[1:] for e in sorted(recorded) if e[1] == "start" and e[2] != "trial"]
    assert set(starts[:2]) == {("start", "loop", "legacy"), ("start", "step", "ekf")}
    assert ("start", "step", "legacy") not in starts and starts[-1] == ("start", "loop", "ekf")


def test_a_failing_task_raises_and_the_pool_stops(recorded, monkeypatch):
    def broken(*args):
        raise RuntimeError("trial exploded")

    monkeypatch.setattr(schedule, "trial_task", broken)
    with pytest.raises(RuntimeError, match="trial exploded"):
        schedule.run_on_pool([(CONFIG, "truth", "lqr", 0, 0)], 2)
