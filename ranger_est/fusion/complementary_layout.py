"""The complementary filter's arrays and prefilter: constants ``P``, state ``S``, the reference
prefilter channels, and the per-update gains of its PI loops.

The per-tick logic is :mod:`.complementary_kernel`; the absolute references' updates
:mod:`.complementary_references`.
"""

from __future__ import annotations

import math

from numba.extending import register_jitable

from ..records import ROBOT_MODES
from .rest import N_REST, N_REST_SETTINGS

MODE_STANDBY = ROBOT_MODES["standby"]
MODE_CAL_GYROS = ROBOT_MODES["cal_gyros"]
MODE_WALK = ROBOT_MODES["walk"]
MODE_BALANCE = ROBOT_MODES["balance"]
N_MODES = len(ROBOT_MODES)
STANCE_OUTER, STANCE_INNER = 0, 1

# ---------------------------------------------------------------------------------------------
# Constants (slots of P)
# ---------------------------------------------------------------------------------------------
(P_DT_S, P_GRAVITY, P_BELOW_HIP_M, P_STANCE_LENGTH_M,
 P_ACC_KP, P_ACC_KB, P_PEND_KP, P_PEND_KB, P_HIP_KP, P_HIP_KB,
 P_DS_OMEGA, P_ZETA,
 P_USE_X, P_USE_Z, P_Z_FLOOR, P_USE_PEND, P_USE_DS, P_CAL_ACCEL,
 P_ACC_GATE, P_FORCE_TOL, P_PEND_GATE, P_DS_GATE, P_DS_MAX_INTERVAL_MS,
 P_DS_SETTLE_MS, P_DS_WINDOW_MS,
 P_HALF_BACKLASH_HIP, P_HALF_BACKLASH_ANKLE, P_ANKLE_COMPLIANCE,
 P_CONTACT_THRESHOLD, P_BALANCE_REF, P_DEFAULT_MODE, P_RATE_SOURCE, P_USED_MASK,
 P_TORQUE_LIMIT, P_ACCEL_WALKING,
 P_GAIN_TRACKING, P_GAIN_FRACTION, P_GAIN_MIN_ROTATION, P_GAIN_TAU_S, P_GAIN_RATE_FLOOR, P_GAIN_LIMIT,
 P_REACQUIRE_MS, P_X_OFFSET_TAU_S, P_DS_REPEAT_MS, P_FRICTION_NM, P_FRICTION_RATIO, P_FRICTION_RATE,
 P_M22, P_LB, P_GB,
 P_L1, P_L2, P_SOLE_R, P_HEEL, P_TOE,
 P_USE_MOMENTUM, P_C0, P_GA, P_MOM_KP, P_MOM_KB) = range(60)
#: The rest detector's settings (:func:`ranger_est.fusion.rest.rest_update`) from P_REST on.
P_REST = 60
N_PARAMS = P_REST + N_REST_SETTINGS

# ---------------------------------------------------------------------------------------------
# Filter state (slots of S)
# ---------------------------------------------------------------------------------------------
(S_THETA, S_BIAS_OUTER, S_PHI, S_BIAS_INNER,
 S_INIT, S_STANCE, S_PREV_MODE, S_PRIMED,
 S_HELD_W_OUTER, S_HELD_W_INNER, S_HELD_FZ, S_HELD_FX, S_HELD_TORQUE, S_HELD_PHI,
 S_PREV_YW_OUTER, S_PREV_YW_INNER,
 S_OFFSET_Z, S_OFFSET_X, S_ACAL_N, S_ACAL_SUM_Z, S_ACAL_SUM_X,
 S_DS_ACTIVE, S_DS_DONE, S_DS_T0_MS, S_DS_N, S_DS_SUM, S_DS_HAVE_EVENT, S_DS_LAST_MS,
 S_DS_LAST_ERROR, S_GAIN_OUTER, S_GAIN_INNER, S_ROT_OUTER, S_POWER_INNER,
 S_ACC_OK_MS, S_PEND_OK_MS, S_X_TILT_OFFSET, S_PREV_T_MS) = range(37)
#: The rest detector's state (:data:`ranger_est.fusion.rest.N_REST`) from S_REST on.
S_REST = 37
N_STATE = S_REST + N_REST

# Rows of the prefilter coefficients FC: numerator b, denominator a (a[0] = 1), and the state of
# the steady state for a unit input (``sensors.filters.DigitalFilter``: b, a, zi_unit).
ROW_B, ROW_A, ROW_ZI = 0, 1, 2

# Prefilter channels (rows of F): gyro rates, accelerometer axes, hip torque, corrected phi, and
# the estimate theta itself (so that references and estimate see the same filter).
(F_W_OUTER, F_W_INNER, F_FZ, F_FX, F_TORQUE, F_PHI, F_THETA) = range(7)
N_CHANNELS = 7

#: Longest interval between two frames the gyros are integrated over, s: a longer one is a gap in
#: the log (nothing is known of the rate in it), integrated as this long (assumption: 1 s, as the
#: legacy estimator's loop grid, ``legacy_input.FILL_LIMIT_S``; five 2015 DAQ channel periods).
MAX_INTEGRATION_S = 1.0


@register_jitable
def integration_interval(t_ms, prev_t_ms, dt):
    """Time the gyros turn over at this frame, s: since the previous frame (a sparse log's frames
    are tens of ms apart), the nominal tick ``dt`` at the first frame or where the interval is
    the tick (to rounding: a dense log integrates exactly as at the loop rate), 0 where time
    stands or goes back, at most :data:`MAX_INTEGRATION_S`."""
    if math.isnan(prev_t_ms):
        return dt
    interval = (float(t_ms) - prev_t_ms) / 1000.0
    if abs(interval - dt) <= 1e-9:
        return dt
    return min(max(interval, 0.0), MAX_INTEGRATION_S)


@register_jitable
def prime(FC, F, channel, x):
    """Set prefilter ``channel`` to the steady state of a constant input ``x``."""
    for i in range(F.shape[1]):
        F[channel, i] = FC[ROW_ZI, i] * x


@register_jitable
def prefilter(FC, F, channel, x):
    """One sample of the prefilter on ``channel`` (transposed direct form II), returns y.

    ``y = z0 + b0 x;  z_i = z_{i+1} + b_{i+1} x - a_{i+1} y;  z_last = b_n x - a_n y``.
    """
    n = F.shape[1]
    y = F[channel, 0] + FC[ROW_B, 0] * x
    for i in range(n - 1):
        F[channel, i] = F[channel, i + 1] + FC[ROW_B, i + 1] * x - FC[ROW_A, i + 1] * y
    F[channel, n - 1] = FC[ROW_B, n] * x - FC[ROW_A, n] * y
    return y


@register_jitable
def pi_gains(omega_rad_s, zeta, interval_s):
    """Per-update gains of a second-order (PI) complementary loop updated every ``interval_s``.

    The loop is ``theta <- theta + T (omega_gyro - bias)`` then, with the innovation
    ``e = theta_ref - theta``, ``theta <- theta + K_theta e`` and ``bias <- bias - K_bias e``.
    Its error dynamics ``[e_theta, e_bias]`` have the transition matrix
    ``[[1 - K_theta, -T (1 - K_theta)], [K_bias, 1 - K_bias T]]`` (determinant ``1 - K_theta``,
    trace ``2 - K_theta - K_bias T``). The gains put its two poles at ``exp(s T)``, ``s`` the
    roots of ``s^2 + 2 zeta omega s + omega^2`` (the continuous PI loop ``k_p = 2 zeta omega``,
    ``k_i = omega^2``), exactly for any ``T``; for ``omega T << 1`` they tend to ``k_p T`` and
    ``k_i T``.

    Parameters
    ----------
    omega_rad_s : float
        Natural frequency of the error dynamics (the crossover), rad/s.
    zeta : float
        Damping ratio (> 0).
    interval_s : float
        Time between updates, s (> 0).

    Returns
    -------
    K_theta : float
        Fraction of the innovation added to the angle (dimensionless).
    K_bias : float
        Innovation-to-bias gain, (rad/s) per rad.
    """
    a = zeta * omega_rad_s * interval_s
    det = math.exp(-2.0 * a)
    if zeta < 1.0:
        trace = 2.0 * math.exp(-a) * math.cos(omega_rad_s * interval_s * math.sqrt(1.0 - zeta * zeta))
    else:
        trace = 2.0 * math.exp(-a) * math.cosh(omega_rad_s * interval_s * math.sqrt(zeta * zeta - 1.0))
    k_theta = 1.0 - det
    return k_theta, (1.0 + det - trace) / interval_s
