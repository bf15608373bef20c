"""Raw-frame generation throughput of the sensor suite (issue: sensors).

ours: the batch mode (one compiled pass over a whole trajectory, noise drawn in blocks);
peer: the same per-tick models as a plain Python loop (``SensorSuite.stream(compiled=False)``),
which gives the same bytes. A second row times the compiled streaming mode of the closed loop.
Target: >= 2 million ticks/s for the batch mode.
"""

from __future__ import annotations

import time

import numpy as np

from ranger_est.records import empty_truth
from ranger_est.sensors import SensorSuite


def _walking_like_truth(n: int) -> np.ndarray:
    """Legs swinging, ankles flipping, loads shifting: every sensor does work every tick."""
    t = np.arange(n) * 1e-3
    w = 2 * np.pi * 1.2
    truth = empty_truth(n)
    truth["t_s"] = t
    truth["theta_outer"] = 0.25 * np.sin(w * t)
    truth["theta_outer_dot"] = 0.25 * w * np.cos(w * t)
    truth["theta_outer_ddot"] = -0.25 * w * w * np.sin(w * t)
    truth["theta_inner"] = -0.25 * np.sin(w * t)
    truth["theta_inner_dot"] = -0.25 * w * np.cos(w * t)
    truth["psi_outer"] = 0.6 * (1 + np.sin(w * t))
    truth["psi_inner"] = 0.6 * (1 - np.sin(w * t))
    truth["hip_x_ddot"] = np.cos(w * t)
    truth["hip_y_ddot"] = np.sin(w * t)
    truth["load_outer_n"] = 27 * (1 + np.sin(w * t))
    truth["load_inner_n"] = 27 * (1 - np.sin(w * t))
    truth["hip_torque_nm"] = 3 * np.sin(3 * w * t)
    truth["ankle_outer_torque_nm"] = np.sin(w * t)
    truth["ankle_inner_torque_nm"] = -np.sin(w * t)
    return truth


def _best_rate(fn, n_ticks: int, repeats: int, clock=time.perf_counter) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = clock()
        fn()
        best = min(best, clock() - start)
    return n_ticks / best


def bench_frame_generation(quick: bool) -> list[dict]:
    suite = SensorSuite()
    n_batch = 200_000 if quick else 2_000_000
    n_plain = 1_000 if quick else 5_000
    n_stream = 5_000 if quick else 50_000
    truth = _walking_like_truth(max(n_batch, n_stream))
    batch_truth = truth[:n_batch]
    suite.frames(truth[:10], 0)  # load (or compile) the kernel outside the timing
    batch = _best_rate(lambda: suite.frames(batch_truth, 1), n_batch, 2 if quick else 3)
    # single-threaded work: its CPU-time rate is what a machine shared with other jobs hides
    batch_cpu = _best_rate(lambda: suite.frames(batch_truth, 1), n_batch, 2 if quick else 3,
                           clock=time.process_time)

    def plain_loop():
        stream = suite.stream(1, compiled=False)
        for record in truth[:n_plain]:
            stream.step(record)

    plain = _best_rate(plain_loop, n_plain, 1 if quick else 2)

    def stream_loop():
        stream = suite.stream(1)
        for record in truth[:n_stream]:
            stream.step(record)

    stream_loop_rate = _best_rate(stream_loop, n_stream, 1 if quick else 2)
    return [
        {
            "name": "sensors: raw frames, batch (full suite)",
            "unit": "ticks/s",
            "ours": batch,
            "peer": plain,
            "peer_name": "plain per-tick Python loop of the same models",
            "notes": (f"target >= 2e6 ticks/s; {n_batch} ticks, identical bytes to the peer; "
                      f"{batch_cpu:.3g} ticks per CPU-second"),
        },
        {
            "name": "sensors: raw frames, streaming step (closed loop)",
            "unit": "ticks/s",
            "ours": stream_loop_rate,
            "peer": plain,
            "peer_name": "plain per-tick Python loop of the same models",
            "notes": f"{1e6 / stream_loop_rate:.1f} us per step incl. record packing",
        },
    ]


BENCHMARKS = [bench_frame_generation]
