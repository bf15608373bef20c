"""Sensor models of the Cornell Ranger and the suite that turns truth into raw frames.

One module per sensor (:mod:`.gyro`, :mod:`.accelerometer`, :mod:`.encoder`, :mod:`.contact`),
each with its forward model and the nominal conversion an estimator uses; the firmware filters
(:mod:`.filters`); the parameters, split into nominal constants (:mod:`.nominal`) and true
imperfections (:mod:`.imperfections`), both held by the suite's record (:mod:`.parameters`), the
gyro's derived from the paper's Tables 3 and 4 (:mod:`.gyro_noise`); and the suite
(:mod:`.suite`). Looks at no estimate.
"""

from .accelerometer import accel_codes_to_specific_force, small_tilt_sensitivity, specific_force
from .encoder import counts_to_rad, rate_counts_to_rad_s, unwrap_counts
from .gyro import gyro_codes_to_rate_rad_s
from .parameters import (
    AccelerometerImperfections,
    AccelerometerNominal,
    AdcNominal,
    ContactImperfections,
    ContactNominal,
    EncoderImperfections,
    EncoderNominal,
    FirmwareFilterNominal,
    GyroImperfections,
    GyroNominal,
    HardwareImperfections,
    HipDriveNominal,
    NominalConstants,
    OutOfPlaneMotion,
    SamplingNominal,
    SensorSuiteParameters,
)
from .suite import (
    COMMAND_DTYPE,
    COMMAND_DTYPE_WITH_BACKLASH,
    EXTERNAL_BACKLASH_FIELD,
    TRUTH_FIELDS_READ,
    SensorRealization,
    SensorRun,
    SensorStream,
    SensorSuite,
    commands_from_truth,
    empty_commands,
    hip_pwm_from_torque,
)

__all__ = [
    "COMMAND_DTYPE",
    "COMMAND_DTYPE_WITH_BACKLASH",
    "EXTERNAL_BACKLASH_FIELD",
    "TRUTH_FIELDS_READ",
    "AccelerometerImperfections",
    "AccelerometerNominal",
    "AdcNominal",
    "ContactImperfections",
    "ContactNominal",
    "EncoderImperfections",
    "EncoderNominal",
    "FirmwareFilterNominal",
    "GyroImperfections",
    "GyroNominal",
    "HardwareImperfections",
    "HipDriveNominal",
    "NominalConstants",
    "OutOfPlaneMotion",
    "SamplingNominal",
    "SensorRealization",
    "SensorRun",
    "SensorStream",
    "SensorSuite",
    "SensorSuiteParameters",
    "accel_codes_to_specific_force",
    "commands_from_truth",
    "counts_to_rad",
    "empty_commands",
    "gyro_codes_to_rate_rad_s",
    "hip_pwm_from_torque",
    "rate_counts_to_rad_s",
    "small_tilt_sensitivity",
    "specific_force",
    "unwrap_counts",
]
