"""Sensor parameters: what the firmware knows (nominal) apart from what the hardware does (true).

Two kinds of record, kept apart on purpose:

* **Nominal constants** (:class:`NominalConstants` and the ``*Nominal`` records): datasheet
  transduction gains, nominal zero codes, counts per radian, firmware filter and threshold, loop
  rate. An estimator may know these, and converts raw frames with them (plus its own calibration
  at rest) through the conversion helpers of each sensor module.
* **True imperfections** (:class:`HardwareImperfections` and the ``*Imperfections`` records):
  turn-on offsets, bias random walk, gain errors, noise, misalignment, backlash, cable compliance,
  contact-sensor response. Only the sensor suite reads them; no estimator may.

The nominal records live in :mod:`.nominal`, the true ones in :mod:`.imperfections`; this module
holds the suite's record of both (:class:`SensorSuiteParameters`) and is the name logs give every
sensor record (``"ranger_est.sensors.parameters.GyroImperfections"``), as they always have.

Every default cites its source: the paper (section or table), the hardware facts sheet
(``ranger-hardware-facts.md``, "facts"), the derivation in ``docs/sensors.md`` (Tables 3 and 4),
or a stated assumption. Units are in the field names or the docstrings. Change values with
:func:`dataclasses.replace`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from .imperfections import (
    ANKLE_ENCODER_IMPERFECTIONS,
    INNER_GYRO_IMPERFECTIONS,
    AccelerometerImperfections,
    ContactImperfections,
    EncoderImperfections,
    GyroImperfections,
    HardwareImperfections,
    OutOfPlaneMotion,
)
from .nominal import (
    G_STANDARD,
    AccelerometerNominal,
    AdcNominal,
    ContactNominal,
    EncoderNominal,
    FirmwareFilterNominal,
    GyroNominal,
    HipDriveNominal,
    NominalConstants,
    SamplingNominal,
)

__all__ = [
    "ANKLE_ENCODER_IMPERFECTIONS",
    "G_STANDARD",
    "INNER_GYRO_IMPERFECTIONS",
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
    "SensorSuiteParameters",
]


@dataclass(frozen=True)
class SensorSuiteParameters:
    """All sensor parameters: ``nominal`` (what estimators may use) and ``hardware`` (the truth).

    Estimators receive the whole record through ``EstimatorContext.sensors`` and must read only
    ``.nominal``.
    """

    nominal: NominalConstants = field(default_factory=NominalConstants)
    hardware: HardwareImperfections = field(default_factory=HardwareImperfections)

    @classmethod
    def ideal(cls, nominal: NominalConstants | None = None) -> SensorSuiteParameters:
        """Nominal constants with :meth:`HardwareImperfections.ideal` hardware."""
        return cls(nominal or NominalConstants(), HardwareImperfections.ideal())

    def with_x_axis(self, enabled: bool = True) -> SensorSuiteParameters:
        """The same suite with the optional accelerometer X axis switched on (or off)."""
        accel = replace(self.nominal.accelerometer, x_axis_enabled=enabled)
        return replace(self, nominal=replace(self.nominal, accelerometer=accel))


# The records' name in logs and pickles (module docstring).
for _record in (AccelerometerImperfections, ContactImperfections, EncoderImperfections,
                GyroImperfections, HardwareImperfections, OutOfPlaneMotion, AccelerometerNominal,
                AdcNominal, ContactNominal, EncoderNominal, FirmwareFilterNominal, GyroNominal,
                HipDriveNominal, NominalConstants, SamplingNominal):
    _record.__module__ = __name__
del _record
