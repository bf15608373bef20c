"""The complementary filter's per-tick kernel, written once and run compiled (``step`` and ``run``).

:func:`tick` reads one raw frame through the shared front-end (:func:`.frontend.convert_tick`),
integrates the gyros and blends in the absolute references with second-order PI complementary
loops; it is registered with :func:`numba.extending.register_jitable`, so

* :func:`run_kernel` (compiled) loops it over a frame array: ``run``;
* :func:`step_kernel` (compiled) runs it on one frame: ``step``;

and both execute the same compiled code on the same state, so they give identical numbers
(tested). Both kernels run without numba's reference counting (NRT): the tick allocates nothing,
and counting references to the argument arrays at every helper call (two atomic updates per
array per call) took 25-30 % of the batch run. The helpers that every tick calls once and that
pass arrays (:func:`_readings`, :func:`_prefiltered`, :func:`_write_estimate`, the hip encoder's
reference) are inlined into :func:`tick` by numba (``inline="always"``), which saves their
calls; the rest stay calls (inlining every helper costs six times the compile time).

The equations, their derivation and the default gains are in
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
from ..sensors.encoder import engage_sign
from . import frontend as fe
from .complementary_layout import (
    F_FX,
    F_FZ,
    F_PHI,
    F_THETA,
    F_TORQUE,
    F_W_INNER,
    F_W_OUTER,
    MODE_BALANCE,
    MODE_CAL_GYROS,
    N_MODES,
    P_ANKLE_COMPLIANCE,
    P_BALANCE_REF,
    P_CAL_ACCEL,
    P_CONTACT_THRESHOLD,
    P_DEFAULT_MODE,
    P_DT_S,
    P_FRICTION_NM,
    P_FRICTION_RATE,
    P_FRICTION_RATIO,
    P_GRAVITY,
    P_HALF_BACKLASH_ANKLE,
    P_HALF_BACKLASH_HIP,
    P_HEEL,
    P_L1,
    P_L2,
    P_MOM_KB,
    P_MOM_KP,
    P_PEND_GATE,
    P_PEND_KB,
    P_PEND_KP,
    P_RATE_SOURCE,
    P_REACQUIRE_MS,
    P_REST,
    P_SOLE_R,
    P_TOE,
    P_TORQUE_LIMIT,
    P_USE_MOMENTUM,
    P_USE_X,
    P_USED_MASK,
    S_ACAL_N,
    S_ACAL_SUM_X,
    S_ACAL_SUM_Z,
    S_ACC_OK_MS,
    S_BIAS_INNER,
    S_BIAS_OUTER,
    S_DS_ACTIVE,
    S_DS_HAVE_EVENT,
    S_GAIN_INNER,
    S_GAIN_OUTER,
    S_HELD_FX,
    S_HELD_FZ,
    S_HELD_PHI,
    S_HELD_TORQUE,
    S_HELD_W_INNER,
    S_HELD_W_OUTER,
    S_INIT,
    S_OFFSET_X,
    S_OFFSET_Z,
    S_PEND_OK_MS,
    S_PHI,
    S_PREV_MODE,
    S_PREV_T_MS,
    S_PREV_YW_INNER,
    S_PREV_YW_OUTER,
    S_PRIMED,
    S_REST,
    S_ROT_OUTER,
    S_STANCE,
    S_THETA,
    STANCE_INNER,
    STANCE_OUTER,
    integration_interval,
    prefilter,
    prime,
)
from .complementary_references import (
    accelerometer_reference,
    double_stance_reference,
    hip_encoder_reference,
    momentum_innovation,
    pendulum_innovation,
    pose_theta,
    reference_update,
)
from .rest import N_REST, N_REST_SETTINGS, rest_offset, rest_reset, rest_update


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
def _robot_mode(P, Z, S):
    """The robot mode in effect (the frame's, else the context's) and whether it was entered now."""
    mode = int(P[P_DEFAULT_MODE])
    mode_f = Z[fe.M_MODE]
    if not math.isnan(mode_f):
        candidate = int(mode_f)
        if 0 <= candidate < N_MODES and float(candidate) == mode_f:
            mode = candidate
    return mode, float(mode) != S[S_PREV_MODE]


@register_jitable(inline="always")
def _readings(fr, P, S, Z):
    """This tick's readings in SI units, corrected and held.

    A NaN gyro holds its last value (the angle keeps integrating); the torque that reaches the
    inner legs has the hip drive's friction removed; the hip encoder loses the backlash on the
    side the command presses the gears to (C-2.2.1); the ankles lose the cable stretch (C-2.2.3).
    Returns (w_o, w_i, fz_raw, fx_raw, fz, fx, torque_raw, torque, phi_raw, phi_meas, psi_o,
    psi_i, loaded_o, loaded_i, contact_missing).
    """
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
    return (w_o, w_i, fz_raw, fx_raw, fz, fx, torque_raw, torque, phi_raw, phi_meas, psi_o, psi_i,
            loaded_o, loaded_i, miss_o or miss_i)


@register_jitable(inline="always")
def _prefiltered(FC, F, S, dt, w_o, w_i, fz, fx, torque, phi_meas):
    """The reference prefilters (one design for every channel, primed at the first tick) and the
    prefiltered angular accelerations of the outer legs (theta_ddot) and of the inner legs
    (absolute), rad/s^2, with the gyros' scale corrections.

    Returns (yw_o, yw_i, yfz, yfx, ytorque, yphi, acc_o, acc_i).
    """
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
    acc_o = S[S_GAIN_OUTER] * (yw_o - S[S_PREV_YW_OUTER]) / dt
    acc_i = S[S_GAIN_INNER] * (yw_i - S[S_PREV_YW_INNER]) / dt
    S[S_PREV_YW_OUTER] = yw_o
    S[S_PREV_YW_INNER] = yw_i
    return yw_o, yw_i, yfz, yfx, ytorque, yphi, acc_o, acc_i


@register_jitable
def _calibration_hold(P, S, F, FC, geo, entry, both, loaded_o, loaded_i, phi_meas, psi_o, psi_i,
                      fz_raw, fx_raw, t_ms, g):
    """Held still (cal_gyros, the gyros already zeroed): set the pose, and take the
    accelerometer's offsets at that known orientation (C-1.1.1)."""
    if entry:
        S[S_ACAL_N] = 0.0
        S[S_ACAL_SUM_Z] = 0.0
        S[S_ACAL_SUM_X] = 0.0
    theta_pose, known = pose_theta(P, geo, both, loaded_o, loaded_i, phi_meas, psi_o, psi_i)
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


@register_jitable(inline="always")
def _write_estimate(P, S, Z, est, ke, mode, w_o, w_i, t_ms, gated, missing, reset, unreferenced):
    """The estimate record ``est[ke]``: angles, rates (the raw or the firmware-filtered gyros, by
    ``rate_source``), stance leg, biases and flags (``unreferenced``: no foot loaded)."""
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
    out["no_ground_reference"] = np.uint8(1 if unreferenced else 0)


@register_jitable
def tick(frames, k, est, ke, P, C, U, S, F, FC, G, Z):
    """One loop tick on frame ``frames[k]``; writes the estimate record ``est[ke]``.

    The steps, in order: the mode; the readings (:func:`_readings`); the reference prefilters
    (:func:`_prefiltered`); at rest, the gyro calibration and the pose (:func:`_calibration_hold`);
    otherwise the gyro integration and the hip encoder's pull, and, while a foot is on the ground,
    the pull of every other absolute reference: pendulum, accelerometer, double stance (with no
    foot loaded the record is flagged ``no_ground_reference``); then the stance leg and the
    record (:func:`_write_estimate`).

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
    mode, entry = _robot_mode(P, Z, S)
    (w_o, w_i, fz_raw, fx_raw, fz, fx, torque_raw, torque, phi_raw, phi_meas, psi_o, psi_i,
     loaded_o, loaded_i, contact_missing) = _readings(fr, P, S, Z)
    if contact_missing:
        missing = 1
    both = loaded_o and loaded_i
    unreferenced = not (loaded_o or loaded_i)
    yw_o, yw_i, yfz, yfx, ytorque, yphi, acc_o, acc_i = _prefiltered(FC, F, S, dt, w_o, w_i, fz, fx,
                                                                      torque, phi_meas)
    # Gyro calibration at rest (C-1.1.2, C-4: offsets in rad/s), in every mode's bookkeeping.
    fe.calibration_update(G, float(mode), Z[fe.M_GYRO_OUTER], Z[fe.M_GYRO_INNER])
    # Rest without a calibration mode (.rest): the gyro offsets from the rest's readings, and
    # the angles held (a robot at rest does not turn; its gyro noise is not integrated). The
    # calibration mode zeroes the gyros itself; detection starts afresh after it.
    R = S[S_REST:S_REST + N_REST]
    turn_w_o, turn_w_i = w_o, w_i
    if mode == MODE_CAL_GYROS:
        rest_reset(R)
    elif rest_update(R, P[P_REST:P_REST + N_REST_SETTINGS], Z):
        if not math.isnan(rest_offset(R, 0)):
            S[S_BIAS_OUTER] = rest_offset(R, 0)
        if not math.isnan(rest_offset(R, 1)):
            S[S_BIAS_INNER] = rest_offset(R, 1)
        turn_w_o, turn_w_i = S[S_BIAS_OUTER], S[S_BIAS_INNER]
    if mode == MODE_CAL_GYROS:
        if G[fe.G_COUNT] > 0.0:
            S[S_BIAS_OUTER] = G[fe.G_MEAN_OUTER]
            S[S_BIAS_INNER] = G[fe.G_MEAN_INNER]
        _calibration_hold(P, S, F, FC, geo, entry, both, loaded_o, loaded_i, phi_meas, psi_o, psi_i,
                          fz_raw, fx_raw, t_ms, g)
    else:
        if S[S_INIT] == 0.0:
            # First tick without a calibration: pose as far as it is known, nominal biases.
            theta_pose, known = pose_theta(P, geo, both, loaded_o, loaded_i, phi_meas, psi_o, psi_i)
            S[S_THETA] = theta_pose if known else P[P_BALANCE_REF]
            S[S_PHI] = phi_meas
            prime(FC, F, F_THETA, S[S_THETA])
            S[S_INIT] = 1.0
            S[S_ACC_OK_MS] = float(t_ms)
            S[S_PEND_OK_MS] = float(t_ms)
        # Integrate the gyros, offsets removed (held at rest). The paper integrates only while
        # a foot is on the ground (C-4), which leaves a lifted robot's angles frozen at their
        # last value, a silent non-answer; here they follow the gyros, the hip encoder still
        # holds phi, and the record says that nothing refers them to the ground
        # (``no_ground_reference``): every reference below needs a foot on the ground.
        # Over the time since the previous frame: a sparse log's frames are tens of ms apart.
        interval = integration_interval(t_ms, S[S_PREV_T_MS], dt)
        turn_o = interval * S[S_GAIN_OUTER] * (turn_w_o - S[S_BIAS_OUTER])
        rate_i_raw = S[S_GAIN_INNER] * (turn_w_i - S[S_BIAS_INNER])
        S[S_THETA] += turn_o
        S[S_PHI] += interval * rate_i_raw - turn_o
        S[S_ROT_OUTER] += turn_o
        ytheta = prefilter(FC, F, F_THETA, S[S_THETA])
        hip_encoder_reference(P, S, dt, phi_raw, rate_i_raw)
        if not unreferenced:
            # Rates of both legs from the prefiltered gyros, bias removed.
            rate_o = S[S_GAIN_OUTER] * (yw_o - S[S_BIAS_OUTER])
            rate_i = S[S_GAIN_INNER] * (yw_i - S[S_BIAS_INNER])
            if P[P_USE_MOMENTUM] == 1.0:
                pend_ok, e_pend, rejected = momentum_innovation(P, mode, loaded_i, phi_raw, yphi, acc_o,
                                                                acc_i, rate_o, rate_i, ytheta)
            else:
                pend_ok, e_pend, rejected = pendulum_innovation(P, mode, loaded_i, torque_raw, phi_raw,
                                                                 yphi, ytorque, acc_o, acc_i, rate_o, ytheta)
            gated += rejected
            ytheta, pend_ok, e_pend, rejected = accelerometer_reference(
                P, S, F, FC, mode, fx_raw, fz_raw, yfx, yfz, yphi, acc_o, acc_i, rate_o, rate_i, ytheta,
                pend_ok, e_pend, t_ms, g, dt)
            gated += rejected
            if pend_ok:
                momentum = P[P_USE_MOMENTUM] == 1.0
                k_theta = P[P_MOM_KP] if momentum else P[P_PEND_KP]
                k_bias = P[P_MOM_KB] if momentum else P[P_PEND_KB]
                shift, rejected = reference_update(S, F, FC, e_pend, k_theta, k_bias,
                                                    P[P_PEND_GATE], S_PEND_OK_MS, t_ms, P[P_REACQUIRE_MS])
                ytheta += shift
                gated += rejected
            applied, rejected = double_stance_reference(P, S, F, FC, geo, both, phi_raw, psi_o, psi_i,
                                                         t_ms)
            reset |= applied
            gated += rejected

    # Stance leg (C-2.2.4): the front foot that loads becomes the stance foot; in balance the
    # outer legs stand (Table 2).
    if mode == MODE_BALANCE:
        S[S_STANCE] = STANCE_OUTER
    elif phi_meas > 0.0 and loaded_i:
        S[S_STANCE] = STANCE_INNER
    elif phi_meas < 0.0 and loaded_o:
        S[S_STANCE] = STANCE_OUTER
    S[S_PREV_MODE] = float(mode)
    S[S_PREV_T_MS] = float(t_ms)
    _write_estimate(P, S, Z, est, ke, mode, w_o, w_i, t_ms, gated, missing, reset, unreferenced)


@kernel(_nrt=False)
def run_kernel(frames, est, P, C, U, S, F, FC, G, Z):  # pragma: no cover
    """Compiled batch: :func:`tick` on every frame."""
    for k in range(frames.shape[0]):
        tick(frames, k, est, k, P, C, U, S, F, FC, G, Z)


@kernel(_nrt=False)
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
