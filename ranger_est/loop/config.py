"""What one closed-loop trial is: the loop's configuration, the operator's handling, the plant's
model error, and the random draws of a trial (common to every estimator and controller).

Defaults are the issue's and the paper's (Section 5); every one says where it comes from. The
reasoning and measured consequences are in ``docs/closed_loop.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..control.lqg import MeasurementNoise
from ..errors import ParameterError
from ..fusion.calibration_record import Calibration
from ..model.parameters import RobotParameters
from ..records import ROBOT_MODES
from ..sensors.parameters import SensorSuiteParameters
from ..sensors.suite import EXTERNAL_BACKLASH_FIELD
from ..sim.batch import DEFAULT_CRITERION
from .actuator import ActuatorParameters

#: Sites of the hip encoder (:attr:`ClosedLoopConfig.hip_encoder`).
HIP_ENCODER_SITES = ("motor", "joint")
#: Release modes of :class:`HandlingProcedure`.
RELEASES = ("full", "leash")
#: Hip drive friction settings of :meth:`ClosedLoopConfig.with_friction`.
FRICTION_SETTINGS = ("off", "hardware")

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


#: The model error of the robot as it is (issue 11's study): masses within +-10 %, centres of mass
#: within +-1 cm of Table 1 (assembly tolerances; an assumption, docs/closed_loop.md).
ROBOT_MODEL_ERROR = ModelError(0.1, 0.01)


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
    calibration : Calibration or None
        A calibration the estimators start from (``EstimatorContext.calibration``; ``balance
        --calibration`` gives the robot's part of one, ``Calibration.of_the_robot``).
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
    calibration: Calibration | None = None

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

    def with_friction(self, setting: str) -> ClosedLoopConfig:
        """The same loop with the hip drive's friction ``"off"`` or at the ``"hardware"`` facts'
        level (:meth:`ActuatorParameters.with_hardware_friction`); the backlash is kept."""
        if setting not in FRICTION_SETTINGS:
            raise ParameterError(f"friction must be one of {', '.join(FRICTION_SETTINGS)}, got {setting!r}")
        hardware = ActuatorParameters.with_hardware_friction()
        coulomb, ratio = ((hardware.coulomb_friction_nm, hardware.current_friction_ratio)
                          if setting == "hardware" else (0.0, 0.0))
        return replace(self, actuator=replace(self.actuator, coulomb_friction_nm=coulomb,
                                              current_friction_ratio=ratio))

    def robot_as_it_is(self) -> ClosedLoopConfig:
        """The same loop on the robot as it really is: the hardware facts' hip friction and the
        model error of :data:`ROBOT_MODEL_ERROR` (masses +-10 %, centres of mass +-1 cm)."""
        return replace(self.with_friction("hardware"), model_error=ROBOT_MODEL_ERROR)

    def friction_setting(self) -> str:
        """``"off"``, ``"hardware"`` (:meth:`with_friction`'s levels) or ``"custom"``."""
        a = self.actuator
        hardware = ActuatorParameters.with_hardware_friction()
        if a.coulomb_friction_nm == 0.0 and a.current_friction_ratio == 0.0:
            return "off"
        if (a.coulomb_friction_nm, a.current_friction_ratio) == (hardware.coulomb_friction_nm,
                                                                 hardware.current_friction_ratio):
            return "hardware"
        return "custom"

    def settings(self) -> dict:
        """The conditions of a study in the terms of ``ranger-est balance``'s flags (release, hip
        encoder site, X axis, friction with its levels, model error, estimator options, the time a
        trial must stay up), JSON-ready."""
        return {
            "release": self.procedure.release,
            "hip_encoder": self.hip_encoder,
            "x_axis": bool(self.sensors.nominal.accelerometer.x_axis_enabled),
            "friction": self.friction_setting(),
            "friction_coulomb_nm": self.actuator.coulomb_friction_nm,
            "friction_current_ratio": self.actuator.current_friction_ratio,
            "model_error": {"mass_fraction": self.model_error.mass_fraction,
                            "com_offset_m": self.model_error.com_offset_m},
            "estimator_options": {name: dict(opts) for name, opts in self.estimator_options.items()},
            "seconds": self.balance_s,
        }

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


# Log metadata names a parameter record by ``module.Class``: the public path
# (``ranger_est.loop.ClosedLoopConfig``), which internal splits of the package leave alone. Logs
# written before the closed loop moved out of ``sim`` name the old path; the reader maps it
# (``ranger_est.datasets.metadata.MOVED_CLASSES``).
for _record in (HandlingProcedure, ModelError, ClosedLoopConfig):
    _record.__module__ = "ranger_est.loop"
