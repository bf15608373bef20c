"""Quantization and saturation shared by the sensor models (scalar, numba-compatible).

The per-tick model functions of the sensor modules are plain Python functions registered with
:func:`numba.extending.register_jitable`: called from Python they run as ordinary Python (the
plain reference path); called from compiled code they are compiled inline (the fast path). Both
perform the same IEEE operations in the same order, so they agree bit for bit (tested).
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable


@register_jitable
def clip(x, lo, hi):
    """x limited to [lo, hi]; NaN passes through."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@register_jitable
def round_half_up(x):
    """floor(x + 1/2) as a float: the rounding used for codes, counts, PWM and timestamps."""
    return np.floor(x + 0.5)


@register_jitable
def adc_code(voltage_v, lsb_v, max_code):
    """Ideal ADC: code = floor(V / LSB + 1/2), limited to 0 .. max_code (float code).

    Code transitions sit at (k - 1/2) LSB, so a voltage of exactly k LSB reads k; inputs beyond
    the rails read the end codes.
    """
    return clip(round_half_up(voltage_v / lsb_v), 0.0, max_code)
