"""Control: LQR gain (Eq. 8) against its Riccati equation, a closed form and python-control."""

import control
import numpy as np
import pytest

from ranger_est.control import (
    DEFAULT_DESIGN,
    PAPER_FINAL_DESIGN,
    BalanceDesign,
    lqr_gain,
    output_row,
    riccati_residual,
    state_weight,
)
from ranger_est.model import RobotParameters, linearize

P = RobotParameters()
R_GRID = [1e-4, 1e-3, 0.03, 0.3, 3.0, 100.0]


@pytest.mark.parametrize("output", ["theta", "com"])
@pytest.mark.parametrize("R", R_GRID)
def test_riccati_residual_is_tiny(output, R):
    robot = P.with_foot_mass(0.2)
    A, B = linearize(robot)
    Q = state_weight(robot, output)
    K, Pm = lqr_gain(A, B, Q, R)
    assert riccati_residual(A, B, Q, R, Pm) < 1e-9
    np.testing.assert_allclose(Pm, Pm.T, rtol=0, atol=1e-9 * np.abs(Pm).max())
    assert np.all(np.linalg.eigvalsh(0.5 * (Pm + Pm.T)) > 0.0)  # stabilizing, positive definite
    assert np.all(np.linalg.eigvals(A - np.outer(B, K)).real < 0.0)


@pytest.mark.parametrize("output", ["theta", "com"])
@pytest.mark.parametrize("R", R_GRID)
def test_gain_equals_python_control_lqr(output, R):
    A, B = linearize(P)
    Q = state_weight(P, output)
    K, _ = lqr_gain(A, B, Q, R)
    K_ref, _, _ = control.lqr(A, B[:, None], Q, np.array([[R]]))
    np.testing.assert_allclose(K, np.asarray(K_ref).ravel(), rtol=1e-8)


@pytest.mark.parametrize("a, b, q, r", [(1.0, 1.0, 1.0, 1.0), (-2.0, 0.5, 3.0, 0.1), (3.3, 2.0, 0.0, 1.0)])
def test_scalar_riccati_closed_form(a, b, q, r):
    """Scalar CARE 2 a p - p^2 b^2 / r + q = 0: p = r (a + sqrt(a^2 + b^2 q / r)) / b^2."""
    K, Pm = lqr_gain(np.array([[a]]), np.array([b]), np.array([[q]]), r)
    p = r * (a + np.sqrt(a * a + b * b * q / r)) / (b * b)
    assert Pm[0, 0] == pytest.approx(p, rel=1e-12)
    assert K[0] == pytest.approx(b * p / r, rel=1e-12)


def test_default_design_gain_is_the_paper_4_3_value():
    """K_theta = -248.9 N m/rad: theta(0) = 0.02 rad commands 4.98 N m (docs/model.md)."""
    K = DEFAULT_DESIGN.gain(P)
    assert K[0] == pytest.approx(-248.92, abs=0.01)
    assert abs(K[0]) * 0.02 == pytest.approx(4.978, abs=1e-3)


def test_designs_match_the_paper():
    assert (DEFAULT_DESIGN.R, DEFAULT_DESIGN.output, DEFAULT_DESIGN.foot_mass_kg,
            DEFAULT_DESIGN.saturation_nm) == (0.03, "theta", 0.0, 5.0)
    assert (PAPER_FINAL_DESIGN.R, PAPER_FINAL_DESIGN.output, PAPER_FINAL_DESIGN.foot_mass_kg) == (
        0.3, "com", 0.2)
    # The final design's plant has the foot mass; its com row uses that plant's masses.
    robot = PAPER_FINAL_DESIGN.plant(P)
    assert robot.m_b == pytest.approx(P.m_b + 0.2)
    np.testing.assert_allclose(output_row(robot, "com")[[1, 3]], 0.0)


def test_closed_loop_eigenvalues_are_two_stable_complex_pairs():
    for design in (DEFAULT_DESIGN, PAPER_FINAL_DESIGN):
        ev = design.closed_loop_eigenvalues(P)
        assert np.all(ev.real < 0.0)
        assert np.sum(ev.imag > 0.0) == 2 and np.sum(ev.imag < 0.0) == 2


def test_bad_designs_are_named():
    with pytest.raises(ValueError, match="R must be a positive"):
        BalanceDesign(R=0.0)
    with pytest.raises(ValueError, match="output must be one of"):
        BalanceDesign(output="zmp")
    with pytest.raises(ValueError, match="foot_mass_kg"):
        BalanceDesign(foot_mass_kg=-0.1)
    with pytest.raises(ValueError, match="saturation_nm"):
        BalanceDesign(saturation_nm=0.0)
    with pytest.raises(ValueError, match="control weight R"):
        lqr_gain(np.eye(1), np.ones(1), np.eye(1), -1.0)
