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
integers); the constants are one float array ``P``. Slot names are the module constants below.

The compiled kernels are :func:`ranger_est.jit.kernel`: their on-disk cache follows every module
they compile in (:mod:`.encoder_calibration`, ``sensors.encoder.wrap_counter``,
``model.double_stance.eq_c2``).
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from ..jit import kernel
from ..layout import layout
from ..model.double_stance import distance_to_heel_strike_as_printed, eq_c2
from ..records import ROBOT_MODES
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

# Compiled code may call the model's numpy formulas (Eq. C-2 and the printed
# DistanceToHeelStrike) as they are: scalar arithmetic and numpy ufuncs.
register_jitable(eq_c2)
register_jitable(distance_to_heel_strike_as_printed)

MODE_STANDBY = ROBOT_MODES["standby"]
MODE_CAL_GYROS = ROBOT_MODES["cal_gyros"]
MODE_CAL_ENCODERS = ROBOT_MODES["cal_encoders"]
MODE_WALK = ROBOT_MODES["walk"]
MODE_BALANCE = ROBOT_MODES["balance"]
N_MODES = len(ROBOT_MODES)

STANCE_OUTER, STANCE_INNER = 0, 1
HIP_FROM_ENCODER, HIP_FROM_CORRECTED, HIP_FROM_GYRO = 0, 1, 2

#: The legacy measurement variables (C-2.2) kept per tick: name, unit, meaning and legacy sign.
#: Every field is float64, so a trace is a plain ``(n, len(LEGACY_FIELDS))`` float array viewed
#: with :data:`LEGACY_DTYPE`. Names not in the paper are marked "(added)".
LEGACY_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("t_ms", "ms", "GBL_Elapsed_mS, the robot clock of the frame"),
    ("RobotMode", "enum", "GBL_Data[RobotMode] in effect (records.ROBOT_MODES)"),
    ("AngleEncoderHip", "rad", "hip, + from back outer leg to front inner leg (C-2.1.1)"),
    ("CorrectedAngleEncoderHip", "rad", "AngleEncoderHip, backlash corrected by the PWM sign"),
    ("AngleRateEncoderHip", "rad/s", "hip rate from the time between encoder ticks (obsolete)"),
    ("AngleGyroHip", "rad", "AngleGyroOuter - AngleGyroInner, + as AngleEncoderHip"),
    ("AngleRateGyroHip", "rad/s", "AngleRateGyroOuter - AngleRateGyroInner"),
    ("AngleHip", "rad", "hip, + from back swing leg to front stance leg"),
    ("AngleRateHip", "rad/s", "AngleRateSwingLeg - AngleRateStanceLeg"),
    ("AngleStanceLeg", "rad", "stance leg, absolute, + from vertical to back"),
    ("AngleRateStanceLeg", "rad/s", "stance leg rate, + as the stance leg moves back"),
    ("AngleSwingLeg", "rad", "swing leg, absolute, + from vertical to back"),
    ("AngleRateSwingLeg", "rad/s", "swing leg rate, + as the swing leg moves back"),
    ("AngleGyroInner", "rad", "inner leg, absolute, + from vertical to back (integrated)"),
    ("AngleRateGyroInner", "rad/s", "(filtered code - OffsetGyroInner) * GyroGainInner, + back"),
    ("AngleGyroOuter", "rad", "outer leg, absolute, + from vertical to back (integrated)"),
    ("AngleRateGyroOuter", "rad/s", "(filtered code - OffsetGyroOuter) * GyroGainOuter, + back"),
    ("OffsetGyroInner", "ADC code", "inner gyro zero-rate code (GyroZero, C-3.3)"),
    ("OffsetGyroOuter", "ADC code", "outer gyro zero-rate code"),
    ("GyroGainInner", "(rad/s)/code", "inner gyro transduction constant, legacy sign"),
    ("GyroGainOuter", "(rad/s)/code", "outer gyro transduction constant, legacy sign"),
    ("AngleEncoderInner", "rad", "inner ankle, + from the leg to the top of the foot (toe down)"),
    ("CorrectedAngleEncoderInner", "rad", "AngleEncoderInner - stiffness * TorqueInner"),
    ("AngleRateEncoderInner", "rad/s", "inner ankle rate, - as the foot retracts"),
    ("AngleEncoderOuter", "rad", "outer ankle, + from the leg to the top of the foot (toe down)"),
    ("CorrectedAngleEncoderOuter", "rad", "AngleEncoderOuter - stiffness * TorqueOuter"),
    ("AngleRateEncoderOuter", "rad/s", "outer ankle rate, - as the foot retracts"),
    ("AngleEncoderStiffnessInner", "rad/(N m)", "inner cable compliance (C-3.1)"),
    ("AngleEncoderStiffnessOuter", "rad/(N m)", "outer cable compliance (C-3.1)"),
    ("AngleStanceFoot", "rad", "stance ankle: AngleEncoderOuter/Inner by StanceLeg"),
    ("AngleRateStanceFoot", "rad/s", "stance ankle rate"),
    ("AngleSwingFoot", "rad", "swing ankle: AngleEncoderInner/Outer by StanceLeg"),
    ("AngleRateSwingFoot", "rad/s", "swing ankle rate"),
    ("FootContactInner", "bool", "pressure on the inner heel"),
    ("FootContactOuter", "bool", "pressure on the outer heel"),
    ("StanceLeg", "enum", "stance leg: 0 outer, 1 inner"),
    ("DistanceToHeelStrike", "m", "cos(AngleStanceLeg) - cos(AngleSwingLeg)"),
    ("GBL_Hip_Backlash", "counts", "half the hip gearbox backlash (C-3.1)"),
    ("TMRA0_CNTR", "counts", "hip counter register"),
    ("TMRA2_CNTR", "counts", "inner ankle counter register"),
    ("TMRB0_CNTR", "counts", "outer ankle counter register"),
    ("PWMDesiredHip", "PWM counts", "hip PWM: the routine's command in cal_encoders, else the frame's"),
    ("TorqueInner", "N m", "inner ankle torque command (as PWMDesiredHip)"),
    ("TorqueOuter", "N m", "outer ankle torque command (as PWMDesiredHip)"),
    ("CalEncodersPhase", "enum", "(added) phase of the C-3.1 routine (encoder_calibration.PHASE_NAMES)"),
    ("Calibrated", "bool", "the encoder calibration has run to its end"),
    ("HeelStrike", "bool", "(added) StanceLeg changed this tick"),
    ("GyroReset", "bool", "(added) the kinematic reset of Eq. C-2 ran this tick"),
    ("ResetErrorGyroInner", "rad", "(added) kinematic minus integrated AngleGyroInner at its reset"),
    ("ResetErrorGyroOuter", "rad", "(added) kinematic minus integrated AngleGyroOuter at its reset"),
    ("InputMissing", "bool", "(added) a reading of the frame was NaN and its last value was held"),
)
LEGACY_NAMES = tuple(f[0] for f in LEGACY_FIELDS)
LEGACY_DTYPE = np.dtype([(name, "f8") for name in LEGACY_NAMES])
N_VARS = len(LEGACY_FIELDS)
_V = {name: i for i, name in enumerate(LEGACY_NAMES)}

V_T_MS = _V["t_ms"]
V_MODE = _V["RobotMode"]
V_ENC_HIP = _V["AngleEncoderHip"]
V_CORR_HIP = _V["CorrectedAngleEncoderHip"]
V_RATE_ENC_HIP = _V["AngleRateEncoderHip"]
V_GYRO_HIP = _V["AngleGyroHip"]
V_RATE_GYRO_HIP = _V["AngleRateGyroHip"]
V_HIP = _V["AngleHip"]
V_RATE_HIP = _V["AngleRateHip"]
V_STANCE = _V["AngleStanceLeg"]
V_RATE_STANCE = _V["AngleRateStanceLeg"]
V_SWING = _V["AngleSwingLeg"]
V_RATE_SWING = _V["AngleRateSwingLeg"]
V_GYRO_INNER = _V["AngleGyroInner"]
V_RATE_GYRO_INNER = _V["AngleRateGyroInner"]
V_GYRO_OUTER = _V["AngleGyroOuter"]
V_RATE_GYRO_OUTER = _V["AngleRateGyroOuter"]
V_OFFSET_INNER = _V["OffsetGyroInner"]
V_OFFSET_OUTER = _V["OffsetGyroOuter"]
V_GAIN_INNER = _V["GyroGainInner"]
V_GAIN_OUTER = _V["GyroGainOuter"]
V_ENC_INNER = _V["AngleEncoderInner"]
V_CORR_INNER = _V["CorrectedAngleEncoderInner"]
V_RATE_ENC_INNER = _V["AngleRateEncoderInner"]
V_ENC_OUTER = _V["AngleEncoderOuter"]
V_CORR_OUTER = _V["CorrectedAngleEncoderOuter"]
V_RATE_ENC_OUTER = _V["AngleRateEncoderOuter"]
V_STIFF_INNER = _V["AngleEncoderStiffnessInner"]
V_STIFF_OUTER = _V["AngleEncoderStiffnessOuter"]
V_STANCE_FOOT = _V["AngleStanceFoot"]
V_RATE_STANCE_FOOT = _V["AngleRateStanceFoot"]
V_SWING_FOOT = _V["AngleSwingFoot"]
V_RATE_SWING_FOOT = _V["AngleRateSwingFoot"]
V_CONTACT_INNER = _V["FootContactInner"]
V_CONTACT_OUTER = _V["FootContactOuter"]
V_STANCE_LEG = _V["StanceLeg"]
V_DISTANCE = _V["DistanceToHeelStrike"]
V_BACKLASH = _V["GBL_Hip_Backlash"]
V_CNT_HIP = _V["TMRA0_CNTR"]
V_CNT_INNER = _V["TMRA2_CNTR"]
V_CNT_OUTER = _V["TMRB0_CNTR"]
V_PWM = _V["PWMDesiredHip"]
V_TORQUE_INNER = _V["TorqueInner"]
V_TORQUE_OUTER = _V["TorqueOuter"]
V_CAL_PHASE = _V["CalEncodersPhase"]
V_CALIBRATED = _V["Calibrated"]
V_HEEL_STRIKE = _V["HeelStrike"]
V_GYRO_RESET = _V["GyroReset"]
V_RESET_ERR_INNER = _V["ResetErrorGyroInner"]
V_RESET_ERR_OUTER = _V["ResetErrorGyroOuter"]
V_MISSING = _V["InputMissing"]

#: Constants ``P`` (:func:`ranger_est.fusion.legacy.pack_parameters`).
PARAMS = layout("LegacyConstants", (
    ("DT_S", 1, "loop period, s (NominalConstants.dt_s)"),
    ("GYRO_ZERO_CODE", 1, "nominal zero-rate code"),
    ("GYRO_GAIN", 1, "nominal legacy GyroGain, (rad/s)/code"),
    ("GAIN_SCALE_INNER", 1, "initial GyroGainInner / nominal"),
    ("GAIN_SCALE_OUTER", 1, "initial GyroGainOuter / nominal"),
    ("HIP_RAD_PER_COUNT", 1, "hip encoder, rad per count"),
    ("HIP_INITIAL", 1, "counter value at hip angle 0"),
    ("ANKLE_RAD_PER_COUNT", 1, "ankle encoders, rad per count"),
    ("ANKLE_INITIAL", 1, "counter value at ankle angle 0 (-25000)"),
    ("HIP_RATE_PER_COUNT_S", 1, "(rad/s) per (counts/s), hip"),
    ("ANKLE_RATE_PER_COUNT_S", 1, "(rad/s) per (counts/s), ankles"),
    ("COUNTER_BITS", 1, "encoder counter width, bits"),
    ("L1", 1, "ankle to arc centre, m (Eq. C-1)"),
    ("L2", 1, "leg, hip to ankle, m"),
    ("RESET_DELAY_MS", 1, "GBL_Param[ResetGyroDelay], ms"),
    ("AUTO_CAL", 1, "1.0: automatic gyro calibration (C-3.3) on"),
    ("OFFSET_FRACTION", 1, "fraction of the offset error added per cycle (C-3.3)"),
    ("GAIN_FRACTION", 1, "fraction of the gain error factored in per half cycle (C-3.3)"),
    ("MIN_GAIN_ROTATION", 1, "smallest integrated rotation for a gain update, rad"),
    ("HIP_SOURCE", 1, "AngleHip from: HIP_FROM_ENCODER, HIP_FROM_CORRECTED or HIP_FROM_GYRO"),
    ("CORRECTED_ANKLES", 1, "1.0: Eq. C-2 with the cable-corrected ankle angles"),
    ("BALANCE_REF", 1, "AngleGyroOuter set on entering balance mode, legacy sign, rad"),
    ("DEFAULT_MODE", 1, "robot mode used where the frame's robot_mode is NaN or unknown"),
    ("SCHED", N_SCHEDULE, "encoder calibration schedule (EncoderCalibrationSchedule.packed)"),
))

#: Private floats ``W``.
WORK = layout("LegacyWork", (
    ("GZ_SUM_INNER", 1, "GyroZero sum of filtered inner codes"),
    ("GZ_SUM_OUTER", 1, "GyroZero sum of filtered outer codes"),
    ("LAST_GYRO_INNER", 1, "last valid inner gyro reading (held over NaN)"),
    ("LAST_GYRO_OUTER", 1, "last valid outer gyro reading"),
    ("LAST_CONTACT_INNER", 1, "last valid inner contact bit"),
    ("LAST_CONTACT_OUTER", 1, "last valid outer contact bit"),
    ("LAST_PWM", 1, "last valid hip PWM"),
    ("LAST_TORQUE_INNER", 1, "last valid inner ankle torque command"),
    ("LAST_TORQUE_OUTER", 1, "last valid outer ankle torque command"),
    ("LAST_RATE_HIP", 1, "last valid hip encoder rate"),
    ("LAST_RATE_INNER", 1, "last valid inner ankle encoder rate"),
    ("LAST_RATE_OUTER", 1, "last valid outer ankle encoder rate"),
    ("KIN_INNER", 1, "kinematic angle at the last reset of the inner gyro angle"),
    ("KIN_OUTER", 1, "kinematic angle at the last reset of the outer gyro angle"),
    ("CAL", N_CAL_FLOAT, "encoder calibration floats (encoder_calibration CF_*)"),
))

#: Private integers ``I``.
INTS = layout("LegacyInts", (
    ("PREV_MODE", 1, "robot mode of the previous tick"),
    ("OFFSETS", 3, "firmware counter offsets: hip, inner, outer"),
    ("RAW", 3, "hardware counters of this tick, last valid held"),
    ("INITIAL", 3, "EncoderZero() values"),
    ("PENDING", 1, "a kinematic reset is due"),
    ("RESET_AT_MS", 1, "time the reset is due, ms"),
    ("STRIKE_LEG", 1, "leg whose heel struck (0 outer, 1 inner)"),
    ("HAVE_INNER", 1, "a reset of the inner gyro angle has happened"),
    ("HAVE_OUTER", 1, "a reset of the outer gyro angle has happened"),
    ("LAST_STRIKE", 1, "leg of the last reset (-1 none)"),
    ("T_INNER_MS", 1, "time of the last reset of the inner gyro angle, ms"),
    ("T_OUTER_MS", 1, "time of the last reset of the outer gyro angle, ms"),
    ("GZ_COUNT", 1, "GyroZero samples"),
    ("CAL", N_CAL_INT, "encoder calibration integers (encoder_calibration C_*)"),
))
N_PARAMS, N_WORK, N_INT = PARAMS.SIZE, WORK.SIZE, INTS.SIZE


@register_jitable
def legacy_to_model(table2, stance_leg, angle_stance_leg, angle_rate_stance_leg, angle_swing_leg,
                    angle_rate_swing_leg, angle_hip, angle_rate_hip, angle_gyro_outer,
                    angle_rate_gyro_outer, angle_gyro_hip, angle_rate_gyro_hip):
    """The one boundary from the legacy variables to the model convention (scalars).

    Model convention (paper Section 2, ``docs/model.md``): theta is the outer leg's foot->hip
    axis from vertical, counterclockwise positive (a leg whose foot is in front of its hip has
    theta > 0); phi is the inner leg relative to the outer, CCW positive; walking is world +x.

    Sign table (legacy variable -> model quantity):

    ========================  ===========================  ===============================
    legacy variable           legacy sign (C-2.1)          model
    ========================  ===========================  ===============================
    AngleStanceLeg            + from vertical to back      stance_leg_angle = -AngleStanceLeg
    AngleSwingLeg             + from vertical to back      swing_leg_angle = -AngleSwingLeg
    AngleRateStanceLeg        + as the leg moves back      stance rate = -AngleRateStanceLeg
    AngleGyroOuter            + from vertical to back      theta = -AngleGyroOuter   (Table 2)
    AngleRateGyroOuter        + as the leg moves back      theta_dot = -AngleRateGyroOuter
    AngleGyroHip              + back outer to front inner  phi = +AngleGyroHip       (Table 2)
    AngleRateGyroHip          as AngleGyroHip              phi_dot = +AngleRateGyroHip
    AngleEncoderHip           + back outer to front inner  phi = +AngleEncoderHip
    AngleHip                  + back swing to front stance phi = +AngleHip (inner stance),
                                                           phi = -AngleHip (outer stance)
    AngleRateHip              as AngleHip                  phi_dot likewise
    AngleEncoderInner/Outer   + leg to top of foot         psi (model.feet) = +AngleEncoder*
    ========================  ===========================  ===============================

    Mapping. ``table2`` true (balance, standby and the calibration modes): Table 2, theta from
    the outer gyro angle and phi from the gyro hip angle (the table's phi_dot entry names
    AngleRateGyroOuter, a misprint for the difference it describes, AngleRateGyroHip).
    ``table2`` false (walking): theta is the outer leg's absolute angle, the stance or the swing
    angle according to ``stance_leg`` (0 outer, 1 inner), and phi is AngleHip with the sign of
    the stance leg.

    Returns
    -------
    theta, theta_dot, phi, phi_dot, stance_leg_angle, swing_leg_angle : float
        rad and rad/s, model convention.
    """
    stance_angle = -angle_stance_leg
    swing_angle = -angle_swing_leg
    if table2:
        return (-angle_gyro_outer, -angle_rate_gyro_outer, angle_gyro_hip, angle_rate_gyro_hip,
                stance_angle, swing_angle)
    if stance_leg == STANCE_INNER:
        return (-angle_swing_leg, -angle_rate_swing_leg, angle_hip, angle_rate_hip,
                stance_angle, swing_angle)
    return (-angle_stance_leg, -angle_rate_stance_leg, -angle_hip, -angle_rate_hip,
            stance_angle, swing_angle)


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
    if V[V_STANCE_LEG] == STANCE_INNER:
        V[V_RATE_STANCE] = V[V_RATE_GYRO_INNER]
        V[V_RATE_SWING] = V[V_RATE_GYRO_OUTER]
        V[V_STANCE_FOOT] = V[V_ENC_INNER]
        V[V_RATE_STANCE_FOOT] = V[V_RATE_ENC_INNER]
        V[V_SWING_FOOT] = V[V_ENC_OUTER]
        V[V_RATE_SWING_FOOT] = V[V_RATE_ENC_OUTER]
    else:
        V[V_RATE_STANCE] = V[V_RATE_GYRO_OUTER]
        V[V_RATE_SWING] = V[V_RATE_GYRO_INNER]
        V[V_STANCE_FOOT] = V[V_ENC_OUTER]
        V[V_RATE_STANCE_FOOT] = V[V_RATE_ENC_OUTER]
        V[V_SWING_FOOT] = V[V_ENC_INNER]
        V[V_RATE_SWING_FOOT] = V[V_RATE_ENC_INNER]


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
    hip = V[V_ENC_HIP]
    strike = -1
    if hip > 0.0 and V[V_CONTACT_INNER] == 1.0 and V[V_STANCE_LEG] != STANCE_INNER:
        strike = STANCE_INNER
    elif hip < 0.0 and V[V_CONTACT_OUTER] == 1.0 and V[V_STANCE_LEG] != STANCE_OUTER:
        strike = STANCE_OUTER
    if strike < 0:
        return 0
    V[V_STANCE_LEG] = strike
    old_stance = V[V_STANCE]
    V[V_STANCE] = V[V_SWING]
    V[V_SWING] = old_stance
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
    hip = abs(V[V_CORR_HIP])
    if P[PARAMS.CORRECTED_ANKLES] == 1.0:
        inner_stance = V[V_STANCE_LEG] == STANCE_INNER
        swing_foot = V[V_CORR_OUTER] if inner_stance else V[V_CORR_INNER]
        stance_foot = V[V_CORR_INNER] if inner_stance else V[V_CORR_OUTER]
    else:
        swing_foot = V[V_SWING_FOOT]
        stance_foot = V[V_STANCE_FOOT]
    V[V_SWING] = eq_c2(abs(swing_foot), hip, abs(stance_foot), P[PARAMS.L1], P[PARAMS.L2])
    V[V_STANCE] = V[V_SWING] - hip
    kin_stance = V[V_STANCE]
    kin_swing = V[V_SWING]
    auto = P[PARAMS.AUTO_CAL] == 1.0
    if I[INTS.STRIKE_LEG] == STANCE_INNER:
        err = kin_stance - V[V_GYRO_INNER]
        V[V_RESET_ERR_INNER] = err
        if auto and I[INTS.HAVE_INNER] == 1:
            elapsed_s = (t_ms - I[INTS.T_INNER_MS]) / 1000.0
            if elapsed_s > 0.0:
                V[V_OFFSET_INNER] -= P[PARAMS.OFFSET_FRACTION] * err / (V[V_GAIN_INNER] * elapsed_s)
        if auto and I[INTS.HAVE_OUTER] == 1 and I[INTS.LAST_STRIKE] == STANCE_OUTER:
            V[V_GAIN_OUTER] = _gain_update(V[V_GAIN_OUTER], kin_swing - W[WORK.KIN_OUTER],
                                           V[V_GYRO_OUTER] - W[WORK.KIN_OUTER], P)
        V[V_GYRO_INNER] = kin_stance
        W[WORK.KIN_INNER] = kin_stance
        I[INTS.T_INNER_MS] = t_ms
        I[INTS.HAVE_INNER] = 1
    else:
        err = kin_stance - V[V_GYRO_OUTER]
        V[V_RESET_ERR_OUTER] = err
        if auto and I[INTS.HAVE_OUTER] == 1:
            elapsed_s = (t_ms - I[INTS.T_OUTER_MS]) / 1000.0
            if elapsed_s > 0.0:
                V[V_OFFSET_OUTER] -= P[PARAMS.OFFSET_FRACTION] * err / (V[V_GAIN_OUTER] * elapsed_s)
        if auto and I[INTS.HAVE_INNER] == 1 and I[INTS.LAST_STRIKE] == STANCE_INNER:
            V[V_GAIN_INNER] = _gain_update(V[V_GAIN_INNER], kin_swing - W[WORK.KIN_INNER],
                                           V[V_GYRO_INNER] - W[WORK.KIN_INNER], P)
        V[V_GYRO_OUTER] = kin_stance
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
    V[V_CNT_HIP] = hip_counter
    V[V_CNT_INNER] = inner_counter
    V[V_CNT_OUTER] = outer_counter
    hip_gain = P[PARAMS.HIP_RAD_PER_COUNT]
    V[V_ENC_HIP] = (hip_counter - P[PARAMS.HIP_INITIAL]) * hip_gain
    backlash = I[INTS.CAL + C_HIP_BACKLASH]
    corrected = hip_counter
    if pwm > 0.0:
        corrected = hip_counter - backlash
    elif pwm < 0.0:
        corrected = hip_counter + backlash
    V[V_CORR_HIP] = (corrected - P[PARAMS.HIP_INITIAL]) * hip_gain
    V[V_RATE_ENC_HIP] = rate_hip * P[PARAMS.HIP_RATE_PER_COUNT_S]
    ankle_gain = P[PARAMS.ANKLE_RAD_PER_COUNT]
    V[V_ENC_INNER] = (inner_counter - P[PARAMS.ANKLE_INITIAL]) * ankle_gain
    V[V_ENC_OUTER] = (outer_counter - P[PARAMS.ANKLE_INITIAL]) * ankle_gain
    V[V_CORR_INNER] = V[V_ENC_INNER] - W[WORK.CAL + CF_STIFFNESS_INNER] * torque_inner
    V[V_CORR_OUTER] = V[V_ENC_OUTER] - W[WORK.CAL + CF_STIFFNESS_OUTER] * torque_outer
    V[V_RATE_ENC_INNER] = rate_inner * P[PARAMS.ANKLE_RATE_PER_COUNT_S]
    V[V_RATE_ENC_OUTER] = rate_outer * P[PARAMS.ANKLE_RATE_PER_COUNT_S]
    V[V_CONTACT_INNER] = contact_inner
    V[V_CONTACT_OUTER] = contact_outer
    V[V_PWM] = pwm
    V[V_TORQUE_INNER] = torque_inner
    V[V_TORQUE_OUTER] = torque_outer

    # ReadGyroRate(): offset and gain, legacy sign.
    V[V_RATE_GYRO_INNER] = (g_inner - V[V_OFFSET_INNER]) * V[V_GAIN_INNER]
    V[V_RATE_GYRO_OUTER] = (g_outer - V[V_OFFSET_OUTER]) * V[V_GAIN_OUTER]
    V[V_RATE_GYRO_HIP] = V[V_RATE_GYRO_OUTER] - V[V_RATE_GYRO_INNER]

    heel = 0
    reset = 0
    if mode == MODE_CAL_ENCODERS:
        ci = I[INTS.CAL:INTS.CAL + N_CAL_INT]
        cf = W[WORK.CAL:WORK.CAL + N_CAL_FLOAT]
        if entry:
            calibration_restart(ci, cf)
            _forget_steps(I)
        V[V_CAL_PHASE] = calibration_tick(t_ms, I[INTS.RAW:INTS.RAW + 3], I[INTS.OFFSETS:INTS.OFFSETS + 3],
                                          I[INTS.INITIAL:INTS.INITIAL + 3], bits, V[V_ENC_INNER],
                                          V[V_ENC_OUTER], ci, cf, P[PARAMS.SCHED:PARAMS.SCHED + N_SCHEDULE])
        V[V_PWM] = cf[CF_PWM_HIP]
        V[V_TORQUE_INNER] = cf[CF_TORQUE_INNER]
        V[V_TORQUE_OUTER] = cf[CF_TORQUE_OUTER]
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
        V[V_OFFSET_INNER] = W[WORK.GZ_SUM_INNER] / I[INTS.GZ_COUNT]
        V[V_OFFSET_OUTER] = W[WORK.GZ_SUM_OUTER] / I[INTS.GZ_COUNT]
        half = 0.5 * V[V_CORR_HIP]
        V[V_STANCE] = -half
        V[V_SWING] = half
        V[V_GYRO_INNER] = V[V_STANCE]
        V[V_GYRO_OUTER] = V[V_SWING]
        V[V_STANCE_LEG] = STANCE_INNER
        _assign_by_stance(V)
    else:
        if mode == MODE_WALK:
            heel = _heel_strike(V, I, t_ms, P)
        elif entry:
            _forget_steps(I)
        _assign_by_stance(V)
        # Integration of the rates (rectangle rule at the nominal loop period).
        dt = P[PARAMS.DT_S]
        V[V_STANCE] += dt * V[V_RATE_STANCE]
        V[V_SWING] += dt * V[V_RATE_SWING]
        V[V_GYRO_INNER] += dt * V[V_RATE_GYRO_INNER]
        V[V_GYRO_OUTER] += dt * V[V_RATE_GYRO_OUTER]
        if mode == MODE_WALK and I[INTS.PENDING] == 1 and t_ms >= I[INTS.RESET_AT_MS]:
            _kinematic_reset(V, W, I, t_ms, P)
            reset = 1
        if mode == MODE_BALANCE and entry:
            # Section 5: entering balance mode sets the references of the integrated angles:
            # the outer legs at the balanced pose, the hip as the encoder reads it.
            V[V_GYRO_OUTER] = P[PARAMS.BALANCE_REF]
            V[V_GYRO_INNER] = V[V_GYRO_OUTER] - V[V_CORR_HIP]
            V[V_STANCE_LEG] = STANCE_OUTER
            V[V_STANCE] = V[V_GYRO_OUTER]
            V[V_SWING] = V[V_GYRO_INNER]
            _assign_by_stance(V)

    # Derived variables.
    V[V_GYRO_HIP] = V[V_GYRO_OUTER] - V[V_GYRO_INNER]
    source = P[PARAMS.HIP_SOURCE]
    if source == HIP_FROM_GYRO:
        hip_source = V[V_GYRO_HIP]
    elif source == HIP_FROM_CORRECTED:
        hip_source = V[V_CORR_HIP]
    else:
        hip_source = V[V_ENC_HIP]
    V[V_HIP] = hip_source if V[V_STANCE_LEG] == STANCE_INNER else -hip_source
    V[V_RATE_HIP] = V[V_RATE_SWING] - V[V_RATE_STANCE]
    V[V_DISTANCE] = distance_to_heel_strike_as_printed(V[V_STANCE], V[V_SWING])
    V[V_BACKLASH] = I[INTS.CAL + C_HIP_BACKLASH]
    V[V_STIFF_INNER] = W[WORK.CAL + CF_STIFFNESS_INNER]
    V[V_STIFF_OUTER] = W[WORK.CAL + CF_STIFFNESS_OUTER]
    V[V_CALIBRATED] = I[INTS.CAL + C_CALIBRATED]
    V[V_HEEL_STRIKE] = heel
    V[V_GYRO_RESET] = reset
    V[V_MISSING] = missing
    V[V_T_MS] = t_ms
    V[V_MODE] = mode
    I[INTS.PREV_MODE] = mode

    theta, theta_dot, phi, phi_dot, stance_angle, swing_angle = legacy_to_model(
        mode != MODE_WALK, V[V_STANCE_LEG], V[V_STANCE], V[V_RATE_STANCE], V[V_SWING],
        V[V_RATE_SWING], V[V_HIP], V[V_RATE_HIP], V[V_GYRO_OUTER], V[V_RATE_GYRO_OUTER],
        V[V_GYRO_HIP], V[V_RATE_GYRO_HIP])
    out = est[ke]
    out["t_ms"] = t_ms
    out["theta"] = theta
    out["theta_dot"] = theta_dot
    out["phi"] = phi
    out["phi_dot"] = phi_dot
    out["stance_leg_angle"] = stance_angle
    out["swing_leg_angle"] = swing_angle
    out["stance"] = np.uint8(V[V_STANCE_LEG])
    # Estimated bias: the model-convention rate the gyro reads at zero true rate.
    zero = P[PARAMS.GYRO_ZERO_CODE]
    out["gyro_bias_outer_rad_s"] = -(V[V_OFFSET_OUTER] - zero) * V[V_GAIN_OUTER]
    out["gyro_bias_inner_rad_s"] = -(V[V_OFFSET_INNER] - zero) * V[V_GAIN_INNER]
    out["gated"] = 0
    out["input_missing"] = missing
    out["reset_applied"] = reset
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
    V[V_OFFSET_INNER] = P[PARAMS.GYRO_ZERO_CODE]
    V[V_OFFSET_OUTER] = P[PARAMS.GYRO_ZERO_CODE]
    V[V_GAIN_INNER] = P[PARAMS.GYRO_GAIN] * P[PARAMS.GAIN_SCALE_INNER]
    V[V_GAIN_OUTER] = P[PARAMS.GYRO_GAIN] * P[PARAMS.GAIN_SCALE_OUTER]
    V[V_STANCE_LEG] = STANCE_INNER
    V[V_RESET_ERR_INNER] = np.nan
    V[V_RESET_ERR_OUTER] = np.nan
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
        r = legacy_to_model(v[V_MODE] != MODE_WALK, v[V_STANCE_LEG], v[V_STANCE], v[V_RATE_STANCE],
                            v[V_SWING], v[V_RATE_SWING], v[V_HIP], v[V_RATE_HIP], v[V_GYRO_OUTER],
                            v[V_RATE_GYRO_OUTER], v[V_GYRO_HIP], v[V_RATE_GYRO_HIP])
        for j in range(6):
            out[k, j] = r[j]
