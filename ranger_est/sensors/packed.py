"""Packed arrays of the sensor kernel: their column layouts, and packing a suite's parameters.

The compiled sensor model (:mod:`ranger_est.sensors.kernel`) takes plain arrays: the float and
int constants of a realization (``kf``, ``ki``), the filter coefficients, and the mutable real
and int state (``sf``, ``si``) with the filter delays. This module names their columns (the
module constants below, built with :func:`ranger_est.layout.layout`), the columns of the hidden
truth and noise rows, the frame fields a tick writes with their freshness bits, and packs a
:class:`SensorSuiteParameters` with a :class:`SensorRealization` into those arrays
(:func:`pack_constants`, :func:`initial_state`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..layout import layout
from ..records import FRESH_BITS
from .encoder import edge_count, ticks_per_loop
from .filters import DigitalFilter, pack_filters
from .random_stream import CHANNEL

# Layout of the packed float constants ``kf``: blocks (offsets from the table) and columns within
# a block. Gyro blocks and accelerometer-axis blocks share the sensor columns below; EXTRA is the
# cross-axis sensitivity of a gyro and the enabled flag (1.0 / 0.0) of an accelerometer axis.
ZERO_V, VOLTS_PER_UNIT, RANGE, LSB_V, MAX_CODE, WHITE_STD, BIAS_STEP, GAIN_ERROR, EXTRA = range(9)
BELOW_HIP, GRAVITY, COS_MIS, SIN_MIS = range(4)
OOP_ALPHA, OOP_DRIVE, PWM_PER_NM, PWM_LIMIT, CONTACT_THRESHOLD = range(5)
UNLOADED, PER_NEWTON, HEEL_GAIN, CONTACT_NOISE, RAW_MAX = range(5)
COMPLIANCE, ENGAGE, HALF_BACKLASH, BACKLASH_START, COUNTS_PER_RAD, PHASE, TIMER_S, TIMEOUT_S = range(8)
JOINT_STRIDE = 8
N_JOINTS = 3  # 0 hip, 1 outer ankle, 2 inner ankle
N_EDGES = 4  # edge-position errors per joint
FLOAT_CONSTANTS = layout("SensorFloatConstants", (
    ("GYRO_OUTER", 9, "outer gyro (ZERO_V .. EXTRA)"),
    ("GYRO_INNER", 9, "inner gyro"),
    ("ACCEL_Z", 9, "accelerometer Z axis"),
    ("ACCEL_X", 9, "accelerometer X axis"),
    ("GEOMETRY", 4, "accelerometer mounting: BELOW_HIP, GRAVITY, COS_MIS, SIN_MIS"),
    ("MISC", 5, "OOP_ALPHA, OOP_DRIVE, PWM_PER_NM, PWM_LIMIT, CONTACT_THRESHOLD"),
    ("CONTACT_OUTER", 5, "outer contact sensor (UNLOADED .. RAW_MAX)"),
    ("CONTACT_INNER", 5, "inner contact sensor"),
    ("JOINT", N_JOINTS * JOINT_STRIDE, "per joint j at JOINT + 8 j: COMPLIANCE .. TIMEOUT_S"),
    ("EDGES", N_JOINTS * N_EDGES, "per joint j at EDGES + 4 j: edge-position errors, counts"),
))
GYRO_OUTER, GYRO_INNER = FLOAT_CONSTANTS.GYRO_OUTER, FLOAT_CONSTANTS.GYRO_INNER
ACCEL_Z, ACCEL_X = FLOAT_CONSTANTS.ACCEL_Z, FLOAT_CONSTANTS.ACCEL_X
GEOMETRY, MISC = FLOAT_CONSTANTS.GEOMETRY, FLOAT_CONSTANTS.MISC
CONTACT_OUTER, CONTACT_INNER = FLOAT_CONSTANTS.CONTACT_OUTER, FLOAT_CONSTANTS.CONTACT_INNER
JOINT, EDGES = FLOAT_CONSTANTS.JOINT, FLOAT_CONSTANTS.EDGES
N_FLOAT_CONSTANTS = FLOAT_CONSTANTS.SIZE
# Packed int constants ``ki``: 4 per joint, then the filter kind and the active flag per channel.
INITIAL_COUNTS, COUNTER_BITS, COUNT_AT_ZERO, TICKS_PER_LOOP = range(4)
JOINT_INT_STRIDE = 4
# Filter kinds (first index of the packed coefficients) and channels (rows of the filter state)
F_GYRO, F_ACCEL, F_CONTACT = range(3)
CH_GYRO_OUTER, CH_GYRO_INNER, CH_ACCEL_Z, CH_ACCEL_X, CH_CONTACT_OUTER, CH_CONTACT_INNER = range(6)
N_FILTER_CHANNELS = 6
# Sensor groups read at their own rates (SamplingNominal), in the order of READ_EVERY.
R_GYRO, R_ACCEL, R_ENCODER, R_CONTACT = range(4)
INT_CONSTANTS = layout("SensorIntConstants", (
    ("JOINTS", N_JOINTS * JOINT_INT_STRIDE, "per joint j at 4 j: INITIAL_COUNTS .. TICKS_PER_LOOP"),
    ("CHANNEL_KIND", N_FILTER_CHANNELS, "filter kind of each channel (F_*)"),
    ("CHANNEL_ACTIVE", N_FILTER_CHANNELS, "1 where the channel is present"),
    ("READ_EVERY", 4, "ticks between reads of the gyros, accelerometer, encoders, contacts (R_*)"),
))
CHANNEL_KIND, CHANNEL_ACTIVE = INT_CONSTANTS.CHANNEL_KIND, INT_CONSTANTS.CHANNEL_ACTIVE
READ_EVERY = INT_CONSTANTS.READ_EVERY
N_INT_CONSTANTS = INT_CONSTANTS.SIZE
CHANNEL_KINDS = (F_GYRO, F_GYRO, F_ACCEL, F_ACCEL, F_CONTACT, F_CONTACT)
# Real state ``sf``: sensor state, then per-tick scratch (filter inputs/outputs, joint inputs and
# outputs) through which the tick hands values to the per-channel and per-joint loops.
REAL_STATE = layout("SensorRealState", (
    ("BIAS_GYRO_OUTER", 1, "outer gyro bias, rad/s"),
    ("BIAS_GYRO_INNER", 1, "inner gyro bias, rad/s"),
    ("BIAS_ACCEL_Z", 1, "Z accelerometer bias, m/s^2"),
    ("BIAS_ACCEL_X", 1, "X accelerometer bias, m/s^2"),
    ("OOP", 1, "out-of-plane rate, rad/s"),
    ("MOTOR", N_JOINTS, "motor-side angle per joint, rad"),
    ("C_PREV", N_JOINTS, "previous continuous count per joint"),
    ("RATE", N_JOINTS, "encoder rate per joint, counts/s"),
    ("FILTER_IN", N_FILTER_CHANNELS, "filter input per channel (scratch)"),
    ("FILTER_OUT", N_FILTER_CHANNELS, "filter output per channel (scratch)"),
    ("JOINT_ANGLE", N_JOINTS, "joint angle input per joint (scratch)"),
    ("JOINT_TORQUE", N_JOINTS, "joint torque input per joint (scratch)"),
    ("JOINT_COMMAND", N_JOINTS, "joint command input per joint (scratch)"),
    ("COUNTER", N_JOINTS, "counter output per joint (scratch)"),
    ("COUNTER_RATE", N_JOINTS, "counter rate output per joint (scratch)"),
    ("JOINT_GAP", N_JOINTS, "motor-side offset imposed by an external actuator model, NaN if none"),
    ("HELD_INPUT", N_FILTER_CHANNELS, "last read raw code of each filter channel (held between reads)"),
    ("HELD_COUNTER", N_JOINTS, "last read counter per joint"),
    ("HELD_RATE", N_JOINTS, "last read counter rate per joint"),
))
(S_BIAS_GYRO_OUTER, S_BIAS_GYRO_INNER, S_BIAS_ACCEL_Z, S_BIAS_ACCEL_X, S_OOP, S_MOTOR, S_C_PREV,
 S_RATE, S_FILTER_IN, S_FILTER_OUT, S_JOINT_ANGLE, S_JOINT_TORQUE, S_JOINT_COMMAND, S_COUNTER,
 S_COUNTER_RATE, S_JOINT_GAP, S_HELD_INPUT, S_HELD_COUNTER, S_HELD_RATE, N_REAL_STATE) = REAL_STATE
# Integer state ``si``
INT_STATE = layout("SensorIntState", (
    ("TICK", 1, "ticks done"),
    ("CNT_PREV", N_JOINTS, "previous counter value per joint"),
    ("STAMP", N_JOINTS, "time stamp of the last edge per joint"),
    ("HAS_STAMP", N_JOINTS, "an edge has been seen, per joint"),
    ("CNT_AT", N_JOINTS, "count at the last edge per joint"),
))
I_TICK, I_CNT_PREV, I_STAMP, I_HAS_STAMP, I_CNT_AT, N_INT_STATE = INT_STATE
# Columns of the hidden-truth rows written each tick
HIDDEN_NAMES = (
    "gyro_bias_outer_rad_s",
    "gyro_bias_inner_rad_s",
    "out_of_plane_rate_rad_s",
    "accel_z_bias_m_s2",
    "accel_x_bias_m_s2",
    "hip_motor_rad",
    "ankle_outer_motor_rad",
    "ankle_inner_motor_rad",
)
H_GYRO_OUTER, H_GYRO_INNER, H_OOP, H_ACCEL_Z, H_ACCEL_X, H_MOTOR = 0, 1, 2, 3, 4, 5

#: Frame fields written by :func:`tick` (any other field of FRAME_DTYPE stays NaN).
WRITTEN_FRAME_FIELDS = (
    "t_ms", "gyro_outer_adc", "gyro_inner_adc", "gyro_outer_filtered", "gyro_inner_filtered",
    "accel_z_adc", "accel_z_filtered", "accel_x_adc", "accel_x_filtered", "hip_counts",
    "ankle_outer_counts", "ankle_inner_counts", "hip_rate_counts_s", "ankle_outer_rate_counts_s",
    "ankle_inner_rate_counts_s", "contact_outer_raw", "contact_inner_raw", "contact_outer",
    "contact_inner", "hip_pwm", "hip_torque_cmd_nm", "ankle_outer_torque_cmd_nm",
    "ankle_inner_torque_cmd_nm", "robot_mode", "fresh",
)

#: ``fresh`` bits of each sensor group's frame fields (a raw reading and its filtered value).
FRESH_GYRO = (FRESH_BITS["gyro_outer_adc"] | FRESH_BITS["gyro_inner_adc"] | FRESH_BITS["gyro_outer_filtered"]
              | FRESH_BITS["gyro_inner_filtered"])
FRESH_ACCEL = (FRESH_BITS["accel_z_adc"] | FRESH_BITS["accel_z_filtered"] | FRESH_BITS["accel_x_adc"]
               | FRESH_BITS["accel_x_filtered"])
FRESH_ENCODER = (FRESH_BITS["hip_counts"] | FRESH_BITS["ankle_outer_counts"] | FRESH_BITS["ankle_inner_counts"]
                 | FRESH_BITS["hip_rate_counts_s"] | FRESH_BITS["ankle_outer_rate_counts_s"]
                 | FRESH_BITS["ankle_inner_rate_counts_s"])
FRESH_CONTACT = (FRESH_BITS["contact_outer_raw"] | FRESH_BITS["contact_inner_raw"] | FRESH_BITS["contact_outer"]
                 | FRESH_BITS["contact_inner"])
#: The commands and the robot mode are set every tick.
FRESH_COMMANDS = (FRESH_BITS["hip_pwm"] | FRESH_BITS["hip_torque_cmd_nm"] | FRESH_BITS["ankle_outer_torque_cmd_nm"]
                  | FRESH_BITS["ankle_inner_torque_cmd_nm"] | FRESH_BITS["robot_mode"])

# Columns of the per-tick noise rows.
Z_OOP = CHANNEL["out_of_plane_drive"]
Z_GYRO_WHITE_OUTER, Z_GYRO_WHITE_INNER = CHANNEL["gyro_outer_white"], CHANNEL["gyro_inner_white"]
Z_GYRO_STEP_OUTER, Z_GYRO_STEP_INNER = CHANNEL["gyro_outer_bias_step"], CHANNEL["gyro_inner_bias_step"]
Z_ACCEL_WHITE_Z, Z_ACCEL_WHITE_X = CHANNEL["accel_z_white"], CHANNEL["accel_x_white"]
Z_ACCEL_STEP_Z, Z_ACCEL_STEP_X = CHANNEL["accel_z_bias_step"], CHANNEL["accel_x_bias_step"]
Z_CONTACT_OUTER, Z_CONTACT_INNER = CHANNEL["contact_outer_white"], CHANNEL["contact_inner_white"]


class Constants(NamedTuple):
    """Packed per-run constants: floats ``kf``, ints ``ki``, filter coefficients (kind, row, i)."""

    kf: np.ndarray
    ki: np.ndarray
    filters: np.ndarray


class State(NamedTuple):
    """Mutable per-run state: reals ``sf``, ints ``si``, filter delays (channel, i)."""

    sf: np.ndarray
    si: np.ndarray
    fz: np.ndarray


def pack_constants(params, realization) -> Constants:
    """Pack a :class:`SensorSuiteParameters` and a :class:`SensorRealization` into arrays."""
    nom, hw, real = params.nominal, params.hardware, realization
    fs, dt = nom.loop_rate_hz, nom.dt_s
    half_band = math.sqrt(fs / 2.0)
    kf = np.zeros(N_FLOAT_CONSTANTS)
    g_nom, a_nom = nom.gyro, nom.accelerometer
    for base, imp, gain in ((GYRO_OUTER, hw.gyro_outer, real.gyro_outer_gain_error),
                            (GYRO_INNER, hw.gyro_inner, real.gyro_inner_gain_error)):
        kf[base: base + 9] = (
            g_nom.zero_v, g_nom.mounting_sign * g_nom.sensitivity_v_per_rad_s, g_nom.range_rad_s,
            g_nom.adc.lsb_v, float(g_nom.adc.max_code), imp.noise_density_rad_s_rthz * half_band,
            imp.bias_random_walk_rad_s_rts * math.sqrt(dt), gain, imp.cross_axis_sensitivity)
    acc = hw.accelerometer
    for base, gain, enabled in ((ACCEL_Z, real.accel_z_gain_error, True),
                                (ACCEL_X, real.accel_x_gain_error, a_nom.x_axis_enabled)):
        kf[base: base + 9] = (
            a_nom.zero_v, a_nom.sensitivity_v_per_m_s2, a_nom.range_m_s2, a_nom.adc.lsb_v,
            float(a_nom.adc.max_code), acc.noise_density_m_s2_rthz * half_band,
            acc.bias_random_walk_m_s2_rts * math.sqrt(dt), gain, 1.0 if enabled else 0.0)
    kf[GEOMETRY: GEOMETRY + 4] = (a_nom.leg_length_m - a_nom.distance_from_foot_m, a_nom.gravity_m_s2,
                                  math.cos(acc.misalignment_rad), math.sin(acc.misalignment_rad))
    alpha = math.exp(-dt / hw.out_of_plane.correlation_time_s)
    kf[MISC: MISC + 5] = (alpha, hw.out_of_plane.rate_std_rad_s * math.sqrt(1.0 - alpha * alpha),
                          nom.hip_drive.pwm_per_nm, float(nom.hip_drive.pwm_limit),
                          nom.contact.threshold_raw)
    for base, c in ((CONTACT_OUTER, hw.contact_outer), (CONTACT_INNER, hw.contact_inner)):
        kf[base: base + 5] = (c.unloaded_raw, (c.loaded_raw - c.unloaded_raw) / c.reference_load_n,
                              c.heel_corner_gain, c.noise_std_raw, c.raw_max)
    joints = ((nom.hip_encoder, hw.hip_encoder), (nom.ankle_encoder, hw.ankle_outer_encoder),
              (nom.ankle_encoder, hw.ankle_inner_encoder))
    ki = np.zeros(N_INT_CONSTANTS, dtype=np.int64)
    for j, (enc, imp) in enumerate(joints):
        kf[EDGES + 4 * j: EDGES + 4 * j + 4] = real.encoder_edges_counts[j]
        phase = float(real.encoder_phase_counts[j])
        kf[JOINT + JOINT_STRIDE * j: JOINT + JOINT_STRIDE * (j + 1)] = (
            imp.compliance_rad_per_nm, imp.engage_torque_nm, 0.5 * imp.backlash_rad,
            real.backlash_start_rad[j], enc.count_sign * enc.counts_per_rad, phase,
            enc.timer_resolution_s, enc.rate_timeout_s)
        ki[JOINT_INT_STRIDE * j: JOINT_INT_STRIDE * (j + 1)] = (
            enc.initial_counts, enc.counter_bits, edge_count(phase, kf, EDGES + 4 * j),
            ticks_per_loop(enc, fs))
    ki[CHANNEL_KIND: CHANNEL_KIND + N_FILTER_CHANNELS] = CHANNEL_KINDS
    ki[CHANNEL_ACTIVE: CHANNEL_ACTIVE + N_FILTER_CHANNELS] = 1
    ki[CHANNEL_ACTIVE + CH_ACCEL_X] = 1 if a_nom.x_axis_enabled else 0
    sampling = nom.sampling
    ki[READ_EVERY: READ_EVERY + 4] = (sampling.gyro_ticks, sampling.accelerometer_ticks,
                                      sampling.encoder_ticks, sampling.contact_ticks)
    f = nom.filters
    filters = pack_filters([DigitalFilter.butterworth(f.order, cut, fs)
                            for cut in (f.gyro_cutoff_hz, f.accelerometer_cutoff_hz, f.contact_cutoff_hz)])
    return Constants(kf, ki, filters)


def initial_state(params, realization) -> State:
    """The state before tick 0: biases at their turn-on offsets, nothing else started."""
    sf = np.zeros(N_REAL_STATE)
    sf[S_BIAS_GYRO_OUTER] = realization.gyro_outer_offset_rad_s
    sf[S_BIAS_GYRO_INNER] = realization.gyro_inner_offset_rad_s
    sf[S_BIAS_ACCEL_Z] = realization.accel_z_offset_m_s2
    sf[S_BIAS_ACCEL_X] = realization.accel_x_offset_m_s2
    return State(sf, np.zeros(N_INT_STATE, dtype=np.int64),
                 np.zeros((N_FILTER_CHANNELS, params.nominal.filters.order)))
