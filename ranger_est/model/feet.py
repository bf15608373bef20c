"""Geometry of the Ranger's legs and feet for walking (hardware facts sheet; paper, C-2.1, C-3.2).

The walking model is planar: a leg pair is a rigid bar from the hip H to the ankle A, and each
foot turns about its ankle. The sole is a circular arc of radius ``R`` about the foot's *virtual
centre* O, which sits ``l1`` from the ankle on the far side of the ankle from the sole (so the
sole passes ``R - l1`` from the ankle axle at its closest). Beyond the heel end of the arc the
foot touches the ground at its heel corner, beyond the toe end at its toe corner.

Frame and angles
----------------
World x is the walking direction, y is up. With the up-vector ``u(a) = (-sin a, cos a)``:

``theta`` (leg angle)
    The leg's ankle->hip axis from vertical, counterclockwise positive:
    ``H = A + l2 u(theta)``. A leg whose foot is in front of the hip has ``theta > 0`` (model
    convention, ``records.TRUTH_FIELDS``).
``psi`` (ankle angle)
    The paper's ``psi`` (C-2.1, "angle between the top of the foot and the leg") in the form in
    which Eq. C-1 uses it: the angle OAB from the leg's ankle->hip axis to the ankle->virtual-centre
    ray, measured clockwise, i.e. positive as the toe goes down (extension)::

        O = A + l1 u(theta - psi)

    ``psi = 0`` is the retracted stop ("feet retracted to their limits", C-3.1), where the virtual
    centre lies on the leg axis above the ankle; the foot cannot retract further, so ``psi >= 0``.
    Retracting (the flip-up in swing) makes ``psi`` decrease, as the paper's sign of the ankle
    rates says ("measured negative as the foot retracts"). Eq. C-1 writes ``OAB = |psi_W|`` and
    ``BCD = |psi_T|``; with this convention both are simply ``psi``.
``f = theta - psi`` (foot orientation)
    The ankle->virtual-centre ray from vertical, counterclockwise positive; a function of the
    foot's attitude alone. A foot rolling forward on its arc has decreasing ``f``.
``alpha`` (sole angle)
    A point of the sole, as the angle about the virtual centre from the centre->ankle ray, positive
    toward the toe: ``S(alpha) = O - R u(f + alpha)``. The sole spans
    ``heel_angle_rad <= alpha <= toe_angle_rad`` (-5 deg to +30 deg, hardware facts). On flat
    ground the arc point directly below O has ``alpha = -f = psi - theta``
    (:func:`ground_sole_angle`).

All functions are written with plain arithmetic and ``numpy`` ufuncs (``sin``, ``cos``,
``sqrt``, ``arctan2``, ``arccos``), so they accept floats, arrays, and any array-like type that
implements those ufuncs (the gait generator passes Taylor jets through them to get exact
derivatives). Positions are returned as ``(x, y)`` tuples of such objects. The scalar ones are
registered with :func:`numba.extending.register_jitable`, so compiled code (the double-stance
solver of :mod:`.double_stance`) calls them as they are, on a :data:`FootGeometry`.
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from enum import IntEnum
from math import radians

import numpy as np
from numba.extending import register_jitable

from ..errors import ParameterError


class SoleContact(IntEnum):
    """Which part of a foot touches the ground."""

    ARC = 0
    HEEL = 1
    TOE = 2


@dataclass(frozen=True)
class WalkerGeometry:
    """Leg and foot geometry for walking; defaults from the hardware facts sheet (later robot).

    The balance model's ``RobotParameters.l = 1 m`` (paper, Table 1) is foot contact to hip. For
    walking the leg is split as in Eq. C-1: ``l2 = AB = BC`` hip to ankle, ``l1 = OA = CD`` ankle to
    virtual centre. The facts sheet's "leg length 0.96 m" is taken as hip to ankle joint: the
    sheet describes the foot separately (arc, virtual centre, sole 0.06 m from the ankle axle), and
    with 0.96 m to the ankle the hip of a robot standing upright on its arcs is
    ``0.96 + 0.20 - 0.14 = 1.02 m`` above the ground, which agrees with the paper's contact-to-hip
    ``l = 1 m``; reading 0.96 m as hip to ground would leave the foot no room.

    Attributes
    ----------
    leg_length_m : float
        l2, hip to ankle joint, m (hardware facts: 0.96). Not the pendulum model's leg length
        ``RobotParameters.l`` (foot contact to hip, 1 m).
    ankle_to_centre_m : float
        l1, ankle joint to the sole arc's virtual centre, m (hardware facts: 0.14).
    sole_radius_m : float
        R, radius of the sole arc, m (hardware facts: 0.20).
    heel_angle_rad : float
        Sole angle of the heel end of the arc (the heel corner), rad (hardware facts: -5 deg).
    toe_angle_rad : float
        Sole angle of the toe end of the arc (the toe corner), rad (hardware facts: +30 deg).
    """

    leg_length_m: float = 0.96
    ankle_to_centre_m: float = 0.14
    sole_radius_m: float = 0.20
    heel_angle_rad: float = radians(-5.0)
    toe_angle_rad: float = radians(30.0)

    def __post_init__(self) -> None:
        for name in ("leg_length_m", "ankle_to_centre_m", "sole_radius_m"):
            value = getattr(self, name)
            if not (0.0 < value < float("inf")):
                raise ParameterError(f"WalkerGeometry.{name} must be a positive finite length in m, got {value!r}")
        if not self.sole_radius_m > self.ankle_to_centre_m:
            raise ParameterError(
                "WalkerGeometry.sole_radius_m must exceed ankle_to_centre_m (the sole passes below "
                f"the ankle), got {self.sole_radius_m!r} <= {self.ankle_to_centre_m!r}"
            )
        if not (-np.pi / 2 < self.heel_angle_rad < self.toe_angle_rad < np.pi / 2):
            raise ParameterError(
                "WalkerGeometry needs -pi/2 < heel_angle_rad < toe_angle_rad < pi/2, got "
                f"{self.heel_angle_rad!r}, {self.toe_angle_rad!r}"
            )

    @property
    def l1(self) -> float:
        """Eq. C-1's l1 = OA = CD, m."""
        return self.ankle_to_centre_m

    @property
    def l2(self) -> float:
        """Eq. C-1's l2 = AB = BC, m."""
        return self.leg_length_m

    @property
    def standing_hip_height_m(self) -> float:
        """Hip height of a leg standing upright at the retracted stop on its arc, m."""
        return self.leg_length_m + self.sole_radius_m - self.ankle_to_centre_m

    def compiled(self) -> FootGeometry:
        """The geometry as the record compiled code takes (:data:`FootGeometry`)."""
        return FootGeometry(self.l1, self.l2, self.sole_radius_m, self.heel_angle_rad, self.toe_angle_rad)


#: The geometry as compiled code takes it: a named tuple with the attribute names the functions
#: of this module read (``l1``, ``l2``, ``sole_radius_m``, ``heel_angle_rad``, ``toe_angle_rad``).
FootGeometry = namedtuple("FootGeometry", ("l1", "l2", "sole_radius_m", "heel_angle_rad", "toe_angle_rad"))


@register_jitable
def up_vector(angle):
    """``u(angle) = (-sin angle, cos angle)``: the unit vector ``angle`` CCW from vertical up."""
    return -np.sin(angle), np.cos(angle)


def foot_orientation(theta, psi):
    """Foot orientation ``f = theta - psi``, rad (ankle->virtual-centre ray from vertical, CCW +)."""
    return theta - psi


@register_jitable
def ground_sole_angle(theta, psi):
    """Sole angle of the arc point whose outward normal points straight down, rad.

    On flat ground this is where the arc touches: ``alpha = psi - theta``. The arc touches when it
    lies within ``[heel_angle_rad, toe_angle_rad]``; below the heel end the heel corner is the
    lowest point of the foot, above the toe end the toe corner.
    """
    return psi - theta


def lowest_part(geometry: WalkerGeometry, theta, psi) -> np.ndarray:
    """Which part of each foot is lowest: ``SoleContact`` codes, array of ``theta``'s shape.

    The foot outline is the sole arc between its two corners; between the corners and the ankle
    the outline stays above the corners for every attitude the gait uses.
    """
    alpha = np.asarray(ground_sole_angle(theta, psi), dtype=float)
    code = np.full(alpha.shape, int(SoleContact.ARC), dtype=np.int8)
    code[alpha < geometry.heel_angle_rad] = int(SoleContact.HEEL)
    code[alpha > geometry.toe_angle_rad] = int(SoleContact.TOE)
    return code


@register_jitable
def ankle_to_centre(geometry: WalkerGeometry, theta, psi):
    """Virtual centre O relative to the ankle A: ``l1 u(theta - psi)``, m, ``(x, y)``."""
    ux, uy = up_vector(theta - psi)
    return geometry.l1 * ux, geometry.l1 * uy


@register_jitable
def centre_to_sole(geometry: WalkerGeometry, theta, psi, sole_angle):
    """Sole point at ``sole_angle`` relative to the virtual centre: ``-R u(f + alpha)``, m."""
    ux, uy = up_vector(theta - psi + sole_angle)
    return -geometry.sole_radius_m * ux, -geometry.sole_radius_m * uy


def contact_sole_angle(geometry: WalkerGeometry, theta, psi, part: SoleContact):
    """Sole angle of the point that touches when ``part`` touches, rad."""
    if part == SoleContact.ARC:
        return ground_sole_angle(theta, psi)
    if part == SoleContact.HEEL:
        return geometry.heel_angle_rad + 0.0 * theta
    if part == SoleContact.TOE:
        return geometry.toe_angle_rad + 0.0 * theta
    raise ParameterError(f"part must be a SoleContact (ARC, HEEL or TOE), got {part!r}")


def centre_to_contact(geometry: WalkerGeometry, theta, psi, part: SoleContact):
    """Contact point relative to the virtual centre when ``part`` touches flat ground, m.

    For the arc this is ``(0, -R)`` (the point straight below O); for a corner it is that corner.
    """
    if part == SoleContact.ARC:
        zero = 0.0 * theta
        return zero, zero - geometry.sole_radius_m
    return centre_to_sole(geometry, theta, psi, contact_sole_angle(geometry, theta, psi, part))


@register_jitable
def hip_to_ankle(geometry: WalkerGeometry, theta):
    """Ankle A relative to the hip H: ``-l2 u(theta)``, m."""
    ux, uy = up_vector(theta)
    return -geometry.l2 * ux, -geometry.l2 * uy


@register_jitable
def hip_to_centre(geometry: WalkerGeometry, theta, psi):
    """Virtual centre O relative to the hip H, m."""
    ax, ay = hip_to_ankle(geometry, theta)
    ox, oy = ankle_to_centre(geometry, theta, psi)
    return ax + ox, ay + oy


def hip_to_contact(geometry: WalkerGeometry, theta, psi, part: SoleContact):
    """The touching point of ``part`` relative to the hip, m (see :func:`centre_to_contact`)."""
    ox, oy = hip_to_centre(geometry, theta, psi)
    cx, cy = centre_to_contact(geometry, theta, psi, part)
    return ox + cx, oy + cy


def hip_to_lowest_point(geometry: WalkerGeometry, theta, psi):
    """Lowest point of each foot relative to the hip, m, and its ``SoleContact`` code.

    Numpy arrays only (the part is chosen per element).

    Returns
    -------
    x, y : arrays of the broadcast shape of ``theta`` and ``psi``, m
    part : int8 array of ``SoleContact`` codes
    """
    theta, psi = np.broadcast_arrays(np.asarray(theta, dtype=float), np.asarray(psi, dtype=float))
    part = lowest_part(geometry, theta, psi)
    x = np.empty(theta.shape)
    y = np.empty(theta.shape)
    for code in SoleContact:
        sel = part == int(code)
        if np.any(sel):
            x[sel], y[sel] = hip_to_contact(geometry, theta[sel], psi[sel], code)
    return x, y, part
