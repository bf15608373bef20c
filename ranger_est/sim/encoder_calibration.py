"""Truth for the encoder calibration routine of Appendix C-3.1 (``MODECALENCODERS``).

The robot stands with all relative angles at zero: legs parallel, both feet retracted to their
stops, legs and feet secured. Nothing moves; the routine only loads the drives so that the sensor
models show the hip gearbox backlash and the ankle cable stretch:

============ ============================ ============ ============================
phase        firmware clock (ms)          hip PWM      ankle torques (N m)
============ ============================ ============ ============================
(entry)      ``t0`` (case 0: counters     0            0
             zeroed, phase ends computed)
reading 1    ``t0 < t <= t1``             +75          0.05
reading 2    ``t1 < t <= t2``             -75          1
test 1       ``t2 < t < t3``              +75          0
test 2       ``t3 <= t < t4``             -75          0
done         ``t >= t4``                  0            0
============ ============================ ============ ============================

with ``t1 = t0 + 500``, ``t2 = t1 + 500``, ``t3 = t2 + 500``, ``t4 = t3 + 500``. The boundary ticks
follow the firmware's comparisons: the measurement ticks ``t == t1`` and ``t == t2`` keep the
commands of the phase that ends there, and ``t == t3`` already belongs to test 2. The printed
code sets no ankle torque in the test phases, so ``TorqueInner``/``TorqueOuter`` would keep their
1 N m; Figure C-10 says the torque "turns off" at ``t2`` and the encoders return to zero, so the
truth follows the figure (ankle torque 0 after reading 2). After ``t4`` the mode returns to
standby and, as Figure C-9 says, "the motor stops applying torque".

Hip torque from PWM (hardware facts, motor stalled against the secured legs)
----------------------------------------------------------------------------
The PWM duty ``pwm / pwm_full_scale`` applies ``V = duty * V_supply`` to the motor. At stall there
is no back-EMF, so the current is ``(|V| - V_contact) / R`` (zero below the brush contact drop)
and the joint torque is

    T = sign(pwm) * G * k_t * max(|V| - V_contact, 0) / R * (1 - mu)

with ``k_t = 0.018 N m/A``, ``R = 1.3 Ohm``, ``V_contact = 0.7 V``, gear ``G = 66`` and the
current-dependent friction ``mu = 0.1`` (all hardware facts). Coulomb friction is left out: with
the legs secured nothing slides, and static friction takes any value up to its limit. The
supply voltage and the PWM full scale are not in the facts sheet: assumed 24 V and +-1000 counts
(the sensor suite's PWM limit), which makes PWM 75 a stall torque of 0.90 N m — a small torque
that takes up the backlash, as C-3.1 intends. The sign follows the PWM: positive PWM drives the
hip encoder's positive direction (inner foot forward), i.e. a counterclockwise torque on the
inner legs (``records``: ``hip_torque_nm`` on the inner legs, CCW +).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..errors import ParameterError
from ..model.feet import SoleContact, WalkerGeometry, hip_to_contact
from ..model.parameters import RobotParameters
from ..records import ROBOT_MODES, Field, empty_truth

#: Command record of the routine, per tick; the same names and types as the sensor suite's
#: ``sensors.COMMAND_DTYPE`` (which copies commands by field name).
COMMAND_FIELDS: tuple[Field, ...] = (
    Field("hip_pwm", "f8", "PWM counts", "commanded hip PWM (PWMDesiredHip), signed"),
    Field("hip_torque_cmd_nm", "f8", "N m", "commanded hip torque on the inner legs, CCW +"),
    Field("ankle_outer_torque_cmd_nm", "f8", "N m", "commanded outer ankle torque (TorqueOuter)"),
    Field("ankle_inner_torque_cmd_nm", "f8", "N m", "commanded inner ankle torque (TorqueInner)"),
    Field("robot_mode", "f8", "enum", "firmware RobotMode (records.ROBOT_MODES)"),
)
COMMAND_DTYPE = np.dtype([(f.name, f.dtype) for f in COMMAND_FIELDS])


@dataclass(frozen=True)
class HipMotor:
    """The hip drive, for the stall torque a PWM command produces (hardware facts).

    Attributes
    ----------
    torque_constant_nm_a : float
        Motor torque constant, N m/A (facts: 0.018).
    resistance_ohm : float
        Terminal resistance, Ohm (facts: 1.3).
    contact_drop_v : float
        Brush contact voltage drop, V (facts: 0.7).
    gear_ratio : float
        Hip gear ratio (facts: 66).
    current_friction : float
        Current-dependent friction as a fraction of the motor torque (facts: about 0.1).
    supply_voltage_v : float
        Voltage at full PWM, V. Assumption: 24 V (not in the facts sheet).
    pwm_full_scale_counts : float
        PWM command at 100 % duty. Assumption: 1000 counts (the sensor suite's limit).
    """

    torque_constant_nm_a: float = 0.018
    resistance_ohm: float = 1.3
    contact_drop_v: float = 0.7
    gear_ratio: float = 66.0
    current_friction: float = 0.1
    supply_voltage_v: float = 24.0
    pwm_full_scale_counts: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("torque_constant_nm_a", "resistance_ohm", "gear_ratio", "supply_voltage_v",
                     "pwm_full_scale_counts"):
            value = getattr(self, name)
            if not (0.0 < value < float("inf")):
                raise ParameterError(f"HipMotor.{name} must be positive and finite, got {value!r}")
        if not (0.0 <= self.contact_drop_v < self.supply_voltage_v):
            raise ParameterError(f"HipMotor.contact_drop_v must lie in [0, supply_voltage_v), got {self.contact_drop_v!r}")
        if not (0.0 <= self.current_friction < 1.0):
            raise ParameterError(f"HipMotor.current_friction must lie in [0, 1), got {self.current_friction!r}")

    def stall_torque_nm(self, pwm_counts) -> np.ndarray:
        """Joint torque of the stalled hip motor for a PWM command, N m (sign of the PWM).

        ``T = sign(pwm) G k_t max(|V| - V_contact, 0) / R (1 - mu)``,
        ``V = pwm / pwm_full_scale * V_supply`` (module docstring).
        """
        pwm = np.asarray(pwm_counts, dtype=float)
        duty = np.clip(pwm / self.pwm_full_scale_counts, -1.0, 1.0)
        volts = np.abs(duty) * self.supply_voltage_v
        current = np.maximum(volts - self.contact_drop_v, 0.0) / self.resistance_ohm
        motor_torque = self.torque_constant_nm_a * current * (1.0 - self.current_friction)
        return np.sign(pwm) * self.gear_ratio * motor_torque


@dataclass(frozen=True)
class EncoderCalibrationParameters:
    """The routine of C-3.1 and the pose it is run in.

    Attributes
    ----------
    start_ms : int
        Robot clock at which MODECALENCODERS is entered (its case-0 tick), ms. Assumption: 500 ms
        of standby before it.
    phase_ms : int
        Duration of each of the four phases, ms (C-3.1: 500).
    hip_pwm_counts : int
        Magnitude of the hip PWM in all four phases (C-3.1: 75).
    ankle_low_torque_nm, ankle_high_torque_nm : float
        Ankle torques of reading phases 1 and 2, N m (C-3.1: 0.05 and 1).
    leg_angle_rad : float
        Absolute angle of the (parallel) legs, model convention. Assumption: 0, held upright.
    motor : HipMotor
        PWM to hip torque.
    geometry : WalkerGeometry
        Feet and legs, for the hip position of the standing robot.
    robot : RobotParameters
        Masses, for the foot loads (the weight shared equally by the two foot pairs).
    """

    start_ms: int = 500
    phase_ms: int = 500
    hip_pwm_counts: int = 75
    ankle_low_torque_nm: float = 0.05
    ankle_high_torque_nm: float = 1.0
    leg_angle_rad: float = 0.0
    motor: HipMotor = field(default_factory=HipMotor)
    geometry: WalkerGeometry = field(default_factory=WalkerGeometry)
    robot: RobotParameters = field(default_factory=RobotParameters)

    def __post_init__(self) -> None:
        for name in ("start_ms", "phase_ms", "hip_pwm_counts"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= (1 if name != "start_ms" else 0)):
                raise ParameterError(f"EncoderCalibrationParameters.{name} must be a positive int, got {value!r}")
        if not (abs(self.leg_angle_rad) < 0.5):
            raise ParameterError(
                f"EncoderCalibrationParameters.leg_angle_rad must be a standing angle (|x| < 0.5), got {self.leg_angle_rad!r}"
            )

    @property
    def end_ms(self) -> int:
        """Clock at which the routine is done (``t4``), ms."""
        return self.start_ms + 4 * self.phase_ms


class CalibrationPhase(NamedTuple):
    """One phase of the routine: commands held on the firmware-clock ticks it covers.

    ``first_ms`` and ``last_ms`` are inclusive (the firmware compares integer milliseconds).
    """

    name: str
    first_ms: int
    last_ms: int
    hip_pwm_counts: float
    ankle_torque_nm: float


class EncoderCalibrationRun(NamedTuple):
    """Truth, per-tick commands and the phase table of one run of the routine."""

    truth: np.ndarray
    commands: np.ndarray
    phases: tuple[CalibrationPhase, ...]


def encoder_calibration_schedule(
    params: EncoderCalibrationParameters = EncoderCalibrationParameters(),
) -> tuple[CalibrationPhase, ...]:
    """The four phases of C-3.1 on the firmware clock (see the module table)."""
    p = params
    t0 = p.start_ms
    t1, t2, t3, t4 = (t0 + i * p.phase_ms for i in range(1, 5))
    pwm = float(p.hip_pwm_counts)
    return (
        CalibrationPhase("reading_1", t0 + 1, t1, +pwm, p.ankle_low_torque_nm),
        CalibrationPhase("reading_2", t1 + 1, t2, -pwm, p.ankle_high_torque_nm),
        CalibrationPhase("test_1", t2 + 1, t3 - 1, +pwm, 0.0),
        CalibrationPhase("test_2", t3, t4 - 1, -pwm, 0.0),
    )


def encoder_calibration_truth(
    seconds: float | None = None,
    *,
    dt_s: float = 0.001,
    params: EncoderCalibrationParameters = EncoderCalibrationParameters(),
) -> EncoderCalibrationRun:
    """Truth and commands of the encoder calibration routine (C-3.1); deterministic.

    Parameters
    ----------
    seconds : float, optional
        Duration, s. Default: the routine and as long again in standby after it
        (``end_ms + start_ms``).
    dt_s : float
        Tick, s; a whole number of milliseconds that divides ``start_ms`` and ``phase_ms`` (the
        firmware's measurements happen on the exact ticks ``t1`` and ``t2``).
    params : EncoderCalibrationParameters

    Returns
    -------
    EncoderCalibrationRun
        ``truth`` (``records.TRUTH_DTYPE``; angles fixed: legs parallel at ``leg_angle_rad``,
        ankles at their stops, no motion; hip torque from the PWM by ``HipMotor``, ankle torques
        as commanded; both feet on their arcs with half the weight each), ``commands`` (per tick:
        hip PWM, hip torque, ankle torques, robot mode — ``cal_encoders`` from ``start_ms``
        through ``t4``, the tick whose "done" branch returns to ``standby``) and ``phases`` (the
        schedule).
    """
    tick_ms = dt_s * 1000.0
    if not (dt_s > 0.0 and abs(tick_ms - round(tick_ms)) < 1e-9 and round(tick_ms) >= 1):
        raise ParameterError(f"dt_s must be a whole number of milliseconds, got {dt_s!r}")
    tick = int(round(tick_ms))
    if params.start_ms % tick or params.phase_ms % tick:
        raise ParameterError(f"dt_s = {dt_s} s must divide start_ms and phase_ms ({params.start_ms}, {params.phase_ms} ms)")
    if seconds is None:
        seconds = (params.end_ms + params.start_ms) / 1000.0
    if not (0.0 < seconds < float("inf")):
        raise ParameterError(f"seconds must be positive and finite, got {seconds!r}")
    n = int(round(seconds / dt_s))
    t_ms = np.arange(n) * tick
    phases = encoder_calibration_schedule(params)

    commands = np.zeros(n, dtype=COMMAND_DTYPE)
    for phase in phases:
        sel = (t_ms >= phase.first_ms) & (t_ms <= phase.last_ms)
        commands["hip_pwm"][sel] = phase.hip_pwm_counts
        commands["ankle_outer_torque_cmd_nm"][sel] = phase.ankle_torque_nm
        commands["ankle_inner_torque_cmd_nm"][sel] = phase.ankle_torque_nm
    hip_torque = params.motor.stall_torque_nm(commands["hip_pwm"])
    commands["hip_torque_cmd_nm"] = hip_torque
    running = (t_ms >= params.start_ms) & (t_ms <= params.end_ms)
    commands["robot_mode"] = np.where(running, ROBOT_MODES["cal_encoders"], ROBOT_MODES["standby"])

    truth = empty_truth(n)
    truth["t_s"] = t_ms / 1000.0
    theta = params.leg_angle_rad
    cx, cy = hip_to_contact(params.geometry, theta, 0.0, SoleContact.ARC)
    truth["theta_outer"] = theta
    truth["theta_inner"] = theta
    truth["hip_x"] = -cx  # the common contact point of both feet at the origin
    truth["hip_y"] = -cy
    weight = params.robot.total_mass * params.robot.g
    truth["load_outer_n"] = 0.5 * weight
    truth["load_inner_n"] = 0.5 * weight
    truth["contact_outer"] = 1
    truth["contact_inner"] = 1
    truth["stance"] = 1  # C-2.2.1: calibration takes the inner leg as stance
    truth["hip_torque_nm"] = hip_torque
    truth["ankle_outer_torque_nm"] = commands["ankle_outer_torque_cmd_nm"]
    truth["ankle_inner_torque_nm"] = commands["ankle_inner_torque_cmd_nm"]
    return EncoderCalibrationRun(truth, commands, phases)
