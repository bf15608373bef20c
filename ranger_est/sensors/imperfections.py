"""True sensor imperfections: what only the simulated hardware knows.

Turn-on offsets, bias random walk, gain errors, noise, misalignment, backlash, cable compliance,
contact-sensor response (:class:`HardwareImperfections` and the ``*Imperfections`` records).
Only the sensor suite reads them; no estimator may. Defaults cite their source as in
:mod:`.nominal`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from ..model.parameters import TABLE1_ROBOT
from .field_checks import check, check_non_negative, check_positive, finite
from .nominal import G_STANDARD

# --------------------------------------------------------------------------------------------
# True imperfections (only the simulated hardware knows them)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GyroImperfections:
    """True imperfections of one rate gyro.

    Measured rate (model convention) ``(1 + gain_error) * omega + bias(t) + noise(t)
    + cross_axis_sensitivity * omega_out_of_plane(t)``, with ``bias(t)`` a random walk started
    at the turn-on offset. The defaults are those of the outer gyro; the inner gyro's noise and
    random walk are larger. Both derived from Tables 3 and 4 (``docs/sensors.md``,
    :func:`ranger_est.sensors.gyro_noise.derive_gyro_noise`).

    Attributes
    ----------
    noise_density_rad_s_rthz : float
        White rate noise, one-sided density, (rad/s)/sqrt(Hz); a raw sample at loop rate f_s has
        standard deviation ``density * sqrt(f_s / 2)`` (derived from Table 4's theta_dot bounds;
        0.041 deg/s/sqrt(Hz), the datasheet figure of the ADXRS150 class is 0.05).
    bias_random_walk_rad_s_rts : float
        Bias random walk, (rad/s)/sqrt(s): the bias changes by this times sqrt(t) (1 sigma)
        after t seconds (derived from Table 3's mean drift of theta).
    turn_on_offset_std_rad_s : float
        Spread of the bias at power-on, rad/s, drawn once per trial; calibration at rest removes
        it (assumption: of the order of the later robot's hand-measured biases, -0.0086 and
        -0.021 rad/s, facts).
    gain_error_std : float
        Spread of the relative sensitivity error, drawn once per trial (assumption: 2 %).
    cross_axis_sensitivity : float
        Pick-up of out-of-plane rotation (see :class:`OutOfPlaneMotion`), rad/s per rad/s
        (option, off: 0).
    """

    noise_density_rad_s_rthz: float = 7.12e-4
    bias_random_walk_rad_s_rts: float = 1.28e-3
    turn_on_offset_std_rad_s: float = 0.02
    gain_error_std: float = 0.02
    cross_axis_sensitivity: float = 0.0

    def __post_init__(self) -> None:
        check_non_negative(self, *(f.name for f in fields(self)))


#: Inner gyro defaults: noisier (Table 4's phi_dot bounds) and wandering more (Table 3's phi).
INNER_GYRO_IMPERFECTIONS = GyroImperfections(
    noise_density_rad_s_rthz=2.27e-3, bias_random_walk_rad_s_rts=1.66e-3
)


@dataclass(frozen=True)
class AccelerometerImperfections:
    """True imperfections of the accelerometer (both axes share them; draws are per axis).

    Attributes
    ----------
    noise_density_m_s2_rthz : float
        White noise, one-sided density, (m/s^2)/sqrt(Hz) (assumption: 110 ug/sqrt(Hz) of the
        ADXL203 class).
    bias_random_walk_m_s2_rts : float
        Bias random walk, (m/s^2)/sqrt(s) (assumption: 1e-4, a slow thermal wander).
    turn_on_offset_std_m_s2 : float
        Spread of the 0 g offset per trial, m/s^2 (assumption: 10 mg); the calibration of C-1.1.1
        at a known orientation removes it.
    gain_error_std : float
        Spread of the relative sensitivity error per trial (assumption: 1 %).
    misalignment_rad : float
        Rotation of the sensing axes from the leg axis in the sagittal plane, CCW +, rad
        (assumption: 0.01 rad mounting error of the controller board).
    """

    noise_density_m_s2_rthz: float = 110e-6 * G_STANDARD
    bias_random_walk_m_s2_rts: float = 1e-4
    turn_on_offset_std_m_s2: float = 0.1
    gain_error_std: float = 0.01
    misalignment_rad: float = 0.01

    def __post_init__(self) -> None:
        check_non_negative(self, "noise_density_m_s2_rthz", "bias_random_walk_m_s2_rts",
                            "turn_on_offset_std_m_s2", "gain_error_std")
        check(self, "misalignment_rad",
               finite(self.misalignment_rad) and abs(self.misalignment_rad) < 0.5, "|.| < 0.5 rad")


@dataclass(frozen=True)
class EncoderImperfections:
    """True mechanics between a joint and its encoder, and the encoder's own edge errors.

    The motor-side angle (joint units) is ``q + compliance * torque + s`` where ``s`` is the
    gearbox play: within [-backlash/2, +backlash/2], pressed to ``sign(torque_cmd) *
    backlash/2`` while the commanded torque magnitude exceeds ``engage_torque_nm``, and dragged
    along by the joint (a play operator) otherwise.

    Attributes
    ----------
    backlash_rad : float
        Full gearbox backlash referred to the joint, rad (assumption: 1 deg, typical of a small
        planetary gearhead; the paper measures it, C-3.1, but gives no value).
    compliance_rad_per_nm : float
        Cable stretch: motor-side minus joint angle per N m of joint torque, rad/(N m)
        (C-2.2.3: ``Corrected = Encoder - stiffness * torque``; ankles: assumption 0.03; hip: 0,
        no cable).
    engage_torque_nm : float
        Commanded torque magnitude above which the gears are pressed to one side, N m (0: any
        non-zero command, the firmware's own rule, C-2.2.1).
    edge_error_std_counts : float
        Spread of the positions of the four quadrature edges of a line, counts, drawn per
        trial (assumption: 0.1 count, typical quadrature phase error); makes rates from the time
        between single edges noisy.
    """

    backlash_rad: float = math.radians(1.0)
    compliance_rad_per_nm: float = 0.0
    engage_torque_nm: float = 0.0
    edge_error_std_counts: float = 0.1

    def __post_init__(self) -> None:
        check_non_negative(self, *(f.name for f in fields(self)))
        check(self, "edge_error_std_counts", self.edge_error_std_counts < 0.2,
               "below 0.2 count (edges must stay ordered)")


#: Ankle encoders: the hip's gearhead backlash plus the cable stretch of C-3.1.
ANKLE_ENCODER_IMPERFECTIONS = EncoderImperfections(compliance_rad_per_nm=0.03)


@dataclass(frozen=True)
class ContactImperfections:
    """True response of one leg pair's optical foot-deflection sensors, summed over the pair.

    Raw = ``unloaded_raw + (loaded_raw - unloaded_raw) * load / reference_load_n`` (times
    ``heel_corner_gain`` when the foot touches on its heel corner) plus noise, rounded.

    Attributes
    ----------
    unloaded_raw : float
        Pair sum in swing, sensor units (facts: about 700; read as the pair sum, the only reading
        consistent with the 850 threshold).
    loaded_raw : float
        Pair sum carrying the whole robot, sensor units (facts: about 7000 in stance).
    reference_load_n : float
        Load at which ``loaded_raw`` is read: the robot's weight, N (Table 1 masses x g).
    heel_corner_gain : float
        Relative deflection per load when the foot rests on its heel corner rather than its arc
        (assumption: 0.5; facts: detection is most reliable with the foot horizontal).
    noise_std_raw : float
        White noise per sample, sensor units (assumption).
    raw_max : float
        Saturation of the pair sum, sensor units (assumption: two 12-bit readings, 2 x 4095).
    """

    unloaded_raw: float = 700.0
    loaded_raw: float = 7000.0
    reference_load_n: float = TABLE1_ROBOT.total_mass * TABLE1_ROBOT.g
    heel_corner_gain: float = 0.5
    noise_std_raw: float = 20.0
    raw_max: float = 8190.0

    def __post_init__(self) -> None:
        check_non_negative(self, "unloaded_raw", "heel_corner_gain", "noise_std_raw")
        check_positive(self, "reference_load_n", "raw_max")
        check(self, "loaded_raw", finite(self.loaded_raw) and self.loaded_raw > self.unloaded_raw,
               f"above unloaded_raw = {self.unloaded_raw}")


@dataclass(frozen=True)
class OutOfPlaneMotion:
    """Out-of-plane rotation of the robot (handling, roll), seen by the gyros' cross-axis pick-up.

    A first-order Gauss-Markov rate process shared by both gyros (option, off by default; C-4
    names operator handling as the source of out-of-plane rotations).

    Attributes
    ----------
    rate_std_rad_s : float
        Stationary standard deviation of the out-of-plane rate, rad/s.
    correlation_time_s : float
        Its correlation time, s (assumption: 0.5 s).
    """

    rate_std_rad_s: float = 0.0
    correlation_time_s: float = 0.5

    def __post_init__(self) -> None:
        check_non_negative(self, "rate_std_rad_s")
        check_positive(self, "correlation_time_s")


@dataclass(frozen=True)
class HardwareImperfections:
    """Everything the simulated hardware does that the nominal constants do not say."""

    gyro_outer: GyroImperfections = GyroImperfections()
    gyro_inner: GyroImperfections = INNER_GYRO_IMPERFECTIONS
    accelerometer: AccelerometerImperfections = AccelerometerImperfections()
    hip_encoder: EncoderImperfections = EncoderImperfections()
    ankle_outer_encoder: EncoderImperfections = ANKLE_ENCODER_IMPERFECTIONS
    ankle_inner_encoder: EncoderImperfections = ANKLE_ENCODER_IMPERFECTIONS
    contact_outer: ContactImperfections = ContactImperfections()
    contact_inner: ContactImperfections = ContactImperfections()
    out_of_plane: OutOfPlaneMotion = OutOfPlaneMotion()

    @classmethod
    def ideal(cls) -> HardwareImperfections:
        """No noise, offsets, gain errors, misalignment, backlash, stretch or edge errors.

        Readings are then exact up to ADC quantization and encoder resolution; contact sensors
        keep their load response without noise.
        """
        gyro = GyroImperfections(0.0, 0.0, 0.0, 0.0, 0.0)
        encoder = EncoderImperfections(0.0, 0.0, 0.0, 0.0)
        contact = ContactImperfections(noise_std_raw=0.0)
        return cls(
            gyro_outer=gyro,
            gyro_inner=gyro,
            accelerometer=AccelerometerImperfections(0.0, 0.0, 0.0, 0.0, 0.0),
            hip_encoder=encoder,
            ankle_outer_encoder=encoder,
            ankle_inner_encoder=encoder,
            contact_outer=contact,
            contact_inner=contact,
            out_of_plane=OutOfPlaneMotion(),
        )
