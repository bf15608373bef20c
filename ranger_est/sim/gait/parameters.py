"""Parameters of the walking truth (:class:`GaitParameters`) and one step of a plan (:class:`Step`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from math import radians
from typing import NamedTuple

from ...errors import ParameterError
from ...model.feet import WalkerGeometry
from ...model.parameters import RobotParameters

#: Leg indices (records' ``stance``): 0 the outer leg pair, 1 the inner.
OUTER, INNER = 0, 1


@dataclass(frozen=True)
class GaitParameters:
    """Parameters of the walking truth; each default says where it comes from.

    Attributes
    ----------
    step_length_m : float
        Mean distance between successive touchdown points, m. Assumption: 0.35 m, Ranger's
        record walk (65 km in about 186 000 steps).
    step_period_s : float
        Mean time between heel-strikes, s. Assumption: 0.60 s, the same walk (about 0.59 m/s).
    step_length_sd_m : float
        Step-to-step standard deviation of the step length, m. Assumption: 0.01 m.
    step_period_sd_s : float
        Step-to-step standard deviation of the period, s. Assumption: 0.015 s.
    double_stance_s : float
        Duration of each double stance, s. Assumption: 0.06 s (a tenth of the step).
    heel_landing_probability : float
        Probability that a step lands on the heel corner instead of the arc (drawn per step):
        0 = all on the arcs, 1 = all on the heel corner (the case of Appendix C-4).
    touchdown_sole_angle_rad : float
        Sole angle that touches first in an arc landing, rad. Assumption: -4 deg, just in front
        of the heel end (-5 deg), which leaves the most sole for rolling.
    heel_overshoot_rad : float
        In a heel landing, how far beyond the heel end of the arc the foot's attitude is, rad.
        Assumption: 0.025 rad (1.4 deg). A front leg at about 0.13 rad cannot put its foot
        further beyond the heel end without the ankle passing its retracted stop; longer steps
        allow more.
    stance_ankle_rad : float
        Stance ankle angle held through mid-stance, rad (psi, 0 at the retracted stop).
        Assumption: 0.18 rad. The extended stance ankle raises the hip at mid-stance, which is
        all the room a kneeless swing leg gets; larger values roll the contact off the toe.
    ankle_rise_s : float
        Time after toe-off of the other foot in which the stance ankle reaches
        ``stance_ankle_rad``, s. Assumption: 0.15 s.
    push_s : float
        Time before the next heel-strike at which the stance ankle starts its push-off, s.
        Assumption: 0.10 s.
    push_off_rate_rad_s : float
        Extension rate of the back ankle at heel-strike (push-off), rad/s; the front ankle is
        held (zero rate). Together they fix the double-stance motion. Assumption: 0.8 rad/s.
    descent_delay_s : float
        Time after the hip's highest point (stance leg near upright) at which the swing foot
        starts its height-controlled descent to touchdown, s. Assumption: 0.10 s.
    flip_s : float
        Time after toe-off in which the swing ankle retracts to its stop (flip-up), s.
        Assumption: 0.10 s.
    extend_s : float
        Time before touchdown in which the swing ankle extends to its landing angle, s.
        Assumption: 0.10 s.
    foot_lift_m : float
        Height of the swing foot's lowest point when its descent to touchdown starts, m (it
        meets the ground along a C2 smoothstep). Assumption: 4 mm; a kneeless leg whose ankle
        cannot retract past the leg axis has only a few millimetres to spare (docs/gait.md).
    first_heel_strike_s : float
        Time of the first heel-strike after t = 0, s (t = 0 is in single stance before it).
    stance_at_start : int
        Stance leg before the first heel-strike: 0 outer, 1 inner (records' ``stance``); the
        other leg lands at ``first_heel_strike_s``.
    geometry : WalkerGeometry
        Leg and foot geometry (hardware facts).
    robot : RobotParameters
        Masses, centre-of-mass distances and inertias (paper Table 1) for loads and torques.
    """

    step_length_m: float = 0.35
    step_period_s: float = 0.60
    step_length_sd_m: float = 0.01
    step_period_sd_s: float = 0.015
    double_stance_s: float = 0.06
    heel_landing_probability: float = 0.0
    touchdown_sole_angle_rad: float = radians(-4.0)
    heel_overshoot_rad: float = 0.025
    stance_ankle_rad: float = 0.18
    ankle_rise_s: float = 0.15
    push_s: float = 0.10
    push_off_rate_rad_s: float = 0.8
    descent_delay_s: float = 0.10
    flip_s: float = 0.10
    extend_s: float = 0.10
    foot_lift_m: float = 0.004
    first_heel_strike_s: float = 0.3
    stance_at_start: int = INNER
    geometry: WalkerGeometry = field(default_factory=WalkerGeometry)
    robot: RobotParameters = field(default_factory=RobotParameters)

    @property
    def heel_strike_ankle_rad(self) -> float:
        """Stance ankle angle at the next heel-strike: the hold plus half the push ramp, rad."""
        return self.stance_ankle_rad + 0.5 * self.push_off_rate_rad_s * self.push_s

    def __post_init__(self) -> None:
        positive = ("step_length_m", "step_period_s", "double_stance_s", "descent_delay_s", "flip_s",
                    "extend_s", "foot_lift_m", "heel_overshoot_rad", "push_off_rate_rad_s", "ankle_rise_s", "push_s")
        for name in positive:
            value = getattr(self, name)
            if not (0.0 < value < float("inf")):
                raise ParameterError(f"GaitParameters.{name} must be positive and finite, got {value!r}")
        for name in ("step_length_sd_m", "step_period_sd_s", "stance_ankle_rad"):
            value = getattr(self, name)
            if not (0.0 <= value < float("inf")):
                raise ParameterError(f"GaitParameters.{name} must be >= 0 and finite, got {value!r}")
        if not (0.0 <= self.heel_landing_probability <= 1.0):
            raise ParameterError(
                "GaitParameters.heel_landing_probability must lie in [0, 1], got "
                f"{self.heel_landing_probability!r}"
            )
        g = self.geometry
        if not (g.heel_angle_rad <= self.touchdown_sole_angle_rad <= g.toe_angle_rad):
            raise ParameterError(
                "GaitParameters.touchdown_sole_angle_rad must lie on the sole, between "
                f"{g.heel_angle_rad:.4f} and {g.toe_angle_rad:.4f} rad, got {self.touchdown_sole_angle_rad!r}"
            )
        if not self.step_length_m > 3.0 * self.step_length_sd_m:
            raise ParameterError("GaitParameters.step_length_sd_m must be below step_length_m / 3")
        shortest_swing = self.step_period_s - 3.0 * self.step_period_sd_s - self.double_stance_s
        needed = max(self.flip_s + self.extend_s, self.ankle_rise_s + self.push_s)
        if not shortest_swing >= needed:
            raise ParameterError(
                "GaitParameters: the shortest swing (step_period_s - 3 step_period_sd_s - "
                f"double_stance_s = {shortest_swing:.4f} s) must be at least flip_s + extend_s "
                f"and ankle_rise_s + push_s ({needed:.4f} s)"
            )
        if not (0.0 <= self.first_heel_strike_s <= shortest_swing):
            raise ParameterError(
                "GaitParameters.first_heel_strike_s must lie in [0, step_period_s - 3 step_period_sd_s "
                f"- double_stance_s] = [0, {shortest_swing:.4f}] s, got {self.first_heel_strike_s!r}"
            )
        if self.stance_at_start not in (OUTER, INNER):
            raise ParameterError(
                f"GaitParameters.stance_at_start must be 0 (outer) or 1 (inner), got {self.stance_at_start!r}"
            )


# Log metadata names a parameter record by ``module.Class``: the public path, as before the
# package split (``ranger_est.sim.gait.GaitParameters``), so logs keep their bytes and names.
GaitParameters.__module__ = "ranger_est.sim.gait"


class Step(NamedTuple):
    """One step of the plan: foot ``leg`` touches down at ``t_heel_strike_s``.

    Attributes
    ----------
    t_heel_strike_s : float
        Touchdown (heel-strike) time, s. The first two steps of a plan precede t = 0.
    leg : int
        Landing leg, the stance leg until the next heel-strike: 0 outer, 1 inner.
    part : int
        ``SoleContact`` that touches first: ARC or HEEL (heel corner).
    period_s : float
        Time to the next heel-strike, s.
    length_m : float
        Distance from this touchdown point to the next, m.
    touchdown_x_m : float
        World x of the touchdown point (arc point or heel corner), m.
    touchdown_attitude_rad : float
        Foot attitude ``f = theta - psi`` at touchdown, rad.
    final_attitude_rad : float
        Foot attitude at the next heel-strike, when this foot becomes the back foot, rad.
    front_roll_rate_rad_s : float
        ``df/dt`` in the double stance that this touchdown starts (foot in front), rad/s.
    back_roll_rate_rad_s : float
        ``df/dt`` in the next double stance (foot behind), rad/s.
    """

    t_heel_strike_s: float
    leg: int
    part: int
    period_s: float
    length_m: float
    touchdown_x_m: float
    touchdown_attitude_rad: float
    final_attitude_rad: float
    front_roll_rate_rad_s: float
    back_roll_rate_rad_s: float
