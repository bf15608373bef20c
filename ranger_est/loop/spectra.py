"""Spectral metrics of the hip torque of a trial: the "rapid oscillation" of Section 6."""

from __future__ import annotations

import math

import numpy as np

#: Lower edge of the "shaking" band of the torque, Hz (assumption: 5 Hz, eight times the 0.6 Hz
#: swing mode and above the closed loop's fastest poles, 3.3 rad/s).
SHAKE_BAND_HZ = 5.0


def band_rms(signal: np.ndarray, dt_s: float, min_hz: float) -> float:
    """RMS of the content of ``signal`` at and above ``min_hz`` (FFT of the whole series)."""
    x = np.asarray(signal, dtype=float)
    if x.size < 2:
        return math.nan
    spectrum = np.fft.rfft(x)
    spectrum[np.fft.rfftfreq(x.size, dt_s) < min_hz] = 0.0
    return float(np.sqrt(np.mean(np.fft.irfft(spectrum, x.size) ** 2)))


def dominant_frequency_hz(signal: np.ndarray, dt_s: float, min_hz: float = 0.2) -> float:
    """Frequency of the largest periodogram peak above ``min_hz`` of a mean-removed series, Hz.

    NaN for a series shorter than 1 s or without variation.
    """
    x = np.asarray(signal, dtype=float)
    if x.size * dt_s < 1.0:
        return math.nan
    x = x - x.mean()
    if not np.any(x):
        return math.nan
    spectrum = np.abs(np.fft.rfft(x * np.hanning(x.size))) ** 2
    freqs = np.fft.rfftfreq(x.size, dt_s)
    band = freqs >= min_hz
    return float(freqs[band][np.argmax(spectrum[band])])
