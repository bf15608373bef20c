"""A PI complementary filter on the raw frames: gyro integration held by absolute references.

The paper's estimator integrates the gyros with nothing but a reset at heel-strike to hold the
angles (Section 7, Appendix C-4). This filter integrates the same gyros (their offsets in rad/s,
C-4) and pulls the integral toward every absolute reference the sensors offer, each through a
second-order complementary loop whose integral term tracks the gyro bias:

* **hip encoder** (every tick): phi, and with it the inner gyro's bias relative to the outer one;
  the gearbox backlash is taken out by the side the commanded torque presses the gears to
  (C-2.2.1);
* **accelerometer** (every tick outside walk mode, outer legs): the direction of gravity in the sensor frame once
  the hip's acceleration and the mounting point's tangential and centripetal terms are removed
  with the gyro-derived rates (stance leg pinned at its foot, ``sensors.accelerometer``). With
  the optional X axis this is the tilt itself, at first order; with Z alone only
  ``g cos(theta)``, which near upright says nothing (weighted out, see ``use_accel_z``);
* **swing-leg pendulum** (balance mode, inner feet in the air): Eq. 2 of the model with the
  commanded hip torque is an algebraic relation for the swinging leg's absolute angle; with the X
  axis present it holds the X axis's tilt offset instead;
* **double stance** (both feet loaded): the general solver of
  :mod:`ranger_est.model.double_stance` (heel and toe corners included, C-4) gives the outer
  leg's absolute angle from the hip and ankle encoders; averaged over a window after the second
  foot loads and applied once per double stance.

Rates are the gyros minus the tracked biases, times tracked scale factors (C-3.3's automatic
gain calibration in a continuous form). The filter integrates only while a foot is on
the ground (C-4), zeroes the gyros and sets the pose while the robot is held still
(``robot_mode == cal_gyros``), and estimates no covariance. Design, crossover reasoning and
measured figures: ``docs/fusion.md`` ("Complementary filter"). Per-tick logic:
:mod:`.complementary_kernel`, one compiled kernel behind both :meth:`ComplementaryFilter.step`
and :meth:`ComplementaryFilter.run`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import NamedTuple

import numpy as np

from ..errors import ParameterError
from ..model.feet import WalkerGeometry
from ..model.parameters import RobotParameters
from ..records import ROBOT_MODES
from ..sensors.filters import DigitalFilter
from . import complementary_kernel as ck
from . import frontend as fe
from .base import ESTIMATE_DTYPE, CompiledStep, Estimate, Estimates, Estimator, EstimatorContext
from .registry import register

__all__ = ["ComplementaryFilter", "ComplementaryParameters", "ErrorBudget", "error_budget", "pi_gains"]

pi_gains = ck.pi_gains

_CONTEXT_MODES = {"walking": ROBOT_MODES["walk"], "balance": ROBOT_MODES["balance"]}
_RATE_SOURCES = ("auto", "raw", "firmware")
_OUTPUT_BLOCK = 4096  # estimate records allocated at a time by step()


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
        Use the swing-leg pendulum reference in balance mode. With the X axis as well, the
        pendulum holds the X axis's tilt offset instead (``x_offset_time_constant_s``) and X
        carries theta.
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
    """

    accel_crossover_hz: float = 0.3
    pendulum_crossover_hz: float = 0.2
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

    def __post_init__(self) -> None:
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
                     "hip_friction_rate_rad_s",
                     "x_offset_time_constant_s", "double_stance_max_interval_s", "hip_torque_limit_nm"):
            if not getattr(self, name) > 0.0:
                raise ParameterError(f"ComplementaryParameters.{name} must be > 0, got {getattr(self, name)!r}")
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
        """Build from ``EstimatorContext.options``; an unknown key is an error naming it."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ParameterError(
                f"unknown complementary filter option(s) {', '.join(unknown)}; valid: {', '.join(sorted(known))}"
            )
        return replace(cls(), **options)


def _omega(f_hz: float) -> float:
    return 2.0 * math.pi * f_hz


def pack_parameters(nominal, params: ComplementaryParameters, robot: RobotParameters,
                    default_mode: int, used_mask: int) -> np.ndarray:
    """The constants ``P`` of :func:`.complementary_kernel.tick` (slots ``P_*``)."""
    dt = nominal.dt_s
    acc = nominal.accelerometer
    zeta = params.damping_ratio
    P = np.zeros(ck.N_PARAMS)
    P[ck.P_DT_S] = dt
    P[ck.P_GRAVITY] = acc.gravity_m_s2
    P[ck.P_BELOW_HIP_M] = acc.leg_length_m - acc.distance_from_foot_m
    P[ck.P_STANCE_LENGTH_M] = acc.leg_length_m
    P[ck.P_ACC_KP], P[ck.P_ACC_KB] = pi_gains(_omega(params.accel_crossover_hz), zeta, dt)
    P[ck.P_PEND_KP], P[ck.P_PEND_KB] = pi_gains(_omega(params.pendulum_crossover_hz), zeta, dt)
    P[ck.P_HIP_KP], P[ck.P_HIP_KB] = pi_gains(_omega(params.hip_crossover_hz), params.hip_damping_ratio, dt)
    P[ck.P_DS_OMEGA] = _omega(params.double_stance_crossover_hz)
    P[ck.P_ZETA] = zeta
    P[ck.P_USE_X] = 1.0 if (params.use_accel_x and acc.x_axis_enabled) else 0.0
    P[ck.P_USE_Z] = 1.0 if params.use_accel_z else 0.0
    P[ck.P_Z_FLOOR] = params.accel_z_floor_rad
    P[ck.P_USE_PEND] = 1.0 if params.use_pendulum else 0.0
    P[ck.P_USE_DS] = 1.0 if params.use_double_stance else 0.0
    P[ck.P_CAL_ACCEL] = 1.0 if params.calibrate_accelerometer else 0.0
    P[ck.P_ACC_GATE] = params.accel_gate_rad
    P[ck.P_FORCE_TOL] = params.specific_force_tolerance_m_s2
    P[ck.P_PEND_GATE] = params.pendulum_gate_rad
    P[ck.P_DS_GATE] = params.double_stance_gate_rad
    P[ck.P_DS_MAX_INTERVAL_MS] = 1000.0 * params.double_stance_max_interval_s
    P[ck.P_DS_SETTLE_MS] = 1000.0 * params.double_stance_settle_s
    P[ck.P_DS_WINDOW_MS] = 1000.0 * params.double_stance_window_s
    P[ck.P_DS_REPEAT_MS] = 1000.0 * params.double_stance_repeat_s
    P[ck.P_HALF_BACKLASH_HIP] = params.half_backlash_rad
    P[ck.P_HALF_BACKLASH_ANKLE] = params.ankle_half_backlash_rad
    P[ck.P_ANKLE_COMPLIANCE] = params.ankle_compliance_rad_per_nm
    threshold = params.contact_threshold_raw
    P[ck.P_CONTACT_THRESHOLD] = nominal.contact.threshold_raw if threshold is None else threshold
    P[ck.P_BALANCE_REF] = params.balance_reference_theta_rad
    P[ck.P_DEFAULT_MODE] = default_mode
    P[ck.P_RATE_SOURCE] = {"raw": 0.0, "firmware": 1.0, "auto": 2.0}[params.rate_source]
    P[ck.P_USED_MASK] = used_mask
    P[ck.P_TORQUE_LIMIT] = params.hip_torque_limit_nm
    P[ck.P_FRICTION_NM] = params.hip_friction_nm
    P[ck.P_FRICTION_RATIO] = params.hip_friction_ratio
    P[ck.P_FRICTION_RATE] = params.hip_friction_rate_rad_s
    P[ck.P_ACCEL_WALKING] = 1.0 if params.accel_in_walking else 0.0
    P[ck.P_GAIN_TRACKING] = 1.0 if params.track_gains else 0.0
    P[ck.P_GAIN_FRACTION] = params.gain_fraction
    P[ck.P_GAIN_MIN_ROTATION] = params.gain_min_rotation_rad
    P[ck.P_GAIN_TAU_S] = params.inner_gain_time_constant_s
    P[ck.P_GAIN_RATE_FLOOR] = params.gain_rate_floor_rad_s
    P[ck.P_GAIN_LIMIT] = params.gain_limit
    P[ck.P_REACQUIRE_MS] = 1000.0 * params.reacquire_s
    P[ck.P_X_OFFSET_TAU_S] = params.x_offset_time_constant_s
    # Eq. 2's constants (docs/model.md): M22 = I_b + m_b b^2, M12 = M22 - m_b l b cos(phi),
    # gravity g m_b b.
    P[ck.P_M22], P[ck.P_LB], P[ck.P_GB] = robot.I22, robot.m_b * robot.l * robot.b, robot.Mg2
    geo = params.geometry
    P[ck.P_L1], P[ck.P_L2], P[ck.P_SOLE_R] = geo.l1, geo.l2, geo.sole_radius_m
    P[ck.P_HEEL], P[ck.P_TOE] = geo.heel_angle_rad, geo.toe_angle_rad
    return P


def _used_mask(params: ComplementaryParameters, front: fe.FrontEnd) -> int:
    """Front-end channels whose NaN sets ``input_missing`` (used here and present by design)."""
    used = fe.B_GYRO_OUTER | fe.B_GYRO_INNER | fe.B_HIP | fe.B_TORQUE
    if params.use_accel_x or params.use_accel_z:
        used |= fe.B_ACCEL_Z | fe.B_ACCEL_X
    if params.use_double_stance:
        used |= fe.B_ANKLE_OUTER | fe.B_ANKLE_INNER
    if params.rate_source != "raw":
        used |= fe.B_GYRO_OUTER_F | fe.B_GYRO_INNER_F
    return used & front.expected_mask


class ComplementaryFilter(Estimator):
    """The PI complementary filter behind the common interface (module docstring).

    Parameters
    ----------
    nominal : SensorSuiteParameters, NominalConstants or None
        Sensor constants the filter may know (only ``.nominal`` of a suite record is read).
    params : ComplementaryParameters, optional
    robot : RobotParameters, optional
        Nominal model for the swing-leg pendulum (default: Table 1).
    mode : str
        ``"walking"`` or ``"balance"``: the robot mode assumed for frames whose ``robot_mode`` is
        NaN.
    """

    name = "complementary"

    def __init__(self, nominal=None, params: ComplementaryParameters | None = None,
                 robot: RobotParameters | None = None, *, mode: str = "walking") -> None:
        if mode not in _CONTEXT_MODES:
            raise ParameterError(f"complementary filter mode must be 'walking' or 'balance', got {mode!r}")
        self.front = fe.FrontEnd(nominal)
        self.nominal = self.front.nominal
        self.params = params or ComplementaryParameters()
        self.robot = robot or RobotParameters()
        self.mode = mode
        self._P = pack_parameters(self.nominal, self.params, self.robot, _CONTEXT_MODES[mode],
                                  _used_mask(self.params, self.front))
        design = DigitalFilter.butterworth(2, self.params.reference_filter_hz, self.nominal.loop_rate_hz)
        self._FC = np.zeros((3, design.order + 1))
        self._FC[ck.ROW_B], self._FC[ck.ROW_A] = design.b, design.a
        self._FC[ck.ROW_ZI, : design.order] = design.zi_unit
        self._C = self.front.constants
        self._frame = np.zeros(1, dtype=fe.FRAME_DTYPE)
        self._Z = np.empty(fe.N_MEASUREMENTS)
        self._block = np.empty(0, dtype=ESTIMATE_DTYPE)
        self._slot = 0
        self.reset()

    @classmethod
    def from_context(cls, context: EstimatorContext) -> ComplementaryFilter:
        """Registry factory: nominal sensors, robot and mode from the context, options as parameters."""
        robot = context.robot if isinstance(context.robot, RobotParameters) else None
        return cls(context.sensors, ComplementaryParameters.from_options(dict(context.options)), robot,
                   mode=context.mode)

    def input_fields(self) -> tuple[str, ...]:
        """Frame fields measured from (:mod:`.inputs`): gyros, hip, contacts, and per options the
        accelerometer, the ankles (double stance) and the filtered gyros."""
        p = self.params
        fields = ["gyro_outer_adc", "gyro_inner_adc", "hip_counts", "contact_outer", "contact_inner"]
        if p.use_accel_z or p.use_accel_x:
            fields.append("accel_z_adc")
            if self.nominal.accelerometer.x_axis_enabled:
                fields.append("accel_x_adc")
        if p.use_double_stance:
            fields += ["ankle_outer_counts", "ankle_inner_counts"]
        if p.rate_source == "filtered":
            fields += ["gyro_outer_filtered", "gyro_inner_filtered"]
        return tuple(fields)

    def reset(self) -> None:
        """Power-on state: no calibration, nothing integrated, nominal offsets."""
        self._U = np.zeros((3, 3))
        self._S = np.zeros(ck.N_STATE)
        self._S[ck.S_PREV_MODE] = -1.0
        self._S[ck.S_HELD_FZ] = self.nominal.accelerometer.gravity_m_s2
        self._S[ck.S_DS_LAST_ERROR] = np.nan
        self._S[ck.S_GAIN_OUTER] = 1.0
        self._S[ck.S_GAIN_INNER] = 1.0
        self._F = np.zeros((ck.N_CHANNELS, self._FC.shape[1] - 1))
        self._G = np.zeros(fe.N_CALIBRATION)

    def _output_slot(self) -> int:
        """A record no earlier estimate uses: the next slot of a preallocated block.

        Each returned :class:`Estimate` views its own slot, so it never changes afterwards.
        """
        if self._slot >= len(self._block):
            self._block = np.empty(_OUTPUT_BLOCK, dtype=ESTIMATE_DTYPE)
            self._slot = 0
        self._slot += 1
        return self._slot - 1

    def step(self, frame: np.void) -> Estimate:
        """One tick: a raw frame (record of FRAME_DTYPE) in, the model-convention estimate out."""
        self._frame[0] = frame
        slot = self._output_slot()
        ck.step_kernel(self._frame, self._block, slot, self._P, self._C, self._U, self._S, self._F,
                       self._FC, self._G, self._Z)
        return Estimate(self._block[slot])

    def kernel(self) -> CompiledStep:
        """The per-tick kernel with this object's state (:func:`.complementary_kernel.loop_step`)."""
        return CompiledStep(ck.loop_step, (self._P, self._C, self._U, self._S, self._F, self._FC, self._G,
                                           self._Z))

    def step_interpreted(self, frame: np.void) -> Estimate:
        """:meth:`step` through the same kernel run as plain Python (the reference; slow)."""
        self._frame[0] = frame
        slot = self._output_slot()
        ck.tick(self._frame, 0, self._block, slot, self._P, self._C, self._U, self._S, self._F,
                self._FC, self._G, self._Z)
        return Estimate(self._block[slot])

    def run(self, frames: np.ndarray) -> Estimates:
        """Reset, then every frame through the compiled kernel; equals the :meth:`step` loop."""
        frames = fe._as_frames(frames)
        self.reset()
        est = np.empty(len(frames), dtype=ESTIMATE_DTYPE)
        ck.run_kernel(frames, est, self._P, self._C, self._U, self._S, self._F, self._FC, self._G, self._Z)
        return Estimates(est)

    @property
    def gyro_gains(self) -> tuple[float, float]:
        """(outer, inner) scale corrections applied to the gyro rates (1: nominal)."""
        return float(self._S[ck.S_GAIN_OUTER]), float(self._S[ck.S_GAIN_INNER])

    @property
    def last_double_stance_error_rad(self) -> float:
        """Kinematic minus estimated outer leg angle at the last double stance, rad (NaN: none)."""
        return float(self._S[ck.S_DS_LAST_ERROR])

    @property
    def accelerometer_offsets_m_s2(self) -> tuple[float, float]:
        """(Z, X) accelerometer offsets taken at the calibration pose, m/s^2."""
        return float(self._S[ck.S_OFFSET_Z]), float(self._S[ck.S_OFFSET_X])


class ErrorBudget(NamedTuple):
    """Predicted steady-state standard deviation of the angle error by source, rad.

    Attributes
    ----------
    gyro_noise, bias_walk, reference_noise, derivative_noise, total : float
    """

    gyro_noise: float
    bias_walk: float
    reference_noise: float
    derivative_noise: float
    total: float


def error_budget(crossover_hz: float, *, gyro_noise_rad_s_rthz: float, bias_walk_rad_s_rts: float,
                 reference_noise_rad_rthz: float, derivative_gain_s2: float = 0.0,
                 derivative_noise_rad_s_rthz: float = 0.0, derivative_filter_hz: float = 5.0,
                 damping_ratio: float = 1.0 / math.sqrt(2.0)) -> ErrorBudget:
    """Steady-state angle error of a continuous PI complementary loop, by noise source.

    With ``k_p = 2 zeta omega``, ``k_i = omega^2`` the estimate is
    ``theta_hat = HP(s) (omega_gyro / s) + LP(s) theta_ref``, ``HP = s^2 / D``,
    ``LP = (k_p s + k_i) / D``, ``D = s^2 + k_p s + k_i``. For white inputs (one-sided densities
    ``N``, two-sided PSD ``N^2 / 2``) the standard integrals give the variances

    * gyro white noise through ``1 / (s D / s^2)``: ``N_g^2 / (4 k_p)``;
    * bias random walk (``E[b^2] = B^2 t``) through ``1 / D``: ``B^2 / (2 k_p k_i)``;
    * white reference noise through ``LP``: ``N_r^2 (k_p^2 + k_i) / (4 k_p)``;
    * a reference term ``c theta_ddot`` made from a differentiated gyro (the accelerometer's
      tangential term, the pendulum's inertia term): above the crossover ``LP s ~ k_p``, so it
      adds white noise ``k_p c B_f(s) omega_n`` to the estimate, ``B_f`` the second-order
      Butterworth prefilter of noise bandwidth ``1.11 f_f``: ``(k_p c)^2 N_d^2 1.11 f_f``.

    Parameters
    ----------
    crossover_hz : float
        Natural frequency of the loop, Hz.
    gyro_noise_rad_s_rthz, bias_walk_rad_s_rts : float
        Gyro white-noise density, (rad/s)/sqrt(Hz), and bias random walk, (rad/s)/sqrt(s).
    reference_noise_rad_rthz : float
        White-noise density of the reference angle, rad/sqrt(Hz).
    derivative_gain_s2 : float
        ``c`` of the differentiated-gyro term, s^2 (e.g. mount distance / g).
    derivative_noise_rad_s_rthz : float
        White-noise density of the differentiated gyro, (rad/s)/sqrt(Hz).
    derivative_filter_hz : float
        Cut-off of the prefilter before differentiation, Hz.
    damping_ratio : float

    Returns
    -------
    ErrorBudget
    """
    w = _omega(crossover_hz)
    kp, ki = 2.0 * damping_ratio * w, w * w
    var_g = gyro_noise_rad_s_rthz**2 / (4.0 * kp)
    var_b = bias_walk_rad_s_rts**2 / (2.0 * kp * ki)
    var_r = reference_noise_rad_rthz**2 * (kp * kp + ki) / (4.0 * kp)
    bandwidth = math.pi / (2.0 * 2.0) / math.sin(math.pi / (2.0 * 2.0)) * derivative_filter_hz
    var_d = (kp * derivative_gain_s2) ** 2 * derivative_noise_rad_s_rthz**2 * bandwidth
    parts = [math.sqrt(v) for v in (var_g, var_b, var_r, var_d)]
    return ErrorBudget(*parts, math.sqrt(var_g + var_b + var_r + var_d))


register("complementary", ComplementaryFilter.from_context,
         "PI complementary filter: gyros held by encoder, accelerometer, pendulum and double stance")
