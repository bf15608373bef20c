"""What a calibration from a log says: one value and 1-sigma uncertainty per parameter, or why not.

The parameters (:data:`PARAMETERS`) are the sensor and model constants the estimators need and a
log can reveal; :mod:`.calibration` estimates them (``docs/fusion.md``, "Calibration from a
log"), :mod:`ranger_est.datasets.calibration_file` writes and reads them, and an estimator given
a :class:`Calibration` in its context starts from the calibrated values
(:meth:`ranger_est.fusion.ekf_parameters.EKFParameters.with_calibration`).

Conventions: the model convention of the paper's Section 2 (theta CCW +), SI units. A gyro
offset is the *bias at the release*: the gyro's additive error (rad/s) at the first tick after
the log's ``cal_gyros`` hold (the first tick of the log when it has none), the instant an
estimator starts integrating; the bias is a random walk (1.28e-3 rad/s/sqrt(s), docs/sensors.md),
so it is the offset of that power-on and that time, not of another log. A gyro scale error
``g`` is the relative sensitivity error: the gyro reads ``(1 + g) omega + bias``. The
accelerometer offsets are what each axis reads at rest minus the nominal specific-force model at
the true pose (0 g offset, gain error times the gravity component, misalignment), at the pose of
the log's hold: the constant the EKF's ``accel_offset_*`` states carry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

#: Parameter name -> (unit, what it is). Order: the calibration file's.
PARAMETERS = MappingProxyType({
    "gyro_offset_outer_rad_s": ("rad/s", "outer gyro's bias at the release (module docstring)"),
    "gyro_offset_inner_rad_s": ("rad/s", "inner gyro's bias at the release"),
    "gyro_scale_error_outer": ("1", "outer gyro's relative sensitivity error g: reads (1 + g) omega"),
    "gyro_scale_error_inner": ("1", "inner gyro's relative sensitivity error"),
    "hip_backlash_rad": ("rad", "full hip gearbox backlash referred to the joint"),
    "accel_offset_z_m_s2": ("m/s^2", "Z reading at rest minus the nominal model (module docstring)"),
    "accel_offset_x_m_s2": ("m/s^2", "X reading at rest minus the nominal model"),
    "ankle_compliance_outer_rad_per_nm": ("rad/(N m)", "outer ankle cable stretch per N m (C-3.1)"),
    "ankle_compliance_inner_rad_per_nm": ("rad/(N m)", "inner ankle cable stretch per N m (C-3.1)"),
    "com_offset_outer_m": ("m", "outer legs' centre of mass along the leg minus the model's a"),
    "com_offset_inner_m": ("m", "inner legs' centre of mass along the leg minus the model's b"),
    "balance_reference_theta_rad": ("rad", "theta with the centre of mass over the outer foot at "
                                    "the hold's phi (the complementary/legacy balance reference)"),
})


#: Parameters of one power-on (the turn-on offsets and their wander): they do not carry over to
#: another run of the robot.
POWER_ON = ("gyro_offset_outer_rad_s", "gyro_offset_inner_rad_s", "accel_offset_z_m_s2", "accel_offset_x_m_s2")


@dataclass(frozen=True)
class CalibratedValue:
    """One parameter: a value with its 1-sigma uncertainty, or None with the reason.

    Attributes
    ----------
    value, sigma : float or None
        Both finite (sigma >= 0) when identified, both None when not.
    method : str
        How the value was found, or would have been (one line).
    reason : str or None
        Why the log does not identify it (None when identified).
    """

    value: float | None
    sigma: float | None
    method: str
    reason: str | None = None

    def __post_init__(self) -> None:
        if self.value is None or self.sigma is None:
            if self.value is not None or self.sigma is not None or not self.reason:
                raise ValueError("a parameter not identified has value and sigma None and a reason")
        elif not (math.isfinite(self.value) and math.isfinite(self.sigma) and self.sigma >= 0.0):
            raise ValueError(f"a calibrated value needs a finite value and sigma >= 0, got "
                             f"{self.value!r} +- {self.sigma!r}")

    @property
    def identified(self) -> bool:
        return self.value is not None

    @classmethod
    def not_identified(cls, method: str, reason: str) -> CalibratedValue:
        return cls(None, None, method, reason)


@dataclass(frozen=True)
class Calibration:
    """Every parameter of :data:`PARAMETERS` from one log.

    Attributes
    ----------
    values : dict of str -> CalibratedValue
        Exactly the names of :data:`PARAMETERS`.
    hardware : str
        The hardware profile of the log (``ranger_est.sensors.profiles``).
    release_tick : int or None
        Index of the tick the gyro offsets refer to (None when no motion followed).
    """

    values: dict
    hardware: str
    release_tick: int | None = None

    def __post_init__(self) -> None:
        names = set(self.values)
        if names != set(PARAMETERS):
            missing = sorted(set(PARAMETERS) - names)
            extra = sorted(names - set(PARAMETERS))
            raise ValueError(f"a calibration needs every parameter; missing {missing}, unknown {extra}")
        # A copy in PARAMETERS order (a plain dict: calibrations travel to worker processes).
        object.__setattr__(self, "values", {n: self.values[n] for n in PARAMETERS})

    def of_the_robot(self) -> Calibration:
        """This calibration without what belongs to the log's power-on (:data:`POWER_ON`): what
        carries over to another run of the same robot (scales, backlash, compliance, centre of
        mass, balance reference)."""
        values = dict(self.values)
        for name in POWER_ON:
            if values[name].identified:
                values[name] = CalibratedValue.not_identified(
                    values[name].method, "an offset of the calibrated log's power-on, not of this run")
        return Calibration(values, self.hardware, None)

    def identified(self, name: str) -> tuple[float, float] | None:
        """(value, sigma) of ``name``, or None when the log did not identify it."""
        v = self.values[name]
        return (v.value, v.sigma) if v.identified else None
