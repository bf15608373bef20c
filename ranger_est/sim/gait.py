"""Walking truth: a kinematically exact walk of the two leg pairs on flat ground (issue 4).

Not a dynamic simulation: the motion is prescribed by smooth curves, and every other quantity
follows from the foot geometry of :mod:`ranger_est.model.feet` by closed-form kinematics. All
angles, hip positions and their first and second derivatives are evaluated in second-order Taylor
arithmetic (:class:`Jet`), so rates and accelerations are the exact derivatives of the angles and
positions, to rounding.

The step cycle (step ``k`` starts when foot ``N_k`` touches down at ``t_k``)
--------------------------------------------------------------------------------
* **Touchdown.** The swing foot meets the ground tangentially: in the last part of the swing its
  lowest possible point descends as a C2 smoothstep to zero height while the ankle extends to its
  landing angle, so the foot arrives with zero relative velocity and acceleration (a soft
  landing; dynamic consistency is not the aim). It lands on its arc, or, selectably, on its heel
  corner (the case of Appendix C-4).
* **Double stance** ``[t_k, t_k + T_ds)``: both feet on the ground, their attitudes linear in
  time; a foot on its arc rolls without slipping, a foot on its heel corner pivots about it until
  its arc meets the ground and then rolls. The hip is where the two legs, hinged at the two
  ankles, meet (the upper intersection of two circles of radius ``l2``), so both contact points
  are on the ground by construction. The two attitude rates are set at touchdown so that the
  front ankle is held still and the back ankle pushes off at ``push_off_rate_rad_s``.
* **Single stance** ``[t_k + T_ds, t_{k+1})``: the stance leg angle is a quintic joining the
  values, rates and accelerations of the two double stances; the stance ankle extends to its
  mid-stance angle, holds, and starts the push-off before the next touchdown; the hip follows
  from the stance foot on the ground. The swing ankle retracts to its stop (the flip-up) after
  toe-off; the swing leg angle is a quintic from toe-off to the start of the descent, which
  begins a fixed delay after the hip's highest point (where a kneeless leg has room to pass).
* Every join matches values, first and second derivatives, so the truth is C2 everywhere except
  at a heel corner's hand-over from pivoting to rolling, where the hip acceleration jumps by
  ``R f_dot^2`` (the sole profile's curvature jumps there too).

The step length (distance between successive touchdown points) and the period of every step are
drawn from normal distributions (clipped at 3 standard deviations); each stance foot's attitude
at the next touchdown is solved so that the touchdown falls at the drawn length.

Loads and torques
-----------------
Total normal force ``M (g + y_com'')`` with the centre of mass from the Table 1 leg-pair masses
(outer centre of mass ``l - a`` below the hip on the outer leg, inner ``b`` below it on the
inner). In double stance it passes from the back foot to the front one along a C2 smoothstep
(two contacts with friction are statically indeterminate; a smooth transfer is the plausible
choice). The hip torque is the inverse dynamics of the swing leg hanging from the moving hip
(the torque the hip motor must apply to produce the prescribed swing), interpolated linearly
across double stance; the torque of a loaded ankle balances the normal force's moment about the
ankle, positive in the ``+psi`` (toe-down) sense; an unloaded (massless) foot needs none.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import ceil, radians
from typing import NamedTuple

import numpy as np
from scipy.optimize import brentq, minimize_scalar
from scipy.special import ndtri

from ..errors import ParameterError
from ..model.feet import SoleContact, WalkerGeometry, hip_to_lowest_point, lowest_part, up_vector
from ..model.parameters import RobotParameters
from ..records import empty_truth

OUTER, INNER = 0, 1


class Jet:
    """Second-order Taylor jet ``(value, first derivative, second derivative)`` in time.

    Arrays of any broadcastable shape. Supports ``+ - * /``, negation and the
    numpy ufuncs ``sin``, ``cos``, ``sqrt``, ``arctan2``, ``arccos``, so geometry written with
    numpy calls (e.g. :mod:`ranger_est.model.feet`) yields exact derivatives by the chain rule.
    """

    __slots__ = ("v", "d", "dd")
    __array_priority__ = 1000

    def __init__(self, v, d=0.0, dd=0.0):
        self.v = np.asarray(v, dtype=float)
        self.d = np.asarray(d, dtype=float)
        self.dd = np.asarray(dd, dtype=float)

    @staticmethod
    def _lift(x) -> Jet:
        return x if isinstance(x, Jet) else Jet(x)

    def __add__(self, other):
        o = Jet._lift(other)
        return Jet(self.v + o.v, self.d + o.d, self.dd + o.dd)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.v, -self.d, -self.dd)

    def __sub__(self, other):
        return self + (-Jet._lift(other))

    def __rsub__(self, other):
        return Jet._lift(other) + (-self)

    def __mul__(self, other):
        o = Jet._lift(other)
        return Jet(
            self.v * o.v,
            self.d * o.v + self.v * o.d,
            self.dd * o.v + 2.0 * self.d * o.d + self.v * o.dd,
        )

    __rmul__ = __mul__

    def __truediv__(self, other):
        o = Jet._lift(other)
        q = self.v / o.v
        qd = (self.d - q * o.d) / o.v
        qdd = (self.dd - 2.0 * qd * o.d - q * o.dd) / o.v
        return Jet(q, qd, qdd)

    def __rtruediv__(self, other):
        return Jet._lift(other) / self

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            return NotImplemented
        ops = {
            np.add: lambda a, b: Jet._lift(a) + b,
            np.subtract: lambda a, b: Jet._lift(a) - b,
            np.multiply: lambda a, b: Jet._lift(a) * b,
            np.true_divide: lambda a, b: Jet._lift(a) / b,
            np.negative: lambda a: -a,
            np.sin: Jet._sin,
            np.cos: Jet._cos,
            np.sqrt: Jet._sqrt,
            np.arccos: Jet._arccos,
            np.arctan2: lambda y, x: Jet._arctan2(Jet._lift(y), Jet._lift(x)),
        }
        if ufunc not in ops:
            return NotImplemented
        return ops[ufunc](*inputs)

    def _sin(self):
        s, c = np.sin(self.v), np.cos(self.v)
        return Jet(s, c * self.d, c * self.dd - s * self.d**2)

    def _cos(self):
        s, c = np.sin(self.v), np.cos(self.v)
        return Jet(c, -s * self.d, -s * self.dd - c * self.d**2)

    def _sqrt(self):
        r = np.sqrt(self.v)
        rd = self.d / (2.0 * r)
        return Jet(r, rd, (self.dd - 2.0 * rd**2) / (2.0 * r))

    def _arccos(self):
        s = np.sqrt(1.0 - self.v**2)
        return Jet(np.arccos(self.v), -self.d / s, -self.dd / s - self.v * self.d**2 / s**3)

    @staticmethod
    def _arctan2(y: Jet, x: Jet):
        r2 = x.v**2 + y.v**2
        n = x.v * y.d - y.v * x.d
        nd = x.v * y.dd - y.v * x.dd
        r2d = 2.0 * (x.v * x.d + y.v * y.d)
        return Jet(np.arctan2(y.v, x.v), n / r2, (nd * r2 - n * r2d) / r2**2)


def _time(t: np.ndarray) -> Jet:
    return Jet(t, np.ones_like(t), np.zeros_like(t))


def _at(t: float) -> Jet:
    """The time jet of a single instant."""
    return _time(np.array([t]))


def _polynomial(coefficients, s):
    """Horner evaluation of ``sum c_i s^i`` (coefficients lowest first)."""
    out = coefficients[-1] + 0.0 * s
    for c in coefficients[-2::-1]:
        out = out * s + c
    return out


def _smoothstep(s):
    """C2 step 10 s^3 - 15 s^4 + 6 s^5 from 0 at s=0 to 1 at s=1 (zero slope and curvature)."""
    return _polynomial((0.0, 0.0, 0.0, 10.0, -15.0, 6.0), s)


def _quintic(start: Jet, end: Jet, a: float, b: float, t: Jet):
    """Quintic Hermite on ``[a, b]`` with the value, rate and acceleration of ``start``/``end``."""
    T = b - a
    p0, v0, a0 = start.v.item(), start.d.item() * T, start.dd.item() * T**2
    p1, v1, a1 = end.v.item(), end.d.item() * T, end.dd.item() * T**2
    c = (
        p0,
        v0,
        0.5 * a0,
        -10 * p0 - 6 * v0 - 1.5 * a0 + 10 * p1 - 4 * v1 + 0.5 * a1,
        15 * p0 + 8 * v0 + 1.5 * a0 - 15 * p1 + 7 * v1 - a1,
        -6 * p0 - 3 * v0 - 0.5 * a0 + 6 * p1 - 3 * v1 + 0.5 * a1,
    )
    return _polynomial(c, (t - a) / T)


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


def _rng(rng) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _touchdown_orientation(gait: GaitParameters, part: int) -> float:
    if part == SoleContact.HEEL:
        return -gait.geometry.heel_angle_rad + gait.heel_overshoot_rad
    return -gait.touchdown_sole_angle_rad


def _front_attitude(step: Step, t):
    """Attitude of the foot of ``step`` in the double stance its touchdown starts (linear)."""
    return step.touchdown_attitude_rad + step.front_roll_rate_rad_s * (t - step.t_heel_strike_s)


def _back_attitude(step: Step, t):
    """Attitude of the foot of ``step`` in the next double stance, as the back foot (linear)."""
    t_next = step.t_heel_strike_s + step.period_s
    return step.final_attitude_rad + step.back_roll_rate_rad_s * (t - t_next)


def _on_heel_at(geometry: WalkerGeometry, step: Step, f) -> bool:
    """Whether a heel-landed foot at attitude ``f`` still rests on its heel corner."""
    return step.part == SoleContact.HEEL and f > -geometry.heel_angle_rad


def _linear_heel_release(geometry: WalkerGeometry, step: Step) -> float:
    """When a heel-landed foot reaches its arc if its front attitude rate held (-inf for arcs)."""
    if step.part != SoleContact.HEEL:
        return -np.inf
    return step.t_heel_strike_s + (
        -geometry.heel_angle_rad - step.touchdown_attitude_rad
    ) / step.front_roll_rate_rad_s


def _stance_centre(geometry: WalkerGeometry, step: Step, f, on_heel: bool):
    """Virtual centre of the foot of ``step`` at attitude ``f`` while it is on the ground.

    Arc: rolling without slip from the touchdown point. Heel corner: pivoting about the corner
    (fixed at ``touchdown_x_m`` on the ground) while ``f > -heel_angle``, then rolling on.
    """
    R = geometry.sole_radius_m
    if step.part == SoleContact.HEEL:
        a_h = geometry.heel_angle_rad
        if on_heel:
            ux, uy = up_vector(f + a_h)
            return step.touchdown_x_m + R * ux, R * uy
        return step.touchdown_x_m - R * (f + a_h), R + 0.0 * f
    return step.touchdown_x_m - R * (f - step.touchdown_attitude_rad), R + 0.0 * f


def _hip_over_stance(geometry: WalkerGeometry, step: Step, theta, psi, on_heel: bool):
    """Hip position from the stance foot on the ground and the stance leg's angles."""
    f = theta - psi
    ox, oy = _stance_centre(geometry, step, f, on_heel)
    fx, fy = up_vector(f)
    lx, ly = up_vector(theta)
    return ox - geometry.l1 * fx + geometry.l2 * lx, oy - geometry.l1 * fy + geometry.l2 * ly


def _leg_at_attitude(geometry: WalkerGeometry, hip_y, f, part: int):
    """Front leg angle that puts a foot of attitude ``f`` on the ground with its ``part``.

    ``y_H - l2 cos(theta) + l1 cos(f) - c = 0`` with ``c = R`` for the arc and
    ``R cos(f + heel_angle)`` for the heel corner.
    """
    if part == SoleContact.HEEL:
        depth = geometry.sole_radius_m * np.cos(f + geometry.heel_angle_rad)
    else:
        depth = geometry.sole_radius_m
    return np.arccos((hip_y + geometry.l1 * np.cos(f) - depth) / geometry.l2)


def _leg_at_ankle(geometry: WalkerGeometry, hip_y, psi, height, part: int, sign: float):
    """Leg angle that puts the foot's ``part`` at ``height`` above ground, ankle angle ``psi``.

    The reference point's height is ``y_H - Re[Z exp(i theta)] - c``, with
    ``Z = l2 - l1 exp(-i psi)`` (+ ``R exp(i (heel_angle - psi))`` and ``c = 0`` for the heel
    corner; ``c = R`` for the arc, whose lowest possible point is ``R`` below the virtual centre).
    Writing ``Re[Z exp(i theta)] = |Z| cos(theta + gamma)`` gives ``theta`` in closed form;
    ``sign`` picks the leg in front (+1) or behind (-1).
    """
    l1, l2, R = geometry.l1, geometry.l2, geometry.sole_radius_m
    za = l2 - l1 * np.cos(psi)
    zb = l1 * np.sin(psi)
    if part == SoleContact.HEEL:
        za = za + R * np.cos(geometry.heel_angle_rad - psi)
        zb = zb + R * np.sin(geometry.heel_angle_rad - psi)
        rhs = hip_y - height
    else:
        rhs = hip_y - R - height
    rho = np.sqrt(za * za + zb * zb)
    gamma = np.arctan2(zb, za)
    return sign * np.arccos(rhs / rho) - gamma


def _touchdown(gait: GaitParameters, stance: Step, f_s: float, part_next: int):
    """Touchdown point, attitude and ankle angle of the next foot (values only).

    The stance foot rests at attitude ``f_s`` with its ankle at ``heel_strike_ankle_rad``; the
    landing foot has its touchdown attitude. Returns NaN where the foot cannot reach the ground.
    """
    geometry = gait.geometry
    psi_s = gait.heel_strike_ankle_rad
    hx, hy = _hip_over_stance(geometry, stance, f_s + psi_s, psi_s, _on_heel_at(geometry, stance, f_s))
    f_n = _touchdown_orientation(gait, part_next)
    with np.errstate(invalid="ignore"):
        theta_n = _leg_at_attitude(geometry, hy, f_n, part_next)
    ax, _ = up_vector(theta_n)
    cx, _ = up_vector(f_n)
    ox = hx - geometry.l2 * ax + geometry.l1 * cx
    if part_next == SoleContact.HEEL:
        ux, _ = up_vector(f_n + geometry.heel_angle_rad)
        x = ox - geometry.sole_radius_m * ux
    else:
        x = ox
    return float(x), f_n, float(theta_n - f_n)


def _final_attitude(miss, f_touch: float) -> float | None:
    """Attitude at the next heel-strike where ``miss`` changes sign from - (short) to + (long).

    An attitude rolled too little leaves the stance leg so upright that the landing foot cannot
    reach the ground (``miss`` is NaN), so the bracket is found on a grid before Brent's method.
    """
    attitudes = f_touch - np.linspace(1e-3, 1.5, 300)
    values = np.array([miss(f) for f in attitudes])
    for i in range(len(attitudes) - 1):
        lo, hi = values[i], values[i + 1]
        if np.isfinite(lo) and np.isfinite(hi) and lo < 0.0 <= hi:
            return float(brentq(miss, attitudes[i + 1], attitudes[i], xtol=1e-15, rtol=1e-15))
    return None


def _double_stance_rates(gait: GaitParameters, back: Step, front: Step):
    """Attitude rates (back, front) in a double stance: front ankle held, back ankle pushing.

    The double-stance velocities are linear in the two attitude rates; the rates solve
    ``psi_front' = 0`` and ``psi_back' = push_off_rate_rad_s`` at the instant of touchdown.
    """
    t_k = front.t_heel_strike_s
    on_heel = front.part == SoleContact.HEEL
    columns = []
    for unit_back, unit_front in ((1.0, 0.0), (0.0, 1.0)):
        f_b = Jet(np.array([back.final_attitude_rad]), unit_back)
        f_f = Jet(np.array([front.touchdown_attitude_rad]), unit_front)
        pose = _double_stance_at(gait, back, front, f_b, f_f, on_heel)
        columns.append((pose.psi[front.leg].d.item(), pose.psi[back.leg].d.item()))
    jacobian = np.array(columns).T
    rates = np.linalg.solve(jacobian, np.array([0.0, gait.push_off_rate_rad_s]))
    if not np.all(rates < 0.0):
        raise ParameterError(
            f"the double stance at t = {t_k:.3f} s needs a foot to roll backwards; raise "
            "push_off_rate_rad_s or change the step"
        )
    return float(rates[0]), float(rates[1])


def plan_steps(seconds: float, rng, gait: GaitParameters = GaitParameters()) -> tuple[Step, ...]:
    """Draw the steps of a walk covering ``[0, seconds)`` (seeded, deterministic).

    Step lengths and periods are normal about their means, clipped at 3 standard deviations;
    each step lands on its heel corner with ``gait.heel_landing_probability``. Each stance
    foot's rolling rate is solved (Brent) so the next touchdown falls at the drawn length. The
    draws are made per step in a fixed order, so a longer walk starts with the same steps.

    Parameters
    ----------
    seconds : float
        Duration the plan must cover, s.
    rng : numpy.random.Generator or int
        Source of the step-to-step variability.
    gait : GaitParameters

    Returns
    -------
    tuple of Step
        Two steps before t = 0, then steps up to two periods past ``seconds``.
    """
    if not (0.0 < seconds < float("inf")):
        raise ParameterError(f"seconds must be positive and finite, got {seconds!r}")
    gen = _rng(rng)
    p_min = gait.step_period_s - 3.0 * gait.step_period_sd_s
    n = int(ceil((seconds + gait.first_heel_strike_s + 3.0 * gait.step_period_s) / p_min)) + 4
    u = gen.random((n, 3))
    z = np.clip(ndtri(np.clip(u[:, :2], 1e-300, 1.0 - 1e-16)), -3.0, 3.0)
    lengths = gait.step_length_m + gait.step_length_sd_m * z[:, 0]
    periods = gait.step_period_s + gait.step_period_sd_s * z[:, 1]
    parts = np.where(u[:, 2] < gait.heel_landing_probability, int(SoleContact.HEEL), int(SoleContact.ARC))
    t = np.empty(n)
    t[2] = gait.first_heel_strike_s
    t[1] = t[2] - periods[1]
    t[0] = t[1] - periods[0]
    t[3:] = t[2] + np.cumsum(periods[2:-1])
    first_leg = 1 - gait.stance_at_start  # the leg that lands at the first heel-strike

    # Touchdown points and attitudes: each stance foot's final attitude puts the next touchdown
    # at the drawn step length (values only; timing does not enter).
    rows = []
    x, f_touch = 0.0, _touchdown_orientation(gait, int(parts[0]))
    for j in range(n - 1):
        leg = (first_leg + j - 2) % 2
        step = Step(float(t[j]), leg, int(parts[j]), float(periods[j]), float(lengths[j]), x, f_touch, 0.0, 0.0, 0.0)

        def miss(f, s=step, j=j):
            return _touchdown(gait, s, f, int(parts[j + 1]))[0] - s.touchdown_x_m - s.length_m

        f_final = _final_attitude(miss, f_touch)
        if f_final is None:
            raise ParameterError(
                f"no stance roll reaches step length {lengths[j]:.4f} m with this geometry; shorten "
                "step_length_m"
            )
        rows.append(step._replace(final_attitude_rad=f_final))
        x, f_touch, psi_touch = _touchdown(gait, rows[-1], f_final, int(parts[j + 1]))
        if psi_touch < 0.0:
            raise ParameterError(
                f"step {j + 1}: the landing ankle would have to be {psi_touch:.4f} rad, beyond its "
                "retracted stop; reduce heel_overshoot_rad (or touchdown_sole_angle_rad) or "
                "lengthen the step"
            )
        if float(t[j + 1]) > seconds + 2.0 * gait.step_period_s:
            break
    # Attitude rates in each double stance: front ankle held, back ankle pushing off.
    steps = list(rows)
    for j in range(1, len(rows)):
        w_back, w_front = _double_stance_rates(gait, rows[j - 1], rows[j])
        steps[j - 1] = steps[j - 1]._replace(back_roll_rate_rad_s=w_back)
        steps[j] = steps[j]._replace(front_roll_rate_rad_s=w_front)
    return tuple(steps)


class _Pose(NamedTuple):
    """Jets of an instant or a segment: leg and ankle angles by leg (outer, inner), hip (x, y)."""

    theta: tuple
    psi: tuple
    hip: tuple


def _by_leg(leg_a: int, value_a, value_b) -> tuple:
    return (value_a, value_b) if leg_a == OUTER else (value_b, value_a)


def _double_stance_at(gait: GaitParameters, back: Step, front: Step, f_b, f_f, front_on_heel: bool) -> _Pose:
    """Both feet on the ground at attitudes ``f_b``, ``f_f``: the hip from the two ankles.

    The back foot rolls on its arc; the front foot rolls on its arc or pivots on its heel
    corner. The hip is the upper intersection of the circles of radius ``l2`` about the ankles.
    """
    geometry = gait.geometry
    l1, l2 = geometry.l1, geometry.l2
    obx, oby = _stance_centre(geometry, back, f_b, False)
    ofx, ofy = _stance_centre(geometry, front, f_f, front_on_heel)
    ubx, uby = up_vector(f_b)
    ufx, ufy = up_vector(f_f)
    abx, aby = obx - l1 * ubx, oby - l1 * uby
    afx, afy = ofx - l1 * ufx, ofy - l1 * ufy
    dx, dy = afx - abx, afy - aby
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    rise = np.sqrt(l2 * l2 - 0.25 * d2)
    hx = 0.5 * (afx + abx) - rise * dy / d
    hy = 0.5 * (afy + aby) + rise * dx / d
    theta_b = np.arctan2(abx - hx, hy - aby)
    theta_f = np.arctan2(afx - hx, hy - afy)
    return _Pose(
        _by_leg(back.leg, theta_b, theta_f),
        _by_leg(back.leg, theta_b - f_b, theta_f - f_f),
        (hx, hy),
    )


def _double_stance(gait: GaitParameters, back: Step, front: Step, t, front_on_heel: bool) -> _Pose:
    """Double stance at times ``t``: both attitudes linear in time (:func:`_double_stance_at`)."""
    return _double_stance_at(gait, back, front, _back_attitude(back, t), _front_attitude(front, t), front_on_heel)


class _Swing(NamedTuple):
    """Timing of one swing: toe-off, start of the height-controlled descent, touchdown (s)."""

    toe_off: float
    descent: float
    touchdown: float


class _Stepper:
    """Evaluates poses of the plan at any times (jets), with the double-stance joins cached."""

    def __init__(self, gait: GaitParameters, steps: tuple[Step, ...]):
        self.gait = gait
        self.steps = steps
        geometry = gait.geometry
        self.ds_start: dict[int, _Pose] = {}
        self.ds_end: dict[int, _Pose] = {}
        for k in range(1, len(steps)):
            t_k = steps[k].t_heel_strike_s
            a = t_k + gait.double_stance_s
            release = _linear_heel_release(geometry, steps[k])
            self.ds_start[k] = _double_stance(gait, steps[k - 1], steps[k], _at(t_k), t_k < release)
            self.ds_end[k] = _double_stance(gait, steps[k - 1], steps[k], _at(a), a < release)
        self.release = {k: self._release_time(k) for k in range(1, len(steps) - 1)}
        self.swing = {k: self._swing_timing(k) for k in range(1, len(steps) - 1)}
        self.descent_start = {k: self._descent(k, _at(self.swing[k].descent))[0] for k in self.swing}

    def _stance_angles(self, k: int, t):
        """Stance leg and ankle angle in single stance k.

        The leg angle is one quintic between the two double stances. The ankle extends from its
        double-stance value to ``stance_ankle_rad`` within ``ankle_rise_s``, holds, and starts
        the push-off ``push_s`` before the next heel-strike (quintics joining the values, rates
        and accelerations of the double stances).
        """
        gait, steps, leg = self.gait, self.steps, self.steps[k].leg
        a = steps[k].t_heel_strike_s + gait.double_stance_s
        b = steps[k + 1].t_heel_strike_s
        start, end = self.ds_end[k], self.ds_start[k + 1]
        theta = _quintic(start.theta[leg], end.theta[leg], a, b, t)
        mid_t = float(np.mean(t.v))
        hold = Jet(gait.stance_ankle_rad)
        if mid_t < a + gait.ankle_rise_s:
            psi = _quintic(start.psi[leg], hold, a, a + gait.ankle_rise_s, t)
        elif mid_t > b - gait.push_s:
            psi = _quintic(hold, end.psi[leg], b - gait.push_s, b, t)
        else:
            psi = gait.stance_ankle_rad + 0.0 * t
        return theta, psi

    def _release_time(self, k: int) -> float:
        """When the foot of step ``k`` leaves its heel corner for its arc (-inf for arc landings).

        In double stance the attitude is linear in time; in single stance it is
        ``theta - psi`` of the two stance quintics, and the hand-over ``f = -heel_angle`` is
        found by Brent's method.
        """
        gait, step = self.gait, self.steps[k]
        linear = _linear_heel_release(gait.geometry, step)
        a = step.t_heel_strike_s + gait.double_stance_s
        if linear <= a:
            return linear
        b = self.steps[k + 1].t_heel_strike_s

        def beyond_heel(t):
            theta, psi = self._stance_angles(k, _at(t))
            return (theta - psi).v.item() + gait.geometry.heel_angle_rad

        if beyond_heel(b) >= 0.0:
            raise ParameterError(
                f"the foot landed at t = {step.t_heel_strike_s:.3f} s is still on its heel corner at "
                "the next heel-strike; reduce heel_overshoot_rad"
            )
        return float(brentq(beyond_heel, a, b, xtol=1e-14, rtol=1e-15))

    def _swing_timing(self, k: int) -> _Swing:
        """The descent starts ``descent_delay_s`` after the hip is highest (stance leg upright).

        Before that the swing leg swings freely through under the hip, where a kneeless leg has
        the most room; the descent is kept clear of the flip-up after toe-off and of the ankle
        extension before touchdown.
        """
        gait, steps = self.gait, self.steps
        a = steps[k].t_heel_strike_s + gait.double_stance_s
        b = steps[k + 1].t_heel_strike_s
        lo = max(a, a + gait.flip_s - gait.descent_delay_s)
        hi = b - gait.extend_s - gait.descent_delay_s

        def depth(t):
            _, _, (_, hy) = self._stance_hip(k, _at(t), self._on_heel(k, t))
            return -hy.v.item()

        peak = minimize_scalar(depth, bounds=(lo, hi), method="bounded", options={"xatol": 1e-9}).x
        return _Swing(a, float(peak) + gait.descent_delay_s, b)

    def _stance_hip(self, k: int, t, on_heel: bool):
        theta, psi = self._stance_angles(k, t)
        return theta, psi, _hip_over_stance(self.gait.geometry, self.steps[k], theta, psi, on_heel)

    def _on_heel(self, k: int, t: float) -> bool:
        return t < self.release[k]

    def _descent(self, k: int, t):
        """Swing leg of single stance k while its foot descends to touchdown.

        The swing foot's lowest possible point is ``foot_lift_m S(s)`` above the ground, ``S``
        the C2 smoothstep and ``s`` the fraction of the descent still to go, so the foot meets
        the ground tangentially (zero relative velocity and acceleration); the ankle extends from
        its stop to the landing angle within ``extend_s`` of touchdown (a quintic to the
        double-stance values). The leg angle solves the height in closed form
        (:func:`_leg_at_ankle`).
        """
        gait, steps = self.gait, self.steps
        sw = self.swing[k]
        mid_t = float(np.mean(t.v))
        _, _, (_, hy) = self._stance_hip(k, t, self._on_heel(k, mid_t))
        landing = steps[k + 1]
        s = (sw.touchdown - t) / (sw.touchdown - sw.descent)
        if mid_t > sw.touchdown - gait.extend_s:
            psi = _quintic(Jet(0.0), self.ds_start[k + 1].psi[landing.leg], sw.touchdown - gait.extend_s, sw.touchdown, t)
        else:
            psi = 0.0 * t
        theta = _leg_at_ankle(gait.geometry, hy, psi, gait.foot_lift_m * _smoothstep(s), landing.part, 1.0)
        return theta, psi

    def single_stance(self, k: int, t, on_heel: bool, phase: str) -> _Pose:
        """Pose in single stance k; ``phase`` is "swing" (before the descent) or "descent".

        Swing: the leg angle is a quintic from its toe-off values to those at the start of the
        descent, and the ankle retracts to its stop (flip-up) within ``flip_s`` of toe-off.
        """
        gait, steps = self.gait, self.steps
        theta_s, psi_s, hip = self._stance_hip(k, t, on_heel)
        sw = self.swing[k]
        if phase == "swing":
            leg = steps[k - 1].leg
            theta_w = _quintic(self.ds_end[k].theta[leg], self.descent_start[k], sw.toe_off, sw.descent, t)
            if float(np.mean(t.v)) < sw.toe_off + gait.flip_s:
                psi_w = _quintic(self.ds_end[k].psi[leg], Jet(0.0), sw.toe_off, sw.toe_off + gait.flip_s, t)
            else:
                psi_w = 0.0 * t
        else:
            theta_w, psi_w = self._descent(k, t)
        return _Pose(_by_leg(steps[k].leg, theta_s, theta_w), _by_leg(steps[k].leg, psi_s, psi_w), hip)

    def segments(self):
        """Time segments ``(start, end, kind, k, on_heel, phase)`` covering the plan from step 1."""
        gait, steps = self.gait, self.steps
        out = []
        for k in range(1, len(steps) - 1):
            t_k = steps[k].t_heel_strike_s
            sw = self.swing[k]
            release = self.release[k]
            cuts = {t_k, sw.toe_off, sw.toe_off + gait.flip_s, sw.descent, sw.touchdown - gait.extend_s,
                    sw.touchdown, sw.toe_off + gait.ankle_rise_s, sw.touchdown - gait.push_s}
            if t_k < release < sw.touchdown:
                cuts.add(release)
            cuts = sorted(cuts)
            for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
                mid = 0.5 * (lo + hi)
                on_heel = mid < release
                if mid < sw.toe_off:
                    out.append((lo, hi, "double", k, on_heel, ""))
                else:
                    out.append((lo, hi, "single", k, on_heel, "swing" if mid < sw.descent else "descent"))
        return out


def _swing_hip_torque(robot: RobotParameters, leg: int, theta: Jet, hip: tuple) -> np.ndarray:
    """Hip torque on the inner legs that swings leg ``leg`` as prescribed (inverse dynamics).

    For a leg pair of mass m, centre of mass d below the hip and inertia I_c about it, hanging from
    a hip accelerating at (x'', y''): ``tau = (I_c + m d^2) theta'' + m d (sin(theta) y'' +
    cos(theta) x'') + m g d sin(theta)``. The torque on the inner legs is ``tau`` when the inner
    legs swing and ``-tau`` (the reaction) when the outer legs swing.
    """
    if leg == INNER:
        m, d, i_c, sign = robot.m_b, robot.b, robot.I_b, 1.0
    else:
        m, d, i_c, sign = robot.m_a, robot.l - robot.a, robot.I_a, -1.0
    s, c = np.sin(theta.v), np.cos(theta.v)
    tau = (i_c + m * d**2) * theta.dd + m * d * (s * hip[1].dd + c * hip[0].dd) + m * robot.g * d * s
    return sign * tau


def truth_from_steps(
    steps: tuple[Step, ...], seconds: float, *, dt_s: float = 0.001, gait: GaitParameters = GaitParameters()
) -> np.ndarray:
    """Evaluate a step plan (:func:`plan_steps`) on the tick grid ``t = i dt_s``, ``0 <= t < seconds``.

    Returns
    -------
    numpy structured array of ``records.TRUTH_DTYPE``, shape ``(round(seconds / dt_s),)``
    """
    if not (0.0 < dt_s < float("inf")):
        raise ParameterError(f"dt_s must be positive and finite, got {dt_s!r}")
    if not (0.0 < seconds < float("inf")):
        raise ParameterError(f"seconds must be positive and finite, got {seconds!r}")
    return truth_at_times(steps, np.arange(int(round(seconds / dt_s))) * dt_s, gait=gait)


def truth_at_times(steps: tuple[Step, ...], t_s, *, gait: GaitParameters = GaitParameters()) -> np.ndarray:
    """Evaluate a step plan at arbitrary times (e.g. jittered sensor timestamps).

    Parameters
    ----------
    steps : tuple of Step
        A plan from :func:`plan_steps` (with the same ``gait``).
    t_s : (n,) array_like, s
        Times, in any order, within the plan (from its second heel-strike to its last).
    gait : GaitParameters

    Returns
    -------
    numpy structured array of ``records.TRUTH_DTYPE``, shape ``(n,)``, in the order of ``t_s``

    Raises
    ------
    ParameterError
        If a time lies outside the plan, or the gait is geometrically impossible with these
        parameters (an ankle beyond its retracted stop, a rolling contact off the sole, the
        swing foot below the ground).
    """
    geometry, robot = gait.geometry, gait.robot
    t_grid = np.asarray(t_s, dtype=float).reshape(-1)
    first, last = steps[1].t_heel_strike_s, steps[-1].t_heel_strike_s
    if t_grid.size and not (np.all(np.isfinite(t_grid)) and t_grid.min() >= first and t_grid.max() < last):
        raise ParameterError(f"times must lie in the plan's span [{first:.4f}, {last:.4f}) s")
    truth = empty_truth(t_grid.size)
    truth["t_s"] = t_grid
    with np.errstate(invalid="raise"):
        try:
            stepper = _Stepper(gait, steps)
        except FloatingPointError as exc:
            raise ParameterError(
                "the swing foot cannot start its descent at foot_lift_m with this gait; lower "
                "foot_lift_m or change descent_delay_s"
            ) from exc

    # Swing torques at the two ends of each double stance: the landing leg's, the lifting leg's.
    tau_start = {
        k: float(_swing_hip_torque(robot, steps[k].leg, p.theta[steps[k].leg], p.hip)[0])
        for k, p in stepper.ds_start.items()
    }
    tau_end = {
        k: float(_swing_hip_torque(robot, steps[k - 1].leg, p.theta[steps[k - 1].leg], p.hip)[0])
        for k, p in stepper.ds_end.items()
    }
    m_total = robot.total_mass
    d_outer = robot.l - robot.a
    for lo, hi, kind, k, on_heel, phase in stepper.segments():
        sel = np.nonzero((t_grid >= lo) & (t_grid < hi))[0]
        if sel.size == 0:
            continue
        t = _time(t_grid[sel])
        stance, back = steps[k], steps[k - 1]
        with np.errstate(invalid="raise"):
            try:
                if kind == "double":
                    pose = _double_stance(gait, back, stance, t, on_heel)
                else:
                    pose = stepper.single_stance(k, t, on_heel, phase)
            except FloatingPointError as exc:
                raise ParameterError(
                    f"the gait is geometrically impossible near t = {lo:.3f} s (the swing foot cannot "
                    "descend from foot_lift_m, or the legs cannot span the feet); lower foot_lift_m "
                    "or change the step"
                ) from exc
        rec = truth[sel]
        for leg, name in ((OUTER, "outer"), (INNER, "inner")):
            th, ps = pose.theta[leg], pose.psi[leg]
            rec[f"theta_{name}"] = th.v
            rec[f"theta_{name}_dot"] = th.d
            rec[f"theta_{name}_ddot"] = th.dd
            rec[f"psi_{name}"] = np.broadcast_to(ps.v, sel.shape)
            rec[f"psi_{name}_dot"] = np.broadcast_to(ps.d, sel.shape)
        hx, hy = pose.hip
        rec["hip_x"], rec["hip_x_dot"], rec["hip_x_ddot"] = hx.v, hx.d, hx.dd
        rec["hip_y"], rec["hip_y_dot"], rec["hip_y_ddot"] = hy.v, hy.d, hy.dd

        # Total normal force M (g + y_com''), centre of mass from the leg-pair masses (Table 1).
        y_com = hy - (
            robot.m_a * d_outer * np.cos(pose.theta[OUTER]) + robot.m_b * robot.b * np.cos(pose.theta[INNER])
        ) / m_total
        normal = m_total * (robot.g + y_com.dd)
        if kind == "double":
            w = (t_grid[sel] - stance.t_heel_strike_s) / gait.double_stance_s
            share = _smoothstep(w)
            loads = {stance.leg: normal * share, back.leg: normal * (1.0 - share)}
            rec["hip_torque_nm"] = (1.0 - w) * tau_start[k] + w * tau_end[k]
        else:
            loads = {stance.leg: normal}
            rec["hip_torque_nm"] = _swing_hip_torque(robot, back.leg, pose.theta[back.leg], pose.hip)
        for leg, name in ((OUTER, "outer"), (INNER, "inner")):
            if leg not in loads:
                continue
            on = stance if leg == stance.leg else back
            heel = leg == stance.leg and on_heel
            f = pose.theta[leg].v - pose.psi[leg].v
            ox, _ = _stance_centre(geometry, on, f, heel)
            ankle_x = ox - geometry.l1 * up_vector(f)[0]
            contact_x = on.touchdown_x_m if heel else ox
            rec[f"load_{name}_n"] = loads[leg]
            rec[f"contact_{name}"] = 1
            rec[f"heel_contact_{name}"] = 1 if heel else 0
            rec[f"ankle_{name}_torque_nm"] = (contact_x - ankle_x) * loads[leg]
        rec["stance"] = stance.leg
        truth[sel] = rec
    _check_geometry(truth, gait)
    return truth


def _check_geometry(truth: np.ndarray, gait: GaitParameters) -> None:
    """Raise ParameterError where the walk is impossible with the chosen parameters."""
    geometry = gait.geometry
    for name in ("outer", "inner"):
        psi = truth[f"psi_{name}"]
        if np.any(psi < -1e-9):
            i = int(np.argmin(psi))
            raise ParameterError(
                f"the {name} ankle goes {-psi[i]:.4f} rad beyond its retracted stop at "
                f"t = {truth['t_s'][i]:.3f} s; raise stance_ankle_rad or lower heel_overshoot_rad"
            )
        on_arc = truth[f"contact_{name}"].astype(bool) & ~truth[f"heel_contact_{name}"].astype(bool)
        part = lowest_part(geometry, truth[f"theta_{name}"][on_arc], psi[on_arc])
        if np.any(part != SoleContact.ARC):
            raise ParameterError(
                f"the {name} foot rolls off its sole arc while on the ground; adjust "
                "stance_ankle_rad, touchdown_sole_angle_rad or the step length"
            )
    for name in ("outer", "inner"):
        swing = truth[f"contact_{name}"] == 0
        if not np.any(swing):
            continue
        _, y_low, _ = hip_to_lowest_point(geometry, truth[f"theta_{name}"][swing], truth[f"psi_{name}"][swing])
        clearance = truth["hip_y"][swing] + y_low
        if np.any(clearance < -1e-9):
            i = int(np.argmin(clearance))
            raise ParameterError(
                f"the swinging {name} foot goes {-clearance[i] * 1e3:.2f} mm below the ground; "
                "raise stance_ankle_rad or lower foot_lift_m"
            )


def walking_truth(
    seconds: float, rng, *, dt_s: float = 0.001, gait: GaitParameters = GaitParameters()
) -> np.ndarray:
    """Truth of a walk on flat ground, ``seconds`` long at ``dt_s`` (seeded, deterministic).

    Parameters
    ----------
    seconds : float
        Duration, s; the array has ``round(seconds / dt_s)`` ticks at ``t = i dt_s``.
    rng : numpy.random.Generator or int
        Step-to-step variability (:func:`plan_steps`).
    dt_s : float
        Tick, s.
    gait : GaitParameters

    Returns
    -------
    numpy structured array of ``records.TRUTH_DTYPE``
        Model-convention angles (theta CCW from vertical of the foot->hip axis; psi per
        :mod:`ranger_est.model.feet`), hip position, velocity and acceleration (world x forward,
        y up, ground at y = 0), loads, contacts, heel-corner contacts, stance leg (C-2.1: the leg
        that struck last, so the front leg in double stance) and torques.
    """
    steps = plan_steps(seconds, rng, gait)
    return truth_from_steps(steps, seconds, dt_s=dt_s, gait=gait)
