"""The legacy estimator (Appendix C): batch replay and streaming throughput on in-memory frames.

* Batch: :meth:`LegacyEstimator.run` over the frames of a ``walking`` scenario (tiled to a long
  array), ticks/s, best of three. Target: >= 1 million ticks/s.
* Streaming: :meth:`LegacyEstimator.step` one frame at a time (the closed loop's call), ticks/s
  and microseconds per tick. Target: < 10 us per tick.

The peer of both is the same per-tick logic run as plain Python: the kernel's ``tick`` function
interpreted (:meth:`LegacyEstimator.step_interpreted`), on the first frames of the same data.
"""

from __future__ import annotations

import numpy as np
from timing import estimator_rows, interpreted_ticks_per_s

from ranger_est.datasets import scenarios
from ranger_est.fusion.legacy import LegacyEstimator

_SEED = 5


def _frames(quick: bool) -> np.ndarray:
    return scenarios.generate("walking", seed=_SEED, seconds=10.0 if quick else 60.0).frames


def bench_legacy(quick: bool) -> list[dict]:
    frames = _frames(quick)
    return estimator_rows(
        "legacy", LegacyEstimator(), frames, quick=quick,
        n_step=len(frames) if quick else 4 * len(frames) // 6,
        peer_ticks_per_s=interpreted_ticks_per_s(LegacyEstimator().step_interpreted, frames, 1000 if quick else 5000),
        peer_name="same tick logic, plain Python loop",
        batch_target=">= 1e6 ticks/s", step_target_us=10.0, tile=10 if quick else 20,
    )


BENCHMARKS = [bench_legacy]
