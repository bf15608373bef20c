"""Extended Kalman filter on the raw frames: gyros, hip encoder, accelerometer, double stance.

The filter fixes the failure of the paper's estimator (Section 7, C-4: gyro integration with no
absolute reference drifts) by estimating the gyro biases and by taking absolute information
from three places:

* **the pendulum dynamics** (balance): with the commanded hip torque known, Eq. 2 (the inner
  leg's row, which no ground disturbance enters) ties the absolute inner-leg angle theta + phi to
  the measured accelerations, and the encoder gives phi, so theta is observable from the
  encoder and the gyros through gravity, without the accelerometer;
* **the accelerometer**, through its full specific-force model (gravity, centripetal and
  tangential terms at its mounting point) — along Z it sees tilt only at second order, along
  the optional X axis at first order;
* **the double-stance kinematics** (walking): the general solver of
  :mod:`ranger_est.model.double_stance` (heel and toe corners included, each foot resting on its
  lowest part) gives the outer leg angle from the hip and ankle encoders, once per double stance
  and every ``double_stance_repeat_s`` while the robot stands on both feet (in any mode; the
  end of a gyro calibration standing re-initializes from it).

State, models and equations: :mod:`.ekf_models`; per-tick logic and the compiled path:
:mod:`.ekf_kernel`; design, tuning and measured figures: ``docs/fusion.md``.

Two backends run the same models and the same tick logic: ``"compiled"`` (numba, the default)
and ``"filterpy"`` (``filterpy.kalman.ExtendedKalmanFilter.predict``/``update`` each tick, the
reference). They agree to 1e-9 (tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from ..jit import kernel
from ..model.double_stance import solve_double_stance_resting
from ..model.feet import WalkerGeometry
from ..model.parameters import RobotParameters
from ..records import FRAME_DTYPE
from ..sensors.parameters import G_STANDARD
from . import ekf_kernel as kern
from . import ekf_models as models
from . import frontend as fe
from .base import (
    ESTIMATE_DTYPE,
    ESTIMATE_FIELDS,
    CompiledStep,
    Estimate,
    Estimates,
    Estimator,
    EstimatorContext,
)
from .registry import register

#: Estimate records and covariances allocated at a time by ``step``.
_OUTPUT_BLOCK = 4096

#: Process models by name.
PROCESS_MODELS = {"dynamic": models.DYNAMIC, "kinematic": models.KINEMATIC}
BACKENDS = ("compiled", "filterpy")


@dataclass(frozen=True)
class EKFParameters:
    """Tuning of the EKF; every default says where it comes from. Densities are one-sided.

    Attributes
    ----------
    process_model : str
        ``"dynamic"`` (pendulum dynamics with the commanded hip torque, for balance),
        ``"kinematic"`` (rates as random walks, for walking) or ``"auto"``: dynamic when the
        context's mode is ``"balance"``, kinematic otherwise.
    backend : str
        ``"compiled"`` (numba) or ``"filterpy"`` (the reference path).
    disturbance_torque_std_nm : float
        Stationary spread of the unknown generalized force on theta (a first-order Gauss-Markov
        state), N m (assumption: the balance scenario's disturbance torque,
        ``sim.BalanceDisturbance``: 0.03 N m).
    disturbance_torque_bandwidth_hz : float
        Its corner frequency, Hz; correlation time 1 / (2 pi f) (assumption: the same, 1 Hz).
    accel_model_density : float
        White acceleration on both angles for unmodelled dynamics (hip friction, parameter
        error), (rad/s^2)^2 s (assumption: 1e-5, a 3 mrad/s^2 rms error over a 1 Hz band; with
        it the balance NEES sits in its 95 % band, docs/fusion.md).
    walk_theta_density, walk_phi_density : float
        Kinematic model: densities of theta_ddot and phi_ddot while walking, (rad/s^2)^2 s
        (assumption: 20 and 60; a 0.6 s step swings the legs by about 0.4 rad with accelerations
        of 2-5 rad/s^2 on theta and twice that between the legs, over a few hertz).
    gyro_noise_outer_rad_s_rthz, gyro_noise_inner_rad_s_rthz : float
        White rate noise of each gyro, (rad/s)/sqrt(Hz) (the figures derived from the paper's
        Table 4, docs/sensors.md: 7.12e-4 outer, 2.27e-3 inner). A raw sample has variance
        density^2 f_s / 2, plus the ADC's quantization LSB^2 / 12.
    gyro_bias_walk_outer_rad_s_rts, gyro_bias_walk_inner_rad_s_rts : float
        Bias random walks, (rad/s)/sqrt(s) (derived from Table 3, docs/sensors.md: 1.28e-3 and
        1.66e-3).
    gyro_scale_std : float
        Prior spread of each gyro's relative scale error (assumption: 3 %, the sensitivity
        tolerance of a MEMS rate gyro of the ADXRS150 class; C-3.3 calibrates it on the robot).
    gyro_scale_walk_rts : float
        Random walk of the scale errors, 1/sqrt(s) (assumption: 1e-5; thermal).
    gyro_bias_std_rad_s : float
        Prior spread of a gyro's bias without an at-rest calibration, rad/s (hardware facts:
        hand-measured biases of -0.0086 and -0.021 rad/s; 0.02).
    accel_noise_m_s2_rthz : float
        Accelerometer white noise, (m/s^2)/sqrt(Hz) (datasheet of the ADXL203 class,
        110 ug/sqrt(Hz)).
    accel_offset_walk_m_s2_rts : float
        Random walk of the accelerometer offsets, (m/s^2)/sqrt(s) (assumption: 1e-4, thermal).
    accel_offset_std_m_s2 : float
        Prior spread of each axis's offset, m/s^2 (assumption: 10 mg turn-on offset plus 1 % gain
        error on g for Z and 0.01 rad misalignment times g for X, combined: 0.15).
    accel_walk_std_m_s2 : float
        Extra accelerometer noise while walking (kinematic model), m/s^2: the pinned-foot model
        against the rolling foot (measured on the gait truth: 0.26 m/s^2 rms in outer single
        stance, docs/fusion.md).
    use_accel_z, use_accel_x : bool
        Whether to use each axis (X only where the hardware has it).
    accel_in_walking : bool
        Whether the kinematic model uses the accelerometer at all (assumption: no. In single
        stance the pinned-foot model is off by 0.26 m/s^2 rms, more than the tilt signal
        g (1 - cos theta) <= 0.22 m/s^2 along Z, and X carries the unmodelled d theta_ddot of
        several m/s^2; with it the walking error grows, docs/fusion.md).
    hip_encoder_noise_counts : float
        Hip encoder noise, counts (assumption: 1 count. Quantization alone is 1/sqrt(12); the
        counter's unknown phase within a count at zeroing and the quadrature edge errors,
        about 0.1 count, add errors that are constant over a power-on, which white noise of a
        full count covers; with less the NEES of phi is too large, docs/fusion.md).
    half_backlash_rad, half_backlash_std_rad : float
        Prior of half the hip gearbox backlash, rad (assumption: 1 deg full backlash of a small
        planetary gearhead, 0.5 deg +- 0.5 deg).
    backlash_walk_rad_rts : float
        Random walk of the half backlash, rad/sqrt(s) (assumption: 1e-6; wear is slow).
    ankle_compliance_rad_per_nm : float
        Ankle cable stretch removed from the ankle angles before the double-stance solve, as
        C-2.2.3 does (``Corrected = Encoder - stiffness * torque``, commanded ankle torque),
        rad/(N m) (assumption: 0.03, the value the encoder calibration of C-3.1 measures).
    ankle_half_backlash_rad : float
        Half the ankle gearbox backlash, removed by the sign of the commanded ankle torque, rad
        (assumption: 0.5 deg, as the hip).
    double_stance_std_rad : float
        Noise of the double-stance outer leg angle, rad (assumption: 0.002. Residual ankle-angle
        errors after the corrections of about 0.2 deg, scaled by d theta / d psi ~ 0.5, and a
        millimetre of sole or ground height over the 0.35 m step; the simulated hardware's are
        smaller, docs/fusion.md gives the sensitivity).
    double_stance_settle_s : float
        Both contacts must be set this long before the double-stance measurement is taken, s
        (assumption: 10 ms, past the contact filter's chatter at touchdown).
    double_stance_repeat_s : float
        While both contacts stay set, the double-stance measurement is taken again every this
        long, s; 0 takes it once per double stance (assumption: 0.2 s. Longer than the 60 ms
        double stance of a walking step, so walking keeps one measurement per step; a robot
        standing on both feet in standby or cal_gyros has no other absolute reference in the
        kinematic model, and 5 solves a second, about 1 ms each in numpy, cost the streaming
        loop under 1 %, docs/fusion.md).
    gate_threshold : float
        Innovation gate on nu^2 / S per row (assumption: 25, i.e. 5 sigma; a chi-square(1) tail
        of 6e-7, about one false rejection per gyro in 10 minutes at 1 kHz).
    theta0_rad : float
        Prior mean of theta at a start, rad (assumption: 0, upright).
    theta_std_rad : float or None
        Prior spread of theta at a start, rad. None: 0.03 with the dynamic model (assumption: an
        operator holds the robot upright within about 2 deg; a wider prior lets the first
        encoder and gyro readings swing the estimate by several centiradians for some tens of
        milliseconds) and 0.3 with the kinematic one (the legs may be anywhere in a stride;
        the first double stance must pass the gate).
    rate_std_rad_s : float
        Prior spread of the rates at a start, rad/s (assumption: 0.05, robot nearly at rest).
    phi_std_rad : float
        Prior spread of phi about the encoder reading, rad (assumption: 0.02, the backlash).
    geometry : WalkerGeometry
        Feet and legs for the double-stance solver (hardware facts).
    """

    process_model: str = "auto"
    backend: str = "compiled"
    disturbance_torque_std_nm: float = 0.03
    disturbance_torque_bandwidth_hz: float = 1.0
    accel_model_density: float = 1e-5
    walk_theta_density: float = 20.0
    walk_phi_density: float = 60.0
    gyro_noise_outer_rad_s_rthz: float = 7.12e-4
    gyro_noise_inner_rad_s_rthz: float = 2.27e-3
    gyro_bias_walk_outer_rad_s_rts: float = 1.28e-3
    gyro_bias_walk_inner_rad_s_rts: float = 1.66e-3
    gyro_scale_std: float = 0.03
    gyro_scale_walk_rts: float = 1e-5
    gyro_bias_std_rad_s: float = 0.02
    accel_noise_m_s2_rthz: float = 110e-6 * G_STANDARD
    accel_offset_walk_m_s2_rts: float = 1e-4
    accel_offset_std_m_s2: float = 0.15
    accel_walk_std_m_s2: float = 0.26
    use_accel_z: bool = True
    use_accel_x: bool = True
    accel_in_walking: bool = False
    hip_encoder_noise_counts: float = 1.0
    half_backlash_rad: float = math.radians(0.5)
    half_backlash_std_rad: float = math.radians(0.5)
    backlash_walk_rad_rts: float = 1e-6
    ankle_compliance_rad_per_nm: float = 0.03
    ankle_half_backlash_rad: float = math.radians(0.5)
    double_stance_std_rad: float = 0.002
    double_stance_settle_s: float = 0.01
    double_stance_repeat_s: float = 0.2
    gate_threshold: float = 25.0
    theta0_rad: float = 0.0
    theta_std_rad: float | None = None
    rate_std_rad_s: float = 0.05
    phi_std_rad: float = 0.02
    geometry: WalkerGeometry = field(default_factory=WalkerGeometry)

    def __post_init__(self) -> None:
        if self.process_model not in (*PROCESS_MODELS, "auto"):
            raise ValueError(f"EKFParameters.process_model must be dynamic, kinematic or auto, got {self.process_model!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"EKFParameters.backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and f.name != "theta0_rad" and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"EKFParameters.{f.name} must be a finite number >= 0, got {value!r}")
        for name in ("gate_threshold", "disturbance_torque_bandwidth_hz"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"EKFParameters.{name} must be > 0, got {getattr(self, name)!r}")

    @classmethod
    def from_options(cls, options: dict) -> EKFParameters:
        """Parameters from ``EstimatorContext.options``; unknown names are refused."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(f"unknown EKF option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return replace(cls(), **options)


def pack_settings(params: EKFParameters, nominal, kind: int) -> np.ndarray:
    """The kernel's settings vector (``ekf_kernel.K_*``) from the parameters and nominal sensors."""
    fs = nominal.loop_rate_hz
    gyro_lsb = 1.0 / nominal.gyro.codes_per_rad_s
    accel_lsb = 1.0 / nominal.accelerometer.codes_per_m_s2
    K = np.zeros(kern.N_SETTINGS)
    K[kern.K_KIND] = kind
    K[kern.K_GATE] = params.gate_threshold
    K[kern.K_R_GYRO_OUTER] = params.gyro_noise_outer_rad_s_rthz**2 * fs / 2.0 + gyro_lsb**2 / 12.0
    K[kern.K_R_GYRO_INNER] = params.gyro_noise_inner_rad_s_rthz**2 * fs / 2.0 + gyro_lsb**2 / 12.0
    K[kern.K_R_HIP] = (params.hip_encoder_noise_counts / nominal.hip_encoder.counts_per_rad) ** 2
    # Gears free (no torque): the play is uniform over +-half backlash, variance (2 beta)^2 / 12.
    K[kern.K_R_HIP_PLAY] = params.half_backlash_rad**2 / 3.0
    K[kern.K_R_ACCEL] = params.accel_noise_m_s2_rthz**2 * fs / 2.0 + accel_lsb**2 / 12.0
    K[kern.K_R_ACCEL_WALK] = params.accel_walk_std_m_s2**2
    K[kern.K_R_DOUBLE_STANCE] = params.double_stance_std_rad**2
    accel = kind == models.DYNAMIC or params.accel_in_walking
    K[kern.K_USE_ACCEL_Z] = 1.0 if (accel and params.use_accel_z) else 0.0
    K[kern.K_USE_ACCEL_X] = 1.0 if (accel and params.use_accel_x and nominal.accelerometer.x_axis_enabled) else 0.0
    K[kern.K_DT_S] = nominal.dt_s
    K[kern.K_THETA0] = params.theta0_rad
    if params.theta_std_rad is not None:
        K[kern.K_SD_THETA] = params.theta_std_rad
    else:
        K[kern.K_SD_THETA] = 0.03 if kind == models.DYNAMIC else 0.3
    K[kern.K_SD_RATE] = params.rate_std_rad_s
    K[kern.K_SD_PHI] = params.phi_std_rad
    K[kern.K_SD_BIAS] = params.gyro_bias_std_rad_s
    K[kern.K_Q_BIAS_OUTER] = params.gyro_bias_walk_outer_rad_s_rts**2
    K[kern.K_Q_BIAS_INNER] = params.gyro_bias_walk_inner_rad_s_rts**2
    K[kern.K_SD_ACCEL_OFFSET] = params.accel_offset_std_m_s2
    K[kern.K_BACKLASH0] = params.half_backlash_rad
    K[kern.K_SD_BACKLASH] = params.half_backlash_std_rad
    K[kern.K_SD_SCALE] = params.gyro_scale_std
    K[kern.K_SETTLE_TICKS] = max(1, int(round(params.double_stance_settle_s * fs))) if kind == models.KINEMATIC else 0
    K[kern.K_REPEAT_TICKS] = int(round(params.double_stance_repeat_s * fs))
    return K


def pack_process_noise(params: EKFParameters) -> np.ndarray:
    """The process-noise densities vector (``ekf_models.Q_*``)."""
    N = np.zeros(models.N_PROCESS)
    N[models.Q_TORQUE_VAR] = params.disturbance_torque_std_nm**2
    N[models.Q_TORQUE_TIME] = 1.0 / (2.0 * math.pi * params.disturbance_torque_bandwidth_hz)
    N[models.Q_ACCEL] = params.accel_model_density
    N[models.Q_WALK_THETA] = params.walk_theta_density
    N[models.Q_WALK_PHI] = params.walk_phi_density
    N[models.Q_BIAS_OUTER] = params.gyro_bias_walk_outer_rad_s_rts**2
    N[models.Q_BIAS_INNER] = params.gyro_bias_walk_inner_rad_s_rts**2
    N[models.Q_ACCEL_OFFSET] = params.accel_offset_walk_m_s2_rts**2
    N[models.Q_BACKLASH] = params.backlash_walk_rad_rts**2
    N[models.Q_SCALE] = params.gyro_scale_walk_rts**2
    return N


# The tick pieces compiled one by one for the filterpy path (same code as the fused kernel).
_update_stance = kernel(kern.update_stance)
_tick_begin = kernel(kern.tick_begin)
_initialize = kernel(kern.initialize)
_measurements = kernel(kern.measurements)
_gate = kernel(kern.gate)
_write_estimate = kernel(kern.write_estimate)
_transition = kernel(models.transition)
_double_stance_event = kernel(kern.double_stance_event)
_double_stance_input = kernel(kern.double_stance_input)
_hold_rows = kernel(kern.hold_rows)
_process_noise = kernel(models.process_noise)


class ModelEKF(ExtendedKalmanFilter):
    """filterpy's ExtendedKalmanFilter with our process model as ``predict_x``.

    ``predict(u=(torque_nm, dt_s))`` sets ``F`` to the Jacobian of the discrete model at the
    posterior and ``x`` to the prior; filterpy then forms ``P = F P F^T + Q``. State is 1-D.
    """

    def __init__(self, kind: int, robot_constants: np.ndarray, process_noise: np.ndarray) -> None:
        super().__init__(dim_x=models.N_STATE, dim_z=models.N_ROWS)
        self.x = np.zeros(models.N_STATE)
        self._kind = kind
        self._robot = robot_constants
        self._noise = process_noise
        self._work_A = np.empty((4, models.N_DYNAMIC))

    def predict_x(self, u=0):
        torque_nm, dt_s = u
        x_next = np.empty(models.N_STATE)
        _transition(self.x, torque_nm, dt_s, self._kind, self._robot, self._noise, x_next, self.F,
                    self._work_A)
        self.x = x_next


class ExtendedKalmanEstimator(Estimator):
    """The EKF behind the common estimator interface (module docstring).

    Parameters
    ----------
    context : EstimatorContext
        ``robot`` (the estimator's nominal model, including any foot mass of the balance design),
        ``sensors`` (only the nominal constants are read) and ``mode``.
    params : EKFParameters, optional
        Default: ``EKFParameters.from_options(context.options)``.
    """

    name = "ekf"

    def __init__(self, context: EstimatorContext, params: EKFParameters | None = None) -> None:
        self.params = params or EKFParameters.from_options(dict(context.options))
        self.robot = context.robot or RobotParameters()
        # One buffer for the mutable filter memory (one argument for the compiled calls); the
        # names below are views of it.
        self.memory = np.zeros(kern.MEMORY_SIZE)
        (self.x, self.P, self.scalars, cal_state, self._out, self._z, self.ds_ticks, unwrap_state,
         _) = kern.memory_views(self.memory)
        self.frontend = fe.FrontEnd(context.sensors, unwrap_state)
        self.calibration = fe.GyroCalibration(cal_state)
        nominal = self.frontend.nominal
        model = self.params.process_model
        if model == "auto":
            model = "dynamic" if context.mode == "balance" else "kinematic"
        self.process_model = model
        self.kind = PROCESS_MODELS[model]
        self.settings = pack_settings(self.params, nominal, self.kind)
        self.robot_constants = models.pack_robot(self.robot, nominal.accelerometer)
        self.noise = pack_process_noise(self.params)
        self.settle_ticks = int(self.settings[kern.K_SETTLE_TICKS])
        self.repeat_ticks = int(self.settings[kern.K_REPEAT_TICKS])
        self.consts = np.concatenate([self.settings, self.robot_constants, self.noise, self.frontend.constants])
        self._active = np.zeros(models.N_ROWS, dtype=np.bool_)
        self._records = np.empty(_OUTPUT_BLOCK, dtype=ESTIMATE_DTYPE)
        self._covs = np.empty((_OUTPUT_BLOCK, 4, 4))
        self._next = 0
        self._work_A = np.empty((4, models.N_DYNAMIC))
        self._filterpy: ModelEKF | None = None
        self.reset()

    @classmethod
    def from_context(cls, context: EstimatorContext) -> ExtendedKalmanEstimator:
        """Registry factory."""
        return cls(context)

    def input_fields(self) -> tuple[str, ...]:
        """Frame fields measured from (:mod:`.inputs`): gyros, hip, contacts, the accelerometer."""
        fields = ["gyro_outer_adc", "gyro_inner_adc", "hip_counts", "contact_outer", "contact_inner"]
        if self.params.use_accel_z:
            fields.append("accel_z_adc")
        if self.params.use_accel_x and self.frontend.nominal.accelerometer.x_axis_enabled:
            fields.append("accel_x_adc")
        return tuple(fields)

    def reset(self) -> None:
        self.frontend.reset()
        self.memory[:] = 0.0
        self.scalars[kern.S_T_PREV] = math.nan
        self.scalars[kern.S_TORQUE_PREV] = math.nan
        self.scalars[kern.S_DS_Z] = math.nan
        self.scalars[kern.S_DS_SLOPE] = math.nan
        if self.params.backend == "filterpy":
            self._filterpy = ModelEKF(self.kind, self.robot_constants, self.noise)

    # ---------------------------------------------------------------------------------------
    def double_stance_measurement(self, z: np.ndarray, ankle_outer_torque_nm: float,
                                  ankle_inner_torque_nm: float) -> tuple[float, float]:
        """(z_ds, slope) of the double-stance row, or NaNs when the solver has no clean answer.

        The ankle angles are first corrected for cable stretch and gearbox backlash with the
        commanded ankle torques (C-2.2.3; unknown torques leave them as read). The general solver, each foot resting on its lowest part (arc, heel or toe corner), gives
        ``Theta(phi, psi_outer, psi_inner)``, the outer leg angle. The encoder's phi carries the
        backlash, which the state knows better; linearized about the encoder's phi
        (``Theta(phi) = Theta(phi_enc) + slope (phi - phi_enc)``, the neglected term is
        ``Theta'' beta^2 / 2 < 1e-5 rad``) the row is ``theta - slope phi = z_ds``.
        """
        phi = z[fe.M_HIP]
        psi_o = self._corrected_ankle(z[fe.M_ANKLE_OUTER], ankle_outer_torque_nm)
        psi_i = self._corrected_ankle(z[fe.M_ANKLE_INNER], ankle_inner_torque_nm)
        if not (math.isfinite(phi) and math.isfinite(psi_o) and math.isfinite(psi_i)):
            return math.nan, math.nan
        eps = 1e-5
        sol = solve_double_stance_resting(self.params.geometry, np.array([phi - eps, phi, phi + eps]), psi_o, psi_i)
        same_parts = np.all(sol.part_outer == sol.part_outer[1]) and np.all(sol.part_inner == sol.part_inner[1])
        if not (np.all(sol.consistent) and same_parts):
            return math.nan, math.nan
        theta = float(sol.theta_outer[1])
        slope = float((sol.theta_outer[2] - sol.theta_outer[0]) / (2.0 * eps))
        return theta - slope * phi, slope

    def _corrected_ankle(self, psi: float, torque_nm: float) -> float:
        if not math.isfinite(torque_nm):
            return psi
        side = float(kern.torque_sign(torque_nm))
        return psi - self.params.ankle_compliance_rad_per_nm * torque_nm - side * self.params.ankle_half_backlash_rad

    def _filterpy_tick(self, z, t_ms, ds_z, ds_slope, out, cov) -> None:
        """The reference tick: our pieces around filterpy's predict and update."""
        kf = self._filterpy
        S, G, K = self.scalars, self.calibration.state, self.settings
        _update_stance(S, z[fe.M_CONTACT_OUTER], z[fe.M_CONTACT_INNER], z[fe.M_HIP])
        action, dt, torque_prev = _tick_begin(z, G, S, K)
        ds_z, ds_slope = _double_stance_input(z, ds_z, ds_slope, S, action)
        y = np.empty(models.N_ROWS)
        h = np.empty(models.N_ROWS)
        H = np.empty((models.N_ROWS, models.N_STATE))
        r = np.empty(models.N_ROWS)
        active = np.zeros(models.N_ROWS, dtype=np.bool_)
        if action == kern.HOLD:
            _initialize(z, G, K, self.noise, kf.x, kf.P)
            n_gated = 0
            if not math.isnan(ds_z):
                _measurements(z, ds_z, ds_slope, kf.x, G, K, self.robot_constants, y, h, H, r, active,
                              self._work_A)
                _hold_rows(active)
                n_gated = _gate(kf.P, H, r, y, h, active, K[kern.K_GATE])
                self._filterpy_update(y, h, H, r, active)
            self.x[:] = kf.x
            self.P[:] = kf.P
            _write_estimate(out, t_ms, kf.x, kf.P, cov, S, G, n_gated, False, False)
            return
        if action == kern.INITIALIZE:
            _initialize(z, G, K, self.noise, kf.x, kf.P)
        else:
            _process_noise(dt, self.kind, self.noise, kf.Q)
            kf.predict(u=(torque_prev, dt))
        missing = _measurements(z, ds_z, ds_slope, kf.x, G, K, self.robot_constants, y, h, H, r, active,
                                self._work_A)
        n_gated = _gate(kf.P, H, r, y, h, active, K[kern.K_GATE])
        self._filterpy_update(y, h, H, r, active)
        self.x[:] = kf.x
        self.P[:] = kf.P
        _write_estimate(out, t_ms, kf.x, kf.P, cov, S, G, n_gated, missing, action == kern.INITIALIZE)

    def _filterpy_update(self, y, h, H, r, active) -> None:
        """filterpy's joint update with the accepted rows (none: no update)."""
        if active.any():
            H_sel, h_sel = H[active], h[active]
            self._filterpy.update(y[active], HJacobian=lambda _x: H_sel, Hx=lambda _x: h_sel,
                                  R=np.diag(r[active]))

    # ---------------------------------------------------------------------------------------
    def _double_stance_at(self, frames: np.ndarray, k: int, z: np.ndarray) -> tuple[float, float]:
        return self.double_stance_measurement(
            z, float(frames["ankle_outer_torque_cmd_nm"][k]), float(frames["ankle_inner_torque_cmd_nm"][k]))

    def step(self, frame: np.void) -> Estimate:
        frames = np.asarray(frame).reshape(1)
        if frames.dtype != FRAME_DTYPE:
            frames = fe._as_frames(frames)
        # Estimates are views into blocks that are never rewritten (a full block is replaced).
        if self._next == _OUTPUT_BLOCK:
            self._records = np.empty(_OUTPUT_BLOCK, dtype=ESTIMATE_DTYPE)
            self._covs = np.empty((_OUTPUT_BLOCK, 4, 4))
            self._next = 0
        i = self._next
        self._next += 1
        records, covs = self._records, self._covs
        if self._filterpy is None:
            if not kern.step_front(frames, self.memory, self.consts, self._active, covs, records, i):
                ds_z, ds_slope = self._double_stance_at(frames, 0, self._z)
                kern.step_finish(float(frames["t_ms"][0]), ds_z, ds_slope, self.memory, self.consts,
                                 self._active, covs, records, i)
            return Estimate(records[i], covs[i])
        z = self.frontend.step(frames)
        event = self.settle_ticks > 0 and _double_stance_event(self.ds_ticks, z, self.settle_ticks,
                                                               float(self.repeat_ticks))
        ds_z, ds_slope = self._double_stance_at(frames, 0, z) if event else (math.nan, math.nan)
        self._filterpy_tick(z, float(frames["t_ms"][0]), ds_z, ds_slope, self._out, covs[i])
        records[i] = tuple(self._out.tolist())
        return Estimate(records[i], covs[i])

    def kernel(self) -> CompiledStep | None:
        """The per-tick kernel with this object's state (:func:`.ekf_kernel.loop_step`); None for
        the filterpy backend."""
        if self._filterpy is not None:
            return None
        return CompiledStep(kern.loop_step, (self.memory, self.consts, self._active, np.empty((1, 4, 4))))

    def run(self, frames: np.ndarray) -> Estimates:
        self.reset()
        frames = fe._as_frames(frames)
        n = len(frames)
        Z = np.empty((n, fe.N_MEASUREMENTS))
        events = np.zeros(n, dtype=np.bool_)
        kern.front_batch(frames, self.memory, self.consts, Z, events)
        ds_z = np.full(n, math.nan)
        ds_slope = np.full(n, math.nan)
        for k in np.flatnonzero(events):
            ds_z[k], ds_slope[k] = self._double_stance_at(frames, k, Z[k])
        t_ms = frames["t_ms"].astype(float)
        out = np.empty((n, kern.N_OUT))
        cov = np.empty((n, 4, 4))
        if self._filterpy is None:
            kern.run_batch(Z, t_ms, ds_z, ds_slope, self.memory, self.consts, self._active, cov, out)
        else:
            for k in range(n):
                self._filterpy_tick(Z[k], t_ms[k], ds_z[k], ds_slope[k], out[k], cov[k])
        records = np.empty(n, dtype=ESTIMATE_DTYPE)
        for i, (name, _, _) in enumerate(ESTIMATE_FIELDS):
            records[name] = out[:, i]
        return Estimates(records, cov)

    @property
    def state_covariance(self) -> np.ndarray:
        """The full (12, 12) covariance of the last tick (``ekf_models.STATE_NAMES`` order)."""
        return self.P.copy()

    @property
    def state(self) -> np.ndarray:
        """The full (12,) state of the last tick."""
        return self.x.copy()


register("ekf", ExtendedKalmanEstimator.from_context,
         "extended Kalman filter: gyro biases, backlash, accelerometer, dynamics/double stance")
