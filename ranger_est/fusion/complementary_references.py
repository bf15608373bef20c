"""The complementary filter's absolute references, each pulling the integrated gyros (one tick).

The hip encoder (phi, the inner gyro's bias and gain), the whole robot's momentum about the foot
(Eq. 1, no hip torque) or the swing-leg pendulum of Eq. 2, the accelerometer (tilt, or g cos(theta) with Z alone), the double stance (the general solver of
:mod:`ranger_est.model.double_stance`, averaged over a window), and the pose of a robot held
still. Each is a second-order (PI) complementary loop on the angle and the gyro bias
(:func:`reference_update`, gains of :func:`.complementary_layout.pi_gains`) with a gate on the
innovation. Registered with :func:`numba.extending.register_jitable` and compiled into
:func:`.complementary_kernel.tick`.
"""

from __future__ import annotations

import math

from numba.extending import register_jitable

from ..model.double_stance import solve_outer_resting
from .complementary_layout import (
    F_THETA,
    MODE_BALANCE,
    MODE_WALK,
    P_ACC_GATE,
    P_ACC_KB,
    P_ACC_KP,
    P_ACCEL_WALKING,
    P_BALANCE_REF,
    P_BELOW_HIP_M,
    P_C0,
    P_DS_GATE,
    P_DS_MAX_INTERVAL_MS,
    P_DS_OMEGA,
    P_DS_REPEAT_MS,
    P_DS_SETTLE_MS,
    P_DS_WINDOW_MS,
    P_FORCE_TOL,
    P_GA,
    P_GAIN_FRACTION,
    P_GAIN_LIMIT,
    P_GAIN_MIN_ROTATION,
    P_GAIN_RATE_FLOOR,
    P_GAIN_TAU_S,
    P_GAIN_TRACKING,
    P_GB,
    P_HIP_KB,
    P_HIP_KP,
    P_LB,
    P_M22,
    P_REACQUIRE_MS,
    P_STANCE_LENGTH_M,
    P_USE_DS,
    P_USE_PEND,
    P_USE_X,
    P_USE_Z,
    P_X_OFFSET_TAU_S,
    P_Z_FLOOR,
    P_ZETA,
    ROW_ZI,
    S_ACC_OK_MS,
    S_BIAS_INNER,
    S_BIAS_OUTER,
    S_DS_ACTIVE,
    S_DS_DONE,
    S_DS_HAVE_EVENT,
    S_DS_LAST_ERROR,
    S_DS_LAST_MS,
    S_DS_N,
    S_DS_SUM,
    S_DS_T0_MS,
    S_GAIN_INNER,
    S_GAIN_OUTER,
    S_OFFSET_X,
    S_OFFSET_Z,
    S_PHI,
    S_POWER_INNER,
    S_ROT_OUTER,
    S_STANCE,
    S_THETA,
    S_X_TILT_OFFSET,
    STANCE_INNER,
    pi_gains,
)


@register_jitable
def shift_theta_filter(F, FC, delta):
    """Add ``delta`` to the whole input history of the theta prefilter (unit DC gain)."""
    for i in range(F.shape[1]):
        F[F_THETA, i] += FC[ROW_ZI, i] * delta


@register_jitable
def correct_theta(S, F, FC, delta):
    S[S_THETA] += delta
    shift_theta_filter(F, FC, delta)


@register_jitable
def reference_update(S, F, FC, err, k_theta, k_bias, gate, ok_slot, t_ms, reacquire_ms):
    """One PI update of theta and the outer bias from a per-tick reference's innovation.

    An innovation beyond ``gate`` is rejected, unless the reference has had none accepted for
    ``reacquire_ms`` (the estimate, not the reference, is then taken to be lost). Returns the
    change of theta and 1 if gated.
    """
    if abs(err) > gate and float(t_ms) - S[ok_slot] < reacquire_ms:
        return 0.0, 1
    correct_theta(S, F, FC, k_theta * err)
    S[S_BIAS_OUTER] -= k_bias * err
    S[ok_slot] = float(t_ms)
    return k_theta * err, 0


@register_jitable
def pose_theta(P, geo, both, loaded_o, loaded_i, phi, psi_o, psi_i):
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
def limited_gain(gain, P):
    """A gain estimate kept within ``exp(+-P_GAIN_LIMIT)`` of nominal."""
    hi = math.exp(P[P_GAIN_LIMIT])
    return min(max(gain, 1.0 / hi), hi)


@register_jitable
def close_double_stance(S, F, FC, P, t_ms):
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
        correct_theta(S, F, FC, err)
    else:
        if abs(err) > P[P_DS_GATE]:
            return 0, 1
        k_theta, k_bias = pi_gains(P[P_DS_OMEGA], P[P_ZETA], interval_ms / 1000.0)
        correct_theta(S, F, FC, k_theta * err)
        S[S_BIAS_OUTER] -= k_bias * err
        # Gain (C-3.3): a scale error delta turns the rotation R integrated since the last event
        # into an innovation -delta R; the bias's share alternates in sign with R from step to
        # step and averages out. Factor a fraction of err / R into the gain.
        rotation = S[S_ROT_OUTER]
        if P[P_GAIN_TRACKING] == 1.0 and abs(rotation) >= P[P_GAIN_MIN_ROTATION]:
            S[S_GAIN_OUTER] = limited_gain(S[S_GAIN_OUTER] * math.exp(P[P_GAIN_FRACTION] * err / rotation), P)
    S[S_DS_HAVE_EVENT] = 1.0
    S[S_DS_LAST_MS] = float(t_ms)
    S[S_ROT_OUTER] = 0.0
    return 1, 0


# ---------------------------------------------------------------------------------------------
# One tick
# ---------------------------------------------------------------------------------------------


@register_jitable(inline="always")
def hip_encoder_reference(P, S, dt, phi_raw, rate_i_raw):
    """Hip encoder: pulls phi and the inner gyro's bias; tracks the inner gyro's gain."""
    if math.isnan(phi_raw):
        return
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
        S[S_GAIN_INNER] = limited_gain(S[S_GAIN_INNER] * math.exp(step), P)


@register_jitable
def pendulum_innovation(P, mode, loaded_i, torque_raw, phi_raw, yphi, ytorque, acc_o, acc_i, rate_o,
                         ytheta):
    """Swing-leg pendulum (balance): Eq. 2 with the commanded hip torque gives the inner leg's
    absolute angle, sin(theta + phi) = [T - M12 th'' - M22 ph'' + m_b l b sin(phi) th'^2] /
    (g m_b b); minus the encoder's phi, the outer leg's. Returns (usable, innovation, rejected)."""
    if (P[P_USE_PEND] == 1.0 and mode == MODE_BALANCE and not loaded_i
            and not math.isnan(torque_raw) and not math.isnan(phi_raw)):
        m12 = P[P_M22] - P[P_LB] * math.cos(yphi)
        s_abs = (ytorque - m12 * acc_o - P[P_M22] * (acc_i - acc_o)
                 + P[P_LB] * math.sin(yphi) * rate_o * rate_o) / P[P_GB]
        if -1.0 < s_abs < 1.0:
            return True, (math.asin(s_abs) - yphi) - ytheta, 0
        return False, 0.0, 1
    return False, 0.0, 0


@register_jitable
def momentum_innovation(P, mode, loaded_i, phi_raw, yphi, acc_o, acc_i, rate_o, rate_i, ytheta):
    """The whole robot's angular momentum about the foot (balance; Eq. 1,
    :mod:`ranger_est.model.balance_point`): the hip torque, its friction and the backlash are
    internal and drop out, so gravity's moment about the foot is what the legs' motion shows,

        g (m_a a + m_b l) sin(theta) - g m_b b sin(theta + phi)
            = M11 th'' + M12 ph'' + m_b l b sin(phi) (2 th' ph' + ph'^2),

    solved for theta: with A = g (m_a a + m_b l) - g m_b b cos(phi), B = g m_b b sin(phi) the left
    side is sqrt(A^2 + B^2) sin(theta - atan2(B, A)). With the model's masses off, theta comes
    out where the model puts the measured centre of mass: the balance point, not the geometric
    angle. Returns (usable, innovation, rejected)."""
    if P[P_USE_PEND] == 1.0 and mode == MODE_BALANCE and not loaded_i and not math.isnan(phi_raw):
        c_ph = math.cos(yphi)
        s_ph = math.sin(yphi)
        lb = P[P_LB]
        phd = rate_i - rate_o
        moment = ((P[P_C0] - 2.0 * lb * c_ph) * acc_o + (P[P_M22] - lb * c_ph) * (acc_i - acc_o)
                  + lb * s_ph * (2.0 * rate_o * phd + phd * phd))
        a_coef = P[P_GA] - P[P_GB] * c_ph
        b_coef = P[P_GB] * s_ph
        ratio = moment / math.hypot(a_coef, b_coef)
        if -1.0 < ratio < 1.0:
            return True, math.atan2(b_coef, a_coef) + math.asin(ratio) - ytheta, 0
        return False, 0.0, 1
    return False, 0.0, 0


@register_jitable
def accelerometer_reference(P, S, F, FC, mode, fx_raw, fz_raw, yfx, yfz, yphi, acc_o, acc_i, rate_o,
                             rate_i, ytheta, pend_ok, e_pend, t_ms, g, dt):
    """Accelerometer: gravity direction in the sensor frame after removing the hip's acceleration
    (stance leg pinned at its foot) and the tangential and centripetal terms of the mounting
    point. With the X axis: the tilt (and, with the pendulum, the X axis's tilt offset); Z alone:
    g cos(theta), weighted out near upright. Returns (ytheta, pend_ok, e_pend, rejected)."""
    gated = 0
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
                shift, rejected = reference_update(S, F, FC, e_acc - S[S_X_TILT_OFFSET], P[P_ACC_KP],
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
            shift, rejected = reference_update(S, F, FC, e_acc, P[P_ACC_KP], P[P_ACC_KB],
                                                P[P_ACC_GATE], S_ACC_OK_MS, t_ms, P[P_REACQUIRE_MS])
            ytheta += shift
            e_pend -= shift
            gated += rejected
    return ytheta, pend_ok, e_pend, gated


@register_jitable
def double_stance_reference(P, S, F, FC, geo, both, phi_raw, psi_o, psi_i, t_ms):
    """Double stance: average the kinematic innovation over a window after the second foot
    loads, then apply it as one update (C-3.2 with the general solver, C-4).
    Returns (reset applied, rejected)."""
    reset = 0
    gated = 0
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
                applied, rejected = close_double_stance(S, F, FC, P, t_ms)
                reset |= applied
                gated += rejected
    elif S[S_DS_ACTIVE] == 1.0:
        if S[S_DS_DONE] == 0.0:
            applied, rejected = close_double_stance(S, F, FC, P, t_ms)
            reset |= applied
            gated += rejected
        S[S_DS_ACTIVE] = 0.0
    return reset, gated
