"""Hardware profiles: which Cornell Ranger a log comes from, and what that robot's readings mean.

The paper's robot (2008) and the later firmware the lab's telemetry comes from (2015) differ in
loop rate, leg length, the zero of the ankle angles and the robot they were measured on; a log
names its robot by profile (``notes.hardware`` of its metadata, ``docs/datasets.md``), an
importer chooses one (``--hardware``), and every estimator reads the profile's nominal
parameters through its :class:`~ranger_est.fusion.base.EstimatorContext`.

============== ============================== ==============================================
profile        ``ranger-2008``                ``ranger-2015``
============== ============================== ==============================================
robot          the paper's (Table 1, l = 1 m)  Table 1 with the later robot's leg, l = 0.96 m
loop           1 kHz (``GBL_Elapsed_mS``)      500 Hz (hardware facts, "Timing")
ankle zero     0: psi from the retracted stop  the firmware reads 1.60 / 1.63 rad there
contacts       700 / 7000 raw, threshold 850   the same (facts, "Contact sensing")
filters        2nd-order Butterworth, 20 Hz joints, 10 Hz contacts (facts; both)
============== ============================== ==============================================

A profile also states the ranges a reading can physically take (:class:`PlausibleRanges`), so
that imports and ``dataset info`` can count readings that cannot be right for that robot
(:mod:`ranger_est.datasets.plausibility`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from ..errors import ParameterError
from ..model.parameters import RobotParameters
from .parameters import AccelerometerNominal, NominalConstants, SensorSuiteParameters


@dataclass(frozen=True)
class PlausibleRanges:
    """Readings a working robot can produce, per quantity (closed intervals).

    Attributes
    ----------
    hip_rad : (float, float)
        phi, inner legs relative to outer, rad. Default +-pi/2: falls were declared when either
        absolute leg angle passed 45 deg (hardware facts, "Geometry"), so two standing legs are
        never more than 90 deg apart.
    ankle_rad : (float, float)
        psi, foot relative to leg from the retracted stop, rad. Default -0.05 .. pi/2: the stop
        cannot be passed (0.05 rad allows for cable stretch, C-2.2.3); assumption: the foot never
        turns past a right angle to the leg (its sole would point forward; the simulated gait
        uses up to 0.3 rad).
    contact_sum_raw : (float, float)
        A leg pair's summed foot sensors, sensor units. Default 0 .. 8190: two 12-bit readings
        (the suite's saturation, :class:`~ranger_est.sensors.parameters.ContactImperfections`).
    gyro_rad_s : (float, float)
        Leg rates, rad/s. Default +-150 deg/s, the gyro's range
        (:class:`~ranger_est.sensors.parameters.GyroNominal`).
    """

    hip_rad: tuple[float, float] = (-math.pi / 2, math.pi / 2)
    ankle_rad: tuple[float, float] = (-0.05, math.pi / 2)
    contact_sum_raw: tuple[float, float] = (0.0, 8190.0)
    gyro_rad_s: tuple[float, float] = (-math.radians(150.0), math.radians(150.0))

    def __post_init__(self) -> None:
        for name in ("hip_rad", "ankle_rad", "contact_sum_raw", "gyro_rad_s"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParameterError(f"PlausibleRanges.{name} must be finite (low, high) with low < high, "
                                     f"got {(lo, hi)!r}")


@dataclass(frozen=True)
class HardwareProfile:
    """One robot and firmware: nominal parameters, ankle zeros and plausible ranges.

    Attributes
    ----------
    name : str
        ``ranger-2008`` or ``ranger-2015`` (:data:`PROFILES`).
    summary : str
        One line for ``--help`` and reports.
    robot : RobotParameters
        Nominal model parameters an estimator should believe.
    nominal : NominalConstants
        Nominal sensor constants (loop rate, filters, contact threshold, conversions).
    ankle_zero_outer_rad, ankle_zero_inner_rad : float
        What the firmware's ankle-angle channel reads with the foot at its retracted stop
        (psi = 0), rad: psi = reading - zero. The paper's robot counts psi from the stop
        (C-2.2.3, zeros 0); the later firmware's channels read 1.60 (outer) and 1.63 (inner)
        there (hardware facts, "Geometry": its two ankle-joint orientation constants; which
        constant belongs to which ankle is an assumption, in the order the facts give them).
    contact_unloaded_raw, contact_loaded_raw : float
        A leg pair's sensor sum in swing and carrying the robot, sensor units (facts: 700, 7000).
    plausible : PlausibleRanges
    """

    name: str
    summary: str
    robot: RobotParameters = field(default_factory=RobotParameters)
    nominal: NominalConstants = field(default_factory=NominalConstants)
    ankle_zero_outer_rad: float = 0.0
    ankle_zero_inner_rad: float = 0.0
    contact_unloaded_raw: float = 700.0
    contact_loaded_raw: float = 7000.0
    plausible: PlausibleRanges = field(default_factory=PlausibleRanges)

    def __post_init__(self) -> None:
        for name in ("ankle_zero_outer_rad", "ankle_zero_inner_rad", "contact_unloaded_raw",
                     "contact_loaded_raw"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"HardwareProfile.{name} must be finite, got {getattr(self, name)!r}")

    @property
    def sensors(self) -> SensorSuiteParameters:
        """The nominal constants as a suite record with ideal hardware (what a log stores)."""
        return SensorSuiteParameters.ideal(self.nominal)


def _ranger_2015() -> HardwareProfile:
    leg_m = 0.96  # hardware facts, "Geometry (later robot)"
    nominal = NominalConstants(
        loop_rate_hz=500.0,  # hardware facts, "Timing": main loop at 500 Hz
        accelerometer=AccelerometerNominal(leg_length_m=leg_m),
    )
    return HardwareProfile(
        name="ranger-2015",
        summary="the later firmware of the lab's telemetry: 500 Hz loop, 0.96 m legs, ankle zeros 1.60/1.63 rad",
        robot=replace(RobotParameters(), l=leg_m),
        nominal=nominal,
        ankle_zero_outer_rad=1.60,
        ankle_zero_inner_rad=1.63,
    )


#: The known profiles by name.
PROFILES: dict[str, HardwareProfile] = {
    "ranger-2008": HardwareProfile(
        name="ranger-2008",
        summary="the paper's robot: 1 kHz loop, Table 1 (l = 1 m), ankles counted from the retracted stop",
    ),
    "ranger-2015": _ranger_2015(),
}

#: The profile of a log that names none: the paper's robot, which the simulator models.
DEFAULT_PROFILE = "ranger-2008"


def hardware_profile(name: str) -> HardwareProfile:
    """The profile called ``name``; an unknown name is an error listing the known ones."""
    try:
        return PROFILES[name]
    except (KeyError, TypeError):
        raise ParameterError(
            f"unknown hardware profile {name!r}; known: {', '.join(PROFILES)}"
        ) from None
