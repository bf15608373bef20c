"""The EKF: batch replay and streaming throughput on the balance frames (dynamic model).

* Batch: :meth:`ExtendedKalmanEstimator.run` (compiled path) over the frames of a balance run
  (1.5 s held in cal_gyros, then the balance truth through the default sensors), ticks/s, best
  of a few. Target: >= 200,000 ticks/s and >= 5x the peer.
* Streaming: :meth:`ExtendedKalmanEstimator.step` one frame at a time (the closed loop's call).
  Target: <= 20 us per tick.

Wall-clock figures depend on the machine's load (the notes give the load average and the
figures per CPU second of this process). The peer of both: a plain loop calling filterpy's ``ExtendedKalmanFilter.predict`` and
``update`` each tick with the same model functions (the EKF's ``backend="filterpy"``, the
reference the tests hold the compiled path to), on the first frames of the same data.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ranger_est.control.lqr import PAPER_FINAL_DESIGN
from ranger_est.fusion.base import EstimatorContext
from ranger_est.fusion.ekf import EKFParameters, ExtendedKalmanEstimator
from ranger_est.records import ROBOT_MODES, balance_truth
from ranger_est.sensors import SensorSuite, SensorSuiteParameters
from ranger_est.sim import generate_balance_truth
from ranger_est.sim.batch import TABLE1_ROBOT

_SEED = 5
_N_CAL = 1500


def _frames(seconds: float) -> tuple[np.ndarray, EstimatorContext]:
    robot = PAPER_FINAL_DESIGN.plant(TABLE1_ROBOT)
    rest = balance_truth(robot, np.arange(_N_CAL) * 0.001, np.zeros((_N_CAL, 4)), np.zeros((_N_CAL, 4)),
                         np.zeros(_N_CAL))
    bal = generate_balance_truth(seconds, np.random.default_rng(_SEED))
    bal["t_s"] += _N_CAL * 0.001
    sensors = SensorSuiteParameters()
    frames = SensorSuite(sensors).frames(np.concatenate([rest, bal]), np.random.default_rng(_SEED + 1))
    frames["robot_mode"] = ROBOT_MODES["balance"]
    frames["robot_mode"][:_N_CAL] = ROBOT_MODES["cal_gyros"]
    return frames, EstimatorContext(robot=robot, sensors=sensors, mode="balance")


def _best(fn, repeats: int) -> tuple[float, float]:
    """Best wall-clock and best process CPU time of ``repeats`` calls, s."""
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        best = min(best, time.perf_counter() - start)
        best_cpu = min(best_cpu, time.process_time() - start_cpu)
    return best, best_cpu


def bench_ekf(quick: bool) -> list[dict]:
    frames, context = _frames(8.5 if quick else 60.0)
    est = ExtendedKalmanEstimator(context)
    est.run(frames[:10])  # load the compiled kernels
    batch_s, batch_cpu_s = _best(lambda: est.run(frames), 2 if quick else 3)
    n_step = 5000 if quick else 30000

    def stream():
        est.reset()
        step = est.step
        for frame in frames[:n_step]:
            step(frame)

    stream()
    step_s, step_cpu_s = _best(stream, 2 if quick else 3)
    peer = ExtendedKalmanEstimator(context, EKFParameters(backend="filterpy"))
    n_peer = 2000 if quick else 6000
    peer.run(frames[:10])  # compile the model pieces it calls
    peer_s, _ = _best(lambda: peer.run(frames[:n_peer]), 1 if quick else 2)
    peer_rate = n_peer / peer_s
    per_tick_us = 1e6 * step_s / n_step
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return [
        {
            "name": "ekf run (batch, balance, dynamic model)",
            "unit": "ticks/s",
            "ours": len(frames) / batch_s,
            "peer": peer_rate,
            "peer_name": "filterpy ExtendedKalmanFilter predict/update loop, same model",
            "notes": (f"target >= 2e5 ticks/s and >= 5x; {len(frames)} ticks; load average {load:.1f}; "
                      f"{len(frames) / batch_cpu_s:.3g} ticks per CPU second"),
        },
        {
            "name": "ekf step (streaming, per tick)",
            "unit": "ticks/s",
            "ours": n_step / step_s,
            "peer": peer_rate,
            "peer_name": "filterpy ExtendedKalmanFilter predict/update loop, same model",
            "notes": (f"{per_tick_us:.2f} us per step ({1e6 * step_cpu_s / n_step:.2f} us of CPU), "
                      "target <= 20 us"),
        },
    ]


BENCHMARKS = [bench_ekf]
