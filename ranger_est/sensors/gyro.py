"""Rate gyro: in-plane leg rate to ADC code, and the nominal conversion back to rad/s (C-1.1.2).

Chain (one gyro, model convention CCW + throughout):

    measured = (1 + gain_error) * omega + bias(t) + white(t) + cross_axis * omega_out_of_plane(t)
    measured limited to +-range                        (the sensor saturates)
    V = zero_v + mounting_sign * sensitivity * measured (nominal datasheet transduction; the true
                                                        unit's deviation is in gain_error/bias)
    code = ADC(V); filtered = firmware Butterworth(code)

``bias(t)`` is a random walk started at the turn-on offset (see
:class:`~ranger_est.sensors.parameters.GyroImperfections`). The nominal conversion
:func:`gyro_codes_to_rate_rad_s` maps codes (raw or filtered) back to model-convention rad/s with
the nominal transduction and a zero code the estimator supplies (its own calibration at rest);
it is the only place that knows the gyro's sign and scale. The legacy estimator's
AngleRateGyro* ("positive as the leg moves back", C-2.1.2) is the negative of this.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from .adc import adc_code, clip
from .parameters import GyroNominal


@register_jitable
def gyro_code(omega_rad_s, bias_rad_s, white_rad_s, pickup_rad_s, gain_error,
              zero_v, volts_per_rad_s, range_rad_s, lsb_v, max_code):
    """ADC code of one gyro sample (per-tick model, scalar).

    Parameters
    ----------
    omega_rad_s : float
        True in-plane rate of the leg pair, rad/s, CCW +.
    bias_rad_s, white_rad_s, pickup_rad_s : float
        Bias, white noise and cross-axis pick-up this tick, rad/s.
    gain_error : float
        Relative sensitivity error of this unit.
    zero_v, volts_per_rad_s, range_rad_s, lsb_v, max_code : float
        Nominal null voltage, signed transduction (mounting_sign x sensitivity), range, ADC LSB
        and largest code.
    """
    measured = (1.0 + gain_error) * omega_rad_s + bias_rad_s + white_rad_s + pickup_rad_s
    limited = clip(measured, -range_rad_s, range_rad_s)
    return adc_code(zero_v + volts_per_rad_s * limited, lsb_v, max_code)


def gyro_codes_to_rate_rad_s(codes, nominal: GyroNominal, zero_code=None):
    """Convert gyro ADC codes to angular rate, rad/s, model convention (CCW +).

    Parameters
    ----------
    codes : array or float
        Raw or firmware-filtered gyro codes from a frame.
    nominal : GyroNominal
        Datasheet constants (never the true ones).
    zero_code : float or array, optional
        The estimator's zero-rate code, e.g. the average of the codes at rest (GyroZero,
        C-1.1.2). Default: the nominal zero code.

    Returns
    -------
    rate_rad_s : array or float
        ``mounting_sign * (codes - zero_code) / codes_per_rad_s``.
    """
    zero = nominal.zero_code if zero_code is None else zero_code
    return nominal.mounting_sign * (np.asarray(codes, dtype=float) - zero) / nominal.codes_per_rad_s
