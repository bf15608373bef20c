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

import numpy as np
from timing import best_of, estimator_rows

from ranger_est.control.lqr import PAPER_FINAL_DESIGN
from ranger_est.fusion.base import EstimatorContext
from ranger_est.fusion.ekf import EKFParameters, ExtendedKalmanEstimator
from ranger_est.model.parameters import TABLE1_ROBOT
from ranger_est.model.truth_record import balance_truth
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import SensorSuite, SensorSuiteParameters
from ranger_est.sim import generate_balance_truth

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


def bench_ekf(quick: bool) -> list[dict]:
    frames, context = _frames(8.5 if quick else 60.0)
    peer = ExtendedKalmanEstimator(context, EKFParameters(backend="filterpy"))
    n_peer = 2000 if quick else 6000
    peer.run(frames[:10])  # compile the model pieces it calls
    peer_s, _ = best_of(lambda: peer.run(frames[:n_peer]), 1 if quick else 2)
    return estimator_rows(
        "ekf", ExtendedKalmanEstimator(context), frames, quick=quick,
        n_step=5000 if quick else 30000, peer_ticks_per_s=n_peer / peer_s,
        peer_name="filterpy ExtendedKalmanFilter predict/update loop, same model",
        batch_target=">= 2e5 ticks/s and >= 5x the peer", step_target_us=20.0,
    )


BENCHMARKS = [bench_ekf]
