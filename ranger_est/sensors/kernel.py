"""The per-tick sensor model of the whole suite, written once, run interpreted or compiled.

:func:`tick` advances every sensor by one loop tick: it reads one truth record (and one command
record), one row of standard normals, the packed constants of a realization and the mutable
state, and writes one frame record. It is a plain Python function registered with
:func:`numba.extending.register_jitable`, so

* called from Python it is the *plain reference* (every model function interpreted), the peer
  of the benchmark and the oracle of the equality tests;
* :func:`run_batch` (compiled) loops it over a whole trajectory (the batch mode) or over a single
  record (the streaming mode).

All three give the same bytes (tested). Packing of parameters into arrays is in
:func:`pack_constants`; column names of the packed arrays are the module constants below.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import types
from numba.extending import overload, register_jitable

from ..jit import kernel
from ..layout import layout
from ..records import FRESH_BITS
from .accelerometer import accel_code, misaligned, specific_force
from .adc import clip, round_half_up
from .contact import contact_bit, contact_raw
from .encoder import (
    edge_count,
    edge_stamp,
    engage_sign,
    held_rate,
    play_step,
    ticks_per_loop,
    wrap_counter,
)
from .filters import DigitalFilter, df2t_channels, pack_filters
from .gyro import gyro_code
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


#: Optional command field: hip motor-side angle minus phi imposed by an external actuator model.
EXTERNAL_BACKLASH_FIELD = "hip_backlash_rad"


def external_hip_gap(command):
    """The command record's external hip backlash offset, rad, or NaN if its dtype has none."""
    if EXTERNAL_BACKLASH_FIELD in command.dtype.names:
        return command[EXTERNAL_BACKLASH_FIELD]
    return math.nan


@overload(external_hip_gap)
def _external_hip_gap_compiled(command):
    """Compiled twin of :func:`external_hip_gap`: the field's presence is decided by the dtype."""
    if isinstance(command, types.Record):
        if EXTERNAL_BACKLASH_FIELD in command.fields:
            return lambda command: command.hip_backlash_rad
        return lambda command: np.nan
    return None


@register_jitable(inline="always")
def _hold_inputs(sf, channel, read):
    """A filter channel's raw input: this tick's code when ``read``, else the last one read."""
    if read:
        sf[S_HELD_INPUT + channel] = sf[S_FILTER_IN + channel]
    else:
        sf[S_FILTER_IN + channel] = sf[S_HELD_INPUT + channel]


@register_jitable(inline="always")
def _joint_rate(k, j, c, cnt, kf, ki, sf, si):
    """The firmware rate (counts/s) of joint j this tick; records new edges in the state."""
    if k == 0:
        return 0.0
    b = JOINT + JOINT_STRIDE * j
    bi = JOINT_INT_STRIDE * j
    if cnt == si[I_CNT_PREV + j]:
        if si[I_HAS_STAMP + j] == 0:
            return 0.0
        since = k * ki[bi + TICKS_PER_LOOP] - si[I_STAMP + j]
        return held_rate(sf[S_RATE + j], since, kf[b + TIMER_S], kf[b + TIMEOUT_S])
    stamp = edge_stamp(k, sf[S_C_PREV + j], c, cnt, cnt > si[I_CNT_PREV + j], kf, EDGES + 4 * j,
                       ki[bi + TICKS_PER_LOOP])
    sf[S_RATE + j] = 0.0
    if si[I_HAS_STAMP + j] == 1:
        interval = float(stamp - si[I_STAMP + j]) * kf[b + TIMER_S]
        sf[S_RATE + j] = float(cnt - si[I_CNT_AT + j]) / interval
    si[I_STAMP + j] = stamp
    si[I_HAS_STAMP + j] = 1
    si[I_CNT_AT + j] = cnt
    return sf[S_RATE + j]


@register_jitable(inline="always")
def _encoders(k, kf, ki, sf, si):
    """All three encoders this tick: joint angle, torque and command in, counter and rate out.

    Reads ``sf[S_JOINT_ANGLE/S_JOINT_TORQUE/S_JOINT_COMMAND/S_JOINT_GAP + j]`` (a finite gap
    replaces the backlash model: motor = gear output + gap); writes the wrapped counter
    to ``sf[S_COUNTER + j]``, the rate to ``sf[S_COUNTER_RATE + j]`` and the motor-side angle to
    ``sf[S_MOTOR + j]``.
    """
    for j in range(3):
        b = JOINT + JOINT_STRIDE * j
        bi = JOINT_INT_STRIDE * j
        p = sf[S_JOINT_ANGLE + j] + kf[b + COMPLIANCE] * sf[S_JOINT_TORQUE + j]
        if k == 0:
            sf[S_MOTOR + j] = p + kf[b + BACKLASH_START]
        if math.isnan(sf[S_JOINT_GAP + j]):
            engage = engage_sign(sf[S_JOINT_COMMAND + j], kf[b + ENGAGE])
            sf[S_MOTOR + j] = play_step(sf[S_MOTOR + j], p, engage, kf[b + HALF_BACKLASH])
        else:
            sf[S_MOTOR + j] = p + sf[S_JOINT_GAP + j]
        m = sf[S_MOTOR + j]
        c = kf[b + COUNTS_PER_RAD] * m + kf[b + PHASE]
        cnt = edge_count(c, kf, EDGES + 4 * j)
        counter = wrap_counter(ki[bi + INITIAL_COUNTS] + (cnt - ki[bi + COUNT_AT_ZERO]), ki[bi + COUNTER_BITS])
        sf[S_COUNTER + j] = float(counter)
        sf[S_COUNTER_RATE + j] = _joint_rate(k, j, c, cnt, kf, ki, sf, si)
        sf[S_C_PREV + j] = c
        si[I_CNT_PREV + j] = cnt


@register_jitable
def tick(truth, kt, commands, kc, commands_from_truth, noise, kz, frames, ko, hidden, kh,
         kf, ki, fc, sf, si, fz):
    """Advance every sensor by one loop tick and write frame ``frames[ko]``.

    Parameters
    ----------
    truth : structured array of TRUTH_DTYPE; kt : int
        The truth record of this tick is ``truth[kt]``.
    commands : structured array of COMMAND_DTYPE; kc : int
        The command record ``commands[kc]``, read only if ``commands_from_truth`` is 0.
    commands_from_truth : int
        1: commands are the truth's applied torques, hip PWM by the nominal drive mapping, robot
        mode unknown (NaN), the suite's own hip backlash model. Command records may carry the
        field :data:`EXTERNAL_BACKLASH_FIELD` (the hip motor-side offset from an external
        actuator model), which then replaces the backlash model.
    noise : (m, N_CHANNELS) array; kz : int
        This tick's standard normals are ``noise[kz]``.
    frames : structured array of FRAME_DTYPE; ko : int
        Output record.
    hidden : (m, 8) array; kh : int
        Output row of hidden truth (:data:`HIDDEN_NAMES`).
    kf, ki, fc : arrays
        :class:`Constants` (packed floats, ints, filter coefficients).
    sf, si, fz : arrays
        :class:`State`, updated in place; ``si[I_TICK]`` counts ticks.
    """
    k = si[I_TICK]
    tr = truth[kt]
    fr = frames[ko]
    fr["t_ms"] = int(round_half_up(tr["t_s"] * 1000.0))

    # Commands (copied into the frame; they set the backlash side).
    if commands_from_truth == 1:
        hip_cmd = tr["hip_torque_nm"]
        ankle_outer_cmd = tr["ankle_outer_torque_nm"]
        ankle_inner_cmd = tr["ankle_inner_torque_nm"]
        limit = kf[MISC + PWM_LIMIT]
        hip_pwm = clip(round_half_up(hip_cmd * kf[MISC + PWM_PER_NM]), -limit, limit)
        robot_mode = np.nan
        sf[S_JOINT_GAP] = np.nan
    else:
        cm = commands[kc]
        hip_cmd = cm["hip_torque_cmd_nm"]
        ankle_outer_cmd = cm["ankle_outer_torque_cmd_nm"]
        ankle_inner_cmd = cm["ankle_inner_torque_cmd_nm"]
        hip_pwm = cm["hip_pwm"]
        robot_mode = cm["robot_mode"]
        sf[S_JOINT_GAP] = external_hip_gap(cm)

    # Gyros (C-1.1.2): random-walk bias, white noise, cross-axis pick-up of out-of-plane rate.
    oop = kf[MISC + OOP_ALPHA] * sf[S_OOP] + kf[MISC + OOP_DRIVE] * noise[kz, Z_OOP]
    sf[S_OOP] = oop
    hidden[kh, H_OOP] = oop
    g = GYRO_OUTER
    bias = sf[S_BIAS_GYRO_OUTER] + kf[g + BIAS_STEP] * noise[kz, Z_GYRO_STEP_OUTER]
    sf[S_BIAS_GYRO_OUTER] = bias
    hidden[kh, H_GYRO_OUTER] = bias
    sf[S_FILTER_IN + CH_GYRO_OUTER] = gyro_code(
        tr["theta_outer_dot"], bias, kf[g + WHITE_STD] * noise[kz, Z_GYRO_WHITE_OUTER], kf[g + EXTRA] * oop,
        kf[g + GAIN_ERROR], kf[g + ZERO_V], kf[g + VOLTS_PER_UNIT], kf[g + RANGE], kf[g + LSB_V], kf[g + MAX_CODE])
    g = GYRO_INNER
    bias = sf[S_BIAS_GYRO_INNER] + kf[g + BIAS_STEP] * noise[kz, Z_GYRO_STEP_INNER]
    sf[S_BIAS_GYRO_INNER] = bias
    hidden[kh, H_GYRO_INNER] = bias
    sf[S_FILTER_IN + CH_GYRO_INNER] = gyro_code(
        tr["theta_inner_dot"], bias, kf[g + WHITE_STD] * noise[kz, Z_GYRO_WHITE_INNER], kf[g + EXTRA] * oop,
        kf[g + GAIN_ERROR], kf[g + ZERO_V], kf[g + VOLTS_PER_UNIT], kf[g + RANGE], kf[g + LSB_V], kf[g + MAX_CODE])

    # Accelerometer (C-1.1.1): specific force at the mounting point on misaligned axes.
    f_z, f_x = specific_force(tr["theta_outer"], tr["theta_outer_dot"], tr["theta_outer_ddot"],
                              tr["hip_x_ddot"], tr["hip_y_ddot"], kf[GEOMETRY + BELOW_HIP],
                              kf[GEOMETRY + GRAVITY])
    f_zm, f_xm = misaligned(f_z, f_x, kf[GEOMETRY + COS_MIS], kf[GEOMETRY + SIN_MIS])
    a = ACCEL_Z
    bias = sf[S_BIAS_ACCEL_Z] + kf[a + BIAS_STEP] * noise[kz, Z_ACCEL_STEP_Z]
    sf[S_BIAS_ACCEL_Z] = bias
    hidden[kh, H_ACCEL_Z] = bias
    sf[S_FILTER_IN + CH_ACCEL_Z] = accel_code(
        f_zm, bias, kf[a + WHITE_STD] * noise[kz, Z_ACCEL_WHITE_Z], kf[a + GAIN_ERROR],
        kf[a + ZERO_V], kf[a + VOLTS_PER_UNIT], kf[a + RANGE], kf[a + LSB_V], kf[a + MAX_CODE])
    a = ACCEL_X
    bias = sf[S_BIAS_ACCEL_X] + kf[a + BIAS_STEP] * noise[kz, Z_ACCEL_STEP_X]
    sf[S_BIAS_ACCEL_X] = bias
    hidden[kh, H_ACCEL_X] = bias
    sf[S_FILTER_IN + CH_ACCEL_X] = accel_code(
        f_xm, bias, kf[a + WHITE_STD] * noise[kz, Z_ACCEL_WHITE_X], kf[a + GAIN_ERROR],
        kf[a + ZERO_V], kf[a + VOLTS_PER_UNIT], kf[a + RANGE], kf[a + LSB_V], kf[a + MAX_CODE])

    # Foot contacts (C-1.1.4): pair-sum deflection (filtered and thresholded below).
    c = CONTACT_OUTER
    sf[S_FILTER_IN + CH_CONTACT_OUTER] = contact_raw(
        tr["load_outer_n"], tr["heel_contact_outer"] != 0, kf[c + CONTACT_NOISE] * noise[kz, Z_CONTACT_OUTER],
        kf[c + UNLOADED], kf[c + PER_NEWTON], kf[c + HEEL_GAIN], kf[c + RAW_MAX])
    c = CONTACT_INNER
    sf[S_FILTER_IN + CH_CONTACT_INNER] = contact_raw(
        tr["load_inner_n"], tr["heel_contact_inner"] != 0, kf[c + CONTACT_NOISE] * noise[kz, Z_CONTACT_INNER],
        kf[c + UNLOADED], kf[c + PER_NEWTON], kf[c + HEEL_GAIN], kf[c + RAW_MAX])

    # Sensors read at a lower rate (SamplingNominal) hold their last reading between reads.
    read_gyro = k % ki[READ_EVERY + R_GYRO] == 0
    read_accel = k % ki[READ_EVERY + R_ACCEL] == 0
    read_encoder = k % ki[READ_EVERY + R_ENCODER] == 0
    read_contact = k % ki[READ_EVERY + R_CONTACT] == 0
    _hold_inputs(sf, CH_GYRO_OUTER, read_gyro)
    _hold_inputs(sf, CH_GYRO_INNER, read_gyro)
    _hold_inputs(sf, CH_ACCEL_Z, read_accel)
    _hold_inputs(sf, CH_ACCEL_X, read_accel)
    _hold_inputs(sf, CH_CONTACT_OUTER, read_contact)
    _hold_inputs(sf, CH_CONTACT_INNER, read_contact)

    # Firmware filters of all six channels (the X axis only if fitted), primed at tick 0.
    df2t_channels(fc, ki, CHANNEL_KIND, CHANNEL_ACTIVE, fz, sf, S_FILTER_IN, S_FILTER_OUT, k == 0)

    # Encoders (C-1.1.3): cable stretch, backlash, edges, 16-bit counter, edge-timed rate.
    sf[S_JOINT_ANGLE] = tr["theta_inner"] - tr["theta_outer"]
    sf[S_JOINT_ANGLE + 1] = tr["psi_outer"]
    sf[S_JOINT_ANGLE + 2] = tr["psi_inner"]
    sf[S_JOINT_TORQUE] = tr["hip_torque_nm"]
    sf[S_JOINT_TORQUE + 1] = tr["ankle_outer_torque_nm"]
    sf[S_JOINT_TORQUE + 2] = tr["ankle_inner_torque_nm"]
    sf[S_JOINT_COMMAND] = hip_cmd
    sf[S_JOINT_COMMAND + 1] = ankle_outer_cmd
    sf[S_JOINT_COMMAND + 2] = ankle_inner_cmd
    sf[S_JOINT_GAP + 1] = np.nan
    sf[S_JOINT_GAP + 2] = np.nan
    _encoders(k, kf, ki, sf, si)
    for j in range(3):
        hidden[kh, H_MOTOR + j] = sf[S_MOTOR + j]
        if read_encoder:
            sf[S_HELD_COUNTER + j] = sf[S_COUNTER + j]
            sf[S_HELD_RATE + j] = sf[S_COUNTER_RATE + j]
        else:
            sf[S_COUNTER + j] = sf[S_HELD_COUNTER + j]
            sf[S_COUNTER_RATE + j] = sf[S_HELD_RATE + j]

    fr["gyro_outer_adc"] = sf[S_FILTER_IN + CH_GYRO_OUTER]
    fr["gyro_outer_filtered"] = sf[S_FILTER_OUT + CH_GYRO_OUTER]
    fr["gyro_inner_adc"] = sf[S_FILTER_IN + CH_GYRO_INNER]
    fr["gyro_inner_filtered"] = sf[S_FILTER_OUT + CH_GYRO_INNER]
    fr["accel_z_adc"] = sf[S_FILTER_IN + CH_ACCEL_Z]
    fr["accel_z_filtered"] = sf[S_FILTER_OUT + CH_ACCEL_Z]
    if ki[CHANNEL_ACTIVE + CH_ACCEL_X] == 1:
        fr["accel_x_adc"] = sf[S_FILTER_IN + CH_ACCEL_X]
        fr["accel_x_filtered"] = sf[S_FILTER_OUT + CH_ACCEL_X]
    else:
        fr["accel_x_adc"] = np.nan
        fr["accel_x_filtered"] = np.nan
    fr["hip_counts"] = sf[S_COUNTER]
    fr["ankle_outer_counts"] = sf[S_COUNTER + 1]
    fr["ankle_inner_counts"] = sf[S_COUNTER + 2]
    fr["hip_rate_counts_s"] = sf[S_COUNTER_RATE]
    fr["ankle_outer_rate_counts_s"] = sf[S_COUNTER_RATE + 1]
    fr["ankle_inner_rate_counts_s"] = sf[S_COUNTER_RATE + 2]
    threshold = kf[MISC + CONTACT_THRESHOLD]
    fr["contact_outer_raw"] = sf[S_FILTER_IN + CH_CONTACT_OUTER]
    fr["contact_outer"] = contact_bit(sf[S_FILTER_OUT + CH_CONTACT_OUTER], threshold)
    fr["contact_inner_raw"] = sf[S_FILTER_IN + CH_CONTACT_INNER]
    fr["contact_inner"] = contact_bit(sf[S_FILTER_OUT + CH_CONTACT_INNER], threshold)
    fr["hip_pwm"] = hip_pwm
    fr["hip_torque_cmd_nm"] = hip_cmd
    fr["ankle_outer_torque_cmd_nm"] = ankle_outer_cmd
    fr["ankle_inner_torque_cmd_nm"] = ankle_inner_cmd
    fr["robot_mode"] = robot_mode
    fresh = FRESH_COMMANDS
    if read_gyro:
        fresh |= FRESH_GYRO
    if read_accel:
        fresh |= FRESH_ACCEL
    if read_encoder:
        fresh |= FRESH_ENCODER
    if read_contact:
        fresh |= FRESH_CONTACT
    fr["fresh"] = np.uint32(fresh)
    si[I_TICK] = k + 1


# The compiled batch loop. It runs without numba's reference counting (NRT): the kernel allocates
# nothing, and counting references to the argument arrays at every helper call would otherwise
# take most of the time. Its cache follows every model module it inlines (ranger_est.jit).
@kernel(_nrt=False)
def run_batch(truth, commands, commands_from_truth, noise, frames, hidden, keep_hidden,
              kf, ki, fc, sf, si, fz):  # pragma: no cover
    """Compiled :func:`tick` over every record of ``truth`` (both the batch and streaming modes).

    ``commands`` (only when ``commands_from_truth`` is 0), ``noise`` and ``frames`` are indexed
    like ``truth``; ``hidden`` too if ``keep_hidden`` is 1, else its single row is overwritten.
    """
    for k in range(truth.shape[0]):
        tick(truth, k, commands, k, commands_from_truth, noise, k, frames, k, hidden, k * keep_hidden,
             kf, ki, fc, sf, si, fz)
