"""The Cornell Ranger's documented legacy estimator (paper, Appendix C), ported faithfully.

The robot's own state estimator, as Appendix C documents it, so that its failures can be studied
and every improvement measured against it. It keeps the paper's measurement variables, with
their names, units and signs (C-2.2; :data:`~ranger_est.fusion.legacy_kernel.LEGACY_FIELDS`),
and converts to the model convention at one boundary,
:func:`~ranger_est.fusion.legacy_kernel.legacy_to_model` (sign table in its docstring).

What runs, by the frames' ``robot_mode`` (``records.ROBOT_MODES``; where a frame has none, the
context's mode: ``walking`` -> walk, ``balance`` -> balance):

* every tick, ``ReadSensors()``/``ReadGyroRate()``: the firmware counters (hardware counter plus
  the offset the firmware last wrote), AngleEncoderHip and its backlash correction from the sign
  of the hip PWM (C-2.2.1), the ankle angles and their cable-stretch corrections (C-2.2.3), the
  contact bits, and AngleRateGyro* = (filtered code - OffsetGyro*) * GyroGain* (C-2.2.2);
* ``cal_gyros``: GyroZero (the mean filtered code since the mode was entered becomes the
  offset) and the isosceles-triangle initialisation of C-2.2.2;
* ``cal_encoders``: the routine of C-3.1 (:mod:`.encoder_calibration`);
* ``walk``: the StanceLeg logic (C-2.2.4), integration of the rates, the absolute-angle reset
  ResetGyroDelay ms after each heel-strike by Eq. C-2 (C-3.2), the gyro angle of the struck leg
  only (footnote C-2), and, if enabled, automatic gyro calibration (C-3.3);
* ``balance``: integration and the Table 2 mapping, the references set on entering (Section 5);
  ``standby``: integration and the Table 2 mapping.

The per-tick logic is one numba kernel (:mod:`.legacy_kernel`) behind both :meth:`step` and
:meth:`run`, on the rows of the loop grid the firmware saw (:mod:`.legacy_input`: for a log with
a frame every tick, its frames), made frame by frame for ``step`` and for the whole log at once
for ``run``, so both give identical numbers (tested, on a dense and on a sparse DAQ log). ``docs/legacy.md`` lists what the paper leaves
unspecified and what was chosen.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np

from ..errors import ParameterError
from ..model.feet import WalkerGeometry
from ..records import FRAME_DTYPE, with_freshness
from ..sensors.encoder import counts_to_rad, rate_counts_to_rad_s
from ..sensors.gyro import gyro_codes_to_rate_rad_s
from ..sensors.parameters import NominalConstants
from . import legacy_kernel as lk
from . import legacy_variables as lv
from .base import ESTIMATE_DTYPE, CompiledStep, Estimate, Estimates, Estimator, EstimatorContext
from .encoder_calibration import EncoderCalibrationSchedule, initial_counts
from .legacy_input import FirmwareInput, at_input_ticks, firmware_input
from .legacy_variables import LEGACY_DTYPE, LEGACY_FIELDS, LEGACY_NAMES, legacy_to_model
from .registry import register
from .rest import RestDetection

__all__ = [
    "LEGACY_DTYPE",
    "LEGACY_FIELDS",
    "LEGACY_NAMES",
    "LegacyEstimator",
    "LegacyParameters",
    "LegacyRun",
    "legacy_to_model",
    "model_from_variables",
]

_CONTEXT_MODES = {"walking": lv.MODE_WALK, "balance": lv.MODE_BALANCE}
_OUTPUT_BLOCK = 4096  # estimate records allocated at a time by step()
_HIP_SOURCES = {"encoder": lv.HIP_FROM_ENCODER, "corrected": lv.HIP_FROM_CORRECTED, "gyro": lv.HIP_FROM_GYRO}


@dataclass(frozen=True)
class LegacyParameters:
    """Settings of the legacy estimator; each default says where it comes from.

    Attributes
    ----------
    reset_gyro_delay_ms : int
        ``GBL_Param[ResetGyroDelay]``: time from the heel-strike (the contact bit) to the
        kinematic reset, ms. The paper gives no value. Assumption: 10 ms; the simulated contact
        bit rises about 23 ms after touchdown, and a 60 ms double stance then leaves the reset
        some 27 ms before toe-off (``docs/legacy.md``).
    auto_gyro_calibration : bool
        Automatic gyro calibration of C-3.3 (C-4: "not enabled in the most recent code": off).
    offset_fraction : float
        Fraction of the offset error added per inner-to-inner (outer-to-outer) cycle.
        Assumption: 0.25 (the paper says "a fraction").
    gain_fraction : float
        Fraction of the gain ratio's error factored in per inner-to-outer (outer-to-inner) half
        cycle. Assumption: 0.5 (with the gain at half its nominal value this reaches 5 % of
        nominal in 12 heel-strikes, ``docs/legacy.md``).
    min_gain_rotation_rad : float
        A gain update needs at least this integrated rotation since the leg's reset, rad
        (assumption: 0.1 rad; the legs turn about 0.35 rad per step).
    hip_angle_source : str
        ``"encoder"``: AngleHip from AngleEncoderHip (C-2.2.1, the default); ``"corrected"``:
        from CorrectedAngleEncoderHip (an option: removes the half-backlash error while the hip
        is driven); ``"gyro"``: from AngleGyroHip (the paper's "if desired").
    reset_uses_corrected_ankles : bool
        False: Eq. C-2 takes AngleSwingFoot/AngleStanceFoot, which C-2.2.3 sets from the
        uncorrected AngleEncoder*; True: from the cable-corrected ones (an option).
    gyro_gain_scale_inner, gyro_gain_scale_outer : float
        Initial GyroGain relative to the nominal transduction (1: nominal; 0.5 reproduces the
        Figure C-13 start).
    balance_reference_theta_rad : float
        theta (model convention) the outer legs are taken to have when balance mode is entered:
        the operator has just balanced the robot (Section 5). Assumption: 0.
    geometry : WalkerGeometry
        l1 and l2 of Eq. C-1/C-2 (hardware facts).
    calibration : EncoderCalibrationSchedule
        The C-3.1 routine's timing and commands.
    rest : bool
        Remove the gyro offsets found at rest without a calibration mode (:mod:`.rest`, with
        its default settings) from the input (:meth:`.legacy_input.FirmwareInput.zero_rest`). Default
        False: the paper's estimator zeroes its gyros only in ``cal_gyros`` (C-4).
    """

    reset_gyro_delay_ms: int = 10
    auto_gyro_calibration: bool = False
    offset_fraction: float = 0.25
    gain_fraction: float = 0.5
    min_gain_rotation_rad: float = 0.1
    hip_angle_source: str = "encoder"
    reset_uses_corrected_ankles: bool = False
    gyro_gain_scale_inner: float = 1.0
    gyro_gain_scale_outer: float = 1.0
    balance_reference_theta_rad: float = 0.0
    geometry: WalkerGeometry = field(default_factory=WalkerGeometry)
    calibration: EncoderCalibrationSchedule = field(default_factory=EncoderCalibrationSchedule)
    rest: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.rest, bool):
            raise ParameterError(f"LegacyParameters.rest must be a bool, got {self.rest!r}")
        if not (isinstance(self.reset_gyro_delay_ms, int) and self.reset_gyro_delay_ms >= 0):
            raise ParameterError(
                f"LegacyParameters.reset_gyro_delay_ms must be an int >= 0, got {self.reset_gyro_delay_ms!r}"
            )
        for name in ("offset_fraction", "gain_fraction"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0.0 <= value <= 1.0):
                raise ParameterError(f"LegacyParameters.{name} must lie in [0, 1], got {value!r}")
        for name in ("gyro_gain_scale_inner", "gyro_gain_scale_outer"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ParameterError(f"LegacyParameters.{name} must be > 0, got {value!r}")
        if not (np.isfinite(self.min_gain_rotation_rad) and self.min_gain_rotation_rad > 0.0):
            raise ParameterError(
                f"LegacyParameters.min_gain_rotation_rad must be > 0, got {self.min_gain_rotation_rad!r}"
            )
        if self.hip_angle_source not in _HIP_SOURCES:
            raise ParameterError(
                "LegacyParameters.hip_angle_source must be 'encoder', 'corrected' or 'gyro', got "
                f"{self.hip_angle_source!r}"
            )
        if not np.isfinite(self.balance_reference_theta_rad):
            raise ParameterError("LegacyParameters.balance_reference_theta_rad must be finite")

    @classmethod
    def from_options(cls, options: dict) -> LegacyParameters:
        """Build from ``EstimatorContext.options``; an unknown key is an error naming it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ParameterError(
                f"unknown legacy estimator option(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}"
            )
        return cls(**options)


def _nominal_of(sensors) -> NominalConstants:
    """The nominal constants from whatever the context holds (suite parameters or nominal)."""
    if sensors is None:
        return NominalConstants()
    if isinstance(sensors, NominalConstants):
        return sensors
    nominal = getattr(sensors, "nominal", None)
    if isinstance(nominal, NominalConstants):
        return nominal
    raise ParameterError(
        f"EstimatorContext.sensors must be SensorSuiteParameters or NominalConstants, got {type(sensors).__name__}"
    )


def pack_parameters(nominal: NominalConstants, params: LegacyParameters, default_mode: int) -> np.ndarray:
    """The constants array ``P`` of the kernel.

    The conversions are the sensor package's helpers, evaluated once: they are affine in the
    code, so the kernel applies slope and intercept (the firmware's own ``gain * counter`` and
    ``(code - offset) * gain`` forms). The legacy GyroGain is the negative of the helper's slope
    (AngleRateGyro* is positive as the leg moves back, the helper returns CCW-positive rates).
    """
    g = nominal.gyro
    zero = g.zero_code
    P = np.zeros(lv.N_PARAMS)
    P[lv.PARAMS.DT_S] = nominal.dt_s
    P[lv.PARAMS.GYRO_ZERO_CODE] = zero
    P[lv.PARAMS.GYRO_GAIN] = -float(gyro_codes_to_rate_rad_s(zero + 1.0, g, zero_code=zero))
    P[lv.PARAMS.GAIN_SCALE_INNER] = params.gyro_gain_scale_inner
    P[lv.PARAMS.GAIN_SCALE_OUTER] = params.gyro_gain_scale_outer
    hip, ankle = nominal.hip_encoder, nominal.ankle_encoder
    P[lv.PARAMS.HIP_INITIAL] = hip.initial_counts
    P[lv.PARAMS.HIP_RAD_PER_COUNT] = float(counts_to_rad(hip.initial_counts + 1, hip))
    P[lv.PARAMS.ANKLE_INITIAL] = ankle.initial_counts
    P[lv.PARAMS.ANKLE_RAD_PER_COUNT] = float(counts_to_rad(ankle.initial_counts + 1, ankle))
    P[lv.PARAMS.HIP_RATE_PER_COUNT_S] = float(rate_counts_to_rad_s(1.0, hip))
    P[lv.PARAMS.ANKLE_RATE_PER_COUNT_S] = float(rate_counts_to_rad_s(1.0, ankle))
    if hip.counter_bits != ankle.counter_bits:
        raise ParameterError("the legacy estimator needs hip and ankle counters of the same width")
    P[lv.PARAMS.COUNTER_BITS] = hip.counter_bits
    P[lv.PARAMS.L1] = params.geometry.l1
    P[lv.PARAMS.L2] = params.geometry.l2
    P[lv.PARAMS.RESET_DELAY_MS] = params.reset_gyro_delay_ms
    P[lv.PARAMS.AUTO_CAL] = 1.0 if params.auto_gyro_calibration else 0.0
    P[lv.PARAMS.OFFSET_FRACTION] = params.offset_fraction
    P[lv.PARAMS.GAIN_FRACTION] = params.gain_fraction
    P[lv.PARAMS.MIN_GAIN_ROTATION] = params.min_gain_rotation_rad
    P[lv.PARAMS.HIP_SOURCE] = _HIP_SOURCES[params.hip_angle_source]
    P[lv.PARAMS.CORRECTED_ANKLES] = 1.0 if params.reset_uses_corrected_ankles else 0.0
    P[lv.PARAMS.BALANCE_REF] = -params.balance_reference_theta_rad  # legacy: + from vertical to back
    P[lv.PARAMS.DEFAULT_MODE] = default_mode
    P[lv.PARAMS.SCHED:lv.PARAMS.SCHED + len(params.calibration.packed())] = params.calibration.packed()
    return P


class LegacyRun(NamedTuple):
    """A batch run with the legacy variables kept for study (Figure C-12 style).

    Attributes
    ----------
    estimates : Estimates
        Model convention, as :meth:`LegacyEstimator.run` returns.
    variables : ndarray of LEGACY_DTYPE, shape (n_ticks,)
        The legacy measurement variables after each tick, paper names, units and signs
        (:data:`LEGACY_FIELDS`).
    """

    estimates: Estimates
    variables: np.ndarray


def _as_frames(frames: np.ndarray) -> np.ndarray:
    frames = with_freshness(frames)
    if frames.dtype == FRAME_DTYPE and frames.ndim == 1 and frames.flags.c_contiguous:
        return frames
    if frames.dtype.names is None or frames.ndim != 1:
        raise ValueError("frames must be a one-dimensional structured array of records.FRAME_DTYPE")
    missing = [name for name in FRAME_DTYPE.names if name not in frames.dtype.names]
    if missing:
        raise ValueError(f"frames lack the field(s) {', '.join(missing)} (see records.FRAME_FIELDS)")
    out = np.empty(len(frames), dtype=FRAME_DTYPE)
    for name in FRAME_DTYPE.names:
        out[name] = frames[name]
    return out


class LegacyEstimator(Estimator):
    """The legacy estimator of Appendix C behind the common interface.

    Parameters
    ----------
    nominal : NominalConstants, optional
        The sensor constants the firmware knows (loop rate, gyro transduction, counts per
        radian, counter width and initial values). Default: the suite's nominal defaults.
    params : LegacyParameters, optional
    mode : str
        ``"walking"`` or ``"balance"``: the robot mode assumed for frames whose ``robot_mode`` is
        NaN.

    Notes
    -----
    :attr:`variables` is the record of legacy variables after the last :meth:`step`; the
    commands of the encoder calibration routine for the next tick are its ``PWMDesiredHip``,
    ``TorqueInner`` and ``TorqueOuter`` (closed loop).
    """

    name = "legacy"

    def __init__(self, nominal: NominalConstants | None = None, params: LegacyParameters | None = None,
                 *, mode: str = "walking") -> None:
        if mode not in _CONTEXT_MODES:
            raise ParameterError(f"legacy estimator mode must be 'walking' or 'balance', got {mode!r}")
        self.nominal = nominal or NominalConstants()
        self.params = params or LegacyParameters()
        self.mode = mode
        self._P = pack_parameters(self.nominal, self.params, _CONTEXT_MODES[mode])
        self._initial = initial_counts(self.nominal)
        self._trace = np.zeros((1, lv.N_VARS))
        self._input = FirmwareInput(self.nominal, RestDetection() if self.params.rest else None)
        self._block = np.empty(0, dtype=ESTIMATE_DTYPE)
        self._slot = 0
        self.reset()

    @classmethod
    def from_context(cls, context: EstimatorContext) -> LegacyEstimator:
        """Registry factory: nominal sensors and mode from the context, options as parameters."""
        return cls(_nominal_of(context.sensors), LegacyParameters.from_options(dict(context.options)),
                   mode=context.mode)

    def input_fields(self) -> tuple[str, ...]:
        """Frame fields measured from (:mod:`.inputs`): the firmware-filtered gyros (C-2.2.2),
        the hip and ankle counters and the contact bits."""
        return ("gyro_outer_filtered", "gyro_inner_filtered", "hip_counts", "ankle_outer_counts",
                "ankle_inner_counts", "contact_outer", "contact_inner")

    def reset(self) -> None:
        """Power-on state: nominal offsets and gains, uncalibrated encoders, nothing integrated."""
        self._V, self._W, self._I = lk.initial_state(self._P, self._initial)
        self._trace[0] = self._V
        self._input.reset()

    @property
    def variables(self) -> np.void:
        """The legacy variables after the last :meth:`step` (a record of LEGACY_DTYPE)."""
        return self._trace.view(LEGACY_DTYPE)[0, 0].copy()

    def step(self, frame: np.void) -> Estimate:
        """One frame (record of FRAME_DTYPE) in, the model-convention estimate at its tick out.

        The frame's loop ticks (:meth:`.legacy_input.FirmwareInput.rows`: the ticks since the
        previous frame, held, then its own; one for a log with a frame every tick) run through
        the kernel; the estimate is its own tick's, stamped with its time. Equals :meth:`run`."""
        rows = self._input.rows(frame)
        block, slot = self._output_slot()
        for k in range(len(rows)):  # the last row is the frame's, with its time
            lk.tick_compiled(rows, k, block, slot, self._trace, 0, 1, self._P, self._V, self._W, self._I)
        return Estimate(block[slot])

    def _output_slot(self) -> tuple[np.ndarray, int]:
        """A record no earlier estimate uses: the next slot of a preallocated block.

        Each returned :class:`Estimate` views its own slot, so it never changes afterwards;
        handing out slots is cheaper than allocating or copying one record per tick.
        """
        if self._slot >= len(self._block):
            self._block = np.empty(_OUTPUT_BLOCK, dtype=ESTIMATE_DTYPE)
            self._slot = 0
        slot = self._slot
        self._slot += 1
        return self._block, slot

    def run(self, frames: np.ndarray) -> Estimates:
        """Reset, then the loop grid of the frames through the compiled kernel; equals the
        :meth:`step` loop.

        A log sparser than the loop, or without filtered gyros, runs on the loop grid the
        firmware saw (:mod:`.legacy_input`) and reports at its own frames."""
        return self.run_variables(frames, keep=False).estimates

    def run_variables(self, frames: np.ndarray, *, keep: bool = True) -> LegacyRun:
        """As :meth:`run`, keeping every tick's legacy variables (``keep``; else none)."""
        frames = _as_frames(frames)
        self.reset()
        rows, index = firmware_input(frames, self.nominal, self._input.rest)
        est = np.empty(len(rows), dtype=ESTIMATE_DTYPE)
        trace = np.empty((len(rows) if keep else 1, lv.N_VARS))
        lk.run_kernel(rows, est, trace, 1 if keep else 0, self._P, self._V, self._W, self._I)
        self._trace[0] = self._V
        variables = trace.view(LEGACY_DTYPE).reshape(len(trace))[index] if keep else None
        return LegacyRun(Estimates(at_input_ticks(est, index, frames["t_ms"])), variables)

    def kernel(self) -> CompiledStep:
        """The per-tick kernel with this object's state (:func:`.legacy_kernel.loop_step`), on
        the frames as the closed loop makes them: one per loop tick, every reading new (their
        loop-grid rows are the frames themselves)."""
        return CompiledStep(lk.loop_step, (self._trace, self._P, self._V, self._W, self._I))

    def step_interpreted(self, frame: np.void) -> Estimate:
        """:meth:`step` through the same kernel run as plain Python (the reference; slow)."""
        rows = self._input.rows(frame)
        block, slot = self._output_slot()
        for k in range(len(rows)):
            lk.tick(rows, k, block, slot, self._trace, 0, 1, self._P, self._V, self._W, self._I)
        return Estimate(block[slot])


def model_from_variables(variables: np.ndarray) -> dict[str, np.ndarray]:
    """The model-convention quantities of a legacy trace, through :func:`legacy_to_model`.

    Parameters
    ----------
    variables : ndarray of LEGACY_DTYPE, (n,)

    Returns
    -------
    dict of (n,) arrays
        ``theta``, ``theta_dot``, ``phi``, ``phi_dot``, ``stance_leg_angle``,
        ``swing_leg_angle`` (rad, rad/s).
    """
    variables = np.asarray(variables)
    if variables.dtype != LEGACY_DTYPE:
        raise ValueError("variables must be an array of legacy.LEGACY_DTYPE")
    flat = np.ascontiguousarray(variables).view(np.float64).reshape(len(variables), lv.N_VARS)
    out = np.empty((len(variables), 6))
    lk.boundary_batch(flat, out)
    names = ("theta", "theta_dot", "phi", "phi_dot", "stance_leg_angle", "swing_leg_angle")
    return {name: out[:, i] for i, name in enumerate(names)}


register("legacy", LegacyEstimator.from_context, "the robot's documented estimator (paper Appendix C)")
