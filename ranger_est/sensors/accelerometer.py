"""Accelerometer on the outer legs: specific force at its mounting point to ADC code (C-1.1.1).

Geometry (model convention, world x forward, y up). The outer legs' unit axis from foot to hip
is u = (-sin th, cos th); the across-leg axis e_x = (cos th, sin th) points forward when
upright. The sensor sits on the axis at distance d from the foot, i.e. r = l - d below the hip:

    p = hip - r u
    a_p = a_hip + r th_ddot e_x + r th_dot^2 u          (tangential and centripetal terms)
    f = a_p - g_vec = a_p + (0, g)                        (specific force; at rest it is +g up)
    f_z = f . u   = a_hip . u   + r th_dot^2 + g cos th
    f_x = f . e_x = a_hip . e_x + r th_ddot  + g sin th

For a leg pinned at its foot (a_hip = -l th_ddot e_x - l th_dot^2 u) these reduce to
f_z = g cos th - d th_dot^2 and f_x = g sin th - d th_ddot. A mounting misalignment delta
rotates the sensing axes by delta (CCW +) in the sagittal plane.

Near upright Z carries tilt only at second order (cos th = 1 - th^2 / 2) and X at first order
(sin th = th); ``docs/sensors.md`` quantifies both against the noise and the balance motion.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from .adc import adc_code, clip
from .parameters import AccelerometerNominal


@register_jitable
def specific_force(theta, theta_dot, theta_ddot, hip_x_ddot, hip_y_ddot, below_hip_m, gravity):
    """True specific force along the leg (Z) and across it (X) at the mounting point, m/s^2.

    Parameters
    ----------
    theta, theta_dot, theta_ddot : float
        Outer-leg angle from vertical (CCW +), rad, and its rate and acceleration.
    hip_x_ddot, hip_y_ddot : float
        Hip acceleration in the world frame, m/s^2.
    below_hip_m : float
        r = leg length - distance of the sensor from the foot, m.
    gravity : float
        g, m/s^2.

    Returns
    -------
    f_z, f_x : float
        Specific force along u (foot to hip) and along e_x, m/s^2 (module docstring).
    """
    s = math.sin(theta)
    c = math.cos(theta)
    f_z = (c * hip_y_ddot - s * hip_x_ddot) + below_hip_m * (theta_dot * theta_dot) + gravity * c
    f_x = (c * hip_x_ddot + s * hip_y_ddot) + below_hip_m * theta_ddot + gravity * s
    return f_z, f_x


@register_jitable
def misaligned(f_z, f_x, cos_delta, sin_delta):
    """Specific force along sensing axes rotated by delta (CCW +) from (u, e_x).

    The Z sensing axis is cos(delta) u - sin(delta) e_x and the X axis cos(delta) e_x +
    sin(delta) u.
    """
    return cos_delta * f_z - sin_delta * f_x, cos_delta * f_x + sin_delta * f_z


@register_jitable
def accel_code(force_m_s2, bias_m_s2, white_m_s2, gain_error,
               zero_v, volts_per_m_s2, range_m_s2, lsb_v, max_code):
    """ADC code of one axis: gain error, bias and noise, saturation, nominal transduction."""
    measured = (1.0 + gain_error) * force_m_s2 + bias_m_s2 + white_m_s2
    limited = clip(measured, -range_m_s2, range_m_s2)
    return adc_code(zero_v + volts_per_m_s2 * limited, lsb_v, max_code)


def accel_codes_to_specific_force(codes, nominal: AccelerometerNominal, zero_code=None):
    """Convert accelerometer ADC codes to specific force along the axis, m/s^2.

    Parameters
    ----------
    codes : array or float
        Raw or filtered codes of one axis.
    nominal : AccelerometerNominal
        Datasheet constants (never the true ones).
    zero_code : float, optional
        The estimator's 0 g code (e.g. from a calibration at a known orientation, C-1.1.1).
        Default: the nominal 0 g code.

    Returns
    -------
    f_m_s2 : array or float
        ``(codes - zero_code) / codes_per_m_s2``; Z reads about +g at rest upright.
    """
    zero = nominal.zero_code if zero_code is None else zero_code
    return (np.asarray(codes, dtype=float) - zero) / nominal.codes_per_m_s2


def small_tilt_sensitivity(theta_rad, nominal: AccelerometerNominal):
    """First-order sensitivity of each axis's gravity term to tilt, m/s^2 per rad.

    d(g cos th)/d th = -g sin th for Z (zero at upright) and d(g sin th)/d th = g cos th for X.

    Returns
    -------
    dz, dx : array or float
    """
    g = nominal.gravity_m_s2
    return -g * np.sin(theta_rad), g * np.cos(theta_rad)
