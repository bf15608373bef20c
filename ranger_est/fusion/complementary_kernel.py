"""The complementary filter's per-tick kernel, written once and run compiled (``step`` and ``run``).

:func:`tick` reads one raw frame through the shared front-end (:func:`.frontend.convert_tick`),
integrates the gyros and blends in the absolute references with second-order PI complementary
loops; it is registered with :func:`numba.extending.register_jitable`, so

* :func:`run_kernel` (compiled) loops it over a frame array: ``run``;
* :func:`step_kernel` (compiled) runs it on one frame: ``step``;

and both execute the same compiled code on the same state, so they give identical numbers
(tested). The equations, their derivation and the default gains are in
:mod:`ranger_est.fusion.complementary` and ``docs/fusion.md``.

State and constants are flat float arrays with named slots (the module constants below): ``P``
the constants, ``S`` the filter state, ``F`` the reference prefilter states (one row per
channel, transposed direct form II), ``FC`` the prefilter coefficients, ``G`` the front-end's at-rest gyro calibration, ``U`` the front-end's
counter unwrapping, ``Z`` the measurement vector of the tick.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from ..jit import kernel
from ..model import feet
from ..model.double_stance import solve_outer_resting
from ..records import ROBOT_MODES
from ..sensors.encoder import engage_sign
from . import frontend as fe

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
 P_L1, P_L2, P_SOLE_R, P_HEEL, P_TOE) = range(55)
N_PARAMS = 55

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
 S_ACC_OK_MS, S_PEND_OK_MS, S_X_TILT_OFFSET) = range(36)
N_STATE = 36

# Rows of the prefilter coefficients FC: numerator b, denominator a (a[0] = 1), and the state of
# the steady state for a unit input (``sensors.filters.DigitalFilter``: b, a, zi_unit).
ROW_B, ROW_A, ROW_ZI = 0, 1, 2

# Prefilter channels (rows of F): gyro rates, accelerometer axes, hip torque, corrected phi, and
# the estimate theta itself (so that references and estimate see the same filter).
(F_W_OUTER, F_W_INNER, F_FZ, F_FX, F_TORQUE, F_PHI, F_THETA) = range(7)
N_CHANNELS = 7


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


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


@register_jitable
def _held(x, S, slot):
    """A reading, or its last valid value if NaN."""
    if math.isnan(x):
        return S[slot]
    S[slot] = x
    return x


@register_jitable
def _loaded(raw, bit, threshold):
    """Whether a foot pair carries load: the raw deflection above the threshold, else the bit.

    The raw pair sum responds without the firmware's 10 Hz contact filter (touchdown is seen
    about 8 ms after it happens instead of 23 ms); the bit is the fallback where the raw
    reading is absent. Returns (loaded, missing).
    """
    if not math.isnan(raw):
        return raw > threshold, False
    if not math.isnan(bit):
        return bit > 0.5, False
    return False, True


@register_jitable
def _shift_theta_filter(F, FC, delta):
    """Add ``delta`` to the whole input history of the theta prefilter (unit DC gain)."""
    for i in range(F.shape[1]):
        F[F_THETA, i] += FC[ROW_ZI, i] * delta


@register_jitable
def _correct_theta(S, F, FC, delta):
    S[S_THETA] += delta
    _shift_theta_filter(F, FC, delta)


@register_jitable
def _reference_update(S, F, FC, err, k_theta, k_bias, gate, ok_slot, t_ms, reacquire_ms):
    """One PI update of theta and the outer bias from a per-tick reference's innovation.

    An innovation beyond ``gate`` is rejected, unless the reference has had none accepted for
    ``reacquire_ms`` (the estimate, not the reference, is then taken to be lost). Returns the
    change of theta and 1 if gated.
    """
    if abs(err) > gate and float(t_ms) - S[ok_slot] < reacquire_ms:
        return 0.0, 1
    _correct_theta(S, F, FC, k_theta * err)
    S[S_BIAS_OUTER] -= k_bias * err
    S[ok_slot] = float(t_ms)
    return k_theta * err, 0


@register_jitable
def _pose_theta(P, geo, both, loaded_o, loaded_i, phi, psi_o, psi_i):
    """Outer leg angle of a robot held still, rad, and whether it is known.

    Both feet down: the double-stance solution (the calibration pose of C-2.2.2, generalised);
    one foot down: that leg at the balance reference (the operator holds it balanced, Section 5);
    none: unknown.
    """
    if both:
        if not (math.isnan(phi) or math.isnan(psi_o) or math.isnan(psi_i)):
            theta, _, _, ok = solve_outer_resting(geo, phi, psi_o, psi_i)
            if ok:
                return theta, True
        return math.nan, False
    if loaded_o:
        return P[P_BALANCE_REF], True
    if loaded_i and not math.isnan(phi):
        return P[P_BALANCE_REF] - phi, True
    return math.nan, False


@register_jitable
def _limited_gain(gain, P):
    """A gain estimate kept within ``exp(+-P_GAIN_LIMIT)`` of nominal."""
    hi = math.exp(P[P_GAIN_LIMIT])
    return min(max(gain, 1.0 / hi), hi)


@register_jitable
def _close_double_stance(S, F, FC, P, t_ms):
    """End of a double-stance window: apply the averaged kinematic innovation as one update.

    The first event after a (re)start is a reset (the whole innovation, no bias change); later
    ones are PI updates with the gains of :func:`pi_gains` for the time since the last event.
    Returns (applied, gated).
    """
    S[S_DS_DONE] = 1.0
    if S[S_DS_N] <= 0.0:
        return 0, 0
    err = S[S_DS_SUM] / S[S_DS_N]
    S[S_DS_LAST_ERROR] = err
    interval_ms = float(t_ms) - S[S_DS_LAST_MS]
    if S[S_DS_HAVE_EVENT] == 0.0 or interval_ms > P[P_DS_MAX_INTERVAL_MS] or interval_ms <= 0.0:
        _correct_theta(S, F, FC, err)
    else:
        if abs(err) > P[P_DS_GATE]:
            return 0, 1
        k_theta, k_bias = pi_gains(P[P_DS_OMEGA], P[P_ZETA], interval_ms / 1000.0)
        _correct_theta(S, F, FC, k_theta * err)
        S[S_BIAS_OUTER] -= k_bias * err
        # Gain (C-3.3): a scale error delta turns the rotation R integrated since the last event
        # into an innovation -delta R; the bias's share alternates in sign with R from step to
        # step and averages out. Factor a fraction of err / R into the gain.
        rotation = S[S_ROT_OUTER]
        if P[P_GAIN_TRACKING] == 1.0 and abs(rotation) >= P[P_GAIN_MIN_ROTATION]:
            S[S_GAIN_OUTER] = _limited_gain(S[S_GAIN_OUTER] * math.exp(P[P_GAIN_FRACTION] * err / rotation), P)
    S[S_DS_HAVE_EVENT] = 1.0
    S[S_DS_LAST_MS] = float(t_ms)
    S[S_ROT_OUTER] = 0.0
    return 1, 0


# ---------------------------------------------------------------------------------------------
# One tick
# ---------------------------------------------------------------------------------------------


@register_jitable
def tick(frames, k, est, ke, P, C, U, S, F, FC, G, Z):
    """One loop tick on frame ``frames[k]``; writes the estimate record ``est[ke]``.

    Parameters
    ----------
    frames : structured array of records.FRAME_DTYPE; k : int
    est : structured array of fusion.base.ESTIMATE_DTYPE; ke : int
    P : (N_PARAMS,) constants; C : front-end constants (:func:`.frontend.pack_constants`)
    U, S, F, G : front-end unwrapping, filter state, prefilter states, gyro calibration
        (updated in place)
    FC : (3, order + 1) prefilter coefficients (rows ``ROW_B``, ``ROW_A``, ``ROW_ZI``)
    Z : (frontend.N_MEASUREMENTS,) work vector
    """
    fr = frames[k]
    fe.convert_tick(fr, C, U, Z)
    t_ms = fr["t_ms"]
    dt = P[P_DT_S]
    g = P[P_GRAVITY]
    geo = feet.FootGeometry(P[P_L1], P[P_L2], P[P_SOLE_R], P[P_HEEL], P[P_TOE])
    missing = 1 if (int(Z[fe.M_MISSING]) & int(P[P_USED_MASK])) != 0 else 0
    gated = 0
    reset = 0

    # Mode: the frame's, else the context's.
    mode = int(P[P_DEFAULT_MODE])
    mode_f = Z[fe.M_MODE]
    if not math.isnan(mode_f):
        candidate = int(mode_f)
        if 0 <= candidate < N_MODES and float(candidate) == mode_f:
            mode = candidate
    entry = float(mode) != S[S_PREV_MODE]

    # Readings; a NaN gyro holds its last value (the angle keeps integrating).
    w_o = _held(Z[fe.M_GYRO_OUTER], S, S_HELD_W_OUTER)
    w_i = _held(Z[fe.M_GYRO_INNER], S, S_HELD_W_INNER)
    fz_raw = Z[fe.M_ACCEL_Z]
    fx_raw = Z[fe.M_ACCEL_X]
    fz = _held(fz_raw, S, S_HELD_FZ)
    fx = _held(fx_raw, S, S_HELD_FX)
    torque_raw = Z[fe.M_TORQUE]
    torque = _held(torque_raw, S, S_HELD_TORQUE)
    torque = min(max(torque, -P[P_TORQUE_LIMIT]), P[P_TORQUE_LIMIT])
    # Torque that reaches the inner legs: the hip drive's friction opposes the joint's rate
    # (Coulomb plus a part proportional to the motor torque, hardware facts), sign smoothed.
    hip_rate = S[S_GAIN_INNER] * (w_i - S[S_BIAS_INNER]) - S[S_GAIN_OUTER] * (w_o - S[S_BIAS_OUTER])
    torque -= ((P[P_FRICTION_NM] + P[P_FRICTION_RATIO] * abs(torque))
               * math.tanh(hip_rate / P[P_FRICTION_RATE]))
    # Backlash: a commanded torque presses the gears to its side (C-2.2.1); cable stretch of
    # the ankles: Corrected = Encoder - stiffness * torque (C-2.2.3).
    phi_raw = Z[fe.M_HIP]
    if not math.isnan(phi_raw):
        side = 0 if math.isnan(torque_raw) else engage_sign(torque_raw, 0.0)
        phi_raw = phi_raw - side * P[P_HALF_BACKLASH_HIP]
    phi_meas = _held(phi_raw, S, S_HELD_PHI)
    psi_o = Z[fe.M_ANKLE_OUTER]
    psi_i = Z[fe.M_ANKLE_INNER]
    tau_o = fr["ankle_outer_torque_cmd_nm"]
    tau_i = fr["ankle_inner_torque_cmd_nm"]
    if not math.isnan(tau_o):
        psi_o = psi_o - P[P_ANKLE_COMPLIANCE] * tau_o - engage_sign(tau_o, 0.0) * P[P_HALF_BACKLASH_ANKLE]
    if not math.isnan(tau_i):
        psi_i = psi_i - P[P_ANKLE_COMPLIANCE] * tau_i - engage_sign(tau_i, 0.0) * P[P_HALF_BACKLASH_ANKLE]
    loaded_o, miss_o = _loaded(fr["contact_outer_raw"], Z[fe.M_CONTACT_OUTER], P[P_CONTACT_THRESHOLD])
    loaded_i, miss_i = _loaded(fr["contact_inner_raw"], Z[fe.M_CONTACT_INNER], P[P_CONTACT_THRESHOLD])
    if miss_o or miss_i:
        missing = 1
    both = loaded_o and loaded_i

    # Reference prefilters (one design for every channel, primed at the first tick).
    if S[S_PRIMED] == 0.0:
        prime(FC, F, F_W_OUTER, w_o)
        prime(FC, F, F_W_INNER, w_i)
        prime(FC, F, F_FZ, fz)
        prime(FC, F, F_FX, fx)
        prime(FC, F, F_TORQUE, torque)
        prime(FC, F, F_PHI, phi_meas)
        prime(FC, F, F_THETA, S[S_THETA])
        S[S_PREV_YW_OUTER] = w_o
        S[S_PREV_YW_INNER] = w_i
        S[S_PRIMED] = 1.0
    yw_o = prefilter(FC, F, F_W_OUTER, w_o)
    yw_i = prefilter(FC, F, F_W_INNER, w_i)
    yfz = prefilter(FC, F, F_FZ, fz)
    yfx = prefilter(FC, F, F_FX, fx)
    ytorque = prefilter(FC, F, F_TORQUE, torque)
    yphi = prefilter(FC, F, F_PHI, phi_meas)
    # Prefiltered angular accelerations of the outer legs (theta_ddot) and of the inner legs
    # (absolute), rad/s^2, with the gyros' scale corrections.
    acc_o = S[S_GAIN_OUTER] * (yw_o - S[S_PREV_YW_OUTER]) / dt
    acc_i = S[S_GAIN_INNER] * (yw_i - S[S_PREV_YW_INNER]) / dt
    S[S_PREV_YW_OUTER] = yw_o
    S[S_PREV_YW_INNER] = yw_i

    if mode == MODE_CAL_GYROS:
        # Held still: zero the gyros (C-1.1.2, C-4: offsets in rad/s), set the pose, and take the
        # accelerometer's offsets at that known orientation (C-1.1.1).
        fe.calibration_update(G, float(mode), Z[fe.M_GYRO_OUTER], Z[fe.M_GYRO_INNER])
        if G[fe.G_COUNT] > 0.0:
            S[S_BIAS_OUTER] = G[fe.G_MEAN_OUTER]
            S[S_BIAS_INNER] = G[fe.G_MEAN_INNER]
        if entry:
            S[S_ACAL_N] = 0.0
            S[S_ACAL_SUM_Z] = 0.0
            S[S_ACAL_SUM_X] = 0.0
        theta_pose, known = _pose_theta(P, geo, both, loaded_o, loaded_i, phi_meas, psi_o, psi_i)
        if known:
            S[S_THETA] = theta_pose
            prime(FC, F, F_THETA, theta_pose)
            x_missing = P[P_USE_X] == 1.0 and math.isnan(fx_raw)
            if P[P_CAL_ACCEL] == 1.0 and not math.isnan(fz_raw) and not x_missing:
                S[S_ACAL_N] += 1.0
                S[S_ACAL_SUM_Z] += fz_raw - g * math.cos(theta_pose)
                if not math.isnan(fx_raw):
                    S[S_ACAL_SUM_X] += fx_raw - g * math.sin(theta_pose)
                S[S_OFFSET_Z] = S[S_ACAL_SUM_Z] / S[S_ACAL_N]
                S[S_OFFSET_X] = S[S_ACAL_SUM_X] / S[S_ACAL_N]
        S[S_PHI] = phi_meas
        S[S_INIT] = 1.0
        S[S_DS_HAVE_EVENT] = 0.0
        S[S_DS_ACTIVE] = 0.0
        S[S_ACC_OK_MS] = float(t_ms)
        S[S_PEND_OK_MS] = float(t_ms)
    else:
        fe.calibration_update(G, float(mode), Z[fe.M_GYRO_OUTER], Z[fe.M_GYRO_INNER])
        if S[S_INIT] == 0.0:
            # First tick without a calibration: pose as far as it is known, nominal biases.
            theta_pose, known = _pose_theta(P, geo, both, loaded_o, loaded_i, phi_meas, psi_o, psi_i)
            S[S_THETA] = theta_pose if known else P[P_BALANCE_REF]
            S[S_PHI] = phi_meas
            prime(FC, F, F_THETA, S[S_THETA])
            S[S_INIT] = 1.0
            S[S_ACC_OK_MS] = float(t_ms)
            S[S_PEND_OK_MS] = float(t_ms)
        if loaded_o or loaded_i:
            # Integrate only while a foot is on the ground (C-4).
            turn_o = dt * S[S_GAIN_OUTER] * (w_o - S[S_BIAS_OUTER])
            rate_i_raw = S[S_GAIN_INNER] * (w_i - S[S_BIAS_INNER])
            S[S_THETA] += turn_o
            S[S_PHI] += dt * rate_i_raw - turn_o
            S[S_ROT_OUTER] += turn_o
            ytheta = prefilter(FC, F, F_THETA, S[S_THETA])

            # Hip encoder: the relative angle and the inner gyro's bias.
            if not math.isnan(phi_raw):
                e_phi = phi_raw - S[S_PHI]
                S[S_PHI] += P[P_HIP_KP] * e_phi
                S[S_BIAS_INNER] -= P[P_HIP_KB] * e_phi
                # Inner gain, normalised LMS: with the loop's proportional gain k_p a scale error
                # delta leaves e_phi ~ -delta omega / k_p, so k_p e_phi omega / <omega^2> averages
                # to -delta; relaxed with time constant tau.
                if P[P_GAIN_TRACKING] == 1.0:
                    S[S_POWER_INNER] += (dt / P[P_GAIN_TAU_S]) * (rate_i_raw * rate_i_raw - S[S_POWER_INNER])
                    k_p = P[P_HIP_KP] / dt
                    norm = S[S_POWER_INNER] + P[P_GAIN_RATE_FLOOR] * P[P_GAIN_RATE_FLOOR]
                    step = (dt / P[P_GAIN_TAU_S]) * k_p * e_phi * rate_i_raw / norm
                    S[S_GAIN_INNER] = _limited_gain(S[S_GAIN_INNER] * math.exp(step), P)

            # Rates of both legs from the prefiltered gyros, bias removed.
            rate_o = S[S_GAIN_OUTER] * (yw_o - S[S_BIAS_OUTER])
            rate_i = S[S_GAIN_INNER] * (yw_i - S[S_BIAS_INNER])

            # Swing-leg pendulum (balance): Eq. 2 with the commanded hip torque gives the inner
            # leg's absolute angle, sin(theta + phi) = [T - M12 th'' - M22 ph'' + m_b l b sin(phi)
            # th'^2] / (g m_b b); minus the encoder's phi, the outer leg's.
            pend_ok = False
            e_pend = 0.0
            if (P[P_USE_PEND] == 1.0 and mode == MODE_BALANCE and not loaded_i
                    and not math.isnan(torque_raw) and not math.isnan(phi_raw)):
                m12 = P[P_M22] - P[P_LB] * math.cos(yphi)
                s_abs = (ytorque - m12 * acc_o - P[P_M22] * (acc_i - acc_o)
                         + P[P_LB] * math.sin(yphi) * rate_o * rate_o) / P[P_GB]
                if -1.0 < s_abs < 1.0:
                    e_pend = (math.asin(s_abs) - yphi) - ytheta
                    pend_ok = True
                else:
                    gated += 1

            # Accelerometer: gravity direction in the sensor frame after removing the hip's
            # acceleration (stance leg pinned at its foot) and the tangential and centripetal
            # terms of the mounting point.
            accel_ok = mode != MODE_WALK or P[P_ACCEL_WALKING] == 1.0
            use_x = accel_ok and P[P_USE_X] == 1.0 and not math.isnan(fx_raw) and not math.isnan(fz_raw)
            use_z = accel_ok and P[P_USE_Z] == 1.0 and not use_x and not math.isnan(fz_raw)
            if use_x or use_z:
                L = P[P_STANCE_LENGTH_M]
                if S[S_STANCE] == STANCE_INNER:
                    s_ph = math.sin(yphi)
                    c_ph = math.cos(yphi)
                    a_e = -L * (acc_i * c_ph - rate_i * rate_i * s_ph)
                    a_u = -L * (acc_i * s_ph + rate_i * rate_i * c_ph)
                else:
                    a_e = -L * acc_o
                    a_u = -L * rate_o * rate_o
                gam_x = yfx - S[S_OFFSET_X] - (a_e + P[P_BELOW_HIP_M] * acc_o)
                gam_z = yfz - S[S_OFFSET_Z] - (a_u + P[P_BELOW_HIP_M] * rate_o * rate_o)
                s_th = math.sin(ytheta)
                c_th = math.cos(ytheta)
                if use_x:
                    if abs(math.hypot(gam_x, gam_z) - g) > P[P_FORCE_TOL]:
                        gated += 1
                    else:
                        e_acc = math.atan2(gam_x * c_th - gam_z * s_th, gam_x * s_th + gam_z * c_th)
                        if pend_ok:
                            # Both references: the pendulum, unbiased but noisier, holds the X
                            # axis's tilt offset (turn-on offset, misalignment, a calibration
                            # pose that was only assumed) through a slow low-pass of their
                            # difference; X then carries theta above that frequency.
                            S[S_X_TILT_OFFSET] += (dt / P[P_X_OFFSET_TAU_S]) * (e_acc - e_pend - S[S_X_TILT_OFFSET])
                        shift, rejected = _reference_update(S, F, FC, e_acc - S[S_X_TILT_OFFSET], P[P_ACC_KP],
                                                            P[P_ACC_KB], P[P_ACC_GATE], S_ACC_OK_MS, t_ms,
                                                            P[P_REACQUIRE_MS])
                        ytheta += shift
                        gated += rejected
                        pend_ok = False  # used through the offset
                else:
                    # Z alone: g cos(theta) has slope -g sin(theta); the weighted inverse fades the
                    # update out near upright, where Z says nothing about the sign or size of theta.
                    floor = P[P_Z_FLOOR]
                    e_acc = -(gam_z - g * c_th) * s_th / (g * (s_th * s_th + floor * floor))
                    shift, rejected = _reference_update(S, F, FC, e_acc, P[P_ACC_KP], P[P_ACC_KB],
                                                        P[P_ACC_GATE], S_ACC_OK_MS, t_ms, P[P_REACQUIRE_MS])
                    ytheta += shift
                    e_pend -= shift
                    gated += rejected
            if pend_ok:
                shift, rejected = _reference_update(S, F, FC, e_pend, P[P_PEND_KP], P[P_PEND_KB],
                                                    P[P_PEND_GATE], S_PEND_OK_MS, t_ms, P[P_REACQUIRE_MS])
                ytheta += shift
                gated += rejected

            # Double stance: average the kinematic innovation over a window after the second
            # foot loads, then apply it as one update (C-3.2 with the general solver, C-4).
            if P[P_USE_DS] == 1.0 and both:
                if S[S_DS_ACTIVE] == 0.0:
                    S[S_DS_ACTIVE] = 1.0
                    S[S_DS_DONE] = 0.0
                    S[S_DS_T0_MS] = float(t_ms)
                    S[S_DS_N] = 0.0
                    S[S_DS_SUM] = 0.0
                age = float(t_ms) - S[S_DS_T0_MS]
                if S[S_DS_DONE] == 1.0 and age >= P[P_DS_SETTLE_MS] + P[P_DS_WINDOW_MS] + P[P_DS_REPEAT_MS]:
                    # Standing on both feet: sample the kinematic angle again.
                    S[S_DS_DONE] = 0.0
                    S[S_DS_T0_MS] = float(t_ms) - P[P_DS_SETTLE_MS]
                    S[S_DS_N] = 0.0
                    S[S_DS_SUM] = 0.0
                    age = P[P_DS_SETTLE_MS]
                if S[S_DS_DONE] == 0.0:
                    if (age >= P[P_DS_SETTLE_MS] and not math.isnan(phi_raw)
                            and not math.isnan(psi_o) and not math.isnan(psi_i)):
                        theta_kin, _, _, ok = solve_outer_resting(geo, phi_raw, psi_o, psi_i)
                        if ok:
                            S[S_DS_SUM] += theta_kin - S[S_THETA]
                            S[S_DS_N] += 1.0
                    if age >= P[P_DS_SETTLE_MS] + P[P_DS_WINDOW_MS]:
                        applied, rejected = _close_double_stance(S, F, FC, P, t_ms)
                        reset |= applied
                        gated += rejected
            elif S[S_DS_ACTIVE] == 1.0:
                if S[S_DS_DONE] == 0.0:
                    applied, rejected = _close_double_stance(S, F, FC, P, t_ms)
                    reset |= applied
                    gated += rejected
                S[S_DS_ACTIVE] = 0.0
        else:
            prefilter(FC, F, F_THETA, S[S_THETA])

    # Stance leg (C-2.2.4): the front foot that loads becomes the stance foot; in balance the
    # outer legs stand (Table 2).
    if mode == MODE_BALANCE:
        S[S_STANCE] = STANCE_OUTER
    elif phi_meas > 0.0 and loaded_i:
        S[S_STANCE] = STANCE_INNER
    elif phi_meas < 0.0 and loaded_o:
        S[S_STANCE] = STANCE_OUTER
    S[S_PREV_MODE] = float(mode)

    firmware_rates = P[P_RATE_SOURCE] == 1.0 or (P[P_RATE_SOURCE] == 2.0 and mode == MODE_BALANCE)
    if firmware_rates:
        r_o = Z[fe.M_GYRO_OUTER_F]
        r_i = Z[fe.M_GYRO_INNER_F]
        if math.isnan(r_o):
            r_o = w_o
        if math.isnan(r_i):
            r_i = w_i
    else:
        r_o = w_o
        r_i = w_i
    theta_dot = S[S_GAIN_OUTER] * (r_o - S[S_BIAS_OUTER])
    phi_dot = S[S_GAIN_INNER] * (r_i - S[S_BIAS_INNER]) - theta_dot
    theta = S[S_THETA]
    phi = S[S_PHI]
    out = est[ke]
    out["t_ms"] = t_ms
    out["theta"] = theta
    out["theta_dot"] = theta_dot
    out["phi"] = phi
    out["phi_dot"] = phi_dot
    if S[S_STANCE] == STANCE_INNER:
        out["stance_leg_angle"] = theta + phi
        out["swing_leg_angle"] = theta
    else:
        out["stance_leg_angle"] = theta
        out["swing_leg_angle"] = theta + phi
    out["stance"] = np.uint8(S[S_STANCE])
    out["gyro_bias_outer_rad_s"] = S[S_BIAS_OUTER]
    out["gyro_bias_inner_rad_s"] = S[S_BIAS_INNER]
    out["gated"] = np.uint8(min(gated, 255))
    out["input_missing"] = np.uint8(missing)
    out["reset_applied"] = np.uint8(reset)


@kernel
def run_kernel(frames, est, P, C, U, S, F, FC, G, Z):  # pragma: no cover
    """Compiled batch: :func:`tick` on every frame."""
    for k in range(frames.shape[0]):
        tick(frames, k, est, k, P, C, U, S, F, FC, G, Z)


@kernel
def step_kernel(frames, est, ke, P, C, U, S, F, FC, G, Z):  # pragma: no cover
    """Compiled single tick on ``frames[0]`` into ``est[ke]``."""
    tick(frames, 0, est, ke, P, C, U, S, F, FC, G, Z)


@register_jitable
def loop_step(frames, truth, k, estimates, state):
    """The compiled step the filter publishes (``Estimator.kernel``): :func:`step_kernel` on
    ``frames[k]`` into ``estimates[k]``; ``state`` is (P, C, U, S, F, FC, G, Z)."""
    P, C, U, S, F, FC, G, Z = state
    step_kernel(frames[k:k + 1], estimates, k, P, C, U, S, F, FC, G, Z)
    return True
