"""Bad input in frame streams: detection (for ``info``) and the policy ``replay`` applies.

The policy, tick by tick in file order (documented in ``docs/datasets.md``):

* **Duplicate timestamp** (``t_ms`` equal to the last accepted frame's): the frame is dropped.
* **Out-of-order timestamp** (``t_ms`` earlier than the last accepted frame's): dropped. An
  estimator integrates over ``t_ms`` differences, so a repeated or backward tick would double
  count or integrate backwards.
* **Gap** (accepted ``t_ms`` more than :attr:`InputPolicy.gap_ms` after the previous): the frame
  is kept (the estimator sees the jump in ``t_ms``) and its estimate is flagged
  ``input_missing`` — the samples in between were never read.
* **Non-finite reading**: an infinite reading is replaced by NaN (the records' "absent"
  marker) before any estimator sees it. A field counts as *present* from its first finite
  value on; a NaN or infinite value of a present field flags that tick's estimate
  ``input_missing``. Fields that are never finite (hardware the robot lacks) flag nothing.

Nothing is interpolated or invented: dropped frames produce no estimate, and every case is
counted.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..records import FRAME_FIELDS


@dataclass(frozen=True)
class InputPolicy:
    """Thresholds of the bad-input policy.

    Attributes
    ----------
    gap_ms : float
        A step in ``t_ms`` longer than this is a gap, ms. Default 20 ms (assumption: ten ticks
        of the 500 Hz loop, five times the worst 1-4 ms jitter; hardware facts, "Timing").
    """

    gap_ms: float = 20.0

    def __post_init__(self) -> None:
        if not (self.gap_ms > 0.0) or self.gap_ms == float("inf"):
            raise ParameterError(f"InputPolicy.gap_ms must be a positive finite number of ms, got {self.gap_ms!r}")


_FLOAT_FIELDS = tuple(f.name for f in FRAME_FIELDS if f.dtype.startswith("f"))


@dataclass(frozen=True)
class Verdict:
    """What the policy decided for one block of frames.

    Attributes
    ----------
    accept : ndarray of bool, shape (n,)
        Frames passed to the estimators.
    input_missing : ndarray of bool, shape (n,)
        Accepted frames whose estimate must be flagged ``input_missing``.
    frames : ndarray of FRAME_DTYPE, shape (n,)
        The block with infinite readings replaced by NaN.
    """

    accept: np.ndarray
    input_missing: np.ndarray
    frames: np.ndarray


class InputMonitor:
    """Streaming detector of bad input over consecutive blocks of frames (constant memory)."""

    def __init__(self, policy: InputPolicy | None = None) -> None:
        self.policy = policy or InputPolicy()
        self.frames = 0
        self.accepted = 0
        self.duplicates = 0
        self.out_of_order = 0
        self.gaps = 0
        self.max_gap_ms = 0
        self.nan = dict.fromkeys(_FLOAT_FIELDS, 0)
        self.inf = dict.fromkeys(_FLOAT_FIELDS, 0)
        self.missing_ticks = 0
        self.present: set[str] = set()
        self.steps_ms: Counter = Counter()
        self.first_ms: int | None = None
        self.last_ms: int | None = None
        self.min_ms: int | None = None
        self.max_ms: int | None = None

    def check(self, frames: np.ndarray) -> Verdict:
        """Apply the policy to the next block of frames (see module docs)."""
        n = len(frames)
        t = frames["t_ms"].astype(np.int64)
        if n == 0:
            return Verdict(np.zeros(0, bool), np.zeros(0, bool), frames)
        self.frames += n
        if self.first_ms is None:
            self.first_ms = int(t[0])
            self.min_ms = self.max_ms = int(t[0])
        self.min_ms = min(self.min_ms, int(t.min()))
        self.last_ms = int(t[-1])
        prev = self.max_ms if self.accepted else None
        # The last accepted time before each tick is the running maximum of the earlier times.
        start = np.iinfo(np.int64).min if prev is None else prev
        running = np.maximum.accumulate(np.concatenate(([start], t)))[:-1]
        accept = t > running
        self.duplicates += int(np.count_nonzero(t == running))
        self.out_of_order += int(np.count_nonzero(t < running))
        self.max_ms = max(self.max_ms, int(t.max()))

        accepted_t = t[accept]
        steps = np.diff(np.concatenate(([prev], accepted_t)) if prev is not None else accepted_t)
        self.steps_ms.update(steps.tolist())
        is_gap = steps > self.policy.gap_ms
        self.gaps += int(np.count_nonzero(is_gap))
        if is_gap.any():
            self.max_gap_ms = max(self.max_gap_ms, int(steps[is_gap].max()))
        gap_after = np.zeros(n, dtype=bool)
        accepted_index = np.flatnonzero(accept)
        gap_after[accepted_index[len(accepted_index) - len(steps) :]] = is_gap

        clean = frames.copy()
        missing = np.zeros(n, dtype=bool)
        for name in _FLOAT_FIELDS:
            col = clean[name]
            finite = np.isfinite(col)
            if finite.all():
                self.present.add(name)
                continue
            nan = np.isnan(col)
            self.nan[name] += int(np.count_nonzero(nan))
            inf = ~finite & ~nan
            if inf.any():
                self.inf[name] += int(np.count_nonzero(inf))
                col[inf] = np.nan
            if name in self.present:
                missing |= ~finite
            elif finite.any():
                first = int(np.argmax(finite))
                missing[first:] |= ~finite[first:]
                self.present.add(name)
        missing = (missing | gap_after) & accept
        self.accepted += int(np.count_nonzero(accept))
        self.missing_ticks += int(np.count_nonzero(missing))
        return Verdict(accept, missing, clean)

    def tick_period_ms(self) -> float | None:
        """Median step between accepted frames, ms (None with fewer than two frames)."""
        total = sum(self.steps_ms.values())
        if total == 0:
            return None
        values = np.array(sorted(self.steps_ms))
        cumulative = np.cumsum([self.steps_ms[v] for v in values])

        def kth(k: int) -> float:  # k-th smallest step, 0-based
            return float(values[np.searchsorted(cumulative, k + 1)])

        return (kth((total - 1) // 2) + kth(total // 2)) / 2

    def summary(self) -> dict:
        """Counts for ``info`` and the replay record (JSON-ready)."""
        return {
            "frames": self.frames,
            "accepted": self.accepted,
            "duplicate_timestamps": self.duplicates,
            "out_of_order_timestamps": self.out_of_order,
            "gaps": self.gaps,
            "max_gap_ms": self.max_gap_ms if self.gaps else None,
            "gap_threshold_ms": self.policy.gap_ms,
            "ticks_flagged_input_missing": self.missing_ticks,
            "nan_readings": {k: v for k, v in self.nan.items() if v},
            "inf_readings": {k: v for k, v in self.inf.items() if v},
            "empty_fields": [k for k in _FLOAT_FIELDS if k not in self.present],
        }
