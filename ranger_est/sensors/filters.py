"""Firmware digital filters: Butterworth low-pass designed at the loop rate.

Design by :func:`scipy.signal.butter`; evaluation one sample at a time by :func:`df2t_step`, the
transposed direct form II in the operation order of scipy's ``lfilter`` C loop, so a series
filtered tick by tick equals ``scipy.signal.lfilter`` on the whole series bit for bit (tested).
The firmware state is primed at the steady state of its first input (assumption: no start-up
transient), ``zi = lfilter_zi(b, a) * x[0]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal
from numba.extending import register_jitable


@dataclass(frozen=True)
class DigitalFilter:
    """A recursive filter ``y[k] = sum b[i] x[k-i] - sum_{i>=1} a[i] y[k-i]`` (a[0] = 1).

    Attributes
    ----------
    b, a : tuple of float
        Numerator and denominator, length order + 1.
    zi_unit : tuple of float
        Transposed-direct-form-II state of the steady state for a constant unit input.
    """

    b: tuple[float, ...]
    a: tuple[float, ...]
    zi_unit: tuple[float, ...]

    @classmethod
    def butterworth(cls, order: int, cutoff_hz: float, rate_hz: float) -> DigitalFilter:
        """Low-pass Butterworth of ``order`` with ``cutoff_hz`` at sampling rate ``rate_hz``.

        :func:`scipy.signal.butter` (bilinear transform with pre-warped cut-off), normalised so
        that a[0] = 1.
        """
        if not 0.0 < cutoff_hz < rate_hz / 2.0:
            raise ValueError(
                f"filter cut-off {cutoff_hz} Hz must lie between 0 and the Nyquist rate "
                f"{rate_hz / 2.0} Hz"
            )
        b, a = scipy.signal.butter(order, cutoff_hz, btype="low", fs=rate_hz)
        b, a = b / a[0], a / a[0]
        zi = scipy.signal.lfilter_zi(b, a)
        return cls(tuple(map(float, b)), tuple(map(float, a)), tuple(map(float, zi)))

    @property
    def order(self) -> int:
        return len(self.a) - 1

    def noise_gain(self, n_taps: int = 1 << 16) -> float:
        """sqrt(sum h[k]^2) of the impulse response: output / input standard deviation for
        white input."""
        impulse = np.zeros(n_taps)
        impulse[0] = 1.0
        h = scipy.signal.lfilter(np.asarray(self.b), np.asarray(self.a), impulse)
        return float(np.sqrt(np.sum(h * h)))

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Filter a whole series, primed with the steady state of ``x[0]`` (scipy ``lfilter``)."""
        x = np.asarray(x, dtype=float)
        if x.size == 0:
            return x.copy()
        y, _ = scipy.signal.lfilter(np.asarray(self.b), np.asarray(self.a), x,
                                    zi=np.asarray(self.zi_unit) * x[0])
        return y


#: Rows of the packed coefficient array ``coefficients[kind, row, i]`` used by :func:`df2t_step`.
ROW_B, ROW_A, ROW_ZI = 0, 1, 2


def pack_filters(designs) -> np.ndarray:
    """Stack designs of equal order into ``(len(designs), 3, order + 1)``: b, a, zi (zi padded)."""
    n = designs[0].order + 1
    out = np.zeros((len(designs), 3, n))
    for i, d in enumerate(designs):
        if d.order + 1 != n:
            raise ValueError("filters packed together must share one order")
        out[i, ROW_B], out[i, ROW_A], out[i, ROW_ZI, : n - 1] = d.b, d.a, d.zi_unit
    return out


@register_jitable(inline="always")
def df2t_channels(coefficients, ki, kind_base, active_base, z, buf, x_base, y_base, prime):
    """One sample of every filter channel (transposed direct form II), in place.

    Channel c (a row of ``z``) is active if ``ki[active_base + c]`` is 1; it runs filter kind
    ``ki[kind_base + c]`` (``coefficients[kind]`` holds b, a, zi) on input ``buf[x_base + c]``
    and writes its output to ``buf[y_base + c]``. With ``prime`` the state is first set to the
    steady state of the input. Per channel, in the operation order of scipy's ``lfilter``:

        y = z0 + b0 x;  z_i = z_{i+1} + x b_{i+1} - y a_{i+1};  z_last = x b_n - y a_n
    """
    n = z.shape[1]
    for c in range(z.shape[0]):
        if ki[active_base + c] == 1:
            kind = ki[kind_base + c]
            x = buf[x_base + c]
            if prime:
                for i in range(n):
                    z[c, i] = coefficients[kind, ROW_ZI, i] * x
            y = z[c, 0] + coefficients[kind, ROW_B, 0] * x
            for i in range(n - 1):
                z[c, i] = z[c, i + 1] + x * coefficients[kind, ROW_B, i + 1] - y * coefficients[kind, ROW_A, i + 1]
            z[c, n - 1] = x * coefficients[kind, ROW_B, n] - y * coefficients[kind, ROW_A, n]
            buf[y_base + c] = y
