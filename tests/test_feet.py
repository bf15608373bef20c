"""Foot geometry (hardware facts sheet) and the psi convention of Eq. C-1."""

import numpy as np
import pytest

from ranger_est.errors import ParameterError
from ranger_est.model.feet import (
    SoleContact,
    WalkerGeometry,
    centre_to_sole,
    ground_sole_angle,
    hip_to_ankle,
    hip_to_centre,
    hip_to_lowest_point,
    lowest_part,
)

G = WalkerGeometry()


def _sole_heights(theta, psi, n=4001):
    """Brute force: heights (relative to the hip) of n points along the sole, corners included."""
    alphas = np.linspace(G.heel_angle_rad, G.toe_angle_rad, n)
    ox, oy = hip_to_centre(G, theta, psi)
    sx, sy = centre_to_sole(G, theta, psi, alphas)
    return alphas, ox + sx, oy + sy


def test_defaults_are_the_hardware_facts():
    assert (G.leg_length_m, G.ankle_to_centre_m, G.sole_radius_m) == (0.96, 0.14, 0.20)
    assert np.degrees([G.heel_angle_rad, G.toe_angle_rad]) == pytest.approx([-5.0, 30.0])
    # Standing upright at the retracted stop: virtual centre R above ground, ankle l1 below it.
    assert G.standing_hip_height_m == pytest.approx(1.02)
    _, y, part = hip_to_lowest_point(G, 0.0, 0.0)
    assert -y == pytest.approx(1.02, abs=1e-15) and part == SoleContact.ARC


@pytest.mark.parametrize(
    "field, value",
    [("leg_length_m", 0.0), ("ankle_to_centre_m", -0.1), ("sole_radius_m", 0.1), ("toe_angle_rad", -0.2)],
)
def test_invalid_geometry_is_named(field, value):
    with pytest.raises(ParameterError, match=field):
        WalkerGeometry(**{field: value})


def test_sole_passes_0p06_m_from_the_ankle_at_its_closest():
    for theta, psi in [(0.0, 0.0), (0.2, 0.1), (-0.3, 0.4)]:
        ax, ay = hip_to_ankle(G, theta)
        alphas, sx, sy = _sole_heights(theta, psi)
        dist = np.hypot(sx - ax, sy - ay)
        assert dist.min() == pytest.approx(0.06, abs=1e-9)
        assert alphas[np.argmin(dist)] == pytest.approx(0.0, abs=1e-3)


def test_psi_is_angle_OAB_clockwise_from_the_leg_axis():
    # Angle at the ankle A between A->B (hip) and A->O (virtual centre) equals psi; O lies in
    # front of the leg axis (toward +x when the leg is upright) for psi > 0: the toe goes down.
    theta = 0.17
    for psi in (0.0, 0.1, 0.35):
        ax, ay = hip_to_ankle(G, theta)
        ox, oy = hip_to_centre(G, theta, psi)
        ab = np.array([-ax, -ay])
        ao = np.array([ox - ax, oy - ay])
        cross = ab[0] * ao[1] - ab[1] * ao[0]
        angle = np.arctan2(cross, ab @ ao)  # CCW from A->B to A->O
        assert angle == pytest.approx(-psi, abs=1e-12)
        assert np.hypot(*ao) == pytest.approx(G.l1)
    # Toe corner goes down as psi grows (extension), at a fixed leg angle.
    toe = [centre_to_sole(G, 0.0, psi, G.toe_angle_rad)[1] + hip_to_centre(G, 0.0, psi)[1] for psi in (0.0, 0.2)]
    assert toe[1] < toe[0]


@pytest.mark.parametrize("theta, psi", [(0.0, 0.0), (0.15, 0.1), (-0.2, 0.25), (0.3, 0.0), (-0.3, 0.4)])
def test_lowest_point_matches_brute_force(theta, psi):
    alphas, _, sy = _sole_heights(theta, psi)
    _, y, part = hip_to_lowest_point(G, theta, psi)
    assert y == pytest.approx(sy.min(), abs=1e-8)
    alpha = ground_sole_angle(theta, psi)
    expected = (
        SoleContact.HEEL if alpha < G.heel_angle_rad else SoleContact.TOE if alpha > G.toe_angle_rad else SoleContact.ARC
    )
    assert part == expected
    if expected == SoleContact.ARC:
        assert alphas[np.argmin(sy)] == pytest.approx(alpha, abs=1e-3)


def test_lowest_part_vectorized():
    theta = np.array([0.2, 0.0, -0.6])
    psi = np.array([0.0, 0.1, 0.0])
    np.testing.assert_array_equal(lowest_part(G, theta, psi), [SoleContact.HEEL, SoleContact.ARC, SoleContact.TOE])
