"""Readings that cannot be right for the robot a log declares, counted per frame field.

A log names its robot by hardware profile (``notes.hardware`` of its metadata; a log that names
none is the paper's robot, :data:`~ranger_est.sensors.profiles.DEFAULT_PROFILE`). The profile's
:class:`~ranger_est.sensors.profiles.PlausibleRanges` bound what a working robot can read:

=============================================== =========================================
frame field                                     checked as
=============================================== =========================================
``hip_counts``                                  phi, rad, from the unwrapped counter
``ankle_outer_counts``, ``ankle_inner_counts``  psi, rad, from the unwrapped counters
``contact_outer_raw``, ``contact_inner_raw``    pair sum, sensor units
``gyro_*_adc``, ``gyro_*_filtered``             leg rate, rad/s, with the nominal zero code
=============================================== =========================================

Counters are unwrapped from their first reading on (:func:`~ranger_est.sensors.encoder.unwrap_counts`
across blocks), so an angle that is already past a wrap at the first reading is read modulo the
counter's span. Implausible readings are counted, never changed or dropped: ``dataset info``
and the DAQ import report them (``implausible_readings``).
"""

from __future__ import annotations

import numpy as np

from ..sensors.encoder import counts_to_rad
from ..sensors.gyro import gyro_codes_to_rate_rad_s
from ..sensors.profiles import DEFAULT_PROFILE, HardwareProfile, hardware_profile

_GYRO_FIELDS = ("gyro_outer_adc", "gyro_inner_adc", "gyro_outer_filtered", "gyro_inner_filtered")
_COUNTERS = {"hip_counts": "hip", "ankle_outer_counts": "ankle", "ankle_inner_counts": "ankle"}


def log_profile(metadata) -> tuple[HardwareProfile, bool]:
    """The hardware profile a log declares (``notes.hardware``), and whether it declared one.

    Raises :class:`~ranger_est.errors.ParameterError` naming an unknown profile.
    """
    name = None if metadata is None else metadata.notes.get("hardware")
    if name is None:
        return hardware_profile(DEFAULT_PROFILE), False
    return hardware_profile(name), True


class PlausibilityCounter:
    """Streaming count of implausible readings over consecutive blocks of frames.

    Parameters
    ----------
    profile : HardwareProfile
    """

    def __init__(self, profile: HardwareProfile) -> None:
        self.profile = profile
        r = profile.plausible
        n = profile.nominal
        self._checks = {
            "hip_counts": ("rad", r.hip_rad),
            "ankle_outer_counts": ("rad", r.ankle_rad),
            "ankle_inner_counts": ("rad", r.ankle_rad),
            "contact_outer_raw": ("sensor units", r.contact_sum_raw),
            "contact_inner_raw": ("sensor units", r.contact_sum_raw),
            **{f: ("rad/s", r.gyro_rad_s) for f in _GYRO_FIELDS},
        }
        self._encoders = {"hip": n.hip_encoder, "ankle": n.ankle_encoder}
        self._last_raw: dict[str, int] = {}
        self._offset: dict[str, int] = {}
        self.counts = dict.fromkeys(self._checks, 0)
        self.low: dict[str, float] = {}
        self.high: dict[str, float] = {}

    def _unwrapped(self, name: str, raw: np.ndarray) -> np.ndarray:
        """Counter readings unwrapped, continuing from the previous block."""
        enc = self._encoders[_COUNTERS[name]]
        half, full = 1 << (enc.counter_bits - 1), 1 << enc.counter_bits
        raw = raw.astype(np.int64)
        if name in self._last_raw:
            first_step = (int(raw[0]) - self._last_raw[name] + half) % full - half
            start = self._last_raw[name] + self._offset[name] + first_step
        else:
            start = int(raw[0])
        steps = (np.diff(raw) + half) % full - half
        out = np.concatenate([[start], start + np.cumsum(steps)])
        self._last_raw[name] = int(raw[-1])
        self._offset[name] = int(out[-1]) - int(raw[-1])
        return out

    def _physical(self, name: str, values: np.ndarray) -> np.ndarray:
        if name in _COUNTERS:
            return counts_to_rad(self._unwrapped(name, values), self._encoders[_COUNTERS[name]])
        if name in _GYRO_FIELDS:
            return np.asarray(gyro_codes_to_rate_rad_s(values, self.profile.nominal.gyro), dtype=float)
        return values

    def add(self, frames: np.ndarray) -> None:
        """Count the implausible readings of a block of frames (NaN and inf are not readings)."""
        for name, (_, (lo, hi)) in self._checks.items():
            column = frames[name]
            finite = np.isfinite(column)
            if not finite.any():
                continue
            values = self._physical(name, column[finite])
            bad = values[(values < lo) | (values > hi)]
            if bad.size:
                self.counts[name] += int(bad.size)
                self.low[name] = min(self.low.get(name, np.inf), float(bad.min()))
                self.high[name] = max(self.high.get(name, -np.inf), float(bad.max()))

    def summary(self) -> dict:
        """Per field with implausible readings: count, their min and max, the plausible range, unit."""
        return {
            name: {
                "count": self.counts[name],
                "min": self.low[name],
                "max": self.high[name],
                "plausible": list(self._checks[name][1]),
                "unit": self._checks[name][0],
            }
            for name in self._checks
            if self.counts[name]
        }
