"""Nominal sensor constants: what the firmware knows, and so what an estimator may know.

Datasheet transduction gains, nominal zero codes, counts per radian, the firmware filter and
threshold, the sampling and the loop rate (:class:`NominalConstants` and the ``*Nominal``
records). An estimator converts raw frames with them (plus its own calibration at rest) through
the conversion helpers of each sensor module. The true imperfections are in
:mod:`.imperfections`; :mod:`.parameters` holds the suite's record of both.

Every default cites its source: the paper (section or table), the hardware facts sheet
(``ranger-hardware-facts.md``, "facts"), the derivation in ``docs/sensors.md`` (Tables 3 and 4),
or a stated assumption. Units are in the field names or the docstrings. Change values with
:func:`dataclasses.replace`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..errors import ParameterError
from ..model.parameters import TABLE1_ROBOT
from .field_checks import check, check_non_negative, check_positive, check_sign, finite

#: Standard gravity, m/s^2 per g: the unit "g" of datasheet figures (CGPM 1901). Not the model's
#: local gravity ``RobotParameters.g`` = 9.81 m/s^2 (Table 1), which the accelerometer measures.
G_STANDARD = 9.80665


# --------------------------------------------------------------------------------------------
# Nominal constants (known to the firmware and to estimators)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AdcNominal:
    """The robot controller's analog-to-digital converter (gyros and accelerometer).

    Attributes
    ----------
    bits : int
        Resolution, bits (assumption: the 12-bit ADC of the DSP controller whose registers the
        paper names, ``*ADCB_ADRSLT7``, C-2.2.2). Codes run 0 .. 2**bits - 1.
    full_scale_v : float
        Input voltage of the top of the range, V (assumption: 3.3 V reference).
    """

    bits: int = 12
    full_scale_v: float = 3.3

    def __post_init__(self) -> None:
        check(self, "bits", isinstance(self.bits, int) and 1 <= self.bits <= 24, "an int in 1..24")
        check_positive(self, "full_scale_v")

    @property
    def lsb_v(self) -> float:
        """Volts per code."""
        return self.full_scale_v / 2**self.bits

    @property
    def max_code(self) -> int:
        """Largest code, 2**bits - 1."""
        return 2**self.bits - 1


@dataclass(frozen=True)
class FirmwareFilterNominal:
    """Digital low-pass filters of the firmware, run at the loop rate.

    Attributes
    ----------
    order : int
        Butterworth order (facts: second-order Butterworth smoothing).
    gyro_cutoff_hz : float
        Gyro filter cut-off, Hz (facts: 20 Hz for joint sensors, angles and rates).
    accelerometer_cutoff_hz : float
        Accelerometer filter cut-off, Hz (assumption: the joint-sensor value of the facts, 20 Hz).
    contact_cutoff_hz : float
        Foot-contact filter cut-off, Hz (facts: 10 Hz for foot-contact sensors).
    """

    order: int = 2
    gyro_cutoff_hz: float = 20.0
    accelerometer_cutoff_hz: float = 20.0
    contact_cutoff_hz: float = 10.0

    def __post_init__(self) -> None:
        check(self, "order", isinstance(self.order, int) and 1 <= self.order <= 8, "an int in 1..8")
        check_positive(self, "gyro_cutoff_hz", "accelerometer_cutoff_hz", "contact_cutoff_hz")


@dataclass(frozen=True)
class GyroNominal:
    """Datasheet constants of the rate gyros (both units are the same part).

    Output voltage at the ADC input: ``V = zero_v + mounting_sign * sensitivity * omega`` with
    ``omega`` the leg's in-plane rate in the model convention (CCW +). The nominal conversion is
    :func:`ranger_est.sensors.gyro.gyro_codes_to_rate_rad_s`.

    Attributes
    ----------
    adc : AdcNominal
        Converter the gyros are read through.
    zero_v : float
        Nominal null (zero-rate) voltage at the ADC input, V (assumption: a ratiometric MEMS gyro
        of the ADXRS150 class nulls at mid-supply, 2.5 V of 5 V, scaled by 3.3/5 to the ADC input:
        1.65 V, i.e. mid-scale).
    sensitivity_v_per_rad_s : float
        Nominal transduction constant at the ADC input, V/(rad/s) (assumption: 12.5 mV/(deg/s)
        datasheet sensitivity of the ADXRS150 class, times 3.3/5).
    range_rad_s : float
        Measurement range; the sensor saturates beyond it, rad/s (assumption: +-150 deg/s).
    mounting_sign : int
        -1: the output voltage rises as the leg moves back (clockwise in the model's view), the
        sign of the legacy AngleRateGyro* with a positive GyroGain (C-2.1.2). The conversion
        helper undoes it and returns model-convention (CCW +) rates.
    """

    adc: AdcNominal = AdcNominal()
    zero_v: float = 1.65
    sensitivity_v_per_rad_s: float = 0.0125 * (3.3 / 5.0) * 180.0 / math.pi
    range_rad_s: float = math.radians(150.0)
    mounting_sign: int = -1

    def __post_init__(self) -> None:
        check(self, "zero_v", finite(self.zero_v) and 0.0 < self.zero_v < self.adc.full_scale_v,
               f"inside the ADC range (0, {self.adc.full_scale_v}) V")
        check_positive(self, "sensitivity_v_per_rad_s", "range_rad_s")
        check_sign(self, "mounting_sign")

    @property
    def zero_code(self) -> float:
        """Nominal zero-rate code, ADC code (2048.0 for the defaults)."""
        return self.zero_v / self.adc.lsb_v

    @property
    def codes_per_rad_s(self) -> float:
        """Nominal transduction in codes per rad/s (about 587 for the defaults)."""
        return self.sensitivity_v_per_rad_s / self.adc.lsb_v


@dataclass(frozen=True)
class AccelerometerNominal:
    """Datasheet and mounting constants of the accelerometer on the outer legs (C-1.1.1, C-1.2).

    The Z axis points along the outer legs from foot to hip; the optional X axis is across the
    legs in the sagittal plane, pointing in the walking direction (+x) when the legs are upright.
    Reading = specific force (acceleration minus gravity) along the axis; at rest upright Z reads
    +g. Voltage ``V = zero_v + sensitivity * f``. Conversion helper:
    :func:`ranger_est.sensors.accelerometer.accel_codes_to_specific_force`.

    Attributes
    ----------
    adc : AdcNominal
    zero_v : float
        Nominal 0 g voltage at the ADC input, V (assumption: ratiometric part, mid-scale).
    sensitivity_v_per_m_s2 : float
        Nominal transduction at the ADC input, V/(m/s^2) (assumption: 1000 mV/g of a +-1.7 g
        ADXL203-class part at 5 V, times 3.3/5).
    range_m_s2 : float
        Measurement range, m/s^2 (assumption: +-1.7 g); the sensor saturates beyond it.
    distance_from_foot_m : float
        Mounting point on the outer-leg axis, measured from the foot end, m (assumption: the
        robot controller sits on the outer legs, C-1.2, about 0.3 m below the hip).
    leg_length_m : float
        Foot-contact-to-hip length of the outer legs, m: the pendulum model's ``l``
        (``RobotParameters.l``, paper Table 1: 1 m), not ``WalkerGeometry.leg_length_m`` (hip to
        ankle joint, 0.96 m).
    gravity_m_s2 : float
        Local gravitational acceleration, m/s^2: the model's ``g`` (``RobotParameters.g``, paper
        Table 1: 9.81), not the datasheet unit :data:`G_STANDARD`.
    x_axis_enabled : bool
        Whether the optional second axis exists (hardware option; off: the paper's robot has
        only the Z accelerometer). When off, the X fields of the frames are NaN.
    """

    adc: AdcNominal = AdcNominal()
    zero_v: float = 1.65
    sensitivity_v_per_m_s2: float = 1.0 * (3.3 / 5.0) / G_STANDARD
    range_m_s2: float = 1.7 * G_STANDARD
    distance_from_foot_m: float = 0.7
    leg_length_m: float = TABLE1_ROBOT.l
    gravity_m_s2: float = TABLE1_ROBOT.g
    x_axis_enabled: bool = False

    def __post_init__(self) -> None:
        check(self, "zero_v", finite(self.zero_v) and 0.0 < self.zero_v < self.adc.full_scale_v,
               f"inside the ADC range (0, {self.adc.full_scale_v}) V")
        check_positive(self, "sensitivity_v_per_m_s2", "range_m_s2", "leg_length_m", "gravity_m_s2")
        check(self, "distance_from_foot_m",
               finite(self.distance_from_foot_m) and 0.0 <= self.distance_from_foot_m <= self.leg_length_m,
               f"between 0 and leg_length_m = {self.leg_length_m} m")
        check(self, "x_axis_enabled", isinstance(self.x_axis_enabled, bool), "a bool")

    @property
    def zero_code(self) -> float:
        """Nominal 0 g code, ADC code."""
        return self.zero_v / self.adc.lsb_v

    @property
    def codes_per_m_s2(self) -> float:
        """Nominal transduction in codes per m/s^2 (about 83.5 for the defaults)."""
        return self.sensitivity_v_per_m_s2 / self.adc.lsb_v


@dataclass(frozen=True)
class EncoderNominal:
    """A quadrature encoder on a motor shaft, counted by a 16-bit timer (C-1.1.3, C-3.1).

    Attributes
    ----------
    lines_per_rev : int
        Encoder lines per motor revolution; the quadrature decoder counts 4 edges per line
        (assumption: 500 lines; the paper gives the tick-to-radian gain only in an unreadable
        fixed-point form, C-2.2.1).
    gear_ratio : float
        Motor turns per joint turn (facts: 66 at the hip, 34 at the ankles).
    initial_counts : int
        Counter value written by ``EncoderZero()`` at the zero configuration (C-3.1: hip 0,
        ankles -25000).
    counter_bits : int
        Counter width; it wraps around, signed (C-2.2.1: ``S16int2FFloat(*TMRA0_CNTR)``).
    count_sign : int
        +1: the count rises with the joint angle in the model convention (hip: with phi, i.e.
        AngleEncoderHip, C-2.1.1; ankles: with psi, AngleEncoder*, C-2.1.3; assumption consistent
        with the ankles' -25000 start leaving room to count up).
    timer_resolution_s : float
        Resolution of the timer that stamps encoder edges for the rate, s (assumption: 1 us).
        ``1 / (loop_rate * timer_resolution)`` must be an integer.
    rate_timeout_s : float
        With no edge for this long, the reported rate is zero, s (assumption).
    """

    lines_per_rev: int = 500
    gear_ratio: float = 66.0
    initial_counts: int = 0
    counter_bits: int = 16
    count_sign: int = 1
    timer_resolution_s: float = 1e-6
    rate_timeout_s: float = 0.1

    def __post_init__(self) -> None:
        check(self, "lines_per_rev", isinstance(self.lines_per_rev, int) and self.lines_per_rev > 0,
               "a positive int")
        check_positive(self, "gear_ratio", "timer_resolution_s", "rate_timeout_s")
        check(self, "counter_bits", isinstance(self.counter_bits, int) and 2 <= self.counter_bits <= 32,
               "an int in 2..32")
        half = 2 ** (self.counter_bits - 1)
        check(self, "initial_counts",
               isinstance(self.initial_counts, int) and -half <= self.initial_counts < half,
               f"an int in [{-half}, {half})")
        check_sign(self, "count_sign")

    @property
    def counts_per_rad(self) -> float:
        """Counter counts per radian of the joint (4 * lines * gear / 2 pi)."""
        return 4.0 * self.lines_per_rev * self.gear_ratio / (2.0 * math.pi)


@dataclass(frozen=True)
class ContactNominal:
    """Firmware side of the foot-contact sensors.

    Attributes
    ----------
    threshold_raw : float
        Contact when the filtered pair sum exceeds this, sensor units (facts: 850).
    """

    threshold_raw: float = 850.0

    def __post_init__(self) -> None:
        check_non_negative(self, "threshold_raw")


@dataclass(frozen=True)
class HipDriveNominal:
    """Mapping from commanded hip torque to the hip PWM command, used when only torques are given.

    Attributes
    ----------
    pwm_per_nm : float
        PWM counts per N m of hip torque (assumption: C-3.1 drives the hip with PWM 75 to take
        up the backlash, which must beat the reflected Coulomb friction of about
        0.01 N m x 66 = 0.66 N m (facts); 100 counts per N m puts 75 counts at 0.75 N m).
    pwm_limit : int
        Largest PWM magnitude (assumption: +-1000; the 5 N m limit is 500 counts).
    """

    pwm_per_nm: float = 100.0
    pwm_limit: int = 1000

    def __post_init__(self) -> None:
        check_positive(self, "pwm_per_nm")
        check(self, "pwm_limit", isinstance(self.pwm_limit, int) and self.pwm_limit > 0,
               "a positive int")


@dataclass(frozen=True)
class SamplingNominal:
    """How often the firmware reads each sensor, in loop ticks (1: every tick).

    A sensor read every ``n`` ticks is read at ticks 0, n, 2n, ...; in between, its frame fields
    hold the last reading with their ``fresh`` bits clear (:data:`ranger_est.records.FRESH_BITS`:
    a held value is not a measurement). The firmware filters run every tick on the held reading,
    and a filtered field is new exactly when its raw reading is.

    Attributes
    ----------
    gyro_ticks, accelerometer_ticks, encoder_ticks, contact_ticks : int
        Ticks between two reads of the gyros, the accelerometer axes, the three encoders
        (counters and rates) and the foot-contact sensors. Default 1: every sensor is read in
        each pass of the loop (the firmware's ``ReadSensors()``, C-2.2).
    """

    gyro_ticks: int = 1
    accelerometer_ticks: int = 1
    encoder_ticks: int = 1
    contact_ticks: int = 1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            check(self, f.name, isinstance(value, int) and not isinstance(value, bool) and value >= 1,
                   "an int >= 1")


@dataclass(frozen=True)
class NominalConstants:
    """Everything an estimator is allowed to know about the sensors.

    Attributes
    ----------
    loop_rate_hz : float
        Control/sampling loop rate, Hz (paper era: 1 kHz, ``GBL_Elapsed_mS``; the later firmware
        ran at 500 Hz, facts). One truth record is one tick.
    filters : FirmwareFilterNominal
    gyro : GyroNominal
        Both gyros (outer on the controller, inner near the battery, C-1.2).
    accelerometer : AccelerometerNominal
    hip_encoder : EncoderNominal
    ankle_encoder : EncoderNominal
        Both ankle encoders (outer ``TMRB0``, inner ``TMRA2``).
    contact : ContactNominal
    hip_drive : HipDriveNominal
    sampling : SamplingNominal
        How often each sensor is read (default: every tick).
    """

    loop_rate_hz: float = 1000.0
    filters: FirmwareFilterNominal = FirmwareFilterNominal()
    gyro: GyroNominal = GyroNominal()
    accelerometer: AccelerometerNominal = AccelerometerNominal()
    hip_encoder: EncoderNominal = EncoderNominal()
    ankle_encoder: EncoderNominal = EncoderNominal(gear_ratio=34.0, initial_counts=-25000)
    contact: ContactNominal = ContactNominal()
    hip_drive: HipDriveNominal = HipDriveNominal()
    sampling: SamplingNominal = SamplingNominal()

    def __post_init__(self) -> None:
        check_positive(self, "loop_rate_hz")
        nyquist = self.loop_rate_hz / 2.0
        f = self.filters
        for name in ("gyro_cutoff_hz", "accelerometer_cutoff_hz", "contact_cutoff_hz"):
            if not getattr(f, name) < nyquist:
                raise ParameterError(
                    f"FirmwareFilterNominal.{name} = {getattr(f, name)} Hz must be below the "
                    f"Nyquist rate {nyquist} Hz of loop_rate_hz = {self.loop_rate_hz}"
                )
        for name in ("hip_encoder", "ankle_encoder"):
            ratio = 1.0 / (self.loop_rate_hz * getattr(self, name).timer_resolution_s)
            if abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise ParameterError(
                    f"{name}.timer_resolution_s must divide the loop period 1/{self.loop_rate_hz} s "
                    f"into an integer number of timer ticks, got {ratio:.6g} ticks"
                )

    @property
    def dt_s(self) -> float:
        """Loop period, s."""
        return 1.0 / self.loop_rate_hz
