"""The legacy estimator's per-tick kernel (Appendix C), written once, run compiled or interpreted.

:func:`tick` is the robot's ``ReadSensors()`` / ``ReadGyroRate()`` / ``StateEstimator()`` and
the mode cases of ``IntRoutine_TMRC0()`` for one loop tick: it reads one raw frame, updates the
legacy measurement variables (:data:`LEGACY_FIELDS`, the paper's names, units and signs) and
the private state, and writes one estimate record in the model convention through the one
boundary, :func:`legacy_to_model`. It is registered with
:func:`numba.extending.register_jitable`:

* :func:`run_kernel` (compiled and cached) loops it over a frame array: ``run``;
* :data:`tick_compiled` is it compiled for one tick: ``step``;
* called from Python it is the plain per-tick reference (the benchmark's peer).

``step`` and ``run`` execute the same compiled code on the same state, so they give identical
numbers (tested). The state is three arrays: ``V`` (the legacy variables, one slot per field of
:data:`LEGACY_FIELDS`; a trace row is a copy of it), ``W`` (private floats) and ``I`` (private
integers); the constants are one float array ``P``. Their layouts are generated from field
tables in :mod:`.legacy_variables` (``V[VARS.AngleHip]``, ``P[PARAMS.DT_S]``, ...).

The compiled kernels are :func:`ranger_est.jit.kernel`: their on-disk cache follows every module
they compile in (:mod:`.encoder_calibration`, ``sensors.encoder.wrap_counter``,
``model.double_stance.eq_c2``).
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from ..jit import kernel
from ..model.double_stance import distance_to_heel_strike_as_printed, eq_c2
from ..sensors.encoder import wrap_counter
from .encoder_calibration import (
    C_CALIBRATED,
    C_HIP_BACKLASH,
    CF_PWM_HIP,
    CF_STIFFNESS_INNER,
    CF_STIFFNESS_OUTER,
    CF_TORQUE_INNER,
    CF_TORQUE_OUTER,
    N_CAL_FLOAT,
    N_CAL_INT,
    N_SCHEDULE,
    calibration_restart,
    calibration_tick,
)
from .legacy_variables import (
    HIP_FROM_CORRECTED,
    HIP_FROM_GYRO,
    INTS,
    MODE_BALANCE,
    MODE_CAL_ENCODERS,
    MODE_CAL_GYROS,
    MODE_WALK,
    N_INT,
    N_MODES,
    N_VARS,
    N_WORK,
    PARAMS,
    STANCE_INNER,
    STANCE_OUTER,
    VARS,
    WORK,
    legacy_to_model,
)

# Compiled code may call the model's numpy formulas (Eq. C-2 and the printed
# DistanceToHeelStrike) as they are: scalar arithmetic and numpy ufuncs.
register_jitable(eq_c2)
register_jitable(distance_to_heel_strike_as_printed)

@register_jitable
def _held(x, W, slot):
    """A reading, or its last valid value if NaN; second value 1 if it was NaN."""
    if math.isnan(x):
        return W[slot], 1
    W[slot] = x
    return x, 0


@register_jitable
def _held_count(x, I, slot):
    """Store a counter reading as int64 in ``I[slot]`` unless NaN (then keep the last); 1 if NaN."""
    if math.isnan(x):
        return 1
    I[slot] = np.int64(x)
    return 0


@register_jitable
def _assign_by_stance(V):
    """StateEstimator(): stance/swing rates and feet from the inner/outer ones by StanceLeg."""
    if V[VARS.StanceLeg] == STANCE_INNER:
        V[VARS.AngleRateStanceLeg] = V[VARS.AngleRateGyroInner]
        V[VARS.AngleRateSwingLeg] = V[VARS.AngleRateGyroOuter]
        V[VARS.AngleStanceFoot] = V[VARS.AngleEncoderInner]
        V[VARS.AngleRateStanceFoot] = V[VARS.AngleRateEncoderInner]
        V[VARS.AngleSwingFoot] = V[VARS.AngleEncoderOuter]
        V[VARS.AngleRateSwingFoot] = V[VARS.AngleRateEncoderOuter]
    else:
        V[VARS.AngleRateStanceLeg] = V[VARS.AngleRateGyroOuter]
        V[VARS.AngleRateSwingLeg] = V[VARS.AngleRateGyroInner]
        V[VARS.AngleStanceFoot] = V[VARS.AngleEncoderOuter]
        V[VARS.AngleRateStanceFoot] = V[VARS.AngleRateEncoderOuter]
        V[VARS.AngleSwingFoot] = V[VARS.AngleEncoderInner]
        V[VARS.AngleRateSwingFoot] = V[VARS.AngleRateEncoderInner]


@register_jitable
def _forget_steps(I):
    """No reset pending and no heel-strike history (after a calibration or a mode change)."""
    I[INTS.PENDING] = 0
    I[INTS.HAVE_INNER] = 0
    I[INTS.HAVE_OUTER] = 0
    I[INTS.LAST_STRIKE] = -1


@register_jitable
def _heel_strike(V, I, t_ms, P):
    """StanceLeg logic of C-2.2.4: the front foot in contact and not yet stance becomes stance.

    The front leg is the inner one when AngleEncoderHip > 0. On a change the stance and swing
    angles exchange roles (each keeps tracking its own leg) and the kinematic reset is scheduled
    ResetGyroDelay ms later. Returns 1 on a heel-strike.
    """
    hip = V[VARS.AngleEncoderHip]
    strike = -1
    if hip > 0.0 and V[VARS.FootContactInner] == 1.0 and V[VARS.StanceLeg] != STANCE_INNER:
        strike = STANCE_INNER
    elif hip < 0.0 and V[VARS.FootContactOuter] == 1.0 and V[VARS.StanceLeg] != STANCE_OUTER:
        strike = STANCE_OUTER
    if strike < 0:
        return 0
    V[VARS.StanceLeg] = strike
    old_stance = V[VARS.AngleStanceLeg]
    V[VARS.AngleStanceLeg] = V[VARS.AngleSwingLeg]
    V[VARS.AngleSwingLeg] = old_stance
    I[INTS.PENDING] = 1
    I[INTS.RESET_AT_MS] = t_ms + np.int64(P[PARAMS.RESET_DELAY_MS])
    I[INTS.STRIKE_LEG] = strike
    return 1


@register_jitable
def _gain_update(gain, kinematic_change, integrated_change, P):
    """C-3.3 gain step: factor a fraction of the ratio's error into the gain."""
    if abs(integrated_change) < P[PARAMS.MIN_GAIN_ROTATION]:
        return gain
    ratio = kinematic_change / integrated_change
    return gain * (1.0 + P[PARAMS.GAIN_FRACTION] * (ratio - 1.0))


@register_jitable
def _kinematic_reset(V, W, I, t_ms, P):
    """The absolute-angle reset of C-3.2 and the automatic gyro calibration of C-3.3.

    AngleSwingLeg from Eq. C-2 with the measurement variables (|AngleSwingFoot|,
    |CorrectedAngleEncoderHip|, |AngleStanceFoot|); AngleStanceLeg = AngleSwingLeg -
    |CorrectedAngleEncoderHip|; the gyro angle of the leg that struck is reset to
    AngleStanceLeg, the other one is not (footnote C-2). With automatic calibration on, the
    error of the struck leg's gyro angle since its previous reset corrects its offset (a fraction
    of the error, as a rate over the elapsed time, in codes), and the other leg's change since
    its own reset, kinematic against integrated, corrects its gain.
    """
    hip = abs(V[VARS.CorrectedAngleEncoderHip])
    if P[PARAMS.CORRECTED_ANKLES] == 1.0:
        inner_stance = V[VARS.StanceLeg] == STANCE_INNER
        swing_foot = V[VARS.CorrectedAngleEncoderOuter] if inner_stance else V[VARS.CorrectedAngleEncoderInner]
        stance_foot = V[VARS.CorrectedAngleEncoderInner] if inner_stance else V[VARS.CorrectedAngleEncoderOuter]
    else:
        swing_foot = V[VARS.AngleSwingFoot]
        stance_foot = V[VARS.AngleStanceFoot]
    V[VARS.AngleSwingLeg] = eq_c2(abs(swing_foot), hip, abs(stance_foot), P[PARAMS.L1], P[PARAMS.L2])
    V[VARS.AngleStanceLeg] = V[VARS.AngleSwingLeg] - hip
    kin_stance = V[VARS.AngleStanceLeg]
    kin_swing = V[VARS.AngleSwingLeg]
    auto = P[PARAMS.AUTO_CAL] == 1.0
    if I[INTS.STRIKE_LEG] == STANCE_INNER:
        err = kin_stance - V[VARS.AngleGyroInner]
        V[VARS.ResetErrorGyroInner] = err
        if auto and I[INTS.HAVE_INNER] == 1:
            elapsed_s = (t_ms - I[INTS.T_INNER_MS]) / 1000.0
            if elapsed_s > 0.0:
                V[VARS.OffsetGyroInner] -= P[PARAMS.OFFSET_FRACTION] * err / (V[VARS.GyroGainInner] * elapsed_s)
        if auto and I[INTS.HAVE_OUTER] == 1 and I[INTS.LAST_STRIKE] == STANCE_OUTER:
            V[VARS.GyroGainOuter] = _gain_update(V[VARS.GyroGainOuter], kin_swing - W[WORK.KIN_OUTER],
                                           V[VARS.AngleGyroOuter] - W[WORK.KIN_OUTER], P)
        V[VARS.AngleGyroInner] = kin_stance
        W[WORK.KIN_INNER] = kin_stance
        I[INTS.T_INNER_MS] = t_ms
        I[INTS.HAVE_INNER] = 1
    else:
        err = kin_stance - V[VARS.AngleGyroOuter]
        V[VARS.ResetErrorGyroOuter] = err
        if auto and I[INTS.HAVE_OUTER] == 1:
            elapsed_s = (t_ms - I[INTS.T_OUTER_MS]) / 1000.0
            if elapsed_s > 0.0:
                V[VARS.OffsetGyroOuter] -= P[PARAMS.OFFSET_FRACTION] * err / (V[VARS.GyroGainOuter] * elapsed_s)
        if auto and I[INTS.HAVE_INNER] == 1 and I[INTS.LAST_STRIKE] == STANCE_INNER:
            V[VARS.GyroGainInner] = _gain_update(V[VARS.GyroGainInner], kin_swing - W[WORK.KIN_INNER],
                                           V[VARS.AngleGyroInner] - W[WORK.KIN_INNER], P)
        V[VARS.AngleGyroOuter] = kin_stance
        W[WORK.KIN_OUTER] = kin_stance
        I[INTS.T_OUTER_MS] = t_ms
        I[INTS.HAVE_OUTER] = 1
    I[INTS.LAST_STRIKE] = I[INTS.STRIKE_LEG]
    I[INTS.PENDING] = 0


@register_jitable
def tick(frames, k, est, ke, trace, kt, write_trace, P, V, W, I):
    """One loop tick of the legacy firmware on frame ``frames[k]``; writes ``est[ke]``.

    Parameters
    ----------
    frames : structured array of records.FRAME_DTYPE; k : int
    est : structured array of fusion.base.ESTIMATE_DTYPE; ke : int
    trace : (m, N_VARS) float array; kt : int
        Row ``kt`` receives a copy of ``V`` when ``write_trace`` is 1.
    write_trace : int
    P : (N_PARAMS,) float array
    V : (N_VARS,) float array; W : (N_WORK,) float array; I : (N_INT,) int64 array
        State, updated in place.
    """
    fr = frames[k]
    t_ms = fr["t_ms"]
    missing = 0

    # Readings (a NaN holds the last valid value, as a register would).
    g_inner, m = _held(fr["gyro_inner_filtered"], W, WORK.LAST_GYRO_INNER)
    missing |= m
    g_outer, m = _held(fr["gyro_outer_filtered"], W, WORK.LAST_GYRO_OUTER)
    missing |= m
    contact_inner, m = _held(fr["contact_inner"], W, WORK.LAST_CONTACT_INNER)
    missing |= m
    contact_outer, m = _held(fr["contact_outer"], W, WORK.LAST_CONTACT_OUTER)
    missing |= m
    pwm, m = _held(fr["hip_pwm"], W, WORK.LAST_PWM)
    missing |= m
    torque_inner, m = _held(fr["ankle_inner_torque_cmd_nm"], W, WORK.LAST_TORQUE_INNER)
    missing |= m
    torque_outer, m = _held(fr["ankle_outer_torque_cmd_nm"], W, WORK.LAST_TORQUE_OUTER)
    missing |= m
    rate_hip, m = _held(fr["hip_rate_counts_s"], W, WORK.LAST_RATE_HIP)
    missing |= m
    rate_inner, m = _held(fr["ankle_inner_rate_counts_s"], W, WORK.LAST_RATE_INNER)
    missing |= m
    rate_outer, m = _held(fr["ankle_outer_rate_counts_s"], W, WORK.LAST_RATE_OUTER)
    missing |= m
    missing |= _held_count(fr["hip_counts"], I, INTS.RAW)
    missing |= _held_count(fr["ankle_inner_counts"], I, INTS.RAW + 1)
    missing |= _held_count(fr["ankle_outer_counts"], I, INTS.RAW + 2)

    mode_f = fr["robot_mode"]
    mode = np.int64(P[PARAMS.DEFAULT_MODE])
    if not math.isnan(mode_f):
        candidate = np.int64(mode_f)
        if 0 <= candidate < N_MODES and float(candidate) == mode_f:
            mode = candidate
    entry = mode != I[INTS.PREV_MODE]

    # ReadSensors(): counters, encoder angles (backlash and cable corrections), contacts.
    bits = np.int64(P[PARAMS.COUNTER_BITS])
    hip_counter = wrap_counter(I[INTS.RAW] + I[INTS.OFFSETS], bits)
    inner_counter = wrap_counter(I[INTS.RAW + 1] + I[INTS.OFFSETS + 1], bits)
    outer_counter = wrap_counter(I[INTS.RAW + 2] + I[INTS.OFFSETS + 2], bits)
    V[VARS.TMRA0_CNTR] = hip_counter
    V[VARS.TMRA2_CNTR] = inner_counter
    V[VARS.TMRB0_CNTR] = outer_counter
    hip_gain = P[PARAMS.HIP_RAD_PER_COUNT]
    V[VARS.AngleEncoderHip] = (hip_counter - P[PARAMS.HIP_INITIAL]) * hip_gain
    backlash = I[INTS.CAL + C_HIP_BACKLASH]
    corrected = hip_counter
    if pwm > 0.0:
        corrected = hip_counter - backlash
    elif pwm < 0.0:
        corrected = hip_counter + backlash
    V[VARS.CorrectedAngleEncoderHip] = (corrected - P[PARAMS.HIP_INITIAL]) * hip_gain
    V[VARS.AngleRateEncoderHip] = rate_hip * P[PARAMS.HIP_RATE_PER_COUNT_S]
    ankle_gain = P[PARAMS.ANKLE_RAD_PER_COUNT]
    V[VARS.AngleEncoderInner] = (inner_counter - P[PARAMS.ANKLE_INITIAL]) * ankle_gain
    V[VARS.AngleEncoderOuter] = (outer_counter - P[PARAMS.ANKLE_INITIAL]) * ankle_gain
    V[VARS.CorrectedAngleEncoderInner] = V[VARS.AngleEncoderInner] - W[WORK.CAL + CF_STIFFNESS_INNER] * torque_inner
    V[VARS.CorrectedAngleEncoderOuter] = V[VARS.AngleEncoderOuter] - W[WORK.CAL + CF_STIFFNESS_OUTER] * torque_outer
    V[VARS.AngleRateEncoderInner] = rate_inner * P[PARAMS.ANKLE_RATE_PER_COUNT_S]
    V[VARS.AngleRateEncoderOuter] = rate_outer * P[PARAMS.ANKLE_RATE_PER_COUNT_S]
    V[VARS.FootContactInner] = contact_inner
    V[VARS.FootContactOuter] = contact_outer
    V[VARS.PWMDesiredHip] = pwm
    V[VARS.TorqueInner] = torque_inner
    V[VARS.TorqueOuter] = torque_outer

    # ReadGyroRate(): offset and gain, legacy sign.
    V[VARS.AngleRateGyroInner] = (g_inner - V[VARS.OffsetGyroInner]) * V[VARS.GyroGainInner]
    V[VARS.AngleRateGyroOuter] = (g_outer - V[VARS.OffsetGyroOuter]) * V[VARS.GyroGainOuter]
    V[VARS.AngleRateGyroHip] = V[VARS.AngleRateGyroOuter] - V[VARS.AngleRateGyroInner]

    heel = 0
    reset = 0
    if mode == MODE_CAL_ENCODERS:
        ci = I[INTS.CAL:INTS.CAL + N_CAL_INT]
        cf = W[WORK.CAL:WORK.CAL + N_CAL_FLOAT]
        if entry:
            calibration_restart(ci, cf)
            _forget_steps(I)
        V[VARS.CalEncodersPhase] = calibration_tick(t_ms, I[INTS.RAW:INTS.RAW + 3], I[INTS.OFFSETS:INTS.OFFSETS + 3],
                                          I[INTS.INITIAL:INTS.INITIAL + 3], bits, V[VARS.AngleEncoderInner],
                                          V[VARS.AngleEncoderOuter], ci, cf, P[PARAMS.SCHED:PARAMS.SCHED + N_SCHEDULE])
        V[VARS.PWMDesiredHip] = cf[CF_PWM_HIP]
        V[VARS.TorqueInner] = cf[CF_TORQUE_INNER]
        V[VARS.TorqueOuter] = cf[CF_TORQUE_OUTER]
        _assign_by_stance(V)
    elif mode == MODE_CAL_GYROS:
        # GyroZero(): average of the filtered codes since the mode was entered; the isosceles
        # triangle of C-2.2.2 (inner stance leg in front, feet retracted) sets every angle.
        if entry:
            W[WORK.GZ_SUM_INNER] = 0.0
            W[WORK.GZ_SUM_OUTER] = 0.0
            I[INTS.GZ_COUNT] = 0
            _forget_steps(I)
        W[WORK.GZ_SUM_INNER] += g_inner
        W[WORK.GZ_SUM_OUTER] += g_outer
        I[INTS.GZ_COUNT] += 1
        V[VARS.OffsetGyroInner] = W[WORK.GZ_SUM_INNER] / I[INTS.GZ_COUNT]
        V[VARS.OffsetGyroOuter] = W[WORK.GZ_SUM_OUTER] / I[INTS.GZ_COUNT]
        half = 0.5 * V[VARS.CorrectedAngleEncoderHip]
        V[VARS.AngleStanceLeg] = -half
        V[VARS.AngleSwingLeg] = half
        V[VARS.AngleGyroInner] = V[VARS.AngleStanceLeg]
        V[VARS.AngleGyroOuter] = V[VARS.AngleSwingLeg]
        V[VARS.StanceLeg] = STANCE_INNER
        _assign_by_stance(V)
    else:
        if mode == MODE_WALK:
            heel = _heel_strike(V, I, t_ms, P)
        elif entry:
            _forget_steps(I)
        _assign_by_stance(V)
        # Integration of the rates (rectangle rule at the nominal loop period).
        dt = P[PARAMS.DT_S]
        V[VARS.AngleStanceLeg] += dt * V[VARS.AngleRateStanceLeg]
        V[VARS.AngleSwingLeg] += dt * V[VARS.AngleRateSwingLeg]
        V[VARS.AngleGyroInner] += dt * V[VARS.AngleRateGyroInner]
        V[VARS.AngleGyroOuter] += dt * V[VARS.AngleRateGyroOuter]
        if mode == MODE_WALK and I[INTS.PENDING] == 1 and t_ms >= I[INTS.RESET_AT_MS]:
            _kinematic_reset(V, W, I, t_ms, P)
            reset = 1
        if mode == MODE_BALANCE and entry:
            # Section 5: entering balance mode sets the references of the integrated angles:
            # the outer legs at the balanced pose, the hip as the encoder reads it.
            V[VARS.AngleGyroOuter] = P[PARAMS.BALANCE_REF]
            V[VARS.AngleGyroInner] = V[VARS.AngleGyroOuter] - V[VARS.CorrectedAngleEncoderHip]
            V[VARS.StanceLeg] = STANCE_OUTER
            V[VARS.AngleStanceLeg] = V[VARS.AngleGyroOuter]
            V[VARS.AngleSwingLeg] = V[VARS.AngleGyroInner]
            _assign_by_stance(V)

    # Derived variables.
    V[VARS.AngleGyroHip] = V[VARS.AngleGyroOuter] - V[VARS.AngleGyroInner]
    source = P[PARAMS.HIP_SOURCE]
    if source == HIP_FROM_GYRO:
        hip_source = V[VARS.AngleGyroHip]
    elif source == HIP_FROM_CORRECTED:
        hip_source = V[VARS.CorrectedAngleEncoderHip]
    else:
        hip_source = V[VARS.AngleEncoderHip]
    V[VARS.AngleHip] = hip_source if V[VARS.StanceLeg] == STANCE_INNER else -hip_source
    V[VARS.AngleRateHip] = V[VARS.AngleRateSwingLeg] - V[VARS.AngleRateStanceLeg]
    V[VARS.DistanceToHeelStrike] = distance_to_heel_strike_as_printed(V[VARS.AngleStanceLeg], V[VARS.AngleSwingLeg])
    V[VARS.GBL_Hip_Backlash] = I[INTS.CAL + C_HIP_BACKLASH]
    V[VARS.AngleEncoderStiffnessInner] = W[WORK.CAL + CF_STIFFNESS_INNER]
    V[VARS.AngleEncoderStiffnessOuter] = W[WORK.CAL + CF_STIFFNESS_OUTER]
    V[VARS.Calibrated] = I[INTS.CAL + C_CALIBRATED]
    V[VARS.HeelStrike] = heel
    V[VARS.GyroReset] = reset
    V[VARS.InputMissing] = missing
    V[VARS.t_ms] = t_ms
    V[VARS.RobotMode] = mode
    I[INTS.PREV_MODE] = mode

    theta, theta_dot, phi, phi_dot, stance_angle, swing_angle = legacy_to_model(
        mode != MODE_WALK, V[VARS.StanceLeg], V[VARS.AngleStanceLeg], V[VARS.AngleRateStanceLeg], V[VARS.AngleSwingLeg],
        V[VARS.AngleRateSwingLeg], V[VARS.AngleHip], V[VARS.AngleRateHip], V[VARS.AngleGyroOuter], V[VARS.AngleRateGyroOuter],
        V[VARS.AngleGyroHip], V[VARS.AngleRateGyroHip])
    out = est[ke]
    out["t_ms"] = t_ms
    out["theta"] = theta
    out["theta_dot"] = theta_dot
    out["phi"] = phi
    out["phi_dot"] = phi_dot
    out["stance_leg_angle"] = stance_angle
    out["swing_leg_angle"] = swing_angle
    out["stance"] = np.uint8(V[VARS.StanceLeg])
    # Estimated bias: the model-convention rate the gyro reads at zero true rate.
    zero = P[PARAMS.GYRO_ZERO_CODE]
    out["gyro_bias_outer_rad_s"] = -(V[VARS.OffsetGyroOuter] - zero) * V[VARS.GyroGainOuter]
    out["gyro_bias_inner_rad_s"] = -(V[VARS.OffsetGyroInner] - zero) * V[VARS.GyroGainInner]
    out["gated"] = 0
    out["input_missing"] = missing
    out["reset_applied"] = reset
    out["no_ground_reference"] = 0  # not told: the paper's estimator integrates regardless of contact
    if write_trace == 1:
        row = trace[kt]
        for j in range(V.shape[0]):
            row[j] = V[j]


@kernel
def run_kernel(frames, est, trace, write_trace, P, V, W, I):  # pragma: no cover
    """Compiled batch: :func:`tick` on every frame; ``trace`` row k gets V when ``write_trace``."""
    for k in range(frames.shape[0]):
        tick(frames, k, est, k, trace, k if write_trace == 1 else 0, write_trace, P, V, W, I)


tick_compiled = kernel(tick)


@register_jitable
def loop_step(frames, truth, k, estimates, state):
    """The compiled step the estimator publishes (``Estimator.kernel``): :data:`tick_compiled` on
    ``frames[k]`` into ``estimates[k]``; ``state`` is (trace, P, V, W, I)."""
    trace, P, V, W, I = state
    tick_compiled(frames[k:k + 1], 0, estimates, k, trace, 0, 1, P, V, W, I)
    return True


def initial_state(P: np.ndarray, initial_counts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fresh ``V``, ``W``, ``I`` for constants ``P``: nominal offsets and gains, nothing measured.

    Until a ``cal_gyros`` block, the offsets are the nominal zero code; until a
    ``cal_encoders`` block, the counters are the hardware's, with no backlash or stiffness
    correction; the stance leg is the inner one (the calibration pose's assumption, C-2.2.2).
    Readings held over NaN start at their zero values.
    """
    V = np.zeros(N_VARS)
    V[VARS.OffsetGyroInner] = P[PARAMS.GYRO_ZERO_CODE]
    V[VARS.OffsetGyroOuter] = P[PARAMS.GYRO_ZERO_CODE]
    V[VARS.GyroGainInner] = P[PARAMS.GYRO_GAIN] * P[PARAMS.GAIN_SCALE_INNER]
    V[VARS.GyroGainOuter] = P[PARAMS.GYRO_GAIN] * P[PARAMS.GAIN_SCALE_OUTER]
    V[VARS.StanceLeg] = STANCE_INNER
    V[VARS.ResetErrorGyroInner] = np.nan
    V[VARS.ResetErrorGyroOuter] = np.nan
    W = np.zeros(N_WORK)
    W[WORK.LAST_GYRO_INNER] = P[PARAMS.GYRO_ZERO_CODE]
    W[WORK.LAST_GYRO_OUTER] = P[PARAMS.GYRO_ZERO_CODE]
    I = np.zeros(N_INT, dtype=np.int64)
    I[INTS.PREV_MODE] = -1
    I[INTS.RAW:INTS.RAW + 3] = initial_counts
    I[INTS.INITIAL:INTS.INITIAL + 3] = initial_counts
    I[INTS.LAST_STRIKE] = -1
    calibration_restart(I[INTS.CAL:INTS.CAL + N_CAL_INT], W[WORK.CAL:WORK.CAL + N_CAL_FLOAT])
    return V, W, I


@kernel
def boundary_batch(variables, out):  # pragma: no cover
    """:func:`legacy_to_model` on every row of a trace; ``out`` is (n, 6)."""
    for k in range(variables.shape[0]):
        v = variables[k]
        r = legacy_to_model(v[VARS.RobotMode] != MODE_WALK, v[VARS.StanceLeg], v[VARS.AngleStanceLeg], v[VARS.AngleRateStanceLeg],
                            v[VARS.AngleSwingLeg], v[VARS.AngleRateSwingLeg], v[VARS.AngleHip], v[VARS.AngleRateHip], v[VARS.AngleGyroOuter],
                            v[VARS.AngleRateGyroOuter], v[VARS.AngleGyroHip], v[VARS.AngleRateGyroHip])
        for j in range(6):
            out[k, j] = r[j]
