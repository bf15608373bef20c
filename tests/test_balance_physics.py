"""The physics the balance estimators rest on, checked against the plant's own equations.

* The whole robot's angular momentum about the stance foot changes only by gravity: the hip
  torque, the hip friction, the gearbox backlash and the rotor are internal
  (:mod:`ranger_est.model.balance_point`).
* A constant torque about the foot cannot be told from a tilt by the gyros and the hip encoder:
  the linearized model with an unknown constant foot torque and an unknown constant hip torque
  error has a one-dimensional unobservable direction, and two nonlinear trajectories that differ
  by a constant tilt and the matching torques give identical gyro and encoder readings.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ranger_est.control.lqr import PAPER_FINAL_DESIGN
from ranger_est.loop import actuator as act
from ranger_est.model import accelerations, mass_matrix
from ranger_est.model.balance_point import (
    angular_momentum_about_foot,
    centre_of_mass_offset_m,
    gravity_moment_about_foot,
    momentum_rate_about_foot,
)
from ranger_est.model.linear import linearize, linearized_mass_matrix
from ranger_est.model.parameters import RobotParameters

ROBOT = PAPER_FINAL_DESIGN.plant(RobotParameters())


def _inner_leg_residual(p, x, tdd, pdd):
    """Eq. 2 without its torque: M12 theta_ddot + M22 phi_ddot - m_b l b sin(phi) theta_dot^2 +
    g m_b b sin(theta + phi); equals the torque on the inner legs."""
    lb = p.m_b * p.l * p.b
    m22 = p.I_b + p.m_b * p.b**2
    m12 = m22 - lb * np.cos(x[2])
    return m12 * tdd + m22 * pdd - lb * np.sin(x[2]) * x[1] ** 2 + p.g * p.m_b * p.b * np.sin(x[0] + x[2])


@pytest.mark.parametrize("mesh", [-1.0, 0.0, 1.0])
def test_momentum_about_the_foot_has_no_hip_torque_term(mesh):
    # The plant's derivatives (Eqs. 1-2 with the rotor, the friction law and the mesh modes of
    # the hip actuator) at random states and torques: dp/dt equals gravity's moment whatever
    # the torque, while the inner legs' equation carries it.
    actuator = act.ActuatorParameters.with_hardware_friction()
    P = act.pack_parameters(ROBOT, actuator)
    rng = np.random.default_rng(5)
    for _ in range(50):
        x = rng.normal(0.0, [0.05, 0.3, 0.3, 0.8])
        gap, gap_rate = rng.uniform(-1.0, 1.0) * P[act.P_HALF], rng.normal(0.0, 0.5)
        torques, residuals = rng.uniform(-5.0, 5.0, 4), []
        for torque in torques:
            tdd, pdd, _, hip = act.derivatives(*x, gap, gap_rate, mesh, torque, P)
            rate = momentum_rate_about_foot(ROBOT, x, tdd, pdd)
            assert rate == pytest.approx(float(gravity_moment_about_foot(ROBOT, x)), rel=1e-12, abs=1e-12)
            residuals.append(_inner_leg_residual(ROBOT, x, tdd, pdd))
            assert residuals[-1] == pytest.approx(hip, rel=1e-9, abs=1e-12)
        # ... and the inner legs' equation does see the torque (when the mesh transmits it).
        if mesh != 0.0:
            assert np.ptp(residuals) > 0.1


def test_momentum_change_is_the_gravity_impulse_through_friction_backlash_and_collisions():
    # A trajectory of the hip actuator plant under a random torque command with the hardware
    # facts' friction and the 1 deg backlash (crossings, plastic collisions): the momentum about
    # the foot changes by the integral of gravity's moment; the impulse of the hip torque (~1
    # N m s) does not appear.
    actuator = act.ActuatorParameters.with_hardware_friction()
    P = act.pack_parameters(ROBOT, actuator)
    X = act.initial_state([0.01, 0.0, 0.02, 0.0], 0.0)
    rng = np.random.default_rng(3)
    h = 1e-4
    p0 = float(angular_momentum_about_foot(ROBOT, X[:4]))
    impulse, torque_impulse = 0.0, 0.0
    g_prev = float(gravity_moment_about_foot(ROBOT, X[:4]))
    for tick in range(1000):
        command = 2.0 * np.sin(2.0 * np.pi * 1.3 * tick * 1e-3) + rng.normal(0.0, 0.5)
        for _ in range(10):
            transmitted = act.advance(X, command, P, h, 1)
            g_now = float(gravity_moment_about_foot(ROBOT, X[:4]))
            impulse += 0.5 * h * (g_prev + g_now)
            torque_impulse += h * abs(transmitted)
            g_prev = g_now
    change = float(angular_momentum_about_foot(ROBOT, X[:4])) - p0
    assert torque_impulse > 0.5
    assert change == pytest.approx(impulse, abs=2e-6)


def test_centre_of_mass_offset_is_zero_upright_and_follows_the_legs():
    assert centre_of_mass_offset_m(ROBOT, np.zeros(4)) == 0.0
    # A lean of theta moves the centre of mass by -(m_a a + m_b (l - b)) theta / M to first order.
    theta = 1e-6
    expected = -(ROBOT.m_a * ROBOT.a + ROBOT.m_b * (ROBOT.l - ROBOT.b)) * theta / ROBOT.total_mass
    assert centre_of_mass_offset_m(ROBOT, np.array([theta, 0, 0, 0])) == pytest.approx(expected, rel=1e-6)


def _observability_rank(hip_torque_unknown: bool, foot_torque_unknown: bool):
    """Rank and null space of the linearized model about upright with the gyros (theta_dot,
    theta_dot + phi_dot) and the hip encoder (phi), states [x, tau (foot), T_d (hip)] held
    constant where unknown. The Z accelerometer reads g cos(theta): no first-order term."""
    A, B = linearize(ROBOT)
    minv = np.linalg.inv(linearized_mass_matrix(ROBOT))
    cols = []
    if foot_torque_unknown:
        cols.append(np.array([0.0, minv[0, 0], 0.0, minv[1, 0]]))
    if hip_torque_unknown:
        cols.append(B)
    n = 4 + len(cols)
    Aa = np.zeros((n, n))
    Aa[:4, :4] = A
    for j, c in enumerate(cols):
        Aa[:4, 4 + j] = c
    C = np.zeros((3, n))
    C[0, 1] = 1.0
    C[1, [1, 3]] = 1.0
    C[2, 2] = 1.0
    O = np.vstack([C @ np.linalg.matrix_power(Aa, k) for k in range(n)])
    scale = np.abs(O).max(axis=0)
    _, s, vt = np.linalg.svd(O / scale)
    rank = int(np.sum(s > 1e-9 * s[0]))
    null = vt[rank:] / scale if rank < n else np.zeros((0, n))
    return rank, n, null


def test_a_constant_foot_torque_is_indistinguishable_from_a_tilt():
    # Both torques unknown: one direction is unobservable, a tilt with the foot torque that
    # holds it and the hip torque that keeps the inner legs where they were.
    rank, n, null = _observability_rank(hip_torque_unknown=True, foot_torque_unknown=True)
    assert (rank, n) == (5, 6)
    v = null[0] / null[0][0]
    ga = ROBOT.g * (ROBOT.m_a * ROBOT.a + ROBOT.m_b * ROBOT.l)
    gb = ROBOT.g * ROBOT.m_b * ROBOT.b
    np.testing.assert_allclose(v, [1.0, 0.0, 0.0, 0.0, -(ga - gb), gb], rtol=1e-6, atol=1e-6 * ga)
    # Either torque known makes the tilt observable: through the inner legs' equation (hip
    # torque known) or through the momentum about the foot (no torque about the foot).
    assert _observability_rank(hip_torque_unknown=False, foot_torque_unknown=True)[0] == 5
    assert _observability_rank(hip_torque_unknown=True, foot_torque_unknown=False)[0] == 5


def test_two_trajectories_with_identical_gyro_and_encoder_readings():
    # Nonlinear: trajectory A from theta0 with no foot torque and a hip torque T_A(t); trajectory
    # B tilted by delta throughout, held by the foot torque G(theta_A, phi) - G(theta_A + delta,
    # phi) (nearly constant) and driven by T_A + g m_b b [sin(theta_A + delta + phi) -
    # sin(theta_A + phi)]. Both have the same rates and phi at all times: the gyros and the
    # encoder cannot tell them apart; the Z accelerometer's g cos(theta) differs by ~1e-6 g.
    delta = 0.005
    gb = ROBOT.g * ROBOT.m_b * ROBOT.b

    def torque_a(t):
        return 0.8 * np.sin(2.0 * np.pi * 0.7 * t)

    def rhs_a(t, x):
        tdd, pdd = accelerations(ROBOT, x, torque_a(t))
        return [x[1], tdd, x[3], pdd]

    sol_a = solve_ivp(rhs_a, (0.0, 1.0), [0.002, 0.0, 0.0, 0.0], rtol=1e-11, atol=1e-13, dense_output=True)

    def rhs_b(t, x):
        xa = sol_a.sol(t)
        xb_shift = xa + np.array([delta, 0.0, 0.0, 0.0])
        foot = float(gravity_moment_about_foot(ROBOT, xa) - gravity_moment_about_foot(ROBOT, xb_shift))
        hip = torque_a(t) + gb * (np.sin(xa[0] + delta + xa[2]) - np.sin(xa[0] + xa[2]))
        tdd, pdd = accelerations(ROBOT, x, hip)
        extra = np.linalg.solve(mass_matrix(ROBOT, x[2]), [foot, 0.0])  # the foot torque on theta
        return [x[1], tdd + extra[0], x[3], pdd + extra[1]]

    sol_b = solve_ivp(rhs_b, (0.0, 1.0), [0.002 + delta, 0.0, 0.0, 0.0], rtol=1e-11, atol=1e-13,
                      dense_output=True)
    t = np.linspace(0.0, 1.0, 201)
    xa, xb = sol_a.sol(t), sol_b.sol(t)
    np.testing.assert_allclose(xb[0] - xa[0], delta, atol=1e-8)
    np.testing.assert_allclose(xb[1], xa[1], atol=1e-8)                      # outer gyro
    np.testing.assert_allclose(xb[1] + xb[3], xa[1] + xa[3], atol=1e-8)      # inner gyro
    np.testing.assert_allclose(xb[2], xa[2], atol=1e-8)                      # hip encoder
    assert np.ptp(xa[2]) > 0.05                                              # the legs did move
    foot = gravity_moment_about_foot(ROBOT, xa.T) - gravity_moment_about_foot(ROBOT, (xa + [[delta], [0], [0], [0]]).T)
    ga = ROBOT.g * (ROBOT.m_a * ROBOT.a + ROBOT.m_b * ROBOT.l)
    np.testing.assert_allclose(foot, -(ga - gb) * delta, rtol=0.02)          # a nearly constant torque
    # The Z accelerometer's g cos(theta) differs at second order only: below g (|theta| delta +
    # delta^2 / 2), here 8e-4 m/s^2, a thirtieth of one sample's noise (110 ug/sqrt(Hz) at 1 kHz).
    bound = np.max(np.abs(xa[0])) * delta + 0.5 * delta**2
    assert np.max(np.abs(np.cos(xb[0]) - np.cos(xa[0]))) <= bound
