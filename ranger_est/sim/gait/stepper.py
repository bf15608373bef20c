"""Poses of a step plan at any times: the single-stance curves between the double stances.

:class:`Stepper` caches the poses at both ends of every double stance and, per single stance,
the heel-corner hand-over and the swing timing; it evaluates the pose of any time segment in
jets (:mod:`.jet`), so the walk is C2 across every join.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from ...errors import ParameterError
from .geometry import (
    Pose,
    by_leg,
    double_stance,
    hip_over_stance,
    leg_at_ankle,
    linear_heel_release,
)
from .jet import Jet, instant_jet, quintic, smoothstep
from .parameters import GaitParameters, Step


class _Swing(NamedTuple):
    """Timing of one swing: toe-off, start of the height-controlled descent, touchdown (s)."""

    toe_off: float
    descent: float
    touchdown: float


class Stepper:
    """Evaluates poses of the plan at any times (jets), with the double-stance joins cached."""

    def __init__(self, gait: GaitParameters, steps: tuple[Step, ...]):
        self.gait = gait
        self.steps = steps
        geometry = gait.geometry
        self.ds_start: dict[int, Pose] = {}
        self.ds_end: dict[int, Pose] = {}
        for k in range(1, len(steps)):
            t_k = steps[k].t_heel_strike_s
            a = t_k + gait.double_stance_s
            release = linear_heel_release(geometry, steps[k])
            self.ds_start[k] = double_stance(gait, steps[k - 1], steps[k], instant_jet(t_k), t_k < release)
            self.ds_end[k] = double_stance(gait, steps[k - 1], steps[k], instant_jet(a), a < release)
        self.release = {k: self._release_time(k) for k in range(1, len(steps) - 1)}
        self.swing = {k: self._swing_timing(k) for k in range(1, len(steps) - 1)}
        self.descent_start = {k: self._descent(k, instant_jet(self.swing[k].descent))[0] for k in self.swing}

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
        theta = quintic(start.theta[leg], end.theta[leg], a, b, t)
        mid_t = float(np.mean(t.v))
        hold = Jet(gait.stance_ankle_rad)
        if mid_t < a + gait.ankle_rise_s:
            psi = quintic(start.psi[leg], hold, a, a + gait.ankle_rise_s, t)
        elif mid_t > b - gait.push_s:
            psi = quintic(hold, end.psi[leg], b - gait.push_s, b, t)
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
        linear = linear_heel_release(gait.geometry, step)
        a = step.t_heel_strike_s + gait.double_stance_s
        if linear <= a:
            return linear
        b = self.steps[k + 1].t_heel_strike_s

        def beyond_heel(t):
            theta, psi = self._stance_angles(k, instant_jet(t))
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
            _, _, (_, hy) = self._stance_hip(k, instant_jet(t), self._on_heel(k, t))
            return -hy.v.item()

        peak = minimize_scalar(depth, bounds=(lo, hi), method="bounded", options={"xatol": 1e-9}).x
        return _Swing(a, float(peak) + gait.descent_delay_s, b)

    def _stance_hip(self, k: int, t, on_heel: bool):
        theta, psi = self._stance_angles(k, t)
        return theta, psi, hip_over_stance(self.gait.geometry, self.steps[k], theta, psi, on_heel)

    def _on_heel(self, k: int, t: float) -> bool:
        return t < self.release[k]

    def _descent(self, k: int, t):
        """Swing leg of single stance k while its foot descends to touchdown.

        The swing foot's lowest possible point is ``foot_lift_m S(s)`` above the ground, ``S``
        the C2 smoothstep and ``s`` the fraction of the descent still to go, so the foot meets
        the ground tangentially (zero relative velocity and acceleration); the ankle extends from
        its stop to the landing angle within ``extend_s`` of touchdown (a quintic to the
        double-stance values). The leg angle solves the height in closed form
        (:func:`leg_at_ankle`).
        """
        gait, steps = self.gait, self.steps
        sw = self.swing[k]
        mid_t = float(np.mean(t.v))
        _, _, (_, hy) = self._stance_hip(k, t, self._on_heel(k, mid_t))
        landing = steps[k + 1]
        s = (sw.touchdown - t) / (sw.touchdown - sw.descent)
        if mid_t > sw.touchdown - gait.extend_s:
            psi = quintic(Jet(0.0), self.ds_start[k + 1].psi[landing.leg], sw.touchdown - gait.extend_s, sw.touchdown, t)
        else:
            psi = 0.0 * t
        theta = leg_at_ankle(gait.geometry, hy, psi, gait.foot_lift_m * smoothstep(s), landing.part, 1.0)
        return theta, psi

    def single_stance(self, k: int, t, on_heel: bool, phase: str) -> Pose:
        """Pose in single stance k; ``phase`` is "swing" (before the descent) or "descent".

        Swing: the leg angle is a quintic from its toe-off values to those at the start of the
        descent, and the ankle retracts to its stop (flip-up) within ``flip_s`` of toe-off.
        """
        gait, steps = self.gait, self.steps
        theta_s, psi_s, hip = self._stance_hip(k, t, on_heel)
        sw = self.swing[k]
        if phase == "swing":
            leg = steps[k - 1].leg
            theta_w = quintic(self.ds_end[k].theta[leg], self.descent_start[k], sw.toe_off, sw.descent, t)
            if float(np.mean(t.v)) < sw.toe_off + gait.flip_s:
                psi_w = quintic(self.ds_end[k].psi[leg], Jet(0.0), sw.toe_off, sw.toe_off + gait.flip_s, t)
            else:
                psi_w = 0.0 * t
        else:
            theta_w, psi_w = self._descent(k, t)
        return Pose(by_leg(steps[k].leg, theta_s, theta_w), by_leg(steps[k].leg, psi_s, psi_w), hip)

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
