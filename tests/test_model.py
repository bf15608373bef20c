"""Model: Lagrange equations, energy, linearization (Eqs. 1-5), centre of mass (A-8)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ranger_est.model import (
    RobotParameters,
    accelerations,
    centre_of_mass,
    linearize,
    mass_matrix,
    state_derivative,
    total_energy,
)

P = RobotParameters()


def test_table1_defaults_and_derived_quantities():
    assert (P.m_a, P.m_b, P.I_a, P.I_b, P.a, P.b, P.l, P.g) == (
        3.135, 2.4015, 0.2857, 0.2607, 0.835, 0.217, 1.0, 9.81
    )
    assert P.I11 == pytest.approx(0.2857 + 0.2607 + 3.135 * 0.835**2 + 2.4015 * 0.783**2)
    assert P.I12 == pytest.approx(0.2607 + 2.4015 * (0.217**2 - 0.217))
    assert P.I22 == pytest.approx(0.2607 + 2.4015 * 0.217**2)
    assert P.Mg1 == pytest.approx(-9.81 * (0.835 * 3.135 + 2.4015 * 0.783))
    assert P.Mg2 == pytest.approx(9.81 * 0.217 * 2.4015)


def test_mass_matrix_at_upright_is_eq3():
    M = mass_matrix(P, 0.0)
    np.testing.assert_allclose(M, [[P.I11, P.I12], [P.I12, P.I22]], rtol=1e-15)


@pytest.mark.parametrize("field, bad", [("m_a", -1.0), ("l", 0.0), ("b", 2.0), ("g", np.nan)])
def test_invalid_parameters_are_named(field, bad):
    with pytest.raises(ValueError, match=field):
        RobotParameters(**{field: bad})


def test_energy_is_conserved_without_torque():
    x0 = np.array([0.3, -0.5, -0.6, 1.2])
    sol = solve_ivp(
        lambda t, x: state_derivative(P, x, 0.0), (0.0, 10.0), x0, method="DOP853",
        rtol=1e-12, atol=1e-12, dense_output=False, t_eval=np.linspace(0, 10, 201),
    )
    E = total_energy(P, sol.y.T)
    assert np.max(np.abs(E - E[0])) / abs(E[0]) < 1e-8


def test_equations_match_lagrangian_by_finite_differences():
    """The accelerations satisfy d/dt dL/dq_dot - dL/dq = [0, T], checked numerically."""
    rng = np.random.default_rng(1)
    h = 1e-6
    for _ in range(5):
        x = rng.uniform(-1, 1, 4)
        torque = rng.uniform(-3, 3)
        thdd, phdd = accelerations(P, x, torque)
        qdd = np.array([thdd, phdd])

        def lagrangian(q, qd):
            from ranger_est.model import kinetic_energy, potential_energy

            s = np.array([q[0], qd[0], q[1], qd[1]])
            return kinetic_energy(P, s) - potential_energy(P, s)

        q, qd = x[[0, 2]], x[[1, 3]]

        def dl_dqd(q_, qd_):
            return np.array(
                [(lagrangian(q_, qd_ + h * e) - lagrangian(q_, qd_ - h * e)) / (2 * h) for e in np.eye(2)]
            )

        dl_dq = np.array(
            [(lagrangian(q + h * e, qd) - lagrangian(q - h * e, qd)) / (2 * h) for e in np.eye(2)]
        )
        dt = 1e-5
        ddt = (dl_dqd(q + qd * dt, qd + qdd * dt) - dl_dqd(q - qd * dt, qd - qdd * dt)) / (2 * dt)
        np.testing.assert_allclose(ddt - dl_dq, [0.0, torque], atol=2e-4)


def test_linearization_equals_numerical_jacobian():
    A, B = linearize(P)
    h = 1e-6
    J = np.zeros((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = h
        J[:, j] = (state_derivative(P, e, 0.0) - state_derivative(P, -e, 0.0)) / (2 * h)
    Bn = (state_derivative(P, np.zeros(4), h) - state_derivative(P, np.zeros(4), -h)) / (2 * h)
    np.testing.assert_allclose(A, J, rtol=1e-6, atol=1e-6 * np.abs(A).max())
    np.testing.assert_allclose(B, Bn, rtol=1e-6, atol=1e-12)


def test_open_loop_eigenvalues_section_441():
    """One positive real, one negative real, one purely imaginary pair."""
    A, _ = linearize(P)
    ev = np.linalg.eigvals(A)
    real = ev[np.abs(ev.imag) < 1e-9].real
    imag = ev[np.abs(ev.imag) >= 1e-9]
    assert len(real) == 2 and real.min() < 0 < real.max()
    assert real.max() == pytest.approx(-real.min(), rel=1e-9)
    assert len(imag) == 2 and np.max(np.abs(imag.real)) < 1e-9


def test_a8_equals_geometric_centre_of_mass():
    """Eq. A-8 is the linearization of the geometric centre of mass (x, relative to the foot)."""
    c_theta = (-P.m_a * P.a - P.m_b * P.l + P.m_b * P.b) / P.total_mass
    c_phi = P.m_b * P.b / P.total_mass
    for th, ph in [(1e-4, 0.0), (0.0, 1e-4), (-2e-4, 3e-4)]:
        x_com = centre_of_mass(P, th, ph)[0]
        assert x_com == pytest.approx(c_theta * th + c_phi * ph, rel=1e-6)
    # and exactly, away from upright, against the mass-weighted positions written out by hand
    th, ph = 0.3, -0.4
    outer = P.a * np.array([-np.sin(th), np.cos(th)])
    hip = P.l * np.array([-np.sin(th), np.cos(th)])
    inner = hip + P.b * np.array([np.sin(th + ph), -np.cos(th + ph)])
    np.testing.assert_allclose(
        centre_of_mass(P, th, ph), (P.m_a * outer + P.m_b * inner) / P.total_mass, rtol=1e-14
    )


def test_foot_mass_moves_centre_of_mass_and_inertia_consistently():
    dm = 0.2
    Q = P.with_foot_mass(dm)
    assert Q.m_b == pytest.approx(P.m_b + dm)
    # first moment about the hip is conserved
    assert Q.m_b * Q.b == pytest.approx(P.m_b * P.b + dm * P.l)
    # inertia about the hip is conserved: I + m b^2
    assert Q.I_b + Q.m_b * Q.b**2 == pytest.approx(P.I_b + P.m_b * P.b**2 + dm * P.l**2)
    assert P.with_foot_mass(0.0) is P
    with pytest.raises(ValueError, match="delta_m"):
        P.with_foot_mass(-0.1)
