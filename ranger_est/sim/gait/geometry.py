"""Where the legs are while the feet of planned steps are on the ground.

A foot on its arc rolls without slipping from its touchdown point; a foot landed on its heel
corner pivots about it until its arc meets the ground, then rolls. In single stance the hip
follows from the stance foot and the stance leg's angles (:func:`hip_over_stance`); in double
stance it is the upper intersection of the two circles of radius ``l2`` about the ankles
(:func:`double_stance_at`), with both foot attitudes linear in time (:func:`double_stance`).
Every function takes values or :class:`~.jet.Jet` s alike.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ...model.feet import SoleContact, WalkerGeometry, up_vector
from .parameters import OUTER, GaitParameters, Step


class Pose(NamedTuple):
    """Jets of an instant or a segment: leg and ankle angles by leg (outer, inner), hip (x, y)."""

    theta: tuple
    psi: tuple
    hip: tuple


def by_leg(leg_a: int, value_a, value_b) -> tuple:
    """``(outer, inner)`` from the value of leg ``leg_a`` and that of the other leg."""
    return (value_a, value_b) if leg_a == OUTER else (value_b, value_a)


def front_attitude(step: Step, t):
    """Attitude of the foot of ``step`` in the double stance its touchdown starts (linear)."""
    return step.touchdown_attitude_rad + step.front_roll_rate_rad_s * (t - step.t_heel_strike_s)


def back_attitude(step: Step, t):
    """Attitude of the foot of ``step`` in the next double stance, as the back foot (linear)."""
    t_next = step.t_heel_strike_s + step.period_s
    return step.final_attitude_rad + step.back_roll_rate_rad_s * (t - t_next)


def linear_heel_release(geometry: WalkerGeometry, step: Step) -> float:
    """When a heel-landed foot reaches its arc if its front attitude rate held (-inf for arcs)."""
    if step.part != SoleContact.HEEL:
        return -np.inf
    return step.t_heel_strike_s + (
        -geometry.heel_angle_rad - step.touchdown_attitude_rad
    ) / step.front_roll_rate_rad_s


def stance_centre(geometry: WalkerGeometry, step: Step, f, on_heel: bool):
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


def hip_over_stance(geometry: WalkerGeometry, step: Step, theta, psi, on_heel: bool):
    """Hip position from the stance foot on the ground and the stance leg's angles."""
    f = theta - psi
    ox, oy = stance_centre(geometry, step, f, on_heel)
    fx, fy = up_vector(f)
    lx, ly = up_vector(theta)
    return ox - geometry.l1 * fx + geometry.l2 * lx, oy - geometry.l1 * fy + geometry.l2 * ly


def leg_at_attitude(geometry: WalkerGeometry, hip_y, f, part: int):
    """Front leg angle that puts a foot of attitude ``f`` on the ground with its ``part``.

    ``y_H - l2 cos(theta) + l1 cos(f) - c = 0`` with ``c = R`` for the arc and
    ``R cos(f + heel_angle)`` for the heel corner.
    """
    if part == SoleContact.HEEL:
        depth = geometry.sole_radius_m * np.cos(f + geometry.heel_angle_rad)
    else:
        depth = geometry.sole_radius_m
    return np.arccos((hip_y + geometry.l1 * np.cos(f) - depth) / geometry.l2)


def leg_at_ankle(geometry: WalkerGeometry, hip_y, psi, height, part: int, sign: float):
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


def double_stance_at(gait: GaitParameters, back: Step, front: Step, f_b, f_f, front_on_heel: bool) -> Pose:
    """Both feet on the ground at attitudes ``f_b``, ``f_f``: the hip from the two ankles.

    The back foot rolls on its arc; the front foot rolls on its arc or pivots on its heel
    corner. The hip is the upper intersection of the circles of radius ``l2`` about the ankles.
    """
    geometry = gait.geometry
    l1, l2 = geometry.l1, geometry.l2
    obx, oby = stance_centre(geometry, back, f_b, False)
    ofx, ofy = stance_centre(geometry, front, f_f, front_on_heel)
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
    return Pose(
        by_leg(back.leg, theta_b, theta_f),
        by_leg(back.leg, theta_b - f_b, theta_f - f_f),
        (hx, hy),
    )


def double_stance(gait: GaitParameters, back: Step, front: Step, t, front_on_heel: bool) -> Pose:
    """Double stance at times ``t``: both attitudes linear in time (:func:`double_stance_at`)."""
    return double_stance_at(gait, back, front, back_attitude(back, t), front_attitude(front, t), front_on_heel)
