"""The per-tick sensor model of the whole suite, written once, run interpreted or compiled.

:func:`tick` advances every sensor by one loop tick: it reads one truth record (and one command
record), one row of standard normals, the packed constants of a realization and the mutable
state, and writes one frame record. It is a plain Python function registered with
:func:`numba.extending.register_jitable`, so

* called from Python it is the *plain reference* (every model function interpreted), the peer
  of the benchmark and the oracle of the equality tests;
* :func:`run_batch` (compiled) loops it over a whole trajectory (the batch mode) or over a single
  record (the streaming mode).

All three give the same bytes (tested). The packed arrays' column layouts and the packing of a
suite's parameters into them are in :mod:`ranger_est.sensors.packed`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import types
from numba.extending import overload, register_jitable

from ..jit import kernel
from .accelerometer import accel_code, misaligned, specific_force
from .adc import clip, round_half_up
from .contact import contact_bit, contact_raw
from .encoder import (
    edge_count,
    edge_stamp,
    engage_sign,
    held_rate,
    play_step,
    wrap_counter,
)
from .filters import df2t_channels
from .gyro import gyro_code
from .packed import (
    ACCEL_X,
    ACCEL_Z,
    BACKLASH_START,
    BELOW_HIP,
    BIAS_STEP,
    CH_ACCEL_X,
    CH_ACCEL_Z,
    CH_CONTACT_INNER,
    CH_CONTACT_OUTER,
    CH_GYRO_INNER,
    CH_GYRO_OUTER,
    CHANNEL_ACTIVE,
    CHANNEL_KIND,
    COMPLIANCE,
    CONTACT_INNER,
    CONTACT_NOISE,
    CONTACT_OUTER,
    CONTACT_THRESHOLD,
    COS_MIS,
    COUNT_AT_ZERO,
    COUNTER_BITS,
    COUNTS_PER_RAD,
    EDGES,
    ENGAGE,
    EXTRA,
    FRESH_ACCEL,
    FRESH_COMMANDS,
    FRESH_CONTACT,
    FRESH_ENCODER,
    FRESH_GYRO,
    GAIN_ERROR,
    GEOMETRY,
    GRAVITY,
    GYRO_INNER,
    GYRO_OUTER,
    H_ACCEL_X,
    H_ACCEL_Z,
    H_GYRO_INNER,
    H_GYRO_OUTER,
    H_MOTOR,
    H_OOP,
    HALF_BACKLASH,
    HEEL_GAIN,
    I_CNT_AT,
    I_CNT_PREV,
    I_HAS_STAMP,
    I_STAMP,
    I_TICK,
    INITIAL_COUNTS,
    JOINT,
    JOINT_INT_STRIDE,
    JOINT_STRIDE,
    LSB_V,
    MAX_CODE,
    MISC,
    OOP_ALPHA,
    OOP_DRIVE,
    PER_NEWTON,
    PHASE,
    PWM_LIMIT,
    PWM_PER_NM,
    R_ACCEL,
    R_CONTACT,
    R_ENCODER,
    R_GYRO,
    RANGE,
    RAW_MAX,
    READ_EVERY,
    S_BIAS_ACCEL_X,
    S_BIAS_ACCEL_Z,
    S_BIAS_GYRO_INNER,
    S_BIAS_GYRO_OUTER,
    S_C_PREV,
    S_COUNTER,
    S_COUNTER_RATE,
    S_FILTER_IN,
    S_FILTER_OUT,
    S_HELD_COUNTER,
    S_HELD_INPUT,
    S_HELD_RATE,
    S_JOINT_ANGLE,
    S_JOINT_COMMAND,
    S_JOINT_GAP,
    S_JOINT_TORQUE,
    S_MOTOR,
    S_OOP,
    S_RATE,
    SIN_MIS,
    TICKS_PER_LOOP,
    TIMEOUT_S,
    TIMER_S,
    UNLOADED,
    VOLTS_PER_UNIT,
    WHITE_STD,
    Z_ACCEL_STEP_X,
    Z_ACCEL_STEP_Z,
    Z_ACCEL_WHITE_X,
    Z_ACCEL_WHITE_Z,
    Z_CONTACT_INNER,
    Z_CONTACT_OUTER,
    Z_GYRO_STEP_INNER,
    Z_GYRO_STEP_OUTER,
    Z_GYRO_WHITE_INNER,
    Z_GYRO_WHITE_OUTER,
    Z_OOP,
    ZERO_V,
)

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
