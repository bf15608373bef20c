"""Double-stance kinematics: Eq. C-1/C-2 as printed, and the general solver (C-3.2, C-4)."""

import numpy as np
import pytest

from ranger_est.model.double_stance import (
    distance_to_heel_strike_as_printed,
    eq_c1,
    eq_c2,
    solve_double_stance,
    solve_double_stance_resting,
    swing_angle_from_double_stance,
    swing_foot_clearance,
)
from ranger_est.model.feet import (
    SoleContact,
    WalkerGeometry,
    hip_to_centre,
    hip_to_contact,
    hip_to_lowest_point,
)

G = WalkerGeometry()
ARC, HEEL = SoleContact.ARC, SoleContact.HEEL


def _grid():
    """Relative configurations with the inner foot in front, both feet on their arcs."""
    rng = np.random.default_rng(4)
    phi = rng.uniform(0.2, 0.5, 400)
    psi_back = rng.uniform(0.1, 0.3, 400)
    psi_front = rng.uniform(0.15, 0.3, 400)
    return phi, psi_back, psi_front


def test_eq_c1_is_the_vector_between_the_arc_centres_in_the_swing_leg_frame():
    phi, psi_a, psi_c = _grid()
    theta_w = -0.21  # any absolute attitude: the frame turns with the swing (back) leg
    ox, oy = hip_to_centre(G, theta_w, psi_a)
    dx, dy = hip_to_centre(G, theta_w + phi, psi_c)
    vx, vy = dx - ox, dy - oy
    # Turn the world vector by -theta_w: j along the swing leg (ankle -> hip), i toward the front.
    c, s = np.cos(theta_w), np.sin(theta_w)
    i_world, j_world = c * vx + s * vy, -s * vx + c * vy
    i, j = eq_c1(psi_a, phi, psi_c, G.l1, G.l2)
    np.testing.assert_allclose(i, i_world, atol=1e-15)
    np.testing.assert_allclose(j, j_world, atol=1e-15)


def test_eq_c2_as_printed_equals_the_swing_leg_angle_on_arcs():
    phi, psi_back, psi_front = _grid()
    sol = solve_double_stance(G, phi, psi_back, psi_front)  # outer = back, inner = front
    ok = sol.consistent  # both arcs really touch (not beyond the heel or toe end)
    assert ok.sum() > 300
    c2 = eq_c2(psi_back, phi, psi_front, G.l1, G.l2)
    np.testing.assert_allclose(c2[ok], -sol.theta_outer[ok], atol=1e-13)  # legacy sign: back is +
    # Both virtual centres are R above the ground (the premise of C-1/C-2).
    for theta, psi in ((sol.theta_outer, psi_back), (sol.theta_inner, psi_front)):
        _, oy = hip_to_centre(G, theta, psi)
        np.testing.assert_allclose(sol.hip_height_m + oy, G.sole_radius_m, atol=1e-14)


def test_isosceles_triangle_with_retracted_feet():
    # psi = 0 on both feet: the paper's gyro-calibration assumption (C-2.2.2), theta_W = phi / 2.
    phi = np.linspace(0.05, 0.6, 12)
    np.testing.assert_allclose(eq_c2(0.0, phi, 0.0, G.l1, G.l2), phi / 2, atol=1e-15)


def test_eq_c2_needs_the_stance_leg_in_front():
    # Label the *back* leg as stance: C-2 uses |phi| and returns the mirror image of the truth,
    # while the signed general solver still gets it right.
    phi, psi_back, psi_front = 0.4, 0.2, 0.25
    truth = solve_double_stance(G, phi, psi_back, psi_front)  # inner in front
    # Legacy view: stance = outer (back), swing = inner (front).
    wrong = eq_c2(psi_front, abs(-phi), psi_back, G.l1, G.l2)  # psi_A = swing ankle = inner
    assert abs(wrong - (-truth.theta_inner)) > 0.1
    general = swing_angle_from_double_stance(G, phi, psi_front, psi_back, stance_is_inner=False)
    assert general == pytest.approx(-truth.theta_inner, abs=1e-14)


def test_general_solver_is_signed_either_leg_in_front():
    phi, psi_o, psi_i = 0.35, 0.22, 0.18
    a = solve_double_stance(G, phi, psi_o, psi_i)
    b = solve_double_stance(G, -phi, psi_i, psi_o)  # the same stance with the legs swapped
    assert a.consistent and b.consistent
    assert b.theta_outer == pytest.approx(a.theta_inner, abs=1e-14)
    assert b.theta_inner == pytest.approx(a.theta_outer, abs=1e-14)
    assert a.hip_height_m == pytest.approx(b.hip_height_m, abs=1e-15)


def _heel_stance(delta):
    """A true double stance with the front (inner) foot on its heel corner, ``delta`` beyond it.

    Back foot on its arc at psi 0.25, legs 0.4 apart; the front ankle is solved so that its foot
    attitude is ``delta`` beyond the heel end of the arc.
    """
    phi, psi_back = 0.4, 0.25
    psi_front = 0.0
    for _ in range(50):  # fixed point: attitude f_front = theta_front - psi_front
        sol = solve_double_stance(G, phi, psi_back, psi_front, ARC, HEEL)
        psi_front = sol.theta_inner - (-G.heel_angle_rad + delta)
    return phi, psi_back, psi_front, solve_double_stance(G, phi, psi_back, psi_front, ARC, HEEL)


@pytest.mark.parametrize("delta", [0.02, 0.05, 0.1])
def test_heel_corner_breaks_eq_c2_and_the_general_solver_explains_it(delta):
    phi, psi_back, psi_front, sol = _heel_stance(delta)
    assert sol.consistent
    # Independent check: both touching points at the same height, ground below everything else.
    _, y_back = hip_to_contact(G, sol.theta_outer, psi_back, ARC)
    _, y_front = hip_to_contact(G, sol.theta_inner, psi_front, HEEL)
    assert y_back == pytest.approx(y_front, abs=1e-14)
    for theta, psi in ((sol.theta_outer, psi_back), (sol.theta_inner, psi_front)):
        assert hip_to_lowest_point(G, theta, psi)[1] == pytest.approx(y_back, abs=1e-14)
    error = eq_c2(psi_back, phi, psi_front, G.l1, G.l2) - (-sol.theta_outer)
    # Eq. C-2 puts the front arc centre at R, but it is R cos(delta) above the ground: the
    # error is the height difference over the distance between the centres.
    ox, oy = hip_to_centre(G, sol.theta_outer, psi_back)
    dx, dy = hip_to_centre(G, sol.theta_inner, psi_front)
    depth = G.sole_radius_m * (1.0 - np.cos(delta))
    assert abs(error) == pytest.approx(depth / np.hypot(dx - ox, dy - oy), rel=0.02)
    assert abs(error) > 1e-5
    general = swing_angle_from_double_stance(G, phi, psi_back, psi_front, True, ARC, HEEL)
    assert general == pytest.approx(-sol.theta_outer, abs=1e-14)


def test_resting_solver_finds_the_heel_corner():
    phi, psi_back, psi_front, heel = _heel_stance(0.05)
    assumed_arcs = solve_double_stance(G, phi, psi_back, psi_front)
    assert not assumed_arcs.consistent
    rest = solve_double_stance_resting(G, phi, psi_back, psi_front)
    assert rest.part_inner == HEEL and rest.part_outer == ARC and rest.consistent
    assert rest.theta_outer == pytest.approx(heel.theta_outer, abs=1e-14)


def test_swing_foot_clearance_and_the_printed_approximation():
    # Clearance is exact geometry; the paper's cos(stance) - cos(swing) with unit legs is an
    # approximation (C-2.2.4) that ignores the feet.
    theta_stance, theta_swing, psi_stance, psi_swing = -0.05, 0.0, 0.2, 0.0
    clearance = swing_foot_clearance(G, theta_stance, psi_stance, theta_swing, psi_swing)
    _, y_st, _ = hip_to_lowest_point(G, theta_stance, psi_stance)
    _, y_sw, _ = hip_to_lowest_point(G, theta_swing, psi_swing)
    assert clearance == pytest.approx(y_sw - y_st)
    # Stance foot on its arc at attitude -0.25, swing leg upright at its stop: closed form.
    assert clearance == pytest.approx(G.l1 * (1 - np.cos(0.25)) - G.l2 * (1 - np.cos(0.05)), abs=1e-15)
    assert clearance > 0
    printed = distance_to_heel_strike_as_printed(-theta_stance, -theta_swing)
    assert printed == pytest.approx(np.cos(0.05) - 1.0)
    # At the touchdown configuration the exact clearance is zero.
    sol = solve_double_stance(G, 0.35, 0.2, 0.15)
    assert swing_foot_clearance(G, sol.theta_outer, 0.2, sol.theta_inner, 0.15) == pytest.approx(0.0, abs=1e-14)
