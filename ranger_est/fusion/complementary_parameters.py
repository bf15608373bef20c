"""The complementary filter's settings (:class:`ComplementaryParameters`: each default says
where it comes from) and their packing into the constants its kernel reads
(:mod:`.complementary_layout`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..errors import ParameterError
from ..model.feet import WalkerGeometry
from ..model.parameters import RobotParameters
from . import complementary_layout as cl
from . import frontend as fe
from .rest import RestDetection, rest_options

pi_gains = cl.pi_gains

_RATE_SOURCES = ("auto", "raw", "firmware")
#: Balance-mode dynamic references (:attr:`ComplementaryParameters.balance_reference`).
BALANCE_REFERENCES = ("momentum", "pendulum")


@dataclass(frozen=True)
class ComplementaryParameters:
    """Settings of the complementary filter; each default says where it comes from.

    Crossovers are the natural frequency ``f_c`` of each loop's error dynamics
    (``s^2 + 2 zeta omega_c s + omega_c^2``, ``omega_c = 2 pi f_c``): below it the reference
    wins, above it the gyro. ``docs/fusion.md`` derives the defaults from the noise budget
    (:func:`error_budget`) and checks them by sweeps on the generated datasets.

    Attributes
    ----------
    accel_crossover_hz : float
        Accelerometer loop, Hz (0.3: the minimum of the balance error budget with the X axis,
        :func:`error_budget`: the gyro noise and bias walk derived from the paper's Tables 3 and
        4 against the accelerometer noise and the noise of the gyro-derived tangential term;
        the balance sweep agrees).
    pendulum_crossover_hz : float
        Swing-leg pendulum loop, Hz (0.2: the minimum of the same budget, whose reference carries
        the differentiated noise of both gyros; the balance sweep agrees).
    balance_reference : str
        The balance-mode dynamic reference: ``"momentum"`` (the whole robot's angular momentum
        about the foot, Eq. 1, which no hip torque enters: friction, backlash and a wrong drive
        model leave it alone, and with wrong masses it puts theta at the balance point) or
        ``"pendulum"`` (the inner legs' Eq. 2 with the commanded torque; exact only for a drive
        that delivers its command). Default ``"momentum"``: measured in the closed loop with
        the hardware facts' friction, 0 / 10 robots balanced with the pendulum, 20 / 20 with
        the momentum (docs/closed_loop.md).
    momentum_crossover_hz : float
        Momentum loop, Hz (0.1, measured in the closed loop: at 0.2 Hz 18 / 20 robots with
        friction and 16 / 20 with a 10 % mass error balanced, at 0.1 Hz 20 / 20 each; its
        reference carries the differentiated outer gyro, c = M11 / (g (m_a a + m_b (l - b)))
        = 0.1 s^2, three times quieter than the pendulum's inner gyro).
    double_stance_crossover_hz : float
        Double-stance loop, Hz, applied once per double stance (0.3: the walking sweep; lower
        lets the bias walk into the angle, higher passes the step-to-step errors of the
        kinematic angle into the bias; with 20 % errors in the ankle corrections the choice
        between 0.2 and 0.5 Hz no longer matters).
    hip_crossover_hz : float
        Hip-encoder loop on phi, Hz (1.0, with ``hip_damping_ratio``: the walking sweep).
    damping_ratio : float
        Damping of the absolute-angle loops (1/sqrt(2): flat, no overshoot of the bias).
    hip_damping_ratio : float
        Damping of the hip loop (3.0: overdamped, its poles at 5.8 Hz for phi, which follows the
        nearly exact encoder, and 0.17 Hz for the inner gyro's bias, which then averages the
        zero-mean rate errors of the gyro's gain error over a stride instead of following them).
    reference_filter_hz : float
        Second-order Butterworth applied alike to every reference input (gyros for the
        derivatives, accelerometer, torque, phi) and to the estimate it is compared with, Hz
        (5.0: well above the balance loop's 0.6 Hz motion, low enough that the differentiated
        gyro noise stays below the accelerometer's).
    use_accel_x : bool
        Use the X axis where the hardware has it (``AccelerometerNominal.x_axis_enabled``).
    use_accel_z : bool
        Use Z alone for tilt when there is no X axis (off: measured, it adds nothing in balance
        and hurts in walking; ``docs/fusion.md``).
    accel_in_walking : bool
        Use the accelerometer in walk mode too (off: measured, the pinned-stance-leg model of
        the hip's acceleration misses the ankle's push-off and rise, 0.07 rad rms of tilt error
        in single stance, so the double stance alone holds the walking angles better).
    accel_z_floor_rad : float
        Z-only weighting ``sin^2 / (sin^2 + floor^2)``, rad (assumption: 0.1).
    use_pendulum : bool
        Use the balance-mode dynamic reference (``balance_reference``). With the X axis as well,
        it holds the X axis's tilt offset instead (``x_offset_time_constant_s``) and X carries
        theta.
    x_offset_time_constant_s : float
        Low-pass of the X-tilt minus pendulum-tilt difference that estimates the X axis's tilt
        offset, s (5 s: the balance sweep over 3-20 s; the offset converges within about 15 s
        and the pendulum's noise, passed below 0.03 Hz, stays under the X axis's own).
    use_double_stance : bool
        Use the double-stance kinematic angle.
    calibrate_accelerometer : bool
        Take the accelerometer offsets at the pose of the gyro calibration (C-1.1.1).
    accel_gate_rad, pendulum_gate_rad, double_stance_gate_rad : float
        Innovations beyond these are rejected and counted in ``gated``, rad (assumption: 0.05
        for the per-tick references, 0.03 for the double stance: several times their errors).
    reacquire_s : float
        A per-tick reference (accelerometer, pendulum) whose innovations have all been gated for
        this long is accepted again, s: the estimate, not the reference, is then the one that is
        off (assumption: 1 s, several bias-loop time constants of the gyro drift).
    specific_force_tolerance_m_s2 : float
        The accelerometer is skipped (gated) when the gravity vector it implies differs from g by
        more than this, m/s^2 (assumption: 0.3; unmodelled dynamics: ankle push-off, impacts).
    double_stance_settle_s : float
        Time after both feet load before the kinematic angle is sampled, s (assumption: 5 ms).
    double_stance_window_s : float
        Length of the sampling window, s (assumption: 25 ms; both raw contacts are loaded for
        about 44 ms of the 60 ms double stance of ``sim.gait``).
    double_stance_repeat_s : float
        Standing on both feet longer than one window, the window is opened again after this
        pause, s (assumption: 0.5 s; a held or standing robot keeps its reference).
    double_stance_max_interval_s : float
        A double stance longer than this after the previous one resets the angle instead of
        updating the bias, s (assumption: 3 s, five steps).
    track_gains : bool
        Estimate each gyro's scale factor (C-3.3's automatic gain calibration, in a continuous
        form): the outer one at the double-stance updates, the inner one against the encoder.
    gain_fraction : float
        Fraction of the outer gain's apparent error taken per double stance (as the legacy
        estimator's assumption for C-3.3's "a fraction": 0.3).
    gain_min_rotation_rad : float
        An outer gain update needs at least this rotation since the last update, rad (as the
        legacy estimator's assumption: 0.1; the legs turn about 0.35 rad per step).
    inner_gain_time_constant_s : float
        Time constant of the inner gain's normalised LMS, s (assumption: 20 s, some 30 steps).
    gain_rate_floor_rad_s : float
        Rate added to the normalisation of the inner gain update so that it idles when the leg
        barely moves, rad/s (assumption: 0.3).
    gain_limit : float
        The gains stay within exp(+-limit) of nominal (assumption: 0.1, five times the 2 %
        spread of the gyros' gain errors).
    half_backlash_rad : float
        Half the hip gearbox backlash, rad (measured by the encoder calibration, C-3.1;
        assumption 0.5 deg, as the EKF's prior).
    ankle_half_backlash_rad : float
        Half the ankle gearbox backlash, rad (as the hip: 0.5 deg).
    ankle_compliance_rad_per_nm : float
        Ankle cable stretch, rad/(N m), removed from the ankle angles as C-2.2.3 does
        (measured by C-3.1; assumption 0.03).
    contact_threshold_raw : float or None
        Raw foot-deflection pair sum above which a foot is loaded (None: the firmware's
        threshold, ``ContactNominal.threshold_raw``).
    balance_reference_theta_rad : float
        theta assumed for a robot held on its outer feet (calibration or first tick): the
        operator holds it balanced (Section 5; assumption 0).
    rate_source : str
        Reported rates from ``"raw"`` gyro codes, the ``"firmware"``'s 20 Hz filtered codes, or
        ``"auto"``: filtered in balance mode, raw otherwise (measured: in balance the filter's
        11 ms lag costs nothing and the rate error falls from 0.016 to 0.004 rad/s rms; in
        walking the lag costs 0.06 rad/s). The angles always integrate the raw codes.
    hip_friction_nm, hip_friction_ratio : float
        Friction of the hip drive at the joint taken off the commanded torque for the pendulum
        reference: Coulomb part, N m, and part proportional to |torque| (0 and 0: the simulated
        drive's default; hardware facts: 0.01 N m x 66 = 0.66 and 0.1).
    hip_friction_rate_rad_s : float
        Joint rate over which the friction's sign is smoothed, ``tanh(phi_dot / rate)``, rad/s
        (assumption: 0.05, the gyro difference's noise per sample).
    hip_torque_limit_nm : float
        Commanded torque is clipped to this for the pendulum reference, N m (paper 4.2: 5).
    geometry : WalkerGeometry
        Legs and feet of the double-stance solver (hardware facts).
    rest : RestDetection
        Rest detection (:mod:`ranger_est.fusion.rest`): at rest, outside ``cal_gyros``, the gyro
        biases are the rest's mean rates and the angles hold; the rate estimates still carry
        the gyro readings. Options ``rest`` (bool) and ``rest_<field>``.
    """

    accel_crossover_hz: float = 0.3
    pendulum_crossover_hz: float = 0.2
    balance_reference: str = "momentum"
    momentum_crossover_hz: float = 0.1
    double_stance_crossover_hz: float = 0.3
    hip_crossover_hz: float = 1.0
    damping_ratio: float = 1.0 / math.sqrt(2.0)
    hip_damping_ratio: float = 3.0
    reference_filter_hz: float = 5.0
    use_accel_x: bool = True
    use_accel_z: bool = False
    accel_in_walking: bool = False
    accel_z_floor_rad: float = 0.1
    use_pendulum: bool = True
    x_offset_time_constant_s: float = 5.0
    use_double_stance: bool = True
    calibrate_accelerometer: bool = True
    accel_gate_rad: float = 0.05
    pendulum_gate_rad: float = 0.05
    double_stance_gate_rad: float = 0.03
    specific_force_tolerance_m_s2: float = 0.3
    reacquire_s: float = 1.0
    double_stance_settle_s: float = 0.005
    double_stance_window_s: float = 0.025
    double_stance_repeat_s: float = 0.5
    double_stance_max_interval_s: float = 3.0
    track_gains: bool = True
    gain_fraction: float = 0.3
    gain_min_rotation_rad: float = 0.1
    inner_gain_time_constant_s: float = 20.0
    gain_rate_floor_rad_s: float = 0.3
    gain_limit: float = 0.1
    half_backlash_rad: float = math.radians(0.5)
    ankle_half_backlash_rad: float = math.radians(0.5)
    ankle_compliance_rad_per_nm: float = 0.03
    contact_threshold_raw: float | None = None
    balance_reference_theta_rad: float = 0.0
    rate_source: str = "auto"
    hip_friction_nm: float = 0.0
    hip_friction_ratio: float = 0.0
    hip_friction_rate_rad_s: float = 0.05
    hip_torque_limit_nm: float = 5.0
    geometry: WalkerGeometry = field(default_factory=WalkerGeometry)
    rest: RestDetection = field(default_factory=RestDetection)

    def __post_init__(self) -> None:
        if not isinstance(self.rest, RestDetection):
            raise ParameterError(f"ComplementaryParameters.rest must be a RestDetection, got {type(self.rest).__name__}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("bool",) and not isinstance(value, bool):
                raise ParameterError(f"ComplementaryParameters.{f.name} must be a bool, got {value!r}")
            if f.type == "float" and not (isinstance(value, int | float) and not isinstance(value, bool)
                                          and math.isfinite(value)):
                raise ParameterError(f"ComplementaryParameters.{f.name} must be a finite number, got {value!r}")
        for name in ("accel_crossover_hz", "pendulum_crossover_hz", "double_stance_crossover_hz",
                     "hip_crossover_hz", "accel_z_floor_rad", "accel_gate_rad", "pendulum_gate_rad",
                     "double_stance_gate_rad", "specific_force_tolerance_m_s2", "double_stance_settle_s",
                     "double_stance_window_s", "double_stance_repeat_s", "half_backlash_rad", "ankle_half_backlash_rad",
                     "ankle_compliance_rad_per_nm", "gain_fraction", "gain_min_rotation_rad",
                     "gain_rate_floor_rad_s", "gain_limit", "reacquire_s", "hip_friction_nm",
                     "hip_friction_ratio"):
            if getattr(self, name) < 0.0:
                raise ParameterError(f"ComplementaryParameters.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("damping_ratio", "hip_damping_ratio", "reference_filter_hz", "inner_gain_time_constant_s",
                     "momentum_crossover_hz",
                     "hip_friction_rate_rad_s",
                     "x_offset_time_constant_s", "double_stance_max_interval_s", "hip_torque_limit_nm"):
            if not getattr(self, name) > 0.0:
                raise ParameterError(f"ComplementaryParameters.{name} must be > 0, got {getattr(self, name)!r}")
        if self.balance_reference not in BALANCE_REFERENCES:
            raise ParameterError(
                f"ComplementaryParameters.balance_reference must be one of {', '.join(BALANCE_REFERENCES)}, "
                f"got {self.balance_reference!r}"
            )
        if self.rate_source not in _RATE_SOURCES:
            raise ParameterError(
                f"ComplementaryParameters.rate_source must be one of {', '.join(_RATE_SOURCES)}, "
                f"got {self.rate_source!r}"
            )
        if self.contact_threshold_raw is not None and not (
            isinstance(self.contact_threshold_raw, int | float) and math.isfinite(self.contact_threshold_raw)
        ):
            raise ParameterError(
                f"ComplementaryParameters.contact_threshold_raw must be a number or None, got {self.contact_threshold_raw!r}"
            )
        if not isinstance(self.geometry, WalkerGeometry):
            raise ParameterError("ComplementaryParameters.geometry must be a WalkerGeometry")

    @classmethod
    def from_options(cls, options: dict) -> ComplementaryParameters:
        """Build from ``EstimatorContext.options``; an unknown key is an error naming it
        (``rest`` and ``rest_<field>``: :func:`ranger_est.fusion.rest.rest_options`)."""
        options, rest = rest_options(options, RestDetection().enabled)
        options["rest"] = rest
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ParameterError(
                f"unknown complementary filter option(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}"
            )
        return replace(cls(), **options)


def omega(f_hz: float) -> float:
    """Angular frequency of ``f_hz``, rad/s."""
    return 2.0 * math.pi * f_hz


def pack_parameters(nominal, params: ComplementaryParameters, robot: RobotParameters,
                    default_mode: int, used_mask: int) -> np.ndarray:
    """The constants ``P`` of :func:`.complementary_kernel.tick` (slots ``P_*``)."""
    dt = nominal.dt_s
    acc = nominal.accelerometer
    zeta = params.damping_ratio
    P = np.zeros(cl.N_PARAMS)
    P[cl.P_DT_S] = dt
    P[cl.P_GRAVITY] = acc.gravity_m_s2
    P[cl.P_BELOW_HIP_M] = acc.leg_length_m - acc.distance_from_foot_m
    P[cl.P_STANCE_LENGTH_M] = acc.leg_length_m
    P[cl.P_ACC_KP], P[cl.P_ACC_KB] = pi_gains(omega(params.accel_crossover_hz), zeta, dt)
    P[cl.P_PEND_KP], P[cl.P_PEND_KB] = pi_gains(omega(params.pendulum_crossover_hz), zeta, dt)
    P[cl.P_HIP_KP], P[cl.P_HIP_KB] = pi_gains(omega(params.hip_crossover_hz), params.hip_damping_ratio, dt)
    P[cl.P_DS_OMEGA] = omega(params.double_stance_crossover_hz)
    P[cl.P_ZETA] = zeta
    P[cl.P_USE_X] = 1.0 if (params.use_accel_x and acc.x_axis_enabled) else 0.0
    P[cl.P_USE_Z] = 1.0 if params.use_accel_z else 0.0
    P[cl.P_Z_FLOOR] = params.accel_z_floor_rad
    P[cl.P_USE_PEND] = 1.0 if params.use_pendulum else 0.0
    P[cl.P_USE_DS] = 1.0 if params.use_double_stance else 0.0
    P[cl.P_CAL_ACCEL] = 1.0 if params.calibrate_accelerometer else 0.0
    P[cl.P_ACC_GATE] = params.accel_gate_rad
    P[cl.P_FORCE_TOL] = params.specific_force_tolerance_m_s2
    P[cl.P_PEND_GATE] = params.pendulum_gate_rad
    P[cl.P_DS_GATE] = params.double_stance_gate_rad
    P[cl.P_DS_MAX_INTERVAL_MS] = 1000.0 * params.double_stance_max_interval_s
    P[cl.P_DS_SETTLE_MS] = 1000.0 * params.double_stance_settle_s
    P[cl.P_DS_WINDOW_MS] = 1000.0 * params.double_stance_window_s
    P[cl.P_DS_REPEAT_MS] = 1000.0 * params.double_stance_repeat_s
    P[cl.P_HALF_BACKLASH_HIP] = params.half_backlash_rad
    P[cl.P_HALF_BACKLASH_ANKLE] = params.ankle_half_backlash_rad
    P[cl.P_ANKLE_COMPLIANCE] = params.ankle_compliance_rad_per_nm
    threshold = params.contact_threshold_raw
    P[cl.P_CONTACT_THRESHOLD] = nominal.contact.threshold_raw if threshold is None else threshold
    P[cl.P_BALANCE_REF] = params.balance_reference_theta_rad
    P[cl.P_DEFAULT_MODE] = default_mode
    P[cl.P_RATE_SOURCE] = {"raw": 0.0, "firmware": 1.0, "auto": 2.0}[params.rate_source]
    P[cl.P_USED_MASK] = used_mask
    P[cl.P_TORQUE_LIMIT] = params.hip_torque_limit_nm
    P[cl.P_FRICTION_NM] = params.hip_friction_nm
    P[cl.P_FRICTION_RATIO] = params.hip_friction_ratio
    P[cl.P_FRICTION_RATE] = params.hip_friction_rate_rad_s
    P[cl.P_ACCEL_WALKING] = 1.0 if params.accel_in_walking else 0.0
    P[cl.P_GAIN_TRACKING] = 1.0 if params.track_gains else 0.0
    P[cl.P_GAIN_FRACTION] = params.gain_fraction
    P[cl.P_GAIN_MIN_ROTATION] = params.gain_min_rotation_rad
    P[cl.P_GAIN_TAU_S] = params.inner_gain_time_constant_s
    P[cl.P_GAIN_RATE_FLOOR] = params.gain_rate_floor_rad_s
    P[cl.P_GAIN_LIMIT] = params.gain_limit
    P[cl.P_REACQUIRE_MS] = 1000.0 * params.reacquire_s
    P[cl.P_X_OFFSET_TAU_S] = params.x_offset_time_constant_s
    # Eq. 2's constants (docs/model.md): M22 = I_b + m_b b^2, M12 = M22 - m_b l b cos(phi),
    # gravity g m_b b; Eq. 1's: M11 = C0 - 2 m_b l b cos(phi), gravity g (m_a a + m_b l).
    P[cl.P_M22], P[cl.P_LB], P[cl.P_GB] = robot.I22, robot.m_b * robot.l * robot.b, robot.Mg2
    P[cl.P_C0] = robot.I_a + robot.I_b + robot.m_a * robot.a**2 + robot.m_b * (robot.l**2 + robot.b**2)
    P[cl.P_GA] = robot.g * (robot.m_a * robot.a + robot.m_b * robot.l)
    P[cl.P_USE_MOMENTUM] = 1.0 if params.balance_reference == "momentum" else 0.0
    P[cl.P_MOM_KP], P[cl.P_MOM_KB] = pi_gains(omega(params.momentum_crossover_hz), zeta, dt)
    geo = params.geometry
    P[cl.P_L1], P[cl.P_L2], P[cl.P_SOLE_R] = geo.l1, geo.l2, geo.sole_radius_m
    P[cl.P_HEEL], P[cl.P_TOE] = geo.heel_angle_rad, geo.toe_angle_rad
    P[cl.P_REST:] = params.rest.pack()
    return P


def used_mask(params: ComplementaryParameters, front: fe.FrontEnd) -> int:
    """Front-end channels whose NaN sets ``input_missing`` (used here and present by design)."""
    used = fe.B_GYRO_OUTER | fe.B_GYRO_INNER | fe.B_HIP | fe.B_TORQUE
    if params.use_accel_x or params.use_accel_z:
        used |= fe.B_ACCEL_Z | fe.B_ACCEL_X
    if params.use_double_stance:
        used |= fe.B_ANKLE_OUTER | fe.B_ANKLE_INNER
    if params.rate_source != "raw":
        used |= fe.B_GYRO_OUTER_F | fe.B_GYRO_INNER_F
    return used & front.expected_mask


# Logs and reprs name the record by its public path (the filter's module).
ComplementaryParameters.__module__ = "ranger_est.fusion.complementary"
