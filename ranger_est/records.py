"""The two record types that cross package boundaries: truth and raw frames.

* **Truth** (:data:`TRUTH_FIELDS`) is the physical state of the robot at each tick, SI units, model
  convention (angles counterclockwise positive from vertical, world frame with x in the walking
  direction and y up). Only ``sim`` writes it; only metrics, tests and the sensor models read it.
* **Raw frames** (:data:`FRAME_FIELDS`) are what the robot's computer reads each tick, in the
  robot's own units (ADC codes, 16-bit counter values, contact bits, milliseconds). ``sensors``
  writes them, ``fusion`` reads them, ``datasets`` stores them.

Both are numpy structured arrays, time-major ``(n_ticks,)``; one tick is a ``numpy.void`` record
(``frames[i]``), accessed by field name. The field tables below are the single source of the dtypes
and of the JSON Schemas in ``ranger_est/datasets/schemas`` (a test keeps the two in sync).
Readings that are absent (a channel the hardware lacks, a dropped sample) are NaN.

**Freshness.** Channels run at different rates: a frame's ``fresh`` bit mask says which of its
readings are new at its tick (bit :data:`FRESH_BITS` ``[name]`` of each field of
:data:`FRESH_FIELDS`). A field whose bit is clear holds the value last read (a register the
firmware did not refresh); a held value is not a measurement. A reading is *new* when its bit is
set and it is finite (:func:`new_readings`): :data:`ALL_FRESH`, the default, makes every finite
reading new, which is how frames without freshness (schema version 1 logs, a CSV without the
``fresh`` column) are read.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Field(NamedTuple):
    """One field of a record: name, numpy dtype, unit and meaning."""

    name: str
    dtype: str
    unit: str
    description: str


TRUTH_FIELDS: tuple[Field, ...] = (
    Field("t_s", "f8", "s", "time since the start of the trajectory"),
    Field("theta_outer", "f8", "rad", "outer leg-pair axis (foot to hip) from vertical, CCW +"),
    Field("theta_inner", "f8", "rad", "inner leg-pair axis (foot to hip) from vertical, CCW +"),
    Field("theta_outer_dot", "f8", "rad/s", "rate of theta_outer"),
    Field("theta_inner_dot", "f8", "rad/s", "rate of theta_inner"),
    Field("theta_outer_ddot", "f8", "rad/s^2", "acceleration of theta_outer"),
    Field("theta_inner_ddot", "f8", "rad/s^2", "acceleration of theta_inner"),
    Field("psi_outer", "f8", "rad", "outer ankle: foot relative to leg, 0 at the retracted stop"),
    Field("psi_inner", "f8", "rad", "inner ankle: foot relative to leg, 0 at the retracted stop"),
    Field("psi_outer_dot", "f8", "rad/s", "rate of psi_outer"),
    Field("psi_inner_dot", "f8", "rad/s", "rate of psi_inner"),
    Field("hip_x", "f8", "m", "hip position, world x (walking direction)"),
    Field("hip_y", "f8", "m", "hip position, world y (up)"),
    Field("hip_x_dot", "f8", "m/s", "hip velocity, world x"),
    Field("hip_y_dot", "f8", "m/s", "hip velocity, world y"),
    Field("hip_x_ddot", "f8", "m/s^2", "hip acceleration, world x"),
    Field("hip_y_ddot", "f8", "m/s^2", "hip acceleration, world y"),
    Field("load_outer_n", "f8", "N", "normal ground force on the outer foot pair"),
    Field("load_inner_n", "f8", "N", "normal ground force on the inner foot pair"),
    Field("contact_outer", "u1", "bool", "outer foot pair touches the ground"),
    Field("contact_inner", "u1", "bool", "inner foot pair touches the ground"),
    Field("heel_contact_outer", "u1", "bool", "outer foot touches on its heel corner, not its arc"),
    Field("heel_contact_inner", "u1", "bool", "inner foot touches on its heel corner, not its arc"),
    Field("stance", "u1", "enum", "stance leg (C-2.1): 0 outer, 1 inner"),
    Field("hip_torque_nm", "f8", "N m", "hip torque applied to the inner legs, CCW +"),
    Field("ankle_outer_torque_nm", "f8", "N m", "outer ankle motor torque at the foot"),
    Field("ankle_inner_torque_nm", "f8", "N m", "inner ankle motor torque at the foot"),
)

FRAME_FIELDS: tuple[Field, ...] = (
    Field("t_ms", "i8", "ms", "robot clock GBL_Elapsed_mS"),
    Field("gyro_outer_adc", "f8", "ADC code", "outer rate gyro, raw ADC code"),
    Field("gyro_inner_adc", "f8", "ADC code", "inner rate gyro, raw ADC code"),
    Field("gyro_outer_filtered", "f8", "ADC code", "outer gyro after the firmware low-pass"),
    Field("gyro_inner_filtered", "f8", "ADC code", "inner gyro after the firmware low-pass"),
    Field("accel_z_adc", "f8", "ADC code", "Z accelerometer (along the outer legs), raw"),
    Field("accel_z_filtered", "f8", "ADC code", "Z accelerometer after the firmware low-pass"),
    Field("accel_x_adc", "f8", "ADC code", "optional X axis (across the outer legs), raw"),
    Field("accel_x_filtered", "f8", "ADC code", "optional X axis after the firmware low-pass"),
    Field("hip_counts", "f8", "counts", "hip encoder counter TMRA0_CNTR, signed 16 bit"),
    Field("ankle_outer_counts", "f8", "counts", "outer ankle encoder counter TMRB0_CNTR"),
    Field("ankle_inner_counts", "f8", "counts", "inner ankle encoder counter TMRA2_CNTR"),
    Field("hip_rate_counts_s", "f8", "counts/s", "hip encoder rate from the time between ticks"),
    Field("ankle_outer_rate_counts_s", "f8", "counts/s", "outer ankle encoder rate"),
    Field("ankle_inner_rate_counts_s", "f8", "counts/s", "inner ankle encoder rate"),
    Field("contact_outer_raw", "f8", "sensor units", "outer feet optical deflection, pair sum"),
    Field("contact_inner_raw", "f8", "sensor units", "inner feet optical deflection, pair sum"),
    Field("contact_outer", "f8", "bool", "FootContactOuter after filter and threshold"),
    Field("contact_inner", "f8", "bool", "FootContactInner after filter and threshold"),
    Field("hip_pwm", "f8", "PWM counts", "commanded hip PWM (PWMDesiredHip), signed"),
    Field("hip_torque_cmd_nm", "f8", "N m", "commanded hip torque"),
    Field("ankle_outer_torque_cmd_nm", "f8", "N m", "commanded outer ankle torque (TorqueOuter)"),
    Field("ankle_inner_torque_cmd_nm", "f8", "N m", "commanded inner ankle torque (TorqueInner)"),
    Field("robot_mode", "f8", "enum", "GBL_Data[RobotMode]: see ROBOT_MODES"),
    Field("fresh", "u4", "bit mask",
          "bit i set: the i-th reading field above (t_ms not counted) is new at this tick"),
)

#: The frame fields that hold readings, in the order of their ``fresh`` bits (every field but
#: ``t_ms`` and ``fresh``; commands and the robot mode included).
FRESH_FIELDS: tuple[str, ...] = tuple(f.name for f in FRAME_FIELDS if f.dtype.startswith("f"))

#: Bit of each reading field in a frame's ``fresh`` mask.
FRESH_BITS: dict[str, int] = {name: 1 << i for i, name in enumerate(FRESH_FIELDS)}

#: The ``fresh`` mask with every bit set: every finite reading is new.
ALL_FRESH: int = (1 << len(FRESH_FIELDS)) - 1

#: Values of the ``robot_mode`` frame field (the firmware's RobotMode, paper Section 5, C-3).
ROBOT_MODES = {
    "standby": 0,  # MODESTANDBY / "balance standby": estimator integrates, no control
    "cal_gyros": 1,  # MODECALGYROS: robot held still in the calibration pose, gyro zeroing
    "cal_encoders": 2,  # MODECALENCODERS: the four-phase routine of C-3.1
    "walk": 3,  # walking: heel-strike resets
    "balance": 4,  # balance mode: Table 2 mapping, LQR enabled
}

TRUTH_DTYPE = np.dtype([(f.name, f.dtype) for f in TRUTH_FIELDS])
FRAME_DTYPE = np.dtype([(f.name, f.dtype) for f in FRAME_FIELDS])


def empty_truth(n_ticks: int) -> np.ndarray:
    """A zero-filled truth array of ``n_ticks`` records."""
    return np.zeros(n_ticks, dtype=TRUTH_DTYPE)


def empty_frames(n_ticks: int) -> np.ndarray:
    """A frame array of ``n_ticks`` records: readings NaN (absent), ``t_ms`` zero, ``fresh``
    :data:`ALL_FRESH` (a reading written later counts as new)."""
    frames = np.zeros(n_ticks, dtype=FRAME_DTYPE)
    for name in FRESH_FIELDS:
        frames[name] = np.nan
    frames["fresh"] = ALL_FRESH
    return frames


def new_readings(frames: np.ndarray, name: str) -> np.ndarray:
    """Where field ``name`` of ``frames`` holds a new reading: its fresh bit set and finite, (n,) bool."""
    values = np.asarray(frames[name], dtype=float)
    bit = np.asarray(frames["fresh"]).astype(np.int64) & FRESH_BITS[name]
    return (bit != 0) & np.isfinite(values)


def with_freshness(frames: np.ndarray) -> np.ndarray:
    """Frames of an older dtype without ``fresh`` as FRAME_DTYPE, every finite reading new.

    Other fields must all be present; an array of FRAME_DTYPE is returned as is.
    """
    frames = np.asarray(frames)
    if frames.dtype == FRAME_DTYPE or frames.dtype.names is None or "fresh" in frames.dtype.names:
        return frames
    missing = [n for n in FRAME_DTYPE.names if n != "fresh" and n not in frames.dtype.names]
    if missing:
        return frames
    out = np.empty(frames.shape, dtype=FRAME_DTYPE)
    for name in FRAME_DTYPE.names:
        out[name] = ALL_FRESH if name == "fresh" else frames[name]
    return out
