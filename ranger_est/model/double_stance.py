"""Double-stance kinematics: the paper's Eqs. C-1 and C-2, and a general solver (paper, C-3.2, C-4).

When both feet touch flat ground, the relative angles the encoders measure (hip angle ``phi`` and
the two ankle angles ``psi``) fix the absolute leg angles. Appendix C-3.2 derives this for both
feet on their arcs (Eq. C-1, C-2); C-4 notes that it fails when a foot touches on its heel
corner. Angles and points follow :mod:`ranger_est.model.feet`.

Eq. C-1 and C-2 as printed are right
------------------------------------
Label the back (swing, W) leg's virtual centre O and ankle A, the hip B, the front (stance, T)
leg's ankle C and virtual centre D. In a frame that turns with the swing leg, ``j`` along A->B and
``i`` perpendicular to it toward the front foot, the feet convention of :mod:`.feet` gives

* ``A - O = -l1 (sin psi_A, cos psi_A)``  (``O = A + l1 u(theta_W - psi_A)``, rotated by
  ``-theta_W``)
* ``B - A = (0, l2)``
* ``C - B = l2 (sin phi, -cos phi)``  (the front leg is ``phi`` counterclockwise from the back
  one)
* ``D - C = l1 (-sin(phi - psi_C), cos(phi - psi_C))``

whose sum is exactly the printed Eq. C-1. Both virtual centres are ``R`` above the ground when
both arcs touch, so ``O -> D`` is horizontal in the world: turning the frame vector by the model
angle ``theta_W`` must give a zero vertical component, ``sin(theta_W) i + cos(theta_W) j = 0``,
i.e. ``tan(-theta_W) = j / i``. The paper's swing-leg angle is "positive from vertical to back",
``-theta_W``, so ``tan(theta_W,paper) = j / i``, and dividing by ``l1`` gives the printed Eq. C-2
term for term. There is no transcription error. Its conditions of validity are:

1. both feet on their arcs (C-4); with a heel corner the centre of that foot is lower than ``R``
   by ``R (1 - cos delta)``, ``delta`` the attitude beyond the heel end, and Eq. C-2 is off by
   about that height over the distance ``|OD|`` (quantified in ``docs/gait.md``);
2. the stance leg in front: Eq. C-2 uses ``|phi|``, so with the back leg labelled stance it
   returns the mirror image of the right answer;
3. ``psi`` measured as OAB from the retracted stop with the virtual centre on the leg axis at
   ``psi = 0`` (:mod:`.feet`); the ``|psi|`` of the paper are then just ``psi``;
4. the plain arctangent: the denominator is the horizontal distance ``|OD| / l1 > 0``.

:func:`solve_double_stance` drops conditions 1 and 2: signed angles, either leg in front, each
foot on its arc or on a corner, in closed form.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba.extending import register_jitable

from ..errors import ParameterError
from ..jit import kernel
from .feet import (
    SoleContact,
    WalkerGeometry,
    centre_to_sole,
    ground_sole_angle,
    hip_to_centre,
    hip_to_lowest_point,
)


def eq_c1(psi_a, phi, psi_c, l1: float, l2: float):
    """Eq. C-1: the vector from the swing foot's arc centre O to the stance foot's arc centre D.

    In the frame of Figure C-11(b): ``j`` along the swing leg (ankle A to hip B), ``i``
    perpendicular to it toward the stance foot.

    Parameters
    ----------
    psi_a : array_like, rad
        ``psi_A = |psi_W|``, the swing (back) ankle angle (angle OAB).
    phi : array_like, rad
        ``|phi|``, the hip angle between the legs (angle ABC).
    psi_c : array_like, rad
        ``psi_C = |psi_T|``, the stance (front) ankle angle (angle BCD).
    l1, l2 : float, m
        Ankle to arc centre (OA = CD) and leg length (AB = BC).

    Returns
    -------
    i, j : arrays, m
        Components of ``r_{O->D}``.
    """
    i = -l1 * np.sin(psi_a) + l2 * np.sin(phi) - l1 * np.sin(phi - psi_c)
    j = -l1 * np.cos(psi_a) + l2 * (1.0 - np.cos(phi)) + l1 * np.cos(phi - psi_c)
    return i, j


def eq_c2(psi_a, phi, psi_c, l1: float, l2: float):
    """Eq. C-2, as printed: the swing-leg angle from double-stance geometry, legacy sign.

    ``theta_W = atan[(r - cos psi_A - r cos phi + cos(phi - psi_C)) /
    (-sin psi_A + r sin phi - sin(phi - psi_C))]`` with ``r = l2 / l1``.

    Valid only with both feet on their arcs and the stance leg in front (module docstring).

    Parameters
    ----------
    psi_a, phi, psi_c : array_like, rad
        As for :func:`eq_c1` (magnitudes: ``|psi_W|``, ``|phi|``, ``|psi_T|``).
    l1, l2 : float, m

    Returns
    -------
    array, rad
        ``AngleSwingLeg``: the swing leg's absolute angle, positive from vertical to the back
        (the model's ``-theta`` of the swing leg).
    """
    r = l2 / l1
    numerator = r - np.cos(psi_a) - r * np.cos(phi) + np.cos(phi - psi_c)
    denominator = -np.sin(psi_a) + r * np.sin(phi) - np.sin(phi - psi_c)
    return np.arctan(numerator / denominator)


def distance_to_heel_strike_as_printed(angle_stance_leg, angle_swing_leg):
    """``DistanceToHeelStrike`` of C-2.2.4: ``cos(AngleStanceLeg) - cos(AngleSwingLeg)``, m.

    The paper's approximation for unit legs and equal foot attitudes; compare
    :func:`swing_foot_clearance`, the exact distance.
    """
    return np.cos(angle_stance_leg) - np.cos(angle_swing_leg)


def swing_foot_clearance(geometry: WalkerGeometry, theta_stance, psi_stance, theta_swing, psi_swing):
    """Height of the swing foot's lowest point above flat ground, stance foot resting on it, m.

    The exact quantity that ``DistanceToHeelStrike`` approximates (minimum distance from the
    bottom of the swing foot to the ground). Negative values mean the swing foot would be below
    the ground. Model convention angles (:mod:`.feet`).
    """
    _, y_stance, _ = hip_to_lowest_point(geometry, theta_stance, psi_stance)
    _, y_swing, _ = hip_to_lowest_point(geometry, theta_swing, psi_swing)
    return y_swing - y_stance


class DoubleStance(NamedTuple):
    """Absolute configuration of a double stance on flat ground (model convention).

    Attributes
    ----------
    theta_outer, theta_inner : arrays, rad
        Absolute leg angles; ``theta_inner - theta_outer = phi``.
    hip_height_m : array, m
        Hip height above the ground.
    part_outer, part_inner : int8 arrays
        ``SoleContact`` code of the part of each foot that touches.
    consistent : bool array
        True where each touching part is also that foot's lowest point and the hip is above the
        ground, so the solution is a physically possible stance (e.g. an ARC assumption whose arc
        point would lie beyond the heel end is not).
    """

    theta_outer: np.ndarray
    theta_inner: np.ndarray
    hip_height_m: np.ndarray
    part_outer: np.ndarray
    part_inner: np.ndarray
    consistent: np.ndarray


# ---------------------------------------------------------------------------------------------
# the solver, scalar (compiled code calls it; the array functions below loop it compiled)
# ---------------------------------------------------------------------------------------------

_ARC, _HEEL, _TOE = int(SoleContact.ARC), int(SoleContact.HEEL), int(SoleContact.TOE)


@register_jitable
def lowest_part_code(geo, theta, psi):
    """SoleContact code of the lowest part of a foot (the scalar :func:`.feet.lowest_part`)."""
    alpha = ground_sole_angle(theta, psi)
    if alpha < geo.heel_angle_rad:
        return _HEEL
    if alpha > geo.toe_angle_rad:
        return _TOE
    return _ARC


@register_jitable
def defining_point(geo, theta, psi, part):
    """Body point of a foot that defines its contact, relative to the hip, and its height above
    the ground when it touches, m.

    Arc: the virtual centre, ``R`` above the ground; corner: the corner, on the ground.
    """
    ox, oy = hip_to_centre(geo, theta, psi)
    if part == _ARC:
        return ox, oy, geo.sole_radius_m
    angle = geo.heel_angle_rad if part == _HEEL else geo.toe_angle_rad
    cx, cy = centre_to_sole(geo, theta, psi, angle)
    return ox + cx, oy + cy, 0.0


@register_jitable
def _wrap(angle):
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@register_jitable
def is_resting(geo, theta, phi, psi_outer, psi_inner, part_outer, part_inner):
    """Whether the double stance at ``theta`` stands: each assumed touching part is its foot's
    lowest part, and the hip is above the ground (False for NaN)."""
    return (not math.isnan(theta) and lowest_part_code(geo, theta, psi_outer) == part_outer
            and lowest_part_code(geo, theta + phi, psi_inner) == part_inner
            and hip_height(geo, theta, psi_outer, part_outer) > 0.0)


@register_jitable
def solve_outer(geo, phi, psi_outer, psi_inner, part_outer, part_inner):
    """Outer leg angle of a double stance with the given touching parts, rad (NaN: none).

    Rotating the rigid relative configuration by theta about the hip maps a point p to a height
    ``p_x sin(theta) + p_y cos(theta)``; both defining points at their ground depths gives
    ``rho sin(theta + beta) = c_inner - c_outer`` with ``v = p_inner - p_outer``,
    ``rho = |v|``, ``beta = atan2(v_y, v_x)``: two roots. The physical one is the root at which
    each assumed part is its foot's lowest part (:func:`is_resting`); where both roots or neither
    qualify, the root nearer upright (it keeps the feet below the hip). Nearer upright alone is not
    enough: with a foot on a corner and the legs nearly together, ``rho`` is small and both roots
    lie within a few tenths of a radian of upright, and the nearer one can put the assumed corner
    above the ground's touching point (``tests/test_double_stance_toe.py``).
    """
    po_x, po_y, c_o = defining_point(geo, 0.0, psi_outer, part_outer)
    pi_x, pi_y, c_i = defining_point(geo, phi, psi_inner, part_inner)
    vx = pi_x - po_x
    vy = pi_y - po_y
    rho = math.hypot(vx, vy)
    beta = math.atan2(vy, vx)
    ratio = (c_i - c_o) / rho if rho > 0.0 else math.nan
    if not (-1.0 <= ratio <= 1.0):
        return math.nan
    s = math.asin(ratio)
    c0 = _wrap(s - beta)
    c1 = _wrap(math.pi - s - beta)
    near, far = (c1, c0) if abs(c1) < abs(c0) else (c0, c1)
    if (not is_resting(geo, near, phi, psi_outer, psi_inner, part_outer, part_inner)
            and is_resting(geo, far, phi, psi_outer, psi_inner, part_outer, part_inner)):
        return far
    return near


@register_jitable
def hip_height(geo, theta, psi_outer, part_outer):
    """Height of the hip above the ground in a double stance with outer leg angle ``theta``, m
    (minus the height of the outer contact point relative to the hip)."""
    po_x, po_y, c_o = defining_point(geo, 0.0, psi_outer, part_outer)
    return -(po_x * math.sin(theta) + po_y * math.cos(theta) - c_o)


@register_jitable
def solve_outer_resting(geo, phi, psi_outer, psi_inner):
    """Double stance with each foot resting on its lowest part (the scalar
    :func:`solve_double_stance_resting`).

    From both arcs, re-choose each foot's touching part as its lowest part at the last solution
    until the choice is stable (at most six times). The fixed point can walk into a pair of parts
    that has no solution, or settle on the upside-down root (e.g. the back foot on its toe corner
    with the legs nearly together and a large sole radius); then every pair of parts is tried and
    the first that stands (:func:`is_resting`) is taken. It is the only one: for two convex feet
    on flat ground there are two common supporting lines, and only one has the hip above the
    ground.

    Returns
    -------
    theta_outer : float, rad (NaN where the feet coincide)
    part_outer, part_inner : int
        SoleContact codes of the touching parts.
    consistent : bool
        Each touching part is that foot's lowest point and the hip is above the ground.
    """
    part_o = _ARC
    part_i = _ARC
    theta = math.nan
    for _ in range(6):
        theta = solve_outer(geo, phi, psi_outer, psi_inner, part_o, part_i)
        if math.isnan(theta):
            break
        new_o = lowest_part_code(geo, theta, psi_outer)
        new_i = lowest_part_code(geo, theta + phi, psi_inner)
        if new_o == part_o and new_i == part_i:
            if hip_height(geo, theta, psi_outer, part_o) > 0.0:
                return theta, part_o, part_i, True
            break
        part_o = new_o
        part_i = new_i
    for try_o in (_ARC, _HEEL, _TOE):
        for try_i in (_ARC, _HEEL, _TOE):
            candidate = solve_outer(geo, phi, psi_outer, psi_inner, try_o, try_i)
            if is_resting(geo, candidate, phi, psi_outer, psi_inner, try_o, try_i):
                return candidate, try_o, try_i, True
    return theta, part_o, part_i, False


@kernel
def _solve_each(geo, phi, psi_outer, psi_inner, part_outer, part_inner, theta, height, consistent):
    for i in range(phi.shape[0]):
        th = solve_outer(geo, phi[i], psi_outer[i], psi_inner[i], part_outer[i], part_inner[i])
        theta[i] = th
        height[i] = hip_height(geo, th, psi_outer[i], part_outer[i])
        consistent[i] = is_resting(geo, th, phi[i], psi_outer[i], psi_inner[i], part_outer[i],
                                   part_inner[i])


@kernel
def _solve_each_resting(geo, phi, psi_outer, psi_inner, part_outer, part_inner, theta, height,
                        consistent):
    for i in range(phi.shape[0]):
        th, po, pi_, ok = solve_outer_resting(geo, phi[i], psi_outer[i], psi_inner[i])
        theta[i] = th
        part_outer[i] = po
        part_inner[i] = pi_
        height[i] = hip_height(geo, th, psi_outer[i], po)
        consistent[i] = ok


# ---------------------------------------------------------------------------------------------
# array forms
# ---------------------------------------------------------------------------------------------


def _as_parts(part, shape):
    codes = np.broadcast_to(np.asarray(part, dtype=np.int8), shape).copy()
    valid = {int(c) for c in SoleContact}
    if not set(np.unique(codes).tolist()) <= valid:
        raise ParameterError(f"contact parts must be SoleContact codes {sorted(valid)}, got {part!r}")
    return codes


def _flat_angles(phi, psi_outer, psi_inner):
    phi, psi_outer, psi_inner = (
        np.asarray(a, dtype=float) for a in np.broadcast_arrays(phi, psi_outer, psi_inner)
    )
    flat = tuple(np.ascontiguousarray(a.reshape(-1), dtype=np.float64) for a in (phi, psi_outer, psi_inner))
    return phi.shape, flat


def _result(shape, phi, theta, height, part_outer, part_inner, consistent) -> DoubleStance:
    return DoubleStance(
        theta.reshape(shape),
        (theta + phi).reshape(shape),
        height.reshape(shape),
        part_outer.astype(np.int8).reshape(shape),
        part_inner.astype(np.int8).reshape(shape),
        consistent.reshape(shape),
    )


def solve_double_stance(
    geometry: WalkerGeometry,
    phi,
    psi_outer,
    psi_inner,
    part_outer=SoleContact.ARC,
    part_inner=SoleContact.ARC,
) -> DoubleStance:
    """Absolute leg angles with both feet on flat ground, from the relative angles (C-3.2, C-4).

    General form of Eq. C-2: signed angles, either leg in front, each foot touching on its arc
    or on a corner, in closed form. The relative configuration (``phi``, both ``psi``) is rigid;
    the one unknown is its rotation about the hip, chosen so that both touching points are at the
    same height (for an arc, the virtual centre ``R`` above the ground; for a corner, the
    corner itself): :func:`solve_outer`, compiled over the elements.

    Parameters
    ----------
    geometry : WalkerGeometry
    phi : array_like, rad
        ``theta_inner - theta_outer`` (model phi: positive when the inner foot is in front).
    psi_outer, psi_inner : array_like, rad
        Ankle angles (:mod:`.feet` convention, 0 at the retracted stop).
    part_outer, part_inner : SoleContact or array of codes
        The part of each foot assumed to touch.

    Returns
    -------
    DoubleStance
        Angles, hip height, the parts, and whether each assumed part is that foot's lowest point.
        Where the two feet coincide (legs parallel, equal ankles) the rotation is undetermined
        and the angles are NaN.
    """
    shape, (phi, psi_o, psi_i) = _flat_angles(phi, psi_outer, psi_inner)
    po = _as_parts(part_outer, shape).reshape(-1).astype(np.int64)
    pi_ = _as_parts(part_inner, shape).reshape(-1).astype(np.int64)
    theta, height = np.empty(phi.size), np.empty(phi.size)
    consistent = np.empty(phi.size, dtype=np.bool_)
    _solve_each(geometry.compiled(), phi, psi_o, psi_i, po, pi_, theta, height, consistent)
    return _result(shape, phi, theta, height, po, pi_, consistent)


def solve_double_stance_resting(geometry: WalkerGeometry, phi, psi_outer, psi_inner) -> DoubleStance:
    """Double stance with each foot resting on whatever part is lowest (arc, heel or toe corner).

    Iterates :func:`solve_double_stance`, starting from both arcs, re-choosing each foot's
    touching part as its lowest part at the last solution, until the choice is stable, and where
    that finds no standing solution tries every pair of parts (:func:`solve_outer_resting`,
    compiled over the elements). This is the configuration flat ground actually imposes for the
    given relative angles.
    """
    shape, (phi, psi_o, psi_i) = _flat_angles(phi, psi_outer, psi_inner)
    po, pi_ = np.empty(phi.size, dtype=np.int64), np.empty(phi.size, dtype=np.int64)
    theta, height = np.empty(phi.size), np.empty(phi.size)
    consistent = np.empty(phi.size, dtype=np.bool_)
    _solve_each_resting(geometry.compiled(), phi, psi_o, psi_i, po, pi_, theta, height, consistent)
    return _result(shape, phi, theta, height, po, pi_, consistent)


def swing_angle_from_double_stance(
    geometry: WalkerGeometry,
    angle_encoder_hip,
    angle_swing_foot,
    angle_stance_foot,
    stance_is_inner,
    part_swing=SoleContact.ARC,
    part_stance=SoleContact.ARC,
):
    """The general solver with the legacy estimator's inputs and output sign.

    Parameters
    ----------
    geometry : WalkerGeometry
    angle_encoder_hip : array_like, rad
        ``AngleEncoderHip`` (or its corrected form): positive when the inner foot is in front,
        i.e. model phi.
    angle_swing_foot, angle_stance_foot : array_like, rad
        ``AngleSwingFoot`` and ``AngleStanceFoot`` (ankle angles, 0 at the retracted stop).
    stance_is_inner : array_like of bool
        ``StanceLeg``: True when the inner leg is the stance leg.
    part_swing, part_stance : SoleContact or codes
        The part of each foot that touches.

    Returns
    -------
    array, rad
        ``AngleSwingLeg`` in the legacy sign (positive from vertical to the back): the value
        Eq. C-2 approximates, exact for any contact parts and either leg in front.
    """
    inner = np.asarray(stance_is_inner, dtype=bool)
    psi_outer = np.where(inner, angle_swing_foot, angle_stance_foot)
    psi_inner = np.where(inner, angle_stance_foot, angle_swing_foot)
    part_swing_arr = np.asarray(part_swing, dtype=np.int8)
    part_stance_arr = np.asarray(part_stance, dtype=np.int8)
    part_outer = np.where(inner, part_swing_arr, part_stance_arr)
    part_inner = np.where(inner, part_stance_arr, part_swing_arr)
    sol = solve_double_stance(geometry, angle_encoder_hip, psi_outer, psi_inner, part_outer, part_inner)
    return -np.where(inner, sol.theta_outer, sol.theta_inner)
