"""Logs too sparse for an estimator, and what such a log still shows.

Some telemetry holds a snapshot of every channel about once a second. An estimator cannot follow
the robot on readings that far apart (:func:`ranger_est.fusion.inputs.max_input_interval_ms`), so
``replay`` and ``bench --log`` compare, per estimator, the median interval between the readings
of each frame field it uses (``input_fields``) with that limit, and say when the log is too
sparse instead of scoring numbers that mean nothing. What a sparse log does show is reported
from the readings themselves:

* **contacts**: per leg pair, the readings of its contact (the ``contact_*`` bit when the log
  has it, else the pair sum above the nominal threshold) and the fraction of them loaded;
* **steps**: heel-strikes, a leg pair's contact going from unloaded to loaded between two of its
  readings (both pairs counted). A step whose stance or swing falls between two readings is not
  seen, so this is a lower bound when the contact interval is longer than the shortest phase;
* **the robot's own estimates**: the telemetry's ``EST_*`` extra channels (the firmware's
  estimator: ``EST_STATE_TH0`` the outer legs' angle, ...): readings, median interval, first,
  last, minimum, maximum and mean.
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from ..fusion.inputs import input_fields, max_input_interval_ms
from ..records import FRESH_FIELDS, new_readings
from .topics import EXTRA_PREFIX

#: Prefix of the telemetry channels that carry the robot's own estimator outputs.
ROBOT_ESTIMATE_PREFIX = "EST_"

_FLOAT_FIELDS = FRESH_FIELDS


def _median_of(counter: Counter) -> float | None:
    total = sum(counter.values())
    if total == 0:
        return None
    values = np.array(sorted(counter))
    cumulative = np.cumsum([counter[v] for v in values])

    def kth(k: int) -> float:
        return float(values[np.searchsorted(cumulative, k + 1)])

    return (kth((total - 1) // 2) + kth(total // 2)) / 2


class ReadingIntervals:
    """Streaming intervals between the new readings of every frame field (fresh bit set and
    finite, :func:`ranger_est.records.new_readings`; a held value is no reading), and the
    contacts.

    Parameters
    ----------
    contact_threshold_raw : float
        Pair sum above which a foot counts as loaded when a frame has no contact bit
        (the nominal threshold, hardware facts: 850).
    """

    def __init__(self, contact_threshold_raw: float) -> None:
        self.threshold = contact_threshold_raw
        self.last_ms: dict[str, int] = {}
        self.intervals: dict[str, Counter] = {f: Counter() for f in _FLOAT_FIELDS}
        self.readings = dict.fromkeys(_FLOAT_FIELDS, 0)
        self._bit = {"outer": _LegContacts(), "inner": _LegContacts()}
        self._raw = {"outer": _LegContacts(), "inner": _LegContacts()}

    def add(self, frames: np.ndarray) -> None:
        """Add a block of accepted frames (time order)."""
        t = frames["t_ms"].astype(np.int64)
        for name in _FLOAT_FIELDS:
            finite = new_readings(frames, name)
            if not finite.any():
                continue
            times = t[finite]
            if name in self.last_ms:
                times_with_last = np.concatenate(([self.last_ms[name]], times))
            else:
                times_with_last = times
            self.intervals[name].update(np.diff(times_with_last).tolist())
            self.readings[name] += int(times.size)
            self.last_ms[name] = int(times[-1])
        for leg in ("outer", "inner"):
            bit, raw = f"contact_{leg}", f"contact_{leg}_raw"
            self._bit[leg].add(frames[bit][new_readings(frames, bit)] > 0.5)
            self._raw[leg].add(frames[raw][new_readings(frames, raw)] > self.threshold)

    def median_ms(self, name: str) -> float | None:
        """Median interval between readings of a frame field, ms (None below two readings)."""
        return _median_of(self.intervals[name])

    def contacts(self) -> dict:
        """Per leg pair: readings, loaded fraction, heel-strikes and the channel they come from
        (``contact_*``, the firmware's filtered and thresholded sum, when the log has it; else
        the raw pair sum, whose two halves may come from different readings); ``steps``: the
        heel-strikes of both pairs."""
        out = {}
        for leg in ("outer", "inner"):
            use_bit = self._bit[leg].readings > 0
            chosen = self._bit[leg] if use_bit else self._raw[leg]
            out[leg] = {**chosen.summary(), "source": f"contact_{leg}" + ("" if use_bit else "_raw")}
        out["steps"] = out["outer"]["heel_strikes"] + out["inner"]["heel_strikes"]
        return out


class _LegContacts:
    def __init__(self) -> None:
        self.readings = 0
        self.loaded = 0
        self.strikes = 0
        self.last: bool | None = None

    def add(self, loaded: np.ndarray) -> None:
        if loaded.size == 0:
            return
        states = loaded if self.last is None else np.concatenate(([self.last], loaded))
        self.strikes += int(np.count_nonzero(states[1:] & ~states[:-1]))
        self.readings += int(loaded.size)
        self.loaded += int(np.count_nonzero(loaded))
        self.last = bool(loaded[-1])

    def summary(self) -> dict:
        return {
            "readings": self.readings,
            "loaded_fraction": self.loaded / self.readings if self.readings else None,
            "heel_strikes": self.strikes,
        }


def sparsity(estimators: dict, intervals: ReadingIntervals, robot=None) -> dict[str, dict]:
    """Per estimator: whether the log is too sparse for it, and why.

    Parameters
    ----------
    estimators : dict
        Name -> estimator instance (its ``input_fields`` are read).
    intervals : ReadingIntervals
        Of the whole log.
    robot : RobotParameters, optional
        The nominal model that sets the limit (:func:`max_input_interval_ms`).

    Returns
    -------
    dict
        Name -> ``too_sparse`` (bool), ``limit_ms``, ``median_interval_ms`` (field -> ms, for
        the fields it uses that the log has), ``too_sparse_fields`` (those over the limit),
        ``absent_fields`` (used fields the log never reads) and ``reason`` (one line, or None).
    """
    limit = max_input_interval_ms(robot)
    out = {}
    for name, model in estimators.items():
        fields = input_fields(model)
        medians = {f: intervals.median_ms(f) for f in fields if intervals.readings[f]}
        slow = {f: ms for f, ms in medians.items() if ms is not None and ms > limit}
        absent = [f for f in fields if not intervals.readings[f]]
        reason = None
        if slow:
            reason = (f"too sparse for {name}: " + ", ".join(f"{f} every {ms:.0f} ms" for f, ms in slow.items())
                      + f" (median intervals); {name} needs each at least every {limit:.0f} ms "
                      "(the robot's fall time constant)")
        out[name] = {
            "too_sparse": bool(slow),
            "limit_ms": limit,
            "median_interval_ms": medians,
            "too_sparse_fields": sorted(slow),
            "absent_fields": absent,
            "reason": reason,
        }
    return out


class RobotEstimates:
    """Summary of the telemetry's ``EST_*`` extra channels (the robot's own estimator)."""

    def __init__(self) -> None:
        self._values: dict[str, list[float]] = {}
        self._times: dict[str, list[int]] = {}

    @staticmethod
    def wants(topic: str) -> bool:
        """Whether an extra topic is one of the robot's estimate channels."""
        return topic.startswith(EXTRA_PREFIX + ROBOT_ESTIMATE_PREFIX)

    def add(self, topic: str, t_ms: int, value: float) -> None:
        name = topic[len(EXTRA_PREFIX):]
        self._values.setdefault(name, []).append(value)
        self._times.setdefault(name, []).append(t_ms)

    def summary(self) -> dict[str, dict]:
        """Per channel: readings, median interval (ms), first, last, min, max, mean (as logged)."""
        out = {}
        for name in sorted(self._values):
            v = np.array(self._values[name])
            t = np.sort(np.array(self._times[name]))
            finite = v[np.isfinite(v)]
            out[name] = {
                "readings": int(v.size),
                "median_interval_ms": float(np.median(np.diff(t))) if t.size > 1 else None,
                "first": float(v[0]),
                "last": float(v[-1]),
                "min": float(finite.min()) if finite.size else None,
                "max": float(finite.max()) if finite.size else None,
                "mean": float(finite.mean()) if finite.size else None,
            }
        return out
