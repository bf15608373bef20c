"""Timing helpers shared by the benchmark modules (not a benchmark itself: no ``bench_`` prefix)."""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numpy as np


def best_of(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Best wall-clock and best process CPU time of ``repeats`` calls of ``fn``, s."""
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        best = min(best, time.perf_counter() - start)
        best_cpu = min(best_cpu, time.process_time() - start_cpu)
    return best, best_cpu


def interpreted_ticks_per_s(step: Callable[[np.void], object], frames: np.ndarray, n: int) -> float:
    """Ticks/s of a plain per-tick loop calling ``step`` on the first ``n`` frames (the peer)."""
    subset = frames[:n]
    start = time.perf_counter()
    for frame in subset:
        step(frame)
    return len(subset) / (time.perf_counter() - start)


def load_average() -> float:
    """The one-minute load average (NaN where the platform has none)."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def estimator_rows(
    label: str,
    estimator,
    frames: np.ndarray,
    *,
    quick: bool,
    n_step: int,
    peer_ticks_per_s: float,
    peer_name: str,
    batch_target: str,
    step_target_us: float,
    tile: int = 1,
) -> list[dict]:
    """Batch ``run`` and streaming ``step`` throughput rows of one estimator against its peer.

    ``frames`` is tiled ``tile`` times for the batch run (a long in-memory log); ``step`` is timed
    on the first ``n_step`` frames after a reset, as the closed loop calls it.
    """
    estimator.run(frames[:10])  # load the compiled kernels
    tiled = np.concatenate([frames] * tile) if tile > 1 else frames
    repeats = 2 if quick else 3
    batch_s, batch_cpu_s = best_of(lambda: estimator.run(tiled), repeats)

    def stream():
        estimator.reset()
        step = estimator.step
        for frame in frames[:n_step]:
            step(frame)

    stream()
    step_s, step_cpu_s = best_of(stream, repeats)
    load = load_average()
    return [
        {
            "name": f"{label} run (batch, in-memory frames)",
            "unit": "ticks/s",
            "ours": len(tiled) / batch_s,
            "peer": peer_ticks_per_s,
            "peer_name": peer_name,
            "notes": (f"target {batch_target}; {len(tiled)} ticks; load average {load:.1f}; "
                      f"{len(tiled) / batch_cpu_s:.3g} ticks per CPU second"),
        },
        {
            "name": f"{label} step (streaming, per tick)",
            "unit": "ticks/s",
            "ours": n_step / step_s,
            "peer": peer_ticks_per_s,
            "peer_name": peer_name,
            "notes": (f"{1e6 * step_s / n_step:.2f} us per step ({1e6 * step_cpu_s / n_step:.2f} us "
                      f"of CPU), target <= {step_target_us:g} us"),
        },
    ]
