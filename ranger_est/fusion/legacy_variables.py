"""The legacy estimator's variables, state layouts and convention boundary (paper, Appendix C).

:data:`LEGACY_FIELDS` is the table of the measurement variables the robot's estimator keeps
(C-2.2: the paper's names, units and signs); the kernel's arrays are laid out from field tables
(:func:`ranger_est.layout.layout`): ``V`` by :data:`VARS` (one slot per variable, so a trace row
is a copy of it), the constants ``P`` by :data:`PARAMS`, the private floats ``W`` by
:data:`WORK` and integers ``I`` by :data:`INTS`. :func:`legacy_to_model` is the one boundary to
the model convention. The per-tick logic is :mod:`.legacy_kernel`.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from ..layout import layout
from ..records import ROBOT_MODES
from .encoder_calibration import N_CAL_FLOAT, N_CAL_INT, N_SCHEDULE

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
#: Slots of ``V`` (and columns of a trace), by the paper's names: ``V[VARS.AngleHip]``.
VARS = layout("LegacyVariables", tuple((name, 1, f"{meaning} ({unit})") for name, unit, meaning in LEGACY_FIELDS))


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
