"""Tuning analyses (Sections 4.4-4.5): damping, basin, robustness, foot mass, final design."""

import numpy as np
import pytest

from ranger_est.control import PAPER_FINAL_DESIGN, BalanceDesign
from ranger_est.sim import BalanceCriterion, simulate_nonlinear
from ranger_est.sim.analyses import (
    STATES,
    boundary_search,
    closed_loop_eigenvalues,
    designs_for,
    eigenvalue_pairs,
    max_initial_condition,
    max_measurement_offset,
)

R_GRID = np.array([0.003, 0.03, 0.3, 3.0])


def test_damping_two_stable_complex_pairs_faster_as_R_decreases():
    """Section 4.4.1 / Figure B-4."""
    R = np.logspace(-4, 2, 25)
    ev = closed_loop_eigenvalues(R)
    assert ev.shape == (25, 4)
    assert np.all(ev.real < 0.0)
    assert np.all(np.sum(ev.imag > 0.0, axis=1) == 2)
    pairs = eigenvalue_pairs(ev)
    assert np.all(pairs.imag > 0.0)
    for k in range(2):
        assert np.all(np.diff(np.abs(pairs[:, k].real)) < 0.0)  # |Re| shrinks as R grows


def test_eigenvalue_pairs_orders_fast_then_slow_and_handles_a_split_pair():
    ev = np.array([[-1 + 2j, -1 - 2j, -5 + 1j, -5 - 1j], [-0.5 + 3j, -4.0, -6.0, -0.5 - 3j]])
    pairs = eigenvalue_pairs(ev)
    np.testing.assert_allclose(pairs, [[-5 + 1j, -1 + 2j], [-5.0, -0.5 + 3j]])


def test_theta_star_is_bracketed_by_section_4_3_and_verified_by_solve_ivp():
    """theta(0) = 0.03 balances and 0.04 falls (Section 4.3), so 0.03 <= theta*(0.03) < 0.04; the
    value found balances, and 2 tol above it falls, in the independent solve_ivp simulation."""
    tol = 1e-4
    theta_star = float(max_initial_condition("theta", 0.03, tol=tol))
    assert 0.03 <= theta_star < 0.04
    assert simulate_nonlinear([theta_star, 0, 0, 0]).balanced
    assert not simulate_nonlinear([theta_star + 2 * tol, 0, 0, 0]).balanced


@pytest.mark.parametrize("state", STATES)
def test_basin_grows_with_R(state):
    """Section 4.4.2 / Figures 4 and B-5."""
    values = max_initial_condition(state, R_GRID, tol=1e-5 if state == "theta" else 1e-4)
    assert np.all(np.isfinite(values)) and np.all(values > 0.0)
    assert np.all(np.diff(values) > 0.0)


@pytest.mark.parametrize("state", STATES)
def test_robustness_grows_with_R(state):
    """Section 4.4.3 / Figures 5 and B-6; theta is the most sensitive state."""
    values = max_measurement_offset(state, R_GRID, tol=1e-5 if state == "theta" else 1e-4)
    assert np.all(np.diff(values) > 0.0)


def test_offset_search_is_verified_by_solve_ivp():
    tol = 1e-5
    d = float(max_measurement_offset("theta", 0.3, tol=tol))
    design = BalanceDesign(R=0.3)
    assert simulate_nonlinear(np.zeros(4), design, offset=[d, 0, 0, 0]).balanced
    assert not simulate_nonlinear(np.zeros(4), design, offset=[d + 2 * tol, 0, 0, 0]).balanced


def test_final_design_delta_theta_star_is_the_papers_0013():
    """Section 7: delta-theta* ~ .013 rad for dm2 = 0.2 kg, centre-of-mass output, R = 0.3."""
    d = PAPER_FINAL_DESIGN
    value = float(max_measurement_offset("theta", d.R, output=d.output, foot_mass_kg=d.foot_mass_kg,
                                         tol=1e-5))
    assert value == pytest.approx(0.013, rel=0.1)


def test_com_output_improves_robustness_by_less_than_one_percent():
    """Section 4.5: regulating the centre of mass gives "less than 1%" more robustness in each of
    the four measures; we measure +0.45 % to +0.77 % (R = 0.3, no foot mass)."""
    for state in STATES:
        tol = 1e-6 if state == "theta" else 1e-5
        th = float(max_measurement_offset(state, 0.3, output="theta", tol=tol))
        com = float(max_measurement_offset(state, 0.3, output="com", tol=tol))
        assert 0.0 < com / th - 1.0 < 0.01


def test_foot_mass_raises_theta_star_and_delta_theta_star():
    """Section 4.5 / Figures B-7 and B-8."""
    masses = np.array([0.0, 0.1, 0.2, 0.3])
    assert np.all(np.diff(max_initial_condition("theta", 0.03, foot_mass_kg=masses)) > 0.0)
    assert np.all(np.diff(max_measurement_offset("theta", 0.03, foot_mass_kg=masses, tol=1e-5)) > 0.0)


@pytest.mark.parametrize("state", ["phi", "phi_dot"])
def test_phi_robustness_peaks_inside_the_foot_mass_domain(state):
    """Section 4.5: delta-phi* and delta-phi_dot* peak and begin to fall within the masses simulated."""
    masses = np.linspace(0.0, 0.3, 7)
    values = max_measurement_offset(state, 0.03, foot_mass_kg=masses, tol=1e-4)
    peak = int(np.argmax(values))
    assert 0 < peak < len(masses) - 1
    assert values[-1] < values[peak]


def test_sweep_over_R_and_foot_mass_broadcasts():
    R = np.array([[0.03], [0.3]])
    masses = np.array([0.0, 0.2])
    grid = max_initial_condition("theta", R, foot_mass_kg=masses, tol=1e-3)
    assert grid.shape == (2, 2)
    single = max_initial_condition("theta", 0.3, foot_mass_kg=0.2, tol=1e-3)
    assert grid[1, 1] == single


def test_numba_and_numpy_searches_agree():
    crit = BalanceCriterion(horizon_s=2.0)
    designs = designs_for([0.01, 0.3], output="com")
    a = boundary_search(designs, "phi", "initial", criterion=crit, tol=1e-3, engine="numba")
    b = boundary_search(designs, "phi", "initial", criterion=crit, tol=1e-3, engine="numpy")
    np.testing.assert_array_equal(a, b)


def test_unbounded_search_reports_inf():
    crit = BalanceCriterion(horizon_s=0.01)
    assert np.isinf(max_measurement_offset("phi", 0.03, criterion=crit, tol=1e-2))


def test_progress_hook_sees_every_round():
    seen = []

    def progress(items, total, label):
        for item in items:
            seen.append((item, total, label))
            yield item

    max_initial_condition("theta", 0.03, tol=1e-3, progress=progress)
    assert seen and seen[0][2] == "initial theta*" and len(seen) <= seen[0][1]


def test_bad_search_arguments_are_named():
    with pytest.raises(ValueError, match="unknown state 'psi'"):
        max_initial_condition("psi", 0.03)
    with pytest.raises(ValueError, match="unknown search kind"):
        boundary_search(designs_for(0.03), "theta", "noise")
    with pytest.raises(ValueError, match="tol must be positive"):
        max_initial_condition("theta", 0.03, tol=0.0)
