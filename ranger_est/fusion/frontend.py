"""The fused estimators' front-end: raw frames to SI measurements, and the at-rest gyro zeroing.

Every fused estimator (complementary filter, EKF) reads frames through this module, so the
sensor conversions are made once, with the *nominal* constants of the
:class:`~ranger_est.fusion.base.EstimatorContext` (never the hardware truth):

* gyro rates, rad/s, model convention (CCW +), raw and firmware-filtered codes, by
  :func:`ranger_est.sensors.gyro.gyro_codes_to_rate_rad_s` with the nominal zero code;
* accelerometer specific force along Z (foot to hip on the outer legs) and X (across them,
  forward when upright), m/s^2, by
  :func:`ranger_est.sensors.accelerometer.accel_codes_to_specific_force` (nominal 0 g code);
* hip angle phi (rad) from the hip counter, unwrapped across the 16-bit wrap-around
  (:func:`ranger_est.sensors.encoder.wrap_counter` on successive readings) and converted by
  :func:`ranger_est.sensors.encoder.counts_to_rad`; the gearbox backlash is *not* corrected
  here (the estimator models it); ankle angles psi (rad) likewise; joint rates by
  :func:`ranger_est.sensors.encoder.rate_counts_to_rad_s`;
* contact bits (1.0 / 0.0), commanded hip torque (N m; from the hip PWM and the nominal drive
  gain when only the PWM is logged), robot mode (``records.ROBOT_MODES``; NaN when not logged);
* only new readings: a reading whose frame ``fresh`` bit is clear (a value held from an earlier
  read, :data:`ranger_est.records.FRESH_BITS`) converts to NaN, so an estimator never counts it
  as a measurement; the contact bits (a state the estimators switch on), the commanded torque
  and the robot mode (inputs in effect until the next command) pass through held;
* a bit mask ``missing`` with one bit per channel (:data:`CHANNEL_BITS`) set where the reading
  is NaN although new (a held reading is not missing). A channel the hardware lacks by design (the X axis with ``x_axis_enabled`` off) is NaN
  but not flagged (:attr:`FrontEnd.expected_mask`).

All conversions are affine in the code. The front-end evaluates each helper once, at code 0 and
code 2**16, and applies ``intercept + slope * code`` in a per-tick kernel written once and compiled
with numba (:func:`convert_tick`); batch :meth:`FrontEnd.convert` and streaming
:meth:`FrontEnd.step` run that same kernel, so they agree bit for bit, and the conversions
agree with the helpers to rounding (tested).

:class:`GyroCalibration` is the at-rest zeroing of C-1.1.2 / C-4: the mean gyro rate over the
frames with ``robot_mode == cal_gyros`` (a new calibration block restarts the average). The
offsets are in rad/s, as C-4 asks, not in ADC codes; an estimator subtracts them from the rates.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from ..jit import inline, kernel
from ..records import FRAME_DTYPE, FRESH_BITS, ROBOT_MODES, with_freshness
from ..sensors.accelerometer import accel_codes_to_specific_force
from ..sensors.encoder import counts_to_rad, rate_counts_to_rad_s, wrap_counter
from ..sensors.gyro import gyro_codes_to_rate_rad_s
from ..sensors.parameters import NominalConstants, SensorSuiteParameters

#: Measurement channels (columns of the measurement vector), unit, meaning.
MEASUREMENT_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("t_s", "s", "robot clock t_ms / 1000"),
    ("gyro_outer_rad_s", "rad/s", "outer leg rate from the raw gyro code, nominal zero, CCW +"),
    ("gyro_inner_rad_s", "rad/s", "inner leg rate from the raw gyro code, nominal zero, CCW +"),
    ("gyro_outer_filtered_rad_s", "rad/s", "outer leg rate from the firmware-filtered code"),
    ("gyro_inner_filtered_rad_s", "rad/s", "inner leg rate from the firmware-filtered code"),
    ("accel_z_m_s2", "m/s^2", "specific force along the outer legs (foot to hip), raw code"),
    ("accel_x_m_s2", "m/s^2", "specific force across the outer legs (forward upright), raw"),
    ("accel_z_filtered_m_s2", "m/s^2", "Z specific force from the firmware-filtered code"),
    ("accel_x_filtered_m_s2", "m/s^2", "X specific force from the firmware-filtered code"),
    ("hip_angle_rad", "rad", "phi from the unwrapped hip counter (backlash not corrected)"),
    ("hip_rate_rad_s", "rad/s", "phi_dot from the hip encoder rate field"),
    ("ankle_outer_rad", "rad", "psi_outer from the unwrapped outer ankle counter"),
    ("ankle_inner_rad", "rad", "psi_inner from the unwrapped inner ankle counter"),
    ("ankle_outer_rate_rad_s", "rad/s", "psi_outer rate"),
    ("ankle_inner_rate_rad_s", "rad/s", "psi_inner rate"),
    ("contact_outer", "bool", "FootContactOuter, 1.0 / 0.0"),
    ("contact_inner", "bool", "FootContactInner, 1.0 / 0.0"),
    ("hip_torque_cmd_nm", "N m", "commanded hip torque on the inner legs, CCW +"),
    ("robot_mode", "enum", "records.ROBOT_MODES value; NaN when not logged"),
    ("missing", "bit mask", "CHANNEL_BITS of the NaN readings this tick"),
)
MEASUREMENT_NAMES = tuple(name for name, _, _ in MEASUREMENT_FIELDS)
MEASUREMENT_DTYPE = np.dtype([(name, "u4" if name == "missing" else "f8") for name in MEASUREMENT_NAMES])
N_MEASUREMENTS = len(MEASUREMENT_FIELDS)
(M_T, M_GYRO_OUTER, M_GYRO_INNER, M_GYRO_OUTER_F, M_GYRO_INNER_F, M_ACCEL_Z, M_ACCEL_X,
 M_ACCEL_Z_F, M_ACCEL_X_F, M_HIP, M_HIP_RATE, M_ANKLE_OUTER, M_ANKLE_INNER, M_ANKLE_OUTER_RATE,
 M_ANKLE_INNER_RATE, M_CONTACT_OUTER, M_CONTACT_INNER, M_TORQUE, M_MODE, M_MISSING) = range(N_MEASUREMENTS)

#: Bit of each channel in the ``missing`` mask (the channels with a NaN reading).
CHANNEL_BITS = {
    name: 1 << i for i, name in enumerate(MEASUREMENT_NAMES[1:M_MODE])
}
(B_GYRO_OUTER, B_GYRO_INNER, B_GYRO_OUTER_F, B_GYRO_INNER_F, B_ACCEL_Z, B_ACCEL_X, B_ACCEL_Z_F,
 B_ACCEL_X_F, B_HIP, B_HIP_RATE, B_ANKLE_OUTER, B_ANKLE_INNER, B_ANKLE_OUTER_RATE,
 B_ANKLE_INNER_RATE, B_CONTACT_OUTER, B_CONTACT_INNER, B_TORQUE) = (1 << i for i in range(M_MODE - 1))

# Frame ``fresh`` bit of the reading behind each measured channel (CHANNEL_BITS order, up to the
# contacts: a contact bit is a state the estimators switch on, and passes through held, like the
# torque command, an input in effect until the next command).
(F_GYRO_OUTER, F_GYRO_INNER, F_GYRO_OUTER_F, F_GYRO_INNER_F, F_ACCEL_Z, F_ACCEL_X, F_ACCEL_Z_F,
 F_ACCEL_X_F, F_HIP, F_HIP_RATE, F_ANKLE_OUTER, F_ANKLE_INNER, F_ANKLE_OUTER_RATE,
 F_ANKLE_INNER_RATE) = FRESH_OF_CHANNEL = tuple(FRESH_BITS[name] for name in (
    "gyro_outer_adc", "gyro_inner_adc", "gyro_outer_filtered", "gyro_inner_filtered", "accel_z_adc",
    "accel_x_adc", "accel_z_filtered", "accel_x_filtered", "hip_counts", "hip_rate_counts_s",
    "ankle_outer_counts", "ankle_inner_counts", "ankle_outer_rate_counts_s", "ankle_inner_rate_counts_s"))

#: robot_mode values used here (records.ROBOT_MODES).
MODE_CAL_GYROS = float(ROBOT_MODES["cal_gyros"])

# Columns of the packed conversion constants.
(C_GYRO_0, C_GYRO_1, C_ACCEL_Z_0, C_ACCEL_Z_1, C_ACCEL_X_0, C_ACCEL_X_1, C_HIP_0, C_HIP_1,
 C_HIP_RATE, C_ANKLE_0, C_ANKLE_1, C_ANKLE_RATE, C_HIP_BITS, C_ANKLE_BITS, C_NM_PER_PWM,
 C_DT_S) = range(16)
N_CONSTANTS = 16

# Unwrapping state: per counter (hip, ankle outer, ankle inner) the last raw reading and the
# unwrapped count, and whether a reading has been seen.
U_LAST, U_UNWRAPPED, U_SEEN = range(3)


def nominal_constants(sensors) -> NominalConstants:
    """The nominal sensor constants from an ``EstimatorContext.sensors`` entry.

    Accepts a :class:`SensorSuiteParameters` (only ``.nominal`` is read), a
    :class:`NominalConstants`, or None (the defaults).
    """
    if sensors is None:
        return NominalConstants()
    if isinstance(sensors, SensorSuiteParameters):
        return sensors.nominal
    if isinstance(sensors, NominalConstants):
        return sensors
    raise ValueError(
        f"EstimatorContext.sensors must be SensorSuiteParameters or NominalConstants, got {type(sensors).__name__}"
    )


def _affine(fn) -> tuple[float, float]:
    """(intercept, slope) of an affine conversion helper ``fn(code)``.

    The slope is taken over a span of 2**16 codes (a power of two: the division is exact) so
    that its relative rounding error is that of the helper's own arithmetic.
    """
    span = 65536.0
    at0 = float(fn(0.0))
    return at0, (float(fn(span)) - at0) / span


def pack_constants(nominal: NominalConstants) -> np.ndarray:
    """The conversion constants of :func:`convert_tick`, shape (N_CONSTANTS,), from the helpers."""
    C = np.zeros(N_CONSTANTS)
    C[C_GYRO_0], C[C_GYRO_1] = _affine(lambda c: gyro_codes_to_rate_rad_s(c, nominal.gyro))
    acc = nominal.accelerometer
    C[C_ACCEL_Z_0], C[C_ACCEL_Z_1] = _affine(lambda c: accel_codes_to_specific_force(c, acc))
    C[C_ACCEL_X_0], C[C_ACCEL_X_1] = _affine(lambda c: accel_codes_to_specific_force(c, acc))
    C[C_HIP_0], C[C_HIP_1] = _affine(lambda c: counts_to_rad(c, nominal.hip_encoder))
    C[C_HIP_RATE] = float(rate_counts_to_rad_s(1.0, nominal.hip_encoder))
    C[C_ANKLE_0], C[C_ANKLE_1] = _affine(lambda c: counts_to_rad(c, nominal.ankle_encoder))
    C[C_ANKLE_RATE] = float(rate_counts_to_rad_s(1.0, nominal.ankle_encoder))
    C[C_HIP_BITS] = nominal.hip_encoder.counter_bits
    C[C_ANKLE_BITS] = nominal.ankle_encoder.counter_bits
    C[C_NM_PER_PWM] = 1.0 / nominal.hip_drive.pwm_per_nm
    C[C_DT_S] = nominal.dt_s
    return C


@register_jitable
def _unwrap(U, j, raw, bits):
    """Unwrapped count of counter ``j`` from its raw (signed, wrapping) reading; NaN stays NaN."""
    if math.isnan(raw):
        return math.nan
    if U[j, U_SEEN] == 0.0:
        U[j, U_UNWRAPPED] = raw
        U[j, U_SEEN] = 1.0
    else:
        U[j, U_UNWRAPPED] += float(wrap_counter(int(raw) - int(U[j, U_LAST]), bits))
    U[j, U_LAST] = raw
    return U[j, U_UNWRAPPED]


@inline
def _new(value, fresh, bit):
    """A frame reading when its ``fresh`` bit is set, else NaN (a held value is no reading)."""
    return value if fresh & bit != 0 else math.nan


@register_jitable
def _apply_affine(code, intercept, slope):
    return intercept + slope * code


@register_jitable
def convert_tick(fr, C, U, out):
    """Convert one frame record ``fr`` into the measurement vector ``out`` (N_MEASUREMENTS,).

    Parameters
    ----------
    fr : record of FRAME_DTYPE
    C : (N_CONSTANTS,) array
        :func:`pack_constants`.
    U : (3, 3) array
        Counter unwrapping state (hip, ankle outer, ankle inner), updated in place.
    out : (N_MEASUREMENTS,) array
        Written in place; ``out[M_MISSING]`` holds the NaN bit mask as a float.
    """
    fresh = int(fr["fresh"])
    out[M_T] = fr["t_ms"] / 1000.0
    out[M_GYRO_OUTER] = _apply_affine(_new(fr["gyro_outer_adc"], fresh, F_GYRO_OUTER), C[C_GYRO_0], C[C_GYRO_1])
    out[M_GYRO_INNER] = _apply_affine(_new(fr["gyro_inner_adc"], fresh, F_GYRO_INNER), C[C_GYRO_0], C[C_GYRO_1])
    out[M_GYRO_OUTER_F] = _apply_affine(_new(fr["gyro_outer_filtered"], fresh, F_GYRO_OUTER_F),
                                        C[C_GYRO_0], C[C_GYRO_1])
    out[M_GYRO_INNER_F] = _apply_affine(_new(fr["gyro_inner_filtered"], fresh, F_GYRO_INNER_F),
                                        C[C_GYRO_0], C[C_GYRO_1])
    out[M_ACCEL_Z] = _apply_affine(_new(fr["accel_z_adc"], fresh, F_ACCEL_Z), C[C_ACCEL_Z_0], C[C_ACCEL_Z_1])
    out[M_ACCEL_X] = _apply_affine(_new(fr["accel_x_adc"], fresh, F_ACCEL_X), C[C_ACCEL_X_0], C[C_ACCEL_X_1])
    out[M_ACCEL_Z_F] = _apply_affine(_new(fr["accel_z_filtered"], fresh, F_ACCEL_Z_F),
                                     C[C_ACCEL_Z_0], C[C_ACCEL_Z_1])
    out[M_ACCEL_X_F] = _apply_affine(_new(fr["accel_x_filtered"], fresh, F_ACCEL_X_F),
                                     C[C_ACCEL_X_0], C[C_ACCEL_X_1])
    hip_bits = int(C[C_HIP_BITS])
    ankle_bits = int(C[C_ANKLE_BITS])
    out[M_HIP] = _apply_affine(_unwrap(U, 0, _new(fr["hip_counts"], fresh, F_HIP), hip_bits),
                               C[C_HIP_0], C[C_HIP_1])
    out[M_HIP_RATE] = C[C_HIP_RATE] * _new(fr["hip_rate_counts_s"], fresh, F_HIP_RATE)
    out[M_ANKLE_OUTER] = _apply_affine(_unwrap(U, 1, _new(fr["ankle_outer_counts"], fresh, F_ANKLE_OUTER),
                                               ankle_bits), C[C_ANKLE_0], C[C_ANKLE_1])
    out[M_ANKLE_INNER] = _apply_affine(_unwrap(U, 2, _new(fr["ankle_inner_counts"], fresh, F_ANKLE_INNER),
                                               ankle_bits), C[C_ANKLE_0], C[C_ANKLE_1])
    out[M_ANKLE_OUTER_RATE] = C[C_ANKLE_RATE] * _new(fr["ankle_outer_rate_counts_s"], fresh, F_ANKLE_OUTER_RATE)
    out[M_ANKLE_INNER_RATE] = C[C_ANKLE_RATE] * _new(fr["ankle_inner_rate_counts_s"], fresh, F_ANKLE_INNER_RATE)
    out[M_CONTACT_OUTER] = fr["contact_outer"]
    out[M_CONTACT_INNER] = fr["contact_inner"]
    torque = fr["hip_torque_cmd_nm"]
    if math.isnan(torque):
        torque = C[C_NM_PER_PWM] * fr["hip_pwm"]
    out[M_TORQUE] = torque
    out[M_MODE] = fr["robot_mode"]
    mask = 0
    for i in range(1, M_MODE):
        # A held reading (fresh bit clear) is NaN here too, but it is not missing.
        if math.isnan(out[i]) and (i >= M_CONTACT_OUTER or fresh & FRESH_OF_CHANNEL[i - 1] != 0):
            mask |= 1 << (i - 1)
    out[M_MISSING] = float(mask)


@kernel
def _convert_batch(frames, C, U, out):
    for k in range(frames.shape[0]):
        convert_tick(frames[k], C, U, out[k])


@kernel
def _convert_one(frames, C, U, out):
    convert_tick(frames[0], C, U, out)


def as_records(values: np.ndarray) -> np.ndarray:
    """Measurement vectors (n, N_MEASUREMENTS) as a structured array of MEASUREMENT_DTYPE."""
    values = np.atleast_2d(values)
    out = np.empty(len(values), dtype=MEASUREMENT_DTYPE)
    for i, name in enumerate(MEASUREMENT_NAMES):
        out[name] = values[:, i]
    return out


def _as_frames(frames) -> np.ndarray:
    frames = with_freshness(frames)
    if frames.dtype != FRAME_DTYPE:
        if frames.dtype.names is None:
            raise ValueError("frames must be a structured array of records.FRAME_DTYPE")
        missing = [n for n in FRAME_DTYPE.names if n not in frames.dtype.names]
        if missing:
            raise ValueError(f"frames lack the field(s) {', '.join(missing)} (see records.FRAME_FIELDS)")
        frames = frames.astype(FRAME_DTYPE)
    return np.ascontiguousarray(frames.reshape(-1))


class FrontEnd:
    """Raw frames to SI measurement vectors with the nominal constants (module docstring).

    Parameters
    ----------
    sensors : SensorSuiteParameters, NominalConstants or None
        ``EstimatorContext.sensors``; only the nominal constants are read.
    unwrap_state : (3, 3) float array, optional
        Where to keep the counter unwrapping state (e.g. a view into a filter's memory);
        default: a new array.

    Attributes
    ----------
    nominal : NominalConstants
    constants : (N_CONSTANTS,) array
        Packed conversion constants (:func:`pack_constants`).
    expected_mask : int
        Bits of the channels the hardware has; a NaN outside it is absence by design.
    """

    def __init__(self, sensors=None, unwrap_state: np.ndarray | None = None) -> None:
        self.nominal = nominal_constants(sensors)
        self.constants = pack_constants(self.nominal)
        absent = 0 if self.nominal.accelerometer.x_axis_enabled else (B_ACCEL_X | B_ACCEL_X_F)
        self.expected_mask = ((1 << (M_MODE - 1)) - 1) & ~absent
        self.unwrap_state = np.zeros((3, 3)) if unwrap_state is None else unwrap_state
        self._row = np.empty(N_MEASUREMENTS)

    def reset(self) -> None:
        """Forget the counter history (the next frame starts the unwrapping)."""
        self.unwrap_state[:] = 0.0

    def convert(self, frames: np.ndarray) -> np.ndarray:
        """Reset, then convert a frame array: measurement vectors, shape (n, N_MEASUREMENTS)."""
        frames = _as_frames(frames)
        self.reset()
        out = np.empty((len(frames), N_MEASUREMENTS))
        _convert_batch(frames, self.constants, self.unwrap_state, out)
        return out

    def convert_more(self, frames: np.ndarray, out: np.ndarray) -> None:
        """Convert a frame array continuing the unwrapping (no reset) into ``out``, shape
        (n, N_MEASUREMENTS): chunk by chunk, the rows :meth:`convert` gives the whole array."""
        _convert_batch(_as_frames(frames), self.constants, self.unwrap_state, out)

    def step(self, frame: np.void) -> np.ndarray:
        """Convert one frame (continuing the unwrapping): a fresh vector (N_MEASUREMENTS,)."""
        frames = frame.reshape(1) if isinstance(frame, np.ndarray) else np.asarray(frame).reshape(1)
        if frames.dtype != FRAME_DTYPE:
            frames = _as_frames(frames)
        out = np.empty(N_MEASUREMENTS)
        _convert_one(frames, self.constants, self.unwrap_state, out)
        return out

    def records(self, frames: np.ndarray) -> np.ndarray:
        """:meth:`convert` as a structured array of :data:`MEASUREMENT_DTYPE`."""
        return as_records(self.convert(frames))

    def unexpected_missing(self, missing_mask: int, used_mask: int) -> bool:
        """Whether a channel the estimator uses and the hardware has is NaN this tick."""
        return bool(int(missing_mask) & used_mask & self.expected_mask)


# --------------------------------------------------------------------------------------------
# Gyro zeroing at rest (C-1.1.2, C-4)
# --------------------------------------------------------------------------------------------

# Calibration state vector: sample count, running means and sums of squared deviations
# (Welford) of the two gyro rates, and whether the previous frame was in cal_gyros.
G_COUNT, G_MEAN_OUTER, G_MEAN_INNER, G_M2_OUTER, G_M2_INNER, G_IN_CAL = range(6)
N_CALIBRATION = 6


@register_jitable
def calibration_update(G, robot_mode, gyro_outer_rad_s, gyro_inner_rad_s):
    """Add one frame to the at-rest average when ``robot_mode`` is cal_gyros (in place).

    A frame entering cal_gyros from another mode starts a new average; frames with a NaN gyro
    reading are skipped. Returns True when the frame was a calibration frame.
    """
    if robot_mode != MODE_CAL_GYROS:
        G[G_IN_CAL] = 0.0
        return False
    if G[G_IN_CAL] == 0.0:
        G[G_COUNT] = 0.0
        G[G_MEAN_OUTER] = 0.0
        G[G_MEAN_INNER] = 0.0
        G[G_M2_OUTER] = 0.0
        G[G_M2_INNER] = 0.0
        G[G_IN_CAL] = 1.0
    if math.isnan(gyro_outer_rad_s) or math.isnan(gyro_inner_rad_s):
        return True
    G[G_COUNT] += 1.0
    running_mean_add(G, G_MEAN_OUTER, G_M2_OUTER, G[G_COUNT], gyro_outer_rad_s)
    running_mean_add(G, G_MEAN_INNER, G_M2_INNER, G[G_COUNT], gyro_inner_rad_s)
    return True


@register_jitable
def running_mean_add(A, mean, m2, n, x):
    """Welford's update, in place: ``x`` is the ``n``-th sample of the running mean ``A[mean]``
    and of the sum of squared deviations from it ``A[m2]`` (the variance is ``A[m2] / (n - 1)``)."""
    d = x - A[mean]
    A[mean] += d / n
    A[m2] += d * (x - A[mean])


@register_jitable
def calibration_standard_error(G, which):
    """Standard error of offset ``which`` (0 outer, 1 inner), rad/s; inf before two samples."""
    n = G[G_COUNT]
    if n < 2.0:
        return math.inf
    m2 = G[G_M2_OUTER] if which == 0 else G[G_M2_INNER]
    return math.sqrt(m2 / (n - 1.0) / n)


class GyroCalibration:
    """At-rest gyro offsets: the mean rate over the cal_gyros frames (C-1.1.2, C-4).

    The state lives in a small float array (:attr:`state`) so the compiled filters can update it
    with :func:`calibration_update` inside their kernels; this class is its Python face.

    Examples
    --------
    >>> cal = GyroCalibration()
    >>> for z in measurements:                       # rows of FrontEnd.convert(frames)
    ...     cal.update(z)
    >>> outer, inner = cal.offsets_rad_s             # subtract from the gyro rates

    Parameters
    ----------
    state : (N_CALIBRATION,) float array, optional
        Where to keep the state (e.g. a view into a filter's memory); default: a new array.
    """

    def __init__(self, state: np.ndarray | None = None) -> None:
        self.state = np.zeros(N_CALIBRATION) if state is None else state

    def reset(self) -> None:
        """Forget every calibration."""
        self.state[:] = 0.0

    def update(self, z: np.ndarray) -> bool:
        """Feed one measurement vector; True when it was a calibration frame."""
        return bool(calibration_update(self.state, z[M_MODE], z[M_GYRO_OUTER], z[M_GYRO_INNER]))

    @property
    def samples(self) -> int:
        """Number of frames averaged in the latest calibration."""
        return int(self.state[G_COUNT])

    @property
    def calibrated(self) -> bool:
        """Whether at least one calibration frame has been averaged."""
        return self.state[G_COUNT] > 0.0

    @property
    def offsets_rad_s(self) -> tuple[float, float]:
        """(outer, inner) gyro offsets, rad/s, model convention; zeros before any calibration."""
        return float(self.state[G_MEAN_OUTER]), float(self.state[G_MEAN_INNER])

    @property
    def standard_errors_rad_s(self) -> tuple[float, float]:
        """Standard errors of the offsets from the sample scatter, rad/s (inf if < 2 samples)."""
        return (float(calibration_standard_error(self.state, 0)),
                float(calibration_standard_error(self.state, 1)))
