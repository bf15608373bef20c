"""The EKF's settings (:class:`EKFParameters`: each default says where it comes from) and
their packing into the arrays its kernel reads (:mod:`.ekf_memory` settings, :mod:`.ekf_models`
process noise)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..errors import ParameterError
from ..model.feet import WalkerGeometry
from ..sensors.parameters import G_STANDARD
from . import ekf_memory as mem
from . import ekf_models as models
from .calibration_record import Calibration
from .rest import RestDetection, rest_options

#: Calibration parameters in the order of the prior slots (:data:`.ekf_memory.PRIOR_STATES`).
PRIOR_NAMES = ("gyro_offset_outer_rad_s", "gyro_offset_inner_rad_s", "accel_offset_z_m_s2",
               "accel_offset_x_m_s2", "gyro_scale_error_outer", "gyro_scale_error_inner")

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
        White acceleration on both angles for unmodelled dynamics (parameter error), (rad/s^2)^2 s
        (assumption: 1e-5, a 3 mrad/s^2 rms error over a 1 Hz band; with it the balance NEES
        sits in its 95 % band, docs/fusion.md).
    hip_torque_error_std_nm : float
        Largest stationary spread of the hip torque error T_e (what reaches the inner legs minus
        the command: friction, backlash crossings, the inner legs' mass model), an OU state, N m
        (hardware facts: the drive's friction is 0.01 N m x 66 = 0.66 N m Coulomb plus 10 % of
        the torque, up to 1.16 N m at 5 N m: 1.0). 0 removes the state (the torque is exact).
    hip_torque_error_bandwidth_hz : float
        Its corner frequency, Hz (assumption: 2 Hz; the Coulomb friction changes sign with the
        inner legs' swing, about 0.6 Hz; measured in the loop, 0.5 to 5 Hz balance alike).
    hip_torque_error_min_std_nm : float
        Floor of the adapted spread, N m (assumption: 0.005, a sixth of the ground disturbance's
        spread: the commanded torque is then trusted as the paper's model does).
    hip_torque_adapt_s : float
        Time constant of the covariance matching that adapts the spread to the data
        (``ekf_hip_torque.hip_torque_variance``), s; 0 keeps the largest spread (measured: 3 s;
        at 1-2 s the spread falls too far with a mass model 10 % off and 3-4 of 20 robots
        fell, at 10 s the balance log's theta error needs a minute and a half to settle,
        docs/fusion.md).
    hip_torque_adapt_gain : float
        Spread over the running RMS of the estimated error (assumption: 2; the estimate of a
        partly observed state is smaller than the state).
    backlash_crossing_s : float
        After the commanded torque changes side the hip row carries the play's variance this
        long, s: the motor is crossing the dead band and the encoder on its shaft reads neither
        side (the closed loop's rotor takes sqrt(2 x 0.0175 x 0.007 / T) = 15-30 ms at 0.3-1 N m,
        longer through friction; 0.05 s, measured: 0.15 s costs torque RMS, 0 lets the lqr
        loop shake, docs/closed_loop.md). The balance log's play switches at once.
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
    max_gap_s : float
        Longest time between two frames that the filter predicts across, s; a longer gap
        restarts the motion states (theta, rates, phi, disturbance torque) from the prior of a
        fresh start, keeping the sensor states (gyro biases and scales, accelerometer offsets,
        backlash) with their covariance grown over the gap, and sets ``reset_applied``. A gap
        up to this long is predicted in steps of at most the nominal tick. Assumption: 0.1 s,
        a third of the upright pendulum's time constant sqrt(l / g) ~ 0.3 s: beyond it the
        linearized prediction of the unstable balance model is no longer a fair guess (a 2 s
        gap grows an error e^(2 / 0.3) ~ 800 fold), docs/fusion.md.
    rest : RestDetection
        Rest detection (:mod:`ranger_est.fusion.rest`): at rest the filter takes theta_dot = 0
        and phi_dot = 0 as measurements, so it learns the gyro offsets in its bias states and
        theta stops integrating them. Options ``rest`` (bool) and ``rest_<field>``.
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
    calibration : Calibration or None
        A calibration from a log (:mod:`.calibration`): the gyro offsets and scale errors and the
        accelerometer offsets it identifies set those states' prior means and sigmas at a start
        (:data:`.ekf_memory.PRIOR_STATES`); set with :meth:`with_calibration`, which also takes
        its backlash and ankle compliance. None (default): the priors above.
    """

    process_model: str = "auto"
    backend: str = "compiled"
    disturbance_torque_std_nm: float = 0.03
    disturbance_torque_bandwidth_hz: float = 1.0
    accel_model_density: float = 1e-5
    hip_torque_error_std_nm: float = 1.0
    hip_torque_error_bandwidth_hz: float = 2.0
    hip_torque_error_min_std_nm: float = 0.005
    hip_torque_adapt_s: float = 3.0
    hip_torque_adapt_gain: float = 2.0
    backlash_crossing_s: float = 0.05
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
    max_gap_s: float = 0.1
    rest: RestDetection = field(default_factory=RestDetection)
    theta0_rad: float = 0.0
    theta_std_rad: float | None = None
    rate_std_rad_s: float = 0.05
    phi_std_rad: float = 0.02
    geometry: WalkerGeometry = field(default_factory=WalkerGeometry)
    calibration: Calibration | None = None

    def __post_init__(self) -> None:
        if self.process_model not in (*PROCESS_MODELS, "auto"):
            raise ParameterError(f"EKFParameters.process_model must be dynamic, kinematic or auto, got {self.process_model!r}")
        if self.backend not in BACKENDS:
            raise ParameterError(f"EKFParameters.backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and f.name != "theta0_rad" and not (math.isfinite(value) and value >= 0.0):
                raise ParameterError(f"EKFParameters.{f.name} must be a finite number >= 0, got {value!r}")
        if not isinstance(self.rest, RestDetection):
            raise ParameterError(f"EKFParameters.rest must be a RestDetection, got {type(self.rest).__name__}")
        for name in ("gate_threshold", "disturbance_torque_bandwidth_hz", "hip_torque_error_bandwidth_hz",
                     "hip_torque_adapt_gain", "max_gap_s"):
            if not getattr(self, name) > 0.0:
                raise ParameterError(f"EKFParameters.{name} must be > 0, got {getattr(self, name)!r}")

    def with_calibration(self, calibration: Calibration) -> EKFParameters:
        """These parameters starting from a calibration: its sensor-state priors
        (:attr:`calibration`), its hip backlash (half of it and half its sigma as the backlash
        prior) and its ankle compliance (the mean of the ankles it identifies); what it does not
        identify keeps the value here."""
        changes: dict = {"calibration": calibration}
        backlash = calibration.identified("hip_backlash_rad")
        if backlash is not None:
            changes["half_backlash_rad"] = 0.5 * backlash[0]
            changes["half_backlash_std_rad"] = 0.5 * backlash[1]
        ankles = [calibration.identified(n) for n in ("ankle_compliance_outer_rad_per_nm",
                                                       "ankle_compliance_inner_rad_per_nm")]
        ankles = [a[0] for a in ankles if a is not None]
        if ankles:
            changes["ankle_compliance_rad_per_nm"] = max(0.0, sum(ankles) / len(ankles))
        return replace(self, **changes)

    @classmethod
    def from_options(cls, options: dict) -> EKFParameters:
        """Parameters from ``EstimatorContext.options``; unknown names are refused."""
        options, rest = rest_options(options, RestDetection().enabled)
        options["rest"] = rest
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ParameterError(f"unknown EKF option(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        return replace(cls(), **options)


def pack_settings(params: EKFParameters, nominal, kind: int) -> np.ndarray:
    """The kernel's settings vector ``cfg`` (slots ``ekf_memory.CFG_*``) from the parameters and
    the nominal sensors (the Kalman gain is the update's own ``k``, not a setting)."""
    fs = nominal.loop_rate_hz
    gyro_lsb = 1.0 / nominal.gyro.codes_per_rad_s
    accel_lsb = 1.0 / nominal.accelerometer.codes_per_m_s2
    cfg = np.zeros(mem.N_SETTINGS)
    cfg[mem.CFG_KIND] = kind
    cfg[mem.CFG_GATE] = params.gate_threshold
    cfg[mem.CFG_R_GYRO_OUTER] = params.gyro_noise_outer_rad_s_rthz**2 * fs / 2.0 + gyro_lsb**2 / 12.0
    cfg[mem.CFG_R_GYRO_INNER] = params.gyro_noise_inner_rad_s_rthz**2 * fs / 2.0 + gyro_lsb**2 / 12.0
    cfg[mem.CFG_R_HIP] = (params.hip_encoder_noise_counts / nominal.hip_encoder.counts_per_rad) ** 2
    # Gears free (no torque): the play is uniform over +-half backlash, variance (2 beta)^2 / 12.
    cfg[mem.CFG_R_HIP_PLAY] = params.half_backlash_rad**2 / 3.0
    cfg[mem.CFG_R_ACCEL] = params.accel_noise_m_s2_rthz**2 * fs / 2.0 + accel_lsb**2 / 12.0
    cfg[mem.CFG_R_ACCEL_WALK] = params.accel_walk_std_m_s2**2
    cfg[mem.CFG_R_DOUBLE_STANCE] = params.double_stance_std_rad**2
    accel = kind == models.DYNAMIC or params.accel_in_walking
    cfg[mem.CFG_USE_ACCEL_Z] = 1.0 if (accel and params.use_accel_z) else 0.0
    cfg[mem.CFG_USE_ACCEL_X] = 1.0 if (accel and params.use_accel_x and nominal.accelerometer.x_axis_enabled) else 0.0
    cfg[mem.CFG_DT_S] = nominal.dt_s
    cfg[mem.CFG_THETA0] = params.theta0_rad
    if params.theta_std_rad is not None:
        cfg[mem.CFG_SD_THETA] = params.theta_std_rad
    else:
        cfg[mem.CFG_SD_THETA] = 0.03 if kind == models.DYNAMIC else 0.3
    cfg[mem.CFG_SD_RATE] = params.rate_std_rad_s
    cfg[mem.CFG_SD_PHI] = params.phi_std_rad
    cfg[mem.CFG_SD_BIAS] = params.gyro_bias_std_rad_s
    cfg[mem.CFG_Q_BIAS_OUTER] = params.gyro_bias_walk_outer_rad_s_rts**2
    cfg[mem.CFG_Q_BIAS_INNER] = params.gyro_bias_walk_inner_rad_s_rts**2
    cfg[mem.CFG_SD_ACCEL_OFFSET] = params.accel_offset_std_m_s2
    cfg[mem.CFG_BACKLASH0] = params.half_backlash_rad
    cfg[mem.CFG_SD_BACKLASH] = params.half_backlash_std_rad
    cfg[mem.CFG_SD_SCALE] = params.gyro_scale_std
    cfg[mem.CFG_SETTLE_TICKS] = max(1, int(round(params.double_stance_settle_s * fs))) if kind == models.KINEMATIC else 0
    cfg[mem.CFG_REPEAT_TICKS] = int(round(params.double_stance_repeat_s * fs))
    cfg[mem.CFG_ANKLE_COMPLIANCE] = params.ankle_compliance_rad_per_nm
    cfg[mem.CFG_ANKLE_HALF_BACKLASH] = params.ankle_half_backlash_rad
    geo = params.geometry
    cfg[mem.CFG_FOOT_L1:mem.CFG_FOOT_TOE + 1] = (geo.l1, geo.l2, geo.sole_radius_m, geo.heel_angle_rad,
                                                 geo.toe_angle_rad)
    cfg[mem.CFG_HIP_ADAPT_RATE] = 1.0 / params.hip_torque_adapt_s if params.hip_torque_adapt_s > 0.0 else 0.0
    cfg[mem.CFG_HIP_ADAPT_GAIN2] = params.hip_torque_adapt_gain**2
    cfg[mem.CFG_HIP_VAR_MIN] = params.hip_torque_error_min_std_nm**2
    cfg[mem.CFG_CROSSING_S] = params.backlash_crossing_s
    cfg[mem.CFG_MAX_GAP_S] = params.max_gap_s
    cfg[mem.CFG_PRIOR_MEAN:mem.CFG_PRIOR_SD + mem.N_PRIOR] = math.nan
    if params.calibration is not None:
        for i, name in enumerate(PRIOR_NAMES):
            value = params.calibration.identified(name)
            if value is not None:
                cfg[mem.CFG_PRIOR_MEAN + i], cfg[mem.CFG_PRIOR_SD + i] = value
    cfg[mem.CFG_REST:] = params.rest.pack()
    return cfg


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
    N[models.Q_HIP_VAR] = params.hip_torque_error_std_nm**2
    N[models.Q_HIP_TIME] = 1.0 / (2.0 * math.pi * params.hip_torque_error_bandwidth_hz)
    return N


# Logs and reprs name the record by its public path (the estimator's module).
EKFParameters.__module__ = "ranger_est.fusion.ekf"
