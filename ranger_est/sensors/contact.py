"""Foot-contact sensors: optical deflection per leg pair, filtered and thresholded (C-1.1.4).

Raw (pair sum) = unloaded + (loaded - unloaded) * load * gain / reference_load + noise, rounded
and limited to the sensor range; ``gain`` is 1 on the sole arc and ``heel_corner_gain`` when
the foot rests on its heel corner. The firmware low-passes the raw sum (10 Hz) and reports
contact while the filtered value exceeds the threshold (850). The heel/arc distinction reaches
the frames only through the smaller deflection on the heel corner: the hardware has no heel bit,
so an estimator must infer the contact geometry from the ankle angles (Appendix C-4).
"""

from __future__ import annotations

from numba.extending import register_jitable

from .adc import clip, round_half_up


@register_jitable
def contact_raw(load_n, heel_corner, white, unloaded_raw, raw_per_newton, heel_corner_gain, raw_max):
    """Raw pair-sum reading, sensor units (per-tick model, scalar).

    Parameters
    ----------
    load_n : float
        Normal ground force on the leg pair, N (negative or NaN reads as zero load).
    heel_corner : bool
        Whether the foot touches on its heel corner.
    white : float
        Noise, sensor units.
    unloaded_raw, raw_per_newton, heel_corner_gain, raw_max : float
        Sensor response (:class:`~ranger_est.sensors.parameters.ContactImperfections`).
    """
    load = load_n if load_n > 0.0 else 0.0
    gain = heel_corner_gain if heel_corner else 1.0
    return clip(round_half_up(unloaded_raw + raw_per_newton * (load * gain) + white), 0.0, raw_max)


@register_jitable
def contact_bit(filtered_raw, threshold_raw):
    """FootContact bit (1.0 / 0.0): the filtered raw value exceeds the threshold."""
    return 1.0 if filtered_raw > threshold_raw else 0.0
