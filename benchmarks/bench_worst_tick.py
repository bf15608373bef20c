"""The worst streaming tick of every estimator, double stance included (issue 15: every tick <= 20 us).

Each estimator's ``step`` is called one frame at a time (the closed loop's call) on a ``walking``
log (double-stance events: the legacy estimator's and the complementary filter's kinematics, the
EKF's double-stance row) and on a ``balance`` log (the EKF's dynamic model), every tick timed with
``time.perf_counter_ns``. The stream is run three times after a reset; a tick's cost is its
minimum over the three passes, which keeps what the tick itself costs (a double-stance tick is
slow in every pass) and drops what the machine adds (another process holding the core: on a
shared machine a single pass shows ~4 ms spikes at random ticks, the scheduler's time slice; the
notes give that raw single-pass maximum too).

Rows: ours = 1 / worst tick (the rate the worst tick allows), peer = 1 / median tick of the same
stream, so the ratio is median / worst: 1 is a flat tail, 0.001 a tick a thousand times the
others. Notes: worst, p99.9, mean and the worst double-stance tick, in microseconds; target: worst
<= 20 us.

One more row for the EKF: its double-stance row (three resting solves and the slope) compiled into
the tick (:func:`ranger_est.fusion.ekf_update.double_stance_row`) against the same row through the
numpy solver API (:func:`ranger_est.model.double_stance.solve_double_stance_resting`, the path a
streaming double-stance tick took before), calls per second.
"""

from __future__ import annotations

import time

import numpy as np

from ranger_est.datasets import scenarios
from ranger_est.datasets.replay import estimator_context
from ranger_est.fusion import create, ekf_kernel, frontend
from ranger_est.model.double_stance import solve_double_stance_resting

_SEED = 15
_ESTIMATORS = ("legacy", "complementary", "ekf")
_PASSES = 3


def _tick_costs_us(estimator, frames: np.ndarray) -> tuple[np.ndarray, float]:
    """Per-tick cost (minimum over the passes) and the raw maximum of the first pass, us."""
    passes = np.empty((_PASSES, len(frames)))
    clock = time.perf_counter_ns
    for p in range(_PASSES):
        estimator.reset()
        step = estimator.step
        costs = passes[p]
        for i, frame in enumerate(frames):
            start = clock()
            step(frame)
            costs[i] = clock() - start
    return passes.min(axis=0) / 1e3, float(passes[0].max() / 1e3)


def _ekf_events(frames: np.ndarray, ekf) -> tuple[np.ndarray, np.ndarray]:
    """The EKF's double-stance events (bool, n) and its measurement vectors (n, N_MEASUREMENTS)."""
    n = len(frames)
    Z, events = np.empty((n, frontend.N_MEASUREMENTS)), np.zeros(n, dtype=bool)
    ds_z, ds_slope = np.empty(n), np.empty(n)
    ekf.reset()
    ekf_kernel.front_batch(frames, ekf.memory, ekf.consts, Z, events, ds_z, ds_slope)
    return events, Z


def _worst_rows(scenario: str, seconds: float) -> list[dict]:
    dataset = scenarios.generate(scenario, seed=_SEED, seconds=seconds)
    frames = dataset.frames
    context = estimator_context(dataset.metadata)
    both = (frames["contact_outer"] == 1) & (frames["contact_inner"] == 1)
    events, _ = _ekf_events(frames, create("ekf", context))
    rows = []
    for name in _ESTIMATORS:
        estimator = create(name, context)
        estimator.run(frames[:10])  # load the compiled kernels
        costs, raw_max = _tick_costs_us(estimator, frames)
        worst, median = float(costs.max()), float(np.median(costs))
        ds_note = ""
        if both.any():
            ds_note = f"both feet down: worst {costs[both].max():.1f} us over {both.sum()} ticks; "
        if events.any():
            ds_note += f"at the {events.sum()} EKF double-stance events: worst {costs[events].max():.1f} us; "
        rows.append({
            "name": f"{name} step worst tick ({scenario})",
            "unit": "ticks/s",
            "ours": 1e6 / worst,
            "peer": 1e6 / median,
            "peer_name": "median tick of the same stream",
            "notes": (f"worst {worst:.1f} us (tick {int(costs.argmax())}), p99.9 {np.percentile(costs, 99.9):.1f} us, "
                      f"mean {costs.mean():.2f} us; {ds_note}single-pass max {raw_max:.0f} us; "
                      f"{len(frames)} ticks, min of {_PASSES} passes; target worst <= 20 us"),
        })
    return rows


def _double_stance_row_rate(quick: bool) -> dict:
    dataset = scenarios.generate("walking", seed=_SEED, seconds=10.0)
    frames = dataset.frames
    ekf = create("ekf", estimator_context(dataset.metadata))
    events, Z = _ekf_events(frames, ekf)
    rows = Z[events]
    params = ekf.params
    eps = 1e-5

    def through_the_array_solver(z):
        phi = z[frontend.M_HIP]
        sol = solve_double_stance_resting(params.geometry, np.array([phi - eps, phi, phi + eps]),
                                          z[frontend.M_ANKLE_OUTER], z[frontend.M_ANKLE_INNER])
        slope = (sol.theta_outer[2] - sol.theta_outer[0]) / (2.0 * eps)
        return sol.theta_outer[1] - slope * phi, slope

    def rate(fn, repeats):
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            for z in rows:
                fn(z)
            best = min(best, time.perf_counter() - start)
        return len(rows) / best

    ekf.double_stance_measurement(rows[0], 0.0, 0.0)  # load the kernel
    through_the_array_solver(rows[0])
    repeats = 3 if quick else 10
    return {
        "name": "ekf double-stance row (compiled, per call)",
        "unit": "calls/s",
        "ours": rate(lambda z: ekf.double_stance_measurement(z, 0.0, 0.0), repeats),
        "peer": rate(through_the_array_solver, repeats),
        "peer_name": "the row through the numpy solver API (solve_double_stance_resting)",
        "notes": f"{len(rows)} double-stance events of a 10 s walk; zero ankle torques",
    }


def bench_worst_tick(quick: bool) -> list[dict]:
    seconds = 10.0 if quick else 30.0
    return _worst_rows("walking", seconds) + _worst_rows("balance", seconds) + [_double_stance_row_rate(quick)]


BENCHMARKS = [bench_worst_tick]
