"""Double-stance solvers on a dense grid of poses, against an independent forward model and a
scipy inverse: the back foot on its toe corner with the legs nearly together (where choosing the
root nearer upright alone picked the wrong one), and arc and heel poses that must keep agreeing.

The forward model below is written from the feet convention of :mod:`ranger_est.model.feet` with
plain trigonometry (no library geometry): with ``u(a) = (-sin a, cos a)``, the hip H at the
origin, ankle ``A = -l2 u(theta)``, virtual centre ``O = A + l1 u(theta - psi)``, sole point
``S(alpha) = O - R u(theta - psi + alpha)`` for ``heel <= alpha <= toe``. A true pose is built
by putting the back foot's toe corner on the ground and solving the front ankle in closed form so
that the front foot's arc touches the same ground.
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from ranger_est.model.double_stance import (
    solve_double_stance,
    solve_double_stance_resting,
    solve_outer,
    solve_outer_resting,
)
from ranger_est.model.feet import SoleContact, WalkerGeometry

ARC, HEEL, TOE = int(SoleContact.ARC), int(SoleContact.HEEL), int(SoleContact.TOE)
TOE_ATOL = 1e-12
GEOMETRIES = {"R 0.20 m": WalkerGeometry(), "R 0.50 m": WalkerGeometry(sole_radius_m=0.5)}


def _centre_y(g, theta, psi):
    return -g.l2 * math.cos(theta) + g.l1 * math.cos(theta - psi)


def _sole_y(g, theta, psi, alpha):
    return _centre_y(g, theta, psi) - g.sole_radius_m * math.cos(theta - psi + alpha)


def _lowest(g, theta, psi):
    """Height below the hip of a foot's lowest point, and which part it is (forward model)."""
    f = theta - psi
    if g.heel_angle_rad <= -f <= g.toe_angle_rad:  # the arc point straight below O is on the sole
        return _centre_y(g, theta, psi) - g.sole_radius_m, ARC
    heel, toe = _sole_y(g, theta, psi, g.heel_angle_rad), _sole_y(g, theta, psi, g.toe_angle_rad)
    return (heel, HEEL) if heel < toe else (toe, TOE)


def _front_ankle(g, theta_front, ground_y):
    """Front ankle angles that put the front foot's arc on the ground at ``ground_y``: its
    centre ``R`` above it, ``l1 cos(theta - psi) = ground_y + R + l2 cos(theta)``."""
    c = (ground_y + g.sole_radius_m + g.l2 * math.cos(theta_front)) / g.l1
    if abs(c) > 1.0:
        return []
    return [theta_front - sign * math.acos(c) for sign in (1.0, -1.0)]


def _poses(g, n):
    """True double stances: back (outer) foot on its toe corner, front (inner) foot on its arc,
    legs 0.005 to 0.3 rad apart; ``n`` values of each of three grid axes. Rows (theta_back,
    psi_back, phi, psi_front)."""
    rows = []
    for theta_back in np.linspace(-0.3, 0.05, n):
        for beyond_toe in np.linspace(0.005, 0.45, n):  # sole angle of the ground point past the toe
            psi_back = g.toe_angle_rad + theta_back + beyond_toe
            ground_y = _sole_y(g, theta_back, psi_back, g.toe_angle_rad)
            for phi in np.geomspace(0.005, 0.3, n):  # denser where the legs are nearly together
                for psi_front in _front_ankle(g, theta_back + phi, ground_y):
                    if not 0.0 <= psi_front <= 1.5:
                        continue
                    y_b, part_b = _lowest(g, theta_back, psi_back)
                    y_f, part_f = _lowest(g, theta_back + phi, psi_front)
                    if (part_b, part_f) == (TOE, ARC):
                        assert y_b == pytest.approx(ground_y, abs=1e-15)
                        assert y_f == pytest.approx(ground_y, abs=1e-14)
                        rows.append((theta_back, psi_back, phi, psi_front))
    return np.array(rows)


def _scipy_inverse(g, phi, psi_o, psi_i):
    """The rotation at which both feet's lowest points are at one height, by Brent's method on
    the forward model, over the upright half-turn (the other root has the hip below the feet)."""

    def gap(theta):
        return _lowest(g, theta, psi_o)[0] - _lowest(g, theta + phi, psi_i)[0]

    return brentq(gap, -math.pi / 2, math.pi / 2, xtol=1e-15)


@pytest.fixture(scope="module", params=sorted(GEOMETRIES))
def toe_case(request):
    g = GEOMETRIES[request.param]
    return g, _poses(g, 14)


def test_the_grid_is_dense_and_the_forward_model_matches_scipy(toe_case):
    g, poses = toe_case
    assert len(poses) > 400
    assert (poses[:, 2] < 0.05).sum() > 100  # legs nearly together
    for theta_b, psi_b, phi, psi_f in poses[::7]:
        assert _scipy_inverse(g, phi, psi_b, psi_f) == pytest.approx(theta_b, abs=1e-12)


def test_solver_with_the_toe_assumed_finds_every_toe_pose(toe_case):
    g, poses = toe_case
    theta_b, psi_b, phi, psi_f = poses.T
    sol = solve_double_stance(g, phi, psi_b, psi_f, TOE, ARC)
    # Rounding grows as 1/|v| (the distance between the defining points, a few mm at the
    # closest): 1e-12 rad here; arc and heel poses below keep 5e-14.
    np.testing.assert_allclose(sol.theta_outer, theta_b, rtol=0, atol=TOE_ATOL)
    assert sol.consistent.all()
    # The hip height: the back toe corner is on the ground (forward model).
    ground = np.array([_sole_y(g, t, p, g.toe_angle_rad) for t, p in zip(theta_b, psi_b, strict=True)])
    np.testing.assert_allclose(sol.hip_height_m, -ground, rtol=0, atol=TOE_ATOL)
    # The same stances with the legs labelled the other way round (the back leg inner).
    swapped = solve_double_stance(g, -phi, psi_f, psi_b, ARC, TOE)
    np.testing.assert_allclose(swapped.theta_inner, theta_b, rtol=0, atol=TOE_ATOL)
    assert swapped.consistent.all()


def test_no_other_pair_of_parts_stands(toe_case):
    # Flat ground admits one stance per relative configuration: every other assumed pair of
    # parts (including the upside-down root of both toes) is flagged inconsistent.
    g, poses = toe_case
    theta_b, psi_b, phi, psi_f = poses.T
    for part_o in (ARC, HEEL, TOE):
        for part_i in (ARC, HEEL, TOE):
            if (part_o, part_i) != (TOE, ARC):
                assert not solve_double_stance(g, phi, psi_b, psi_f, part_o, part_i).consistent.any()


def test_resting_solver_finds_every_toe_pose_and_its_parts(toe_case):
    g, poses = toe_case
    theta_b, psi_b, phi, psi_f = poses.T
    rest = solve_double_stance_resting(g, phi, psi_b, psi_f)
    np.testing.assert_allclose(rest.theta_outer, theta_b, rtol=0, atol=TOE_ATOL)
    assert rest.consistent.all()
    assert (rest.part_outer == TOE).all() and (rest.part_inner == ARC).all()


def test_arc_and_heel_poses_still_agree_with_scipy():
    # Back foot on its arc, front on its arc or heel: the poses the solvers always got right.
    g = WalkerGeometry()
    rng = np.random.default_rng(15)
    checked = 0
    for _ in range(400):
        phi, psi_o, psi_i = rng.uniform(0.05, 0.5), rng.uniform(0.0, 0.35), rng.uniform(0.0, 0.5)
        truth = _scipy_inverse(g, phi, psi_o, psi_i)
        part_o, part_i = _lowest(g, truth, psi_o)[1], _lowest(g, truth + phi, psi_i)[1]
        if part_o != ARC or part_i == TOE:
            continue
        checked += 1
        sol = solve_double_stance(g, phi, psi_o, psi_i, part_o, part_i)
        rest = solve_double_stance_resting(g, phi, psi_o, psi_i)
        assert sol.consistent and rest.consistent
        assert sol.theta_outer == pytest.approx(truth, abs=5e-14)
        assert rest.theta_outer == pytest.approx(truth, abs=5e-14)
    assert checked > 200


def test_compiled_solvers_equal_the_plain_python_ones(toe_case):
    # The kernels compile the same register_jitable functions the plain calls below interpret.
    # Not bit for bit: interpreted, the feet's np.sin/np.cos of a float is numpy's vectorized
    # sine, compiled it is libm's; they differ in the last place on some arguments, so the
    # angles agree to a few ulp (times the 1/|v| conditioning) and the parts exactly.
    g, poses = toe_case
    geo = g.compiled()
    theta_b, psi_b, phi, psi_f = poses.T
    sol = solve_double_stance(g, phi, psi_b, psi_f, TOE, ARC)
    rest = solve_double_stance_resting(g, phi, psi_b, psi_f)
    plain = np.array([solve_outer(geo, p, a, b, TOE, ARC) for p, a, b in zip(phi, psi_b, psi_f, strict=True)])
    plain_rest = [solve_outer_resting(geo, p, a, b) for p, a, b in zip(phi, psi_b, psi_f, strict=True)]
    np.testing.assert_allclose(sol.theta_outer, plain, rtol=0, atol=1e-14)
    np.testing.assert_allclose(rest.theta_outer, np.array([r[0] for r in plain_rest]), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(rest.part_outer, np.array([r[1] for r in plain_rest]))
    np.testing.assert_array_equal(rest.part_inner, np.array([r[2] for r in plain_rest]))
    np.testing.assert_array_equal(rest.consistent, np.array([r[3] for r in plain_rest]))
