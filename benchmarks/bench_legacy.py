"""The legacy estimator (Appendix C): batch replay and streaming throughput on in-memory frames.

* Batch: :meth:`LegacyEstimator.run` over the frames of a ``walking`` scenario (tiled to a long
  array), ticks/s, best of three. Target: >= 1 million ticks/s.
* Streaming: :meth:`LegacyEstimator.step` one frame at a time (the closed loop's call), ticks/s
  and microseconds per tick. Target: < 10 us per tick.

The peer of both is the same per-tick logic run as plain Python: the kernel's ``tick`` function
interpreted (:meth:`LegacyEstimator.step_interpreted`), on the first frames of the same data.
"""

from __future__ import annotations

import time

import numpy as np

from ranger_est.datasets import scenarios
from ranger_est.fusion.legacy import LegacyEstimator

_SEED = 5


def _frames(quick: bool) -> np.ndarray:
    return scenarios.generate("walking", seed=_SEED, seconds=10.0 if quick else 60.0).frames


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _peer_ticks_per_s(frames: np.ndarray, n: int) -> float:
    est = LegacyEstimator()
    subset = frames[:n]
    step = est.step_interpreted
    start = time.perf_counter()
    for frame in subset:
        step(frame)
    return n / (time.perf_counter() - start)


def bench_legacy(quick: bool) -> list[dict]:
    frames = _frames(quick)
    est = LegacyEstimator()
    est.run(frames[:10])  # load the compiled kernels
    tiled = np.concatenate([frames] * (10 if quick else 20))
    batch_s = _best(lambda: est.run(tiled), 2 if quick else 3)
    n_step = len(frames) if quick else 4 * len(frames) // 6

    def stream():
        est.reset()
        step = est.step
        for frame in frames[:n_step]:
            step(frame)

    stream()
    step_s = _best(stream, 2 if quick else 3)
    peer = _peer_ticks_per_s(frames, 1000 if quick else 5000)
    per_tick_us = 1e6 * step_s / n_step
    return [
        {
            "name": "legacy run (batch, in-memory frames)",
            "unit": "ticks/s",
            "ours": len(tiled) / batch_s,
            "peer": peer,
            "peer_name": "same tick logic, plain Python loop",
            "notes": f"target >= 1e6 ticks/s; {len(tiled)} ticks",
        },
        {
            "name": "legacy step (streaming, per tick)",
            "unit": "ticks/s",
            "ours": n_step / step_s,
            "peer": peer,
            "peer_name": "same tick logic, plain Python loop",
            "notes": f"{per_tick_us:.2f} us per step, target < 10 us",
        },
    ]


BENCHMARKS = [bench_legacy]
