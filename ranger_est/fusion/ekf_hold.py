"""The EKF held in cal_gyros, at rest, and released: the per-tick pieces of :mod:`.ekf_kernel`.

While the operator holds the robot for the gyro calibration (robot mode ``cal_gyros``) the filter
keeps running on a held-still model (:func:`hold_predict`, :func:`hold_measurements`); at rest
outside a hold the rest detector's zero-rate updates apply (:func:`at_rest`, :mod:`.rest`); at
the release the calibration's mean gyro rates, or a calibration from a log, become the gyro
offsets (:func:`apply_gyro_calibration`, :func:`calibrated_offsets`). numba-compilable, called by
the compiled tick and by the filterpy reference path (:mod:`.ekf`) alike.
"""

from __future__ import annotations

import math

from numba.extending import register_jitable

from . import frontend as fe
from .ekf_memory import (
    CFG_DT_S,
    CFG_PRIOR_MEAN,
    CFG_PRIOR_SD,
    CFG_Q_BIAS_INNER,
    CFG_Q_BIAS_OUTER,
    CFG_REST,
    PRIOR_STATES,
    S_REST,
)
from .ekf_models import (
    DYNAMIC,
    KINEMATIC,
    N_STATE,
    Q_HIP_VAR,
    X_BIAS_INNER,
    X_BIAS_OUTER,
    X_PHI_DOT,
    X_THETA_DOT,
    predict,
    process_noise,
    transition,
)
from .rest import N_REST, N_REST_SETTINGS, RC_ZERO_RATE_STD, rest_update, zero_rate_update


@register_jitable
def at_rest(z, S, cfg, x, P, column):
    """The rest detector on this tick's readings and, at rest, the zero-rate updates of
    theta_dot and phi_dot (:mod:`.rest`), in place; ``column`` (N_STATE,) is scratch."""
    R = S[S_REST:S_REST + N_REST]
    rc = cfg[CFG_REST:CFG_REST + N_REST_SETTINGS]
    if rest_update(R, rc, z):
        variance = rc[RC_ZERO_RATE_STD] ** 2
        zero_rate_update(x, P, X_THETA_DOT, variance, column)
        zero_rate_update(x, P, X_PHI_DOT, variance, column)


@register_jitable
def hold_predict(x, P, dt, Rb, N, F, Q, xn, T, A):
    """Prediction over a tick held in cal_gyros, in place: the operator holds the robot still,
    so the pendulum's dynamics do not apply. The kinematic transition (angles integrate the
    rates; no gravity, no torque) with the model-error acceleration density on both angles
    (``accel_model_density``: the hand is not perfectly still), whatever the process model;
    :func:`hold_measurements` then holds the rates at zero. ``F``, ``Q``, ``T`` (N_STATE,
    N_STATE), ``xn`` (N_STATE,) and ``A`` (4, N_DYNAMIC) are scratch; ``F`` is left holding the
    transition (the smoother's record)."""
    process_noise(dt, DYNAMIC, N, Q, N[Q_HIP_VAR])
    transition(x, 0.0, dt, KINEMATIC, Rb, N, xn, F, A)
    for i in range(N_STATE):
        x[i] = xn[i]
    predict(P, F, Q, T)


@register_jitable
def hold_measurements(x, P, cfg, column):
    """Held still: theta_dot = 0 and phi_dot = 0 as measurements (the zero-rate
    pseudo-measurements of :mod:`.rest`, ``rest_zero_rate_std_rad_s``), in place, after the
    tick's joint update. ``column`` (N_STATE,) is scratch."""
    variance = cfg[CFG_REST + RC_ZERO_RATE_STD] ** 2
    zero_rate_update(x, P, X_THETA_DOT, variance, column)
    zero_rate_update(x, P, X_PHI_DOT, variance, column)


@register_jitable
def calibrated_offsets(x, P, G, cfg):
    """The gyro bias states at a calibration's offsets (``CFG_PRIOR_*``, absolute rad/s) minus
    the at-rest mean, with the calibration's variance and no correlation; in place."""
    for i in range(2):
        mean = cfg[CFG_PRIOR_MEAN + i]
        if not math.isnan(mean):
            s = PRIOR_STATES[i]
            x[s] = mean - G[fe.G_MEAN_OUTER + i]
            for j in range(N_STATE):
                P[s, j] = 0.0
                P[j, s] = 0.0
            P[s, s] = cfg[CFG_PRIOR_SD + i] ** 2


@register_jitable
def apply_gyro_calibration(x, P, G, cfg, column):
    """The end of a hold: the calibration's mean gyro rates are a measurement of the offsets.

    The residual bias states are taken relative to the calibration's offsets (the gyro rows
    subtract them, :func:`.ekf_update.measurements`); the calibration measures each residual
    as zero with the variance of :func:`initialize`'s bias prior (the standard error of the
    mean plus the bias wander over the window). A scalar update per gyro, in place; none
    without two calibration samples. ``column`` (N_STATE,) is scratch.

    A calibration from a log (``CFG_PRIOR_*``) already holds what the hold says about the offsets
    at the release (and what the rest of the log says): its offsets replace the bias states'
    estimate instead, relative to the calibration's mean, uncorrelated with the rest.
    """
    if not math.isnan(cfg[CFG_PRIOR_MEAN]) or not math.isnan(cfg[CFG_PRIOR_MEAN + 1]):
        calibrated_offsets(x, P, G, cfg)
        return
    n_cal = G[fe.G_COUNT]
    if n_cal < 2.0:
        return
    window = n_cal * cfg[CFG_DT_S]
    zero_rate_update(x, P, X_BIAS_OUTER, fe.calibration_standard_error(G, 0) ** 2
                     + cfg[CFG_Q_BIAS_OUTER] * window / 3.0, column)
    zero_rate_update(x, P, X_BIAS_INNER, fe.calibration_standard_error(G, 1) ** 2
                     + cfg[CFG_Q_BIAS_INNER] * window / 3.0, column)

