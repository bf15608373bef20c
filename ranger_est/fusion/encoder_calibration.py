"""The encoder calibration routine of Appendix C-3.1 (``MODECALENCODERS``) as a state machine.

The robot is held with every relative angle at zero (legs parallel, feet retracted to their
stops) while the routine

1. zeroes the counters (``EncoderZero()``: hip ``TMRA0_CNTR = 0``, ankles ``TMRA2_CNTR`` and
   ``TMRB0_CNTR = -25000``) and sets the ends of four 500 ms phases from ``GBL_Elapsed_mS``;
2. **reading phase 1**: hip PWM +75, ankle torques 0.05 N m, which mesh every gear train on one
   side; on its last tick it remembers the hip counter (``GBL_Hip_Backlash = *TMRA0_CNTR``) and
   the ankle angles at low torque (``Angle_Encoder_*_Low``);
3. **reading phase 2**: hip PWM -75 (the other side of the hip backlash), ankle torques 1 N m
   (stretching the cables); on its last tick ``GBL_Hip_Backlash = (GBL_Hip_Backlash -
   *TMRA0_CNTR) >> 1`` (half the backlash, in counts), the hip counter is re-initialised to
   ``-GBL_Hip_Backlash`` (so that the centre of the backlash reads zero), and the cable
   stiffness is the ankle angle at high torque minus the one at low torque;
4. **test phases 1 and 2**: hip PWM +75 then -75, so that the operator can see
   ``CorrectedAngleEncoderHip`` stay at zero (Figure C-9);
5. done: ``Calibrated = 1``, commands off, the firmware returns to standby.

The per-tick logic (:func:`calibration_tick`) is a plain function registered with
:func:`numba.extending.register_jitable`: the legacy estimator's compiled kernel runs it inline
when the frames' ``robot_mode`` is ``cal_encoders``, and :class:`EncoderCalibration` runs the
same function interpreted, one tick at a time, to drive a simulated robot in closed loop.

Counters. The frames carry the hardware counters; the firmware's counter registers are modelled
as ``wrap16(raw + offset)``, and every write of the firmware to a counter register
(``EncoderZero()``, the hip re-initialisation) sets that counter's ``offset``.

Choices where the paper is silent or its code cannot be run as printed (``docs/legacy.md``):

* The measurements are taken on the first tick at or after each phase end, not only when
  ``GBL_Elapsed_mS`` *equals* it: identical at the paper's 1 kHz, and still taken at a loop rate
  whose period does not divide 500 ms.
* The test phases command the hip only; the ankle torques are set to zero there (the printed
  code leaves ``TorqueInner/Outer`` at 1 N m, Figure C-10 shows the torque off after reading
  phase 2).
* Stiffness: the paper takes the difference of the two readings as the stiffness in rad/(N m),
  calling the actual torque step of 0.95 N m "negligible". That is a 5 % bias, so by default the
  difference is divided by the torque step (``literal_stiffness=False``);
  ``literal_stiffness=True`` reproduces the paper's number.
* After the routine is done, it does not restart until ``robot_mode`` leaves ``cal_encoders``
  and enters it again (the firmware leaves the mode itself, ``GBL_Data[RobotMode] =
  MODESTANDBY``; a log keeps whatever mode was recorded).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from ..errors import ParameterError
from ..sensors.encoder import counts_to_rad, wrap_counter
from ..sensors.parameters import NominalConstants

#: Phases of the routine (``C_PHASE``), in order.
PHASE_IDLE, PHASE_START, PHASE_READ_1, PHASE_READ_2, PHASE_TEST_1, PHASE_TEST_2, PHASE_DONE = range(7)
PHASE_NAMES = ("idle", "start", "read_1", "read_2", "test_1", "test_2", "done")

# Integer state (slots of the ``ci`` array).
C_BACKLASH_MEASURED = 0  # the firmware's BacklashMeasured: 0 routine begins, 1 in progress
C_READ_TIME_1 = 1  # read_encoders_time_1, ms
C_READ_TIME_2 = 2  # read_encoders_time_2, ms
C_TEST_TIME_1 = 3  # TestHipEncoderTime1, ms
C_TEST_TIME_2 = 4  # TestHipEncoderTime2, ms
C_HIP_BACKLASH = 5  # GBL_Hip_Backlash, counts (half the backlash once measured)
C_MEASURED_1 = 6  # first reading taken
C_MEASURED_2 = 7  # second reading taken
C_CALIBRATED = 8  # the firmware's Calibrated
C_SPRING_CALIBRATED = 9  # the firmware's SpringCalibrated
C_PHASE = 10  # PHASE_* of the last tick
N_CAL_INT = 11

# Float state (slots of the ``cf`` array).
CF_INNER_LOW = 0  # Angle_Encoder_Inner_Low, rad
CF_OUTER_LOW = 1  # Angle_Encoder_Outer_Low, rad
CF_STIFFNESS_INNER = 2  # GBL_Data[AngleEncoderStiffnessInner], rad/(N m)
CF_STIFFNESS_OUTER = 3  # GBL_Data[AngleEncoderStiffnessOuter], rad/(N m)
CF_PWM_HIP = 4  # GBL_Data[PWMDesiredHip] commanded this tick, PWM counts
CF_TORQUE_INNER = 5  # GBL_Data[TorqueInner] commanded this tick, N m
CF_TORQUE_OUTER = 6  # GBL_Data[TorqueOuter] commanded this tick, N m
N_CAL_FLOAT = 7

# Schedule constants (slots of the packed ``sched`` array).
S_PHASE_MS, S_HIP_PWM, S_TORQUE_LOW, S_TORQUE_HIGH, S_STIFFNESS_DIVISOR = range(5)
N_SCHEDULE = 5

# Counter order in the ``raw``, ``offsets`` and ``initial`` arrays.
HIP, INNER, OUTER = 0, 1, 2


@dataclass(frozen=True)
class EncoderCalibrationSchedule:
    """Commands and timing of the routine.

    Attributes
    ----------
    phase_ms : int
        Length of each of the four phases, ms (C-3.1: ``GBL_Elapsed_mS + 500``).
    hip_pwm : float
        PWM magnitude sent to the hip, PWM counts (C-3.1: ``S16int2FFloat(75)``).
    torque_low_nm : float
        Ankle torque of reading phase 1, N m (C-3.1: ``IEEE2FFloat(.05)``).
    torque_high_nm : float
        Ankle torque of reading phase 2, N m (C-3.1: ``S16int2FFloat(1)``).
    literal_stiffness : bool
        True: stiffness = high reading minus low reading, as printed (5 % low, the 0.95 N m step
        read as 1 N m); False (default): that difference divided by the torque step.
    """

    phase_ms: int = 500
    hip_pwm: float = 75.0
    torque_low_nm: float = 0.05
    torque_high_nm: float = 1.0
    literal_stiffness: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.phase_ms, int) and self.phase_ms > 0):
            raise ParameterError(f"EncoderCalibrationSchedule.phase_ms must be a positive int, got {self.phase_ms!r}")
        if not (np.isfinite(self.hip_pwm) and self.hip_pwm > 0):
            raise ParameterError(f"EncoderCalibrationSchedule.hip_pwm must be > 0, got {self.hip_pwm!r}")
        if not (np.isfinite(self.torque_low_nm) and np.isfinite(self.torque_high_nm)
                and 0.0 <= self.torque_low_nm < self.torque_high_nm):
            raise ParameterError(
                "EncoderCalibrationSchedule needs 0 <= torque_low_nm < torque_high_nm, got "
                f"{self.torque_low_nm!r}, {self.torque_high_nm!r}"
            )

    def packed(self) -> np.ndarray:
        """The schedule as the float array :func:`calibration_tick` reads."""
        out = np.empty(N_SCHEDULE)
        out[S_PHASE_MS] = self.phase_ms
        out[S_HIP_PWM] = self.hip_pwm
        out[S_TORQUE_LOW] = self.torque_low_nm
        out[S_TORQUE_HIGH] = self.torque_high_nm
        out[S_STIFFNESS_DIVISOR] = 1.0 if self.literal_stiffness else self.torque_high_nm - self.torque_low_nm
        return out


@register_jitable
def calibration_restart(ci, cf):
    """Entering ``MODECALENCODERS``: the next tick begins the routine (``BacklashMeasured = 0``).

    The measured backlash and stiffnesses are kept until the routine replaces them.
    """
    ci[C_BACKLASH_MEASURED] = 0
    ci[C_MEASURED_1] = 0
    ci[C_MEASURED_2] = 0
    ci[C_PHASE] = PHASE_IDLE


@register_jitable
def _command(cf, pwm, torque_inner, torque_outer):
    cf[CF_PWM_HIP] = pwm
    cf[CF_TORQUE_INNER] = torque_inner
    cf[CF_TORQUE_OUTER] = torque_outer


@register_jitable
def calibration_tick(t_ms, raw, offsets, initial, bits, angle_encoder_inner, angle_encoder_outer,
                     ci, cf, sched):
    """One tick of ``case MODECALENCODERS`` (after ``ReadSensors()``); returns the phase.

    Parameters
    ----------
    t_ms : int
        ``GBL_Elapsed_mS``.
    raw : (3,) int64 array
        Hardware counters this tick (hip, inner ankle, outer ankle).
    offsets : (3,) int64 array
        Firmware counter offsets (firmware counter = ``wrap16(raw + offset)``); written by
        ``EncoderZero()`` and the hip re-initialisation.
    initial : (3,) int64 array
        Values ``EncoderZero()`` writes (0, -25000, -25000).
    bits : int
        Counter width.
    angle_encoder_inner, angle_encoder_outer : float
        ``GBL_Data[AngleEncoderInner/Outer]`` read this tick, rad.
    ci, cf : int64 and float arrays
        Routine state (``C_*`` and ``CF_*`` slots); the commands of this tick are left in
        ``cf[CF_PWM_HIP]``, ``cf[CF_TORQUE_INNER]``, ``cf[CF_TORQUE_OUTER]``.
    sched : float array
        :meth:`EncoderCalibrationSchedule.packed`.
    """
    pwm = sched[S_HIP_PWM]
    low = sched[S_TORQUE_LOW]
    high = sched[S_TORQUE_HIGH]
    if ci[C_PHASE] == PHASE_DONE:
        _command(cf, 0.0, 0.0, 0.0)
        return PHASE_DONE
    if ci[C_BACKLASH_MEASURED] == 0:
        # case 0: EncoderZero() and the phase ends; no command is written this tick.
        for j in range(3):
            offsets[j] = initial[j] - raw[j]
        phase = int(sched[S_PHASE_MS])
        ci[C_READ_TIME_1] = t_ms + phase
        ci[C_READ_TIME_2] = ci[C_READ_TIME_1] + phase
        ci[C_TEST_TIME_1] = ci[C_READ_TIME_2] + phase
        ci[C_TEST_TIME_2] = ci[C_TEST_TIME_1] + phase
        ci[C_BACKLASH_MEASURED] = 1
        ci[C_MEASURED_1] = 0
        ci[C_MEASURED_2] = 0
        ci[C_PHASE] = PHASE_START
        _command(cf, 0.0, 0.0, 0.0)
        return PHASE_START
    hip_counter = wrap_counter(raw[HIP] + offsets[HIP], bits)
    if t_ms < ci[C_READ_TIME_1]:
        _command(cf, pwm, low, low)
        ci[C_PHASE] = PHASE_READ_1
    elif ci[C_MEASURED_1] == 0:
        # reading phase 1 almost over: keep the gears meshed and remember this side.
        _command(cf, pwm, low, low)
        ci[C_HIP_BACKLASH] = hip_counter
        cf[CF_INNER_LOW] = angle_encoder_inner
        cf[CF_OUTER_LOW] = angle_encoder_outer
        ci[C_MEASURED_1] = 1
        ci[C_PHASE] = PHASE_READ_1
    elif t_ms < ci[C_READ_TIME_2]:
        _command(cf, -pwm, high, high)
        ci[C_PHASE] = PHASE_READ_2
    elif ci[C_MEASURED_2] == 0:
        # reading phase 2 almost over: the other side of the backlash, and the stretched cables.
        _command(cf, -pwm, high, high)
        backlash = ci[C_HIP_BACKLASH] - hip_counter
        backlash = backlash >> 1  # divide by two (arithmetic shift, as the firmware)
        ci[C_HIP_BACKLASH] = backlash
        offsets[HIP] = -backlash - raw[HIP]  # *TMRA0_CNTR = -GBL_Hip_Backlash
        divisor = sched[S_STIFFNESS_DIVISOR]
        cf[CF_STIFFNESS_INNER] = (angle_encoder_inner - cf[CF_INNER_LOW]) / divisor
        cf[CF_STIFFNESS_OUTER] = (angle_encoder_outer - cf[CF_OUTER_LOW]) / divisor
        ci[C_MEASURED_2] = 1
        ci[C_PHASE] = PHASE_READ_2
    elif t_ms < ci[C_TEST_TIME_1]:
        _command(cf, pwm, 0.0, 0.0)
        ci[C_PHASE] = PHASE_TEST_1
    elif t_ms < ci[C_TEST_TIME_2]:
        _command(cf, -pwm, 0.0, 0.0)
        ci[C_PHASE] = PHASE_TEST_2
    else:
        # almost done: BacklashMeasured = 0, Calibrated = 1, SpringCalibrated = 0.
        _command(cf, 0.0, 0.0, 0.0)
        ci[C_BACKLASH_MEASURED] = 0
        ci[C_CALIBRATED] = 1
        ci[C_SPRING_CALIBRATED] = 0
        ci[C_PHASE] = PHASE_DONE
    return ci[C_PHASE]


class CalibrationCommand(NamedTuple):
    """What the routine commands on one tick.

    Attributes
    ----------
    phase : str
        One of :data:`PHASE_NAMES`.
    hip_pwm : float
        ``PWMDesiredHip``, PWM counts (signed).
    torque_inner_nm, torque_outer_nm : float
        ``TorqueInner``, ``TorqueOuter``, N m.
    """

    phase: str
    hip_pwm: float
    torque_inner_nm: float
    torque_outer_nm: float


class EncoderCalibrationResult(NamedTuple):
    """What the routine has measured so far.

    Attributes
    ----------
    calibrated : bool
        The routine has run to its end (``Calibrated``).
    hip_backlash_counts : int
        ``GBL_Hip_Backlash``: half the hip gearbox backlash, encoder counts.
    hip_half_backlash_rad : float
        The same in joint radians (nominal counts per radian).
    stiffness_inner_rad_per_nm, stiffness_outer_rad_per_nm : float
        ``AngleEncoderStiffnessInner/Outer``: cable compliance, rad/(N m).
    counter_offsets : tuple of int
        Firmware counter minus hardware counter, (hip, inner ankle, outer ankle).
    """

    calibrated: bool
    hip_backlash_counts: int
    hip_half_backlash_rad: float
    stiffness_inner_rad_per_nm: float
    stiffness_outer_rad_per_nm: float
    counter_offsets: tuple[int, int, int]


def initial_counts(nominal: NominalConstants) -> np.ndarray:
    """The values ``EncoderZero()`` writes: (hip, inner ankle, outer ankle), int64."""
    return np.array([nominal.hip_encoder.initial_counts, nominal.ankle_encoder.initial_counts,
                     nominal.ankle_encoder.initial_counts], dtype=np.int64)


class EncoderCalibration:
    """The C-3.1 routine on its own, one tick at a time (closed-loop simulation and tests).

    Feed it the hardware counters of each tick from the first tick in ``cal_encoders``; it
    returns the commands to send (they take effect on the next tick) and accumulates
    :attr:`result`. The legacy estimator runs the same :func:`calibration_tick` inside its
    kernel.

    Parameters
    ----------
    nominal : NominalConstants
        Counter width, initial values and counts per radian (the firmware's constants).
    schedule : EncoderCalibrationSchedule
    """

    def __init__(self, nominal: NominalConstants | None = None,
                 schedule: EncoderCalibrationSchedule | None = None) -> None:
        self.nominal = nominal or NominalConstants()
        self.schedule = schedule or EncoderCalibrationSchedule()
        self._sched = self.schedule.packed()
        self._initial = initial_counts(self.nominal)
        self._bits = self.nominal.hip_encoder.counter_bits
        self.reset()

    def reset(self) -> None:
        """Forget everything: the next :meth:`step` begins the routine."""
        self._ci = np.zeros(N_CAL_INT, dtype=np.int64)
        self._cf = np.zeros(N_CAL_FLOAT)
        self._offsets = np.zeros(3, dtype=np.int64)
        calibration_restart(self._ci, self._cf)

    def firmware_counters(self, hip_counts, ankle_inner_counts, ankle_outer_counts) -> np.ndarray:
        """The firmware's counter registers for given hardware counters (hip, inner, outer)."""
        raw = np.array([hip_counts, ankle_inner_counts, ankle_outer_counts], dtype=np.int64)
        return np.array([wrap_counter(int(r + o), self._bits) for r, o in zip(raw, self._offsets, strict=True)],
                        dtype=np.int64)

    def step(self, t_ms: int, hip_counts, ankle_inner_counts, ankle_outer_counts) -> CalibrationCommand:
        """One tick: hardware counters in, this tick's commands out.

        Parameters
        ----------
        t_ms : int
            Robot clock, ms.
        hip_counts, ankle_inner_counts, ankle_outer_counts : int or float
            Hardware counters of the frame (``hip_counts``, ``ankle_inner_counts``,
            ``ankle_outer_counts``).
        """
        raw = np.array([hip_counts, ankle_inner_counts, ankle_outer_counts], dtype=np.int64)
        fw = self.firmware_counters(*raw)
        ankle = self.nominal.ankle_encoder
        phase = calibration_tick(int(t_ms), raw, self._offsets, self._initial, self._bits,
                                 float(counts_to_rad(fw[INNER], ankle)), float(counts_to_rad(fw[OUTER], ankle)),
                                 self._ci, self._cf, self._sched)
        cf = self._cf
        return CalibrationCommand(PHASE_NAMES[int(phase)], float(cf[CF_PWM_HIP]),
                                  float(cf[CF_TORQUE_INNER]), float(cf[CF_TORQUE_OUTER]))

    @property
    def result(self) -> EncoderCalibrationResult:
        """The measurements so far (backlash, stiffnesses, counter offsets)."""
        half = int(self._ci[C_HIP_BACKLASH]) if self._ci[C_MEASURED_2] else 0
        return EncoderCalibrationResult(
            calibrated=bool(self._ci[C_CALIBRATED]),
            hip_backlash_counts=half,
            hip_half_backlash_rad=half / self.nominal.hip_encoder.counts_per_rad,
            stiffness_inner_rad_per_nm=float(self._cf[CF_STIFFNESS_INNER]),
            stiffness_outer_rad_per_nm=float(self._cf[CF_STIFFNESS_OUTER]),
            counter_offsets=tuple(int(o) for o in self._offsets),
        )
