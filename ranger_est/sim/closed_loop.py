"""Closed-loop balance with the estimator in the loop: plant, sensors, estimator, controller, actuator.

One trial follows the paper's procedure (Section 5):

1. **Calibration hold** (``robot_mode = cal_gyros``, :attr:`HandlingProcedure.calibration_s`):
   the operator holds the robot still near balance, at a pose ``theta_hold, phi_hold`` drawn per
   trial (the operator's balance error); the estimator zeroes its gyros; no torque.
2. **Balance mode** (``robot_mode = balance``): the estimator sets its reference angles as if the
   robot were balanced (the hold pose is then the initial estimate error), the control law is
   enabled, and the operator lets go: the robot is either fully released or "retained by its
   leash", a soft restoring torque ``-k theta - c theta_dot`` about the foot
   (:attr:`HandlingProcedure.release`).

Each control tick k (period ``1 / loop_rate_hz`` of the sensor suite's nominal constants):

* the true state at t_k becomes a truth record (:func:`ranger_est.records.balance_truth` fields,
  with the torque the mesh transmits at t_k);
* the sensor suite turns it, with the command record of the tick (the torque being applied, its
  PWM, the robot mode, and the actuator's mesh side so that the hip encoder reads the motor shaft
  the actuator simulates), into the raw frame of tick k;
* the estimator consumes the frame, the controller maps the estimate to the command c_k;
* the plant (:mod:`ranger_est.sim.actuator`: Eqs. 1-2 with saturation, backlash, rotor inertia,
  friction) is integrated over [t_k, t_k+1) by RK4 sub-steps with the torque held (zero-order
  hold) at the command of ``delay_ticks`` ticks earlier, a_k = c_{k - delay} (one tick of
  computation delay by default).

A trial falls when |theta| exceeds the fall angle (:class:`ranger_est.sim.BalanceCriterion`); it
balances when it has not fallen ``balance_s`` seconds after the release. Options: a per-trial
error of the true plant against the model (:class:`ModelError`), the hip encoder on the joint
instead of the motor shaft (:attr:`ClosedLoopConfig.hip_encoder`), the loop rate, the delay.
Results and the reasoning behind every default: ``docs/closed_loop.md``.

Three engines give the same numbers (tested):

``"plain"``
    The public pieces one call at a time: :func:`actuator.advance`,
    :func:`ranger_est.records.balance_truth`, :meth:`SensorStream.step`, the estimator's ``step``.
``"fused"``
    Plant integration, truth record and sensor tick in one compiled call per tick (the sensor
    kernel inlined); the estimator and controller are still called from Python, so any registered
    estimator runs.
``"compiled"``
    The whole trial in one compiled loop: plant, sensors, the estimator's own per-tick kernel
    (for :data:`COMPILED_ESTIMATORS`) and the controller's law (:meth:`Controller.law`; the LQG
    filter is one shared kernel). ``"auto"`` (the default) picks it when it can.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace

import numba
import numpy as np
from numba.extending import register_jitable

from ..control.designs import (
    LAW_DELAYED,
    LAW_LQG,
    LAW_STATIC,
    Controller,
    LQGController,
    MeasurementNoise,
    lqg_tick,
)
from ..control.designs import create as create_controller
from ..control.designs import spec as controller_spec
from ..control.laws import delayed_state_feedback, saturate, state_feedback
from ..errors import ParameterError
from ..fusion import complementary_kernel, ekf_kernel, legacy_kernel
from ..fusion import registry as estimators
from ..fusion.base import STATE_NAMES, EstimatorContext, empty_estimates
from ..fusion.complementary import ComplementaryFilter
from ..fusion.ekf import ExtendedKalmanEstimator
from ..fusion.frontend import (
    M_GYRO_INNER,
    M_GYRO_OUTER,
    M_HIP,
    N_MEASUREMENTS,
    FrontEnd,
    convert_tick,
)
from ..fusion.legacy import LegacyEstimator
from ..fusion.oracle import TruthPassthrough, truth_estimate
from ..jit import kernel
from ..model.parameters import RobotParameters
from ..model.truth_record import balance_truth, truth_geometry, write_balance_truth
from ..records import ROBOT_MODES, TRUTH_DTYPE, empty_frames
from ..sensors import kernel as sensor_kernel
from ..sensors.parameters import SensorSuiteParameters
from ..sensors.random_stream import draw_ticks
from ..sensors.suite import (
    EXTERNAL_BACKLASH_FIELD,
    SensorSuite,
    empty_commands,
    hip_pwm_from_torque,
)
from . import actuator as act
from .actuator import ActuatorParameters
from .batch import DEFAULT_CRITERION

#: Names accepted by ``engine=``.
ENGINES = ("auto", "compiled", "fused", "plain")
#: Sites of the hip encoder (:attr:`ClosedLoopConfig.hip_encoder`).
HIP_ENCODER_SITES = ("motor", "joint")
#: Release modes of :class:`HandlingProcedure`.
RELEASES = ("full", "leash")

MODE_CAL_GYROS = float(ROBOT_MODES["cal_gyros"])
MODE_BALANCE = float(ROBOT_MODES["balance"])

#: Command field that carries the actuator's mesh side to the sensor suite.
MESH_FIELD = EXTERNAL_BACKLASH_FIELD


@dataclass(frozen=True)
class HandlingProcedure:
    """How the operator handles the robot (paper, Section 5); defaults are assumptions.

    Attributes
    ----------
    calibration_s : float
        Duration of the still hold in ``cal_gyros`` mode before balance mode, s (assumption:
        2 s; the firmware's GyroZero averages over the calibration mode).
    hold_theta_std_rad : float
        Spread of the stance angle at which the operator holds the robot "near balance", rad
        (assumption: 0.005 rad = 0.3 deg, a careful operator; the estimator's reference is set
        there, so this is its initial theta error).
    hold_phi_std_rad : float
        Spread of the hip angle the operator holds, rad (assumption: 0.01 rad).
    release : str
        ``"full"`` (fully released) or ``"leash"`` (retained by the leash).
    leash_stiffness_nm_rad : float
        Leash restoring stiffness on theta, N m/rad (assumption: 30 N m/rad, half the
        toppling stiffness g (m_a a + m_b (l - b)) = 60 N m/rad of the robot: retained, it still
        falls, slowly, as in Section 6 balance standby).
    leash_damping_nm_s_rad : float
        Leash damping on theta_dot, N m s/rad (assumption: 5).
    """

    calibration_s: float = 2.0
    hold_theta_std_rad: float = 0.005
    hold_phi_std_rad: float = 0.01
    release: str = "full"
    leash_stiffness_nm_rad: float = 30.0
    leash_damping_nm_s_rad: float = 5.0

    def __post_init__(self) -> None:
        for name in ("calibration_s", "hold_theta_std_rad", "hold_phi_std_rad",
                     "leash_stiffness_nm_rad", "leash_damping_nm_s_rad"):
            value = getattr(self, name)
            if not (value >= 0.0) or not math.isfinite(value):
                raise ParameterError(f"HandlingProcedure.{name} must be a finite number >= 0, got {value!r}")
        if self.release not in RELEASES:
            raise ParameterError(f"HandlingProcedure.release must be one of {RELEASES}, got {self.release!r}")


@dataclass(frozen=True)
class ModelError:
    """Per-trial error of the true plant against the model the estimator and controller use.

    Each trial draws, uniformly and independently, the two leg-pair masses within
    ``+-mass_fraction`` of nominal (their inertias about their own centres of mass scale with
    them: the same shapes) and the two centre-of-mass distances ``a``, ``b`` within
    ``+-com_offset_m``. The issue's study: +-10 %, +-1 cm. Default: none.

    Attributes
    ----------
    mass_fraction : float
        Largest relative mass error.
    com_offset_m : float
        Largest centre-of-mass position error, m.
    """

    mass_fraction: float = 0.0
    com_offset_m: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.mass_fraction < 1.0):
            raise ParameterError(f"ModelError.mass_fraction must lie in [0, 1), got {self.mass_fraction!r}")
        if not (0.0 <= self.com_offset_m < 0.2):
            raise ParameterError(f"ModelError.com_offset_m must lie in [0, 0.2) m, got {self.com_offset_m!r}")

    def apply(self, robot: RobotParameters, unit: np.ndarray) -> RobotParameters:
        """``robot`` perturbed by the draws ``unit`` (4,) in [-1, 1]: m_a, m_b, a, b."""
        fa = 1.0 + self.mass_fraction * unit[0]
        fb = 1.0 + self.mass_fraction * unit[1]
        return replace(robot, m_a=robot.m_a * fa, I_a=robot.I_a * fa, m_b=robot.m_b * fb,
                       I_b=robot.I_b * fb, a=robot.a + self.com_offset_m * unit[2],
                       b=robot.b + self.com_offset_m * unit[3])


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Everything one closed-loop trial needs except the estimator, controller and seed.

    Attributes
    ----------
    robot : RobotParameters
        The true robot before the foot mass (default: Table 1).
    nominal_robot : RobotParameters
        What the estimator and controller believe (default: Table 1). Differs from ``robot`` in
        model-error studies.
    foot_mass_kg : float
        Mass added at the swing foot of both (Section 4.5: 0.2 kg, on the robot of Section 5).
    sensors : SensorSuiteParameters
        The sensor suite (nominal constants and true imperfections); its loop rate is the loop's.
    actuator : ActuatorParameters
        Hip drive; its backlash must equal the sensors' hip-encoder backlash.
    procedure : HandlingProcedure
    balance_s : float
        Time after the release a trial must stay up to count as balanced, s (issue: 60 s).
    fall_angle_rad : float
        Fall threshold on |theta|, rad (:class:`BalanceCriterion` default, 0.5 rad).
    substeps : int
        RK4 sub-steps per control tick (assumption: 10, 0.1 ms at 1 kHz: resolves the backlash
        crossings, a few ms each, and is stable against the friction law).
    delay_ticks : int
        Computation delay, ticks (>= 1; the issue: one tick).
    estimator_options : dict
        Options per estimator name, passed to its factory (``EstimatorContext.options``), e.g.
        ``{"ekf": {"hip_encoder_noise_counts": 90.0}}``.
    hip_encoder : str
        Where the hip encoder sits: ``"motor"`` (the robot: on the motor shaft, so it reads the
        joint angle plus the mesh side of the gearbox) or ``"joint"`` (a hardware change: on the
        output, reading phi itself; the backlash stays in the torque path).
    model_error : ModelError
        Per-trial error of the true plant (``robot``) against ``nominal_robot`` (default: none).
    """

    robot: RobotParameters = field(default_factory=RobotParameters)
    nominal_robot: RobotParameters = field(default_factory=RobotParameters)
    foot_mass_kg: float = 0.2
    sensors: SensorSuiteParameters = field(default_factory=SensorSuiteParameters)
    actuator: ActuatorParameters = field(default_factory=ActuatorParameters)
    procedure: HandlingProcedure = field(default_factory=HandlingProcedure)
    balance_s: float = 60.0
    fall_angle_rad: float = DEFAULT_CRITERION.fall_angle_rad
    substeps: int = 10
    delay_ticks: int = 1
    estimator_options: dict = field(default_factory=dict)
    hip_encoder: str = "motor"
    model_error: ModelError = field(default_factory=ModelError)

    def __post_init__(self) -> None:
        if self.hip_encoder not in HIP_ENCODER_SITES:
            raise ParameterError(
                f"ClosedLoopConfig.hip_encoder must be one of {HIP_ENCODER_SITES}, got {self.hip_encoder!r}")
        if not isinstance(self.estimator_options, dict) or not all(
                isinstance(v, dict) for v in self.estimator_options.values()):
            raise ParameterError("ClosedLoopConfig.estimator_options maps estimator names to option dicts")
        if not (self.balance_s > 0.0) or not math.isfinite(self.balance_s):
            raise ParameterError(f"ClosedLoopConfig.balance_s must be a positive duration, got {self.balance_s!r}")
        if not (0.0 < self.fall_angle_rad < math.pi):
            raise ParameterError(f"ClosedLoopConfig.fall_angle_rad must lie in (0, pi), got {self.fall_angle_rad!r}")
        if not (isinstance(self.substeps, int) and self.substeps >= 1):
            raise ParameterError(f"ClosedLoopConfig.substeps must be an int >= 1, got {self.substeps!r}")
        if not (isinstance(self.delay_ticks, int) and self.delay_ticks >= 1):
            raise ParameterError(f"ClosedLoopConfig.delay_ticks must be an int >= 1, got {self.delay_ticks!r}")
        if not (self.foot_mass_kg >= 0.0):
            raise ParameterError(f"ClosedLoopConfig.foot_mass_kg must be >= 0, got {self.foot_mass_kg!r}")
        hip = self.sensors.hardware.hip_encoder.backlash_rad
        if self.hip_encoder == "motor" and abs(self.actuator.backlash_rad - hip) > 1e-12:
            raise ParameterError(
                f"the actuator's backlash ({self.actuator.backlash_rad!r} rad) must equal the sensor "
                f"suite's hip-encoder backlash ({hip!r} rad): one gearbox; use "
                "ActuatorParameters.for_sensors(sensors, ...)"
            )

    @property
    def dt_s(self) -> float:
        """Control tick, s (the sensor suite's loop period)."""
        return self.sensors.nominal.dt_s

    @property
    def plant(self) -> RobotParameters:
        """The true robot with the foot mass (without any per-trial model error)."""
        return self.robot.with_foot_mass(self.foot_mass_kg)

    def trial_plant(self, seeds: TrialSeeds) -> RobotParameters:
        """The true robot of one trial: ``robot`` with its model error draws, then the foot mass."""
        return self.model_error.apply(self.robot, seeds.model_error_unit).with_foot_mass(self.foot_mass_kg)

    @property
    def nominal_plant(self) -> RobotParameters:
        """The robot the estimator and controller believe in, with the foot mass."""
        return self.nominal_robot.with_foot_mass(self.foot_mass_kg)

    @property
    def calibration_ticks(self) -> int:
        return int(round(self.procedure.calibration_s / self.dt_s))

    @property
    def balance_ticks(self) -> int:
        return max(1, int(round(self.balance_s / self.dt_s)))

    def with_sensors(self, sensors: SensorSuiteParameters) -> ClosedLoopConfig:
        """The same loop with another sensor suite (the actuator's backlash follows it)."""
        return replace(self, sensors=sensors,
                       actuator=replace(self.actuator, backlash_rad=sensors.hardware.hip_encoder.backlash_rad))

    def with_loop_rate(self, loop_rate_hz: float) -> ClosedLoopConfig:
        """The same loop run at another control rate, Hz."""
        nominal = replace(self.sensors.nominal, loop_rate_hz=float(loop_rate_hz))
        return replace(self, sensors=replace(self.sensors, nominal=nominal))

    def measurement_noise(self) -> MeasurementNoise:
        """Sensor noise figures for the LQG design: the paper-calibrated sensor model's values.

        Gyro white noise of one raw sample, ``density sqrt(f_s / 2)`` (Table 4 derivation), with
        the ADC's quantization ``LSB / sqrt(12)`` added in quadrature; bias random walks (Table 3
        derivation); the hip backlash as the encoder calibration measures it, and the encoder
        error left after correcting for it (a quarter of the backlash, at least a count; see
        :class:`MeasurementNoise`).
        """
        hw, nom = self.sensors.hardware, self.sensors.nominal
        fs = nom.loop_rate_hz
        quantization = 1.0 / (nom.gyro.codes_per_rad_s * math.sqrt(12.0))

        def gyro(imp):
            return math.hypot(imp.noise_density_rad_s_rthz * math.sqrt(fs / 2.0), quantization)

        return MeasurementNoise(
            gyro_std_rad_s=(gyro(hw.gyro_outer), gyro(hw.gyro_inner)),
            gyro_bias_walk_rad_s_rts=(hw.gyro_outer.bias_random_walk_rad_s_rts,
                                      hw.gyro_inner.bias_random_walk_rad_s_rts),
            encoder_std_rad=max(0.25 * hw.hip_encoder.backlash_rad, 1.0 / nom.hip_encoder.counts_per_rad),
            half_backlash_rad=0.5 * hw.hip_encoder.backlash_rad,
        )


@dataclass(frozen=True)
class TrialSeeds:
    """The random draws of one trial, shared by every estimator and controller run on it."""

    hold_theta_rad: float
    hold_phi_rad: float
    sensor_seed: np.random.SeedSequence
    model_error_unit: np.ndarray

    @classmethod
    def draw(cls, seed: int, trial: int, procedure: HandlingProcedure) -> TrialSeeds:
        """Trial ``trial`` of the study seeded ``seed`` (independent streams per trial).

        Streams: the hold pose, the sensor realization, the model error draws (4 uniforms in
        [-1, 1], drawn whether or not a model error is configured).
        """
        hold, sensors, model = np.random.SeedSequence([int(seed), int(trial)]).spawn(3)
        z = np.random.default_rng(hold).standard_normal(2)
        unit = np.random.default_rng(model).uniform(-1.0, 1.0, 4)
        return cls(float(procedure.hold_theta_std_rad * z[0]), float(procedure.hold_phi_std_rad * z[1]),
                   sensors, unit)


@dataclass(frozen=True)
class TrialSeries:
    """Per-tick records of a trial (time-major, one row per tick up to the fall or the end).

    Attributes
    ----------
    truth : ndarray of TRUTH_DTYPE
    frames : ndarray of FRAME_DTYPE
    estimates : ndarray of ESTIMATE_DTYPE
        What the controller was given (for ``lqg``: its own Kalman filter's posterior).
    command_nm : (n,) array
        c_k, the command computed at each tick, N m.
    applied_nm : (n,) array
        a_k, the command applied (held) during each tick, N m.
    transmitted_nm : (n,) array
        Mean torque the mesh transmitted over each tick, N m.
    gap_rad : (n,) array
        Mesh side (motor shaft minus joint) at each tick, rad.
    release_tick : int
        First tick of balance mode.
    """

    truth: np.ndarray
    frames: np.ndarray
    estimates: np.ndarray
    command_nm: np.ndarray
    applied_nm: np.ndarray
    transmitted_nm: np.ndarray
    gap_rad: np.ndarray
    release_tick: int


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one trial.

    Attributes
    ----------
    trial : int
    estimator, controller : str
    balanced : bool
        Stayed up for ``balance_s`` after the release.
    fall_time_s : float
        Time from the release to the fall, s; NaN when balanced.
    torque_rms_nm : float
        RMS of the applied command over balance mode, N m.
    torque_peak_hz : float
        Dominant frequency of the applied command over balance mode (largest periodogram peak
        above 0.2 Hz of the mean-removed series), Hz; NaN when balance mode lasted under 1 s.
    torque_hf_rms_nm : float
        RMS of the command's content above :data:`SHAKE_BAND_HZ` (the "rapid oscillation" of
        Section 6, well above the 0.6 Hz balance dynamics), N m.
    torque_hf_peak_hz : float
        Dominant frequency of the command above :data:`SHAKE_BAND_HZ`, Hz.
    theta_error_rms_rad : float
        RMS of (estimate - truth) of theta over balance mode, rad.
    theta_error_end_rad : float
        |estimate - truth| of theta at the last tick, rad.
    saturated_fraction : float
        Fraction of balance-mode ticks with the command at its limit.
    balance_ticks : int
        Balance-mode ticks the statistics above are over (up to the fall).
    series : TrialSeries or None
        The per-tick records, when requested.
    """

    trial: int
    estimator: str
    controller: str
    balanced: bool
    fall_time_s: float
    torque_rms_nm: float
    torque_peak_hz: float
    torque_hf_rms_nm: float
    torque_hf_peak_hz: float
    theta_error_rms_rad: float
    theta_error_end_rad: float
    saturated_fraction: float
    balance_ticks: int
    series: TrialSeries | None = None

    def summary(self) -> dict:
        """The scalar outcome as a JSON-ready dict (no series)."""
        return {
            "trial": self.trial, "estimator": self.estimator, "controller": self.controller,
            "balanced": self.balanced, "fall_time_s": self.fall_time_s,
            "torque_rms_nm": self.torque_rms_nm, "torque_peak_hz": self.torque_peak_hz,
            "torque_hf_rms_nm": self.torque_hf_rms_nm, "torque_hf_peak_hz": self.torque_hf_peak_hz,
            "theta_error_rms_rad": self.theta_error_rms_rad,
            "theta_error_end_rad": self.theta_error_end_rad,
            "saturated_fraction": self.saturated_fraction,
            "balance_ticks": self.balance_ticks,
        }


#: Lower edge of the "shaking" band of the torque, Hz (assumption: 5 Hz, eight times the 0.6 Hz
#: swing mode and above the closed loop's fastest poles, 3.3 rad/s).
SHAKE_BAND_HZ = 5.0


def band_rms(signal: np.ndarray, dt_s: float, min_hz: float) -> float:
    """RMS of the content of ``signal`` at and above ``min_hz`` (FFT of the whole series)."""
    x = np.asarray(signal, dtype=float)
    if x.size < 2:
        return math.nan
    spectrum = np.fft.rfft(x)
    spectrum[np.fft.rfftfreq(x.size, dt_s) < min_hz] = 0.0
    return float(np.sqrt(np.mean(np.fft.irfft(spectrum, x.size) ** 2)))


def dominant_frequency_hz(signal: np.ndarray, dt_s: float, min_hz: float = 0.2) -> float:
    """Frequency of the largest periodogram peak above ``min_hz`` of a mean-removed series, Hz.

    NaN for a series shorter than 1 s or without variation.
    """
    x = np.asarray(signal, dtype=float)
    if x.size * dt_s < 1.0:
        return math.nan
    x = x - x.mean()
    if not np.any(x):
        return math.nan
    spectrum = np.abs(np.fft.rfft(x * np.hanning(x.size))) ** 2
    freqs = np.fft.rfftfreq(x.size, dt_s)
    band = freqs >= min_hz
    return float(freqs[band][np.argmax(spectrum[band])])


# ---------------------------------------------------------------------------------------------
# per-tick pieces
# ---------------------------------------------------------------------------------------------


# Compile options of the fused tick and the compiled loops: numba's defaults (no fastmath
# contraction, the Python error model). With them the truth fields and the inlined sensor,
# estimator and LQG kernels round exactly as the plain path's numpy and kernel calls do; with
# ``error_model="numpy"`` the firmware filters' outputs measurably differed in the last bit.


# ---------------------------------------------------------------------------------------------
# the trial
# ---------------------------------------------------------------------------------------------


class _Plant:
    """Plant state, truth records, command records and raw frames of a trial, for either engine."""

    def __init__(self, config: ClosedLoopConfig, seeds: TrialSeeds, n_ticks: int, engine: str) -> None:
        self.config = config
        self.engine = engine
        self.plant = plant = config.trial_plant(seeds)
        proc = config.procedure
        leash = proc.release == "leash"
        self.P = act.pack_parameters(
            plant, config.actuator,
            leash_stiffness_nm_rad=proc.leash_stiffness_nm_rad if leash else 0.0,
            leash_damping_nm_s_rad=proc.leash_damping_nm_s_rad if leash else 0.0,
        )
        self.P[act.P_HELD] = 1.0
        suite = SensorSuite(config.sensors)
        realization = suite.realize(np.random.default_rng(seeds.sensor_seed))
        # The actuator's mesh starts where the sensor realization put the hip gears.
        gap0 = float(realization.backlash_start_rad[0])
        self.X = act.initial_state([seeds.hold_theta_rad, 0.0, seeds.hold_phi_rad, 0.0], gap0)
        self.dt = config.dt_s
        self.substeps = config.substeps
        self.release_tick = config.calibration_ticks
        self.drive = config.sensors.nominal.hip_drive
        # The encoder reads phi plus the mesh side on the motor shaft, phi itself on the joint.
        self.mesh_scale = 1.0 if config.hip_encoder == "motor" else 0.0
        self.truth = np.zeros(n_ticks, dtype=TRUTH_DTYPE)
        self.frames = empty_frames(n_ticks)
        self.commands = empty_commands(n_ticks, external_backlash=True)
        self.modes = np.where(np.arange(n_ticks) < self.release_tick, MODE_CAL_GYROS, MODE_BALANCE)
        self.applied = np.zeros(n_ticks)
        self.transmitted = np.zeros(n_ticks)
        self.gap = np.zeros(n_ticks)
        if engine == "plain":
            self.stream = suite.stream(realization)
        else:
            # The sensor kernel's packed constants and mutable state, as one plain tuple.
            self.kernel_arrays = (tuple(sensor_kernel.pack_constants(config.sensors, realization))
                                  + tuple(sensor_kernel.initial_state(config.sensors, realization)))
            self.noise = draw_ticks(realization.noise_seed, n_ticks)
            self.hidden = np.zeros((1, len(sensor_kernel.HIDDEN_NAMES)))
            self.geometry = truth_geometry(plant)
            self.pwm = (float(self.drive.pwm_per_nm), float(self.drive.pwm_limit), self.mesh_scale)

    def tick(self, k: int) -> None:
        """Integrate tick k - 1 (if any), then write truth, command and frame of tick k.

        ``self.applied[k]`` must hold the torque applied during tick k.
        """
        if self.engine == "fused":
            _tick_fused(k, self.X, self.P, self.dt, self.substeps, self.release_tick, self.applied,
                        self.modes, self.transmitted, self.gap, self.geometry, self.pwm, self.truth,
                        self.commands, self.frames, self.noise, self.hidden, self.kernel_arrays)
            return
        if k > 0:
            self.transmitted[k - 1] = act.advance(self.X, self.applied[k - 1], self.P, self.dt,
                                                  self.substeps)
        if k == self.release_tick:
            self.P[act.P_HELD] = 0.0
        X, applied = self.X, float(self.applied[k])
        self.gap[k] = X[act.GAP]
        a_th, a_ph, hip = act.snapshot(X, applied, self.P)
        truth = balance_truth(self.plant, np.array([k * self.dt]), X[None, :4],
                              np.array([[X[1], a_th, X[3], a_ph]]), np.array([hip]))
        cmd = empty_commands(1, external_backlash=True)
        cmd["hip_torque_cmd_nm"] = applied
        cmd["hip_pwm"] = hip_pwm_from_torque(applied, self.drive)
        cmd["robot_mode"] = self.modes[k]
        cmd[MESH_FIELD] = X[act.GAP] * self.mesh_scale
        self.truth[k] = truth[0]
        self.commands[k] = cmd[0]
        self.frames[k] = self.stream.step(truth[0], cmd[0])

    def finish(self, k: int) -> None:
        """Integrate the last tick k (the trial ended without a fall)."""
        self.transmitted[k] = act.advance(self.X, self.applied[k], self.P, self.dt, self.substeps)


@register_jitable
def _plant_sense(k, X, P, dt, substeps, release_tick, applied, modes, transmitted, gap, geometry,
                 pwm, truth, commands, frames, noise, hidden, kf, ki, fc, sf, si, fz):
    """Integrate tick k - 1 (if any), then write truth, command and frame of tick k."""
    if k > 0:
        transmitted[k - 1] = act.advance(X, applied[k - 1], P, dt, substeps)
    if k == release_tick:
        P[act.P_HELD] = 0.0
    a_k = applied[k]
    gap[k] = X[act.GAP]
    a_th, a_ph, hip = act.snapshot(X, a_k, P)
    write_balance_truth(truth, k, k * dt, X[0], X[1], a_th, X[2], X[3], a_ph, hip, geometry)
    cm = commands[k]
    cm["hip_torque_cmd_nm"] = a_k
    pwm_per_nm, pwm_limit, mesh_scale = pwm
    cm["hip_pwm"] = min(max(np.floor(a_k * pwm_per_nm + 0.5), -pwm_limit), pwm_limit)
    cm["robot_mode"] = modes[k]
    cm["hip_backlash_rad"] = X[act.GAP] * mesh_scale
    sensor_kernel.tick(truth, k, commands, k, 0, noise, k, frames, k, hidden, 0, kf, ki, fc, sf, si, fz)


@kernel
def _tick_fused(k, X, P, dt, substeps, release_tick, applied, modes, transmitted, gap, geometry,
                pwm, truth, commands, frames, noise, hidden, kernel_arrays):
    """One compiled call per tick (fused engine): :func:`_plant_sense`."""
    kf, ki, fc, sf, si, fz = kernel_arrays
    _plant_sense(k, X, P, dt, substeps, release_tick, applied, modes, transmitted, gap, geometry,
                 pwm, truth, commands, frames, noise, hidden, kf, ki, fc, sf, si, fz)


#: Estimators the compiled engine runs inside its loop, by registry name.
COMPILED_ESTIMATORS = ("truth", "legacy", "complementary", "ekf")
_EST_TRUTH, _EST_LEGACY, _EST_COMPLEMENTARY, _EST_EKF = range(4)


@register_jitable
def _begin_tick(k, n_cal, delay, fall_angle, command, plant):
    """Apply the delayed command, integrate to tick k and sense it; True when the robot fell."""
    (X, P, dt, substeps, applied, modes, transmitted, gap, geometry, pwm, truth, commands, frames,
     noise, hidden, kf, ki, fc, sf, si, fz) = plant
    if k - delay >= n_cal:
        applied[k] = command[k - delay]
    _plant_sense(k, X, P, dt, substeps, n_cal, applied, modes, transmitted, gap, geometry, pwm,
                 truth, commands, frames, noise, hidden, kf, ki, fc, sf, si, fz)
    return k >= n_cal and not abs(X[0]) <= fall_angle


@register_jitable
def _control(k, balancing, law, gain, estimates, lqg_state, front, command, plant):
    """The controller's command at tick k, from the estimate (or, for LQG, its own filter)."""
    applied, frames = plant[4], plant[12]
    y, half_backlash, rows, IKH, L, F, G, sat, prior, post, stats = lqg_state
    front_C, front_U, front_z = front
    c_k = 0.0
    if law == LAW_LQG:
        convert_tick(frames[k], front_C, front_U, front_z)
        y[0] = front_z[M_GYRO_OUTER]
        y[1] = front_z[M_GYRO_INNER]
        y[2] = front_z[M_HIP]
        c_k = lqg_tick(y, applied[k], balancing, half_backlash, rows, IKH, L, F, G, gain, sat,
                       prior, post, stats)
        if balancing:
            row = estimates[k]
            row["theta"] = post[0]
            row["theta_dot"] = post[1]
            row["phi"] = post[2]
            row["phi_dot"] = post[3]
    elif balancing:
        row = estimates[k]
        x0, x1, x2, x3 = row["theta"], row["theta_dot"], row["phi"], row["phi_dot"]
        if math.isfinite(x0 + x1 + x2 + x3):
            if law == LAW_STATIC:
                c_k = saturate(state_feedback(gain[0], gain[1], gain[2], gain[3], x0, x1, x2, x3), sat)
            elif law == LAW_DELAYED:
                c_k = saturate(delayed_state_feedback(gain[0], gain[1], gain[2], gain[3], gain[4],
                                                      x0, x1, x2, x3, applied[k]), sat)
    if balancing:
        command[k] = c_k


@register_jitable
def _finish(fall_tick, n_total, plant):
    X, P, dt, substeps, applied, transmitted = plant[0], plant[1], plant[2], plant[3], plant[4], plant[6]
    if fall_tick < 0:
        transmitted[n_total - 1] = act.advance(X, applied[n_total - 1], P, dt, substeps)
    return fall_tick


# One compiled loop per estimator kernel: tick for tick the operations of run_trial's Python loop
# with the fused tick. Each returns the fall tick, -1 (balanced) or -2 (the estimator needed a
# step the compiled engine cannot take).


@kernel
def _loop_truth_legacy(est_kind, n_cal, n_total, delay, fall_angle, plant, estimates, legacy,
                       law, gain, lqg_state, front, command):
    trace, lP, lV, lW, lI = legacy
    truth, frames = plant[10], plant[12]
    for k in range(n_total):
        if _begin_tick(k, n_cal, delay, fall_angle, command, plant):
            return k
        if est_kind == _EST_TRUTH:
            truth_estimate(frames, truth, k, estimates)
        else:
            legacy_kernel.tick_compiled(frames[k:k + 1], 0, estimates, k, trace, 0, 1, lP, lV, lW, lI)
        _control(k, k >= n_cal, law, gain, estimates, lqg_state, front, command, plant)
    return _finish(-1, n_total, plant)


@kernel
def _loop_complementary(n_cal, n_total, delay, fall_angle, plant, estimates, state, law, gain,
                        lqg_state, front, command):
    cP, cC, cU, cS, cF, cFC, cG, cZ = state
    frames = plant[12]
    for k in range(n_total):
        if _begin_tick(k, n_cal, delay, fall_angle, command, plant):
            return k
        complementary_kernel.step_kernel(frames[k:k + 1], estimates, k, cP, cC, cU, cS, cF, cFC, cG, cZ)
        _control(k, k >= n_cal, law, gain, estimates, lqg_state, front, command, plant)
    return _finish(-1, n_total, plant)


@kernel
def _loop_ekf(n_cal, n_total, delay, fall_angle, plant, estimates, state, law, gain, lqg_state,
              front, command):
    memory, consts, active, covs = state
    frames = plant[12]
    for k in range(n_total):
        if _begin_tick(k, n_cal, delay, fall_angle, command, plant):
            return k
        if not ekf_kernel.step_front(frames[k:k + 1], memory, consts, active, covs, estimates, k):
            return -2
        _control(k, k >= n_cal, law, gain, estimates, lqg_state, front, command, plant)
    return _finish(-1, n_total, plant)


def _nominal_context(config: ClosedLoopConfig, estimator: str) -> EstimatorContext:
    return EstimatorContext(robot=config.nominal_plant, sensors=config.sensors, mode="balance",
                            options=dict(config.estimator_options.get(estimator, {})))


def run_trial(
    config: ClosedLoopConfig,
    estimator: str,
    controller: str,
    seed: int,
    trial: int = 0,
    *,
    engine: str = "auto",
    record: bool = False,
) -> TrialResult:
    """Run one closed-loop trial (module docstring).

    Parameters
    ----------
    config : ClosedLoopConfig
    estimator : str
        Registered estimator (:func:`ranger_est.fusion.available`). With the ``lqg``
        controller it still runs (its theta error is not reported: the controller's own Kalman
        filter's is).
    controller : str
        Registered controller (:func:`ranger_est.control.designs.available`).
    seed, trial : int
        The study seed and the trial index: trial ``i`` of seed ``s`` draws the same hold pose and
        sensor realization whatever the estimator and controller (common random numbers).
    engine : {"auto", "compiled", "fused", "plain"}
        Implementation (module docstring); all give the same result. ``"auto"``: compiled when
        the estimator has a compiled kernel (:data:`COMPILED_ESTIMATORS`), fused otherwise.
    record : bool
        Keep the per-tick series (:class:`TrialSeries`).

    Returns
    -------
    TrialResult
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
    controller_spec(controller)
    model = estimators.create(estimator, _nominal_context(config, estimator))
    ctrl: Controller = create_controller(controller, config.nominal_robot, config.dt_s,
                                         config.measurement_noise())
    compiled = _compiled_kind(model)
    if engine == "compiled" and compiled is None:
        raise ValueError(f"the compiled engine runs the estimators {', '.join(COMPILED_ESTIMATORS)}, "
                         f"not {estimator!r}; use engine='fused'")
    auto = engine == "auto"
    if auto:
        engine = "compiled" if compiled is not None else "fused"
    seeds = TrialSeeds.draw(seed, trial, config.procedure)
    n_cal = config.calibration_ticks
    n_total = n_cal + config.balance_ticks
    plant = _Plant(config, seeds, n_total, engine)
    estimates = empty_estimates(n_total)
    command = np.zeros(n_total)
    model.reset()
    ctrl.reset()
    if engine == "compiled":
        try:
            fall_tick = _compiled_trial(config, compiled, model, ctrl, plant, estimates, command, n_cal,
                                        n_total)
        except (AttributeError, numba.core.errors.TypingError) as exc:
            # The estimator's internals no longer match its compiled adapter (they changed):
            # nothing has run yet, so the fused engine can take over with fresh objects.
            if not auto:
                raise
            _warn_fallback(estimator, exc)
            return run_trial(config, estimator, controller, seed, trial, engine="fused", record=record)
    else:
        fall_tick = _python_trial(config, model, ctrl, plant, estimates, command, n_cal, n_total)
    n = n_total if fall_tick < 0 else fall_tick + 1
    return _result(config, estimator, controller, trial, plant, estimates, command, n, n_cal,
                   fall_tick, record)


_FALLBACK_WARNED: set[str] = set()


def _warn_fallback(estimator: str, exc: Exception) -> None:
    if estimator not in _FALLBACK_WARNED:
        _FALLBACK_WARNED.add(estimator)
        warnings.warn(f"the compiled closed loop cannot run the {estimator!r} estimator "
                      f"({type(exc).__name__}: {str(exc).splitlines()[0]}); using the fused engine",
                      RuntimeWarning, stacklevel=3)


def _compiled_kind(model) -> int | None:
    """Which compiled estimator kernel runs ``model``, or None."""
    if isinstance(model, TruthPassthrough):
        return _EST_TRUTH
    if isinstance(model, LegacyEstimator):
        return _EST_LEGACY
    if isinstance(model, ComplementaryFilter) and hasattr(complementary_kernel, "step_kernel"):
        return _EST_COMPLEMENTARY
    if (isinstance(model, ExtendedKalmanEstimator) and getattr(model, "_filterpy", None) is None
            and hasattr(ekf_kernel, "step_front")):
        return _EST_EKF
    return None


def _python_trial(config, model, ctrl, plant, estimates, command, n_cal, n_total) -> int:
    """The trial loop in Python (fused and plain engines); returns the fall tick or -1."""
    applied = plant.applied
    frames, truth, X = plant.frames, plant.truth, plant.X
    needs_truth = bool(getattr(model, "needs_truth", False))
    front = FrontEnd(config.sensors) if ctrl.uses_measurements else None
    estimator_step, controller_step = model.step, ctrl.step
    delay = config.delay_ticks
    fall_angle = config.fall_angle_rad
    for k in range(n_total):
        balancing = k >= n_cal
        if k - delay >= n_cal:
            applied[k] = command[k - delay]
        plant.tick(k)
        if balancing and not abs(X[0]) <= fall_angle:
            return k
        frame = frames[k]
        est = estimator_step(frame, truth[k]) if needs_truth else estimator_step(frame)
        rec = est.record
        estimates[k] = rec
        if front is not None:
            z = front.step(frame)
            c_k = controller_step(None, applied[k], np.array([z[M_GYRO_OUTER], z[M_GYRO_INNER], z[M_HIP]]),
                                  balancing)
            if balancing:
                post = ctrl.posterior
                row = estimates[k]
                for i, name in enumerate(STATE_NAMES):
                    row[name] = post[i]
        elif balancing:
            x_hat = rec.item()[1:5]
            c_k = controller_step(x_hat, applied[k]) if math.isfinite(sum(x_hat)) else 0.0
        else:
            c_k = 0.0
        if balancing:
            command[k] = c_k
    plant.finish(n_total - 1)
    return -1


def _compiled_trial(config, kind, model, ctrl, plant, estimates, command, n_cal, n_total) -> int:
    """The trial in the compiled loop of the estimator's kernel; the estimator's and controller's
    state arrays are handed to the kernel as they are (so the objects end in the state the Python
    loop leaves them in)."""
    law, gain = ctrl.law()
    if isinstance(ctrl, LQGController):
        lqg_state = (ctrl._y, ctrl.half_backlash_rad, ctrl._rows, ctrl._IKH, ctrl.L, ctrl.F, ctrl.G,
                     float(ctrl.saturation_nm), ctrl.prior, ctrl.posterior, ctrl.stats)
    else:
        lqg_state = (np.zeros(3), 0.0, np.zeros(2, dtype=np.int64), np.zeros((5, 5)), np.zeros((5, 2)),
                     np.zeros((5, 5)), np.zeros(5), float(ctrl.saturation_nm), np.zeros(5), np.zeros(5),
                     np.zeros(5))
    fe = FrontEnd(config.sensors)
    front = (fe.constants, fe.unwrap_state, np.zeros(N_MEASUREMENTS))
    p = plant
    kf, ki, fc, sf, si, fz = p.kernel_arrays
    plant_args = (p.X, p.P, p.dt, p.substeps, p.applied, p.modes, p.transmitted, p.gap, p.geometry,
                  p.pwm, p.truth, p.commands, p.frames, p.noise, p.hidden, kf, ki, fc, sf, si, fz)
    gain = np.asarray(gain, dtype=float)
    head = (n_cal, n_total, config.delay_ticks, float(config.fall_angle_rad), plant_args, estimates)
    tail = (law, gain, lqg_state, front, command)
    if kind in (_EST_TRUTH, _EST_LEGACY):
        if kind == _EST_LEGACY:
            legacy = (model._trace, model._P, model._V, model._W, model._I)
        else:
            legacy = (np.zeros((1, 1)), np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1, dtype=np.int64))
        fall_tick = _loop_truth_legacy(kind, *head, legacy, *tail)
    elif kind == _EST_COMPLEMENTARY:
        m = model
        fall_tick = _loop_complementary(*head, (m._P, m._C, m._U, m._S, m._F, m._FC, m._G, m._Z), *tail)
    else:
        m = model
        state = (m.memory, m.consts, m._active, np.empty((n_total, 4, 4)))
        fall_tick = _loop_ekf(*head, state, *tail)
    if fall_tick == -2:
        raise RuntimeError("the EKF met a double-stance event, which the compiled engine cannot solve; "
                           "use engine='fused'")
    return int(fall_tick)


def _result(config, estimator, controller, trial, plant, estimates, command, n, n_cal, fall_tick,
            record) -> TrialResult:
    dt = config.dt_s
    sat = config.actuator.saturation_nm
    fell = fall_tick >= 0
    # Balance mode up to the end, or up to (not including) the fall tick, which has no estimate.
    bal = slice(n_cal, fall_tick if fell else n)
    a = plant.applied[bal]
    err = estimates["theta"][bal] - plant.truth["theta_outer"][bal]
    series = None
    if record:
        series = TrialSeries(plant.truth[:n].copy(), plant.frames[:n].copy(), estimates[:n].copy(),
                             command[:n].copy(), plant.applied[:n].copy(),
                             plant.transmitted[:n].copy(), plant.gap[:n].copy(), n_cal)
    finite = err[np.isfinite(err)]
    return TrialResult(
        trial=trial,
        estimator=estimator,
        controller=controller,
        balanced=not fell,
        fall_time_s=(fall_tick - n_cal) * dt if fell else math.nan,
        torque_rms_nm=float(np.sqrt(np.mean(a**2))) if a.size else math.nan,
        torque_peak_hz=dominant_frequency_hz(a, dt),
        torque_hf_rms_nm=band_rms(a, dt, SHAKE_BAND_HZ),
        torque_hf_peak_hz=dominant_frequency_hz(a, dt, SHAKE_BAND_HZ),
        theta_error_rms_rad=float(np.sqrt(np.mean(finite**2))) if finite.size else math.nan,
        theta_error_end_rad=float(abs(err[-1])) if err.size and np.isfinite(err[-1]) else math.nan,
        saturated_fraction=float(np.mean(np.abs(a) >= sat * (1.0 - 1e-12))) if a.size else math.nan,
        balance_ticks=int(a.size),
        series=series,
    )
