"""EKF process and measurement models against independent answers: the model package's Eqs. 1-2
and Eq. 5, finite differences, the sensor package's specific force, and closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from ranger_est.control.lqr import PAPER_FINAL_DESIGN
from ranger_est.fusion import ekf_models as M
from ranger_est.model import linearize, state_derivative
from ranger_est.model.parameters import TABLE1_ROBOT
from ranger_est.model.truth_record import balance_truth
from ranger_est.sensors import AccelerometerNominal, specific_force

ROBOT = PAPER_FINAL_DESIGN.plant(TABLE1_ROBOT)
ACC = AccelerometerNominal()
R = M.pack_robot(ROBOT, ACC)
NOISE = np.array([0.03**2, 0.16, 1e-5, 20.0, 60.0, 1.6e-6, 2.8e-6, 1e-8, 1e-12, 1e-10, 1.0, 0.08])
STATES = np.random.default_rng(0).normal(0.0, [0.1, 0.5, 0.4, 1.0], size=(20, 4))


def _full(x4, tau=0.0, hip_error=0.0):
    x = np.zeros(M.N_STATE)
    x[:4] = x4
    x[M.X_TORQUE] = tau
    x[M.X_HIP_TORQUE] = hip_error
    x[M.X_BACKLASH] = 0.008
    return x


@pytest.mark.parametrize("i", range(5))
def test_dynamics_equal_eqs_1_2(i):
    x, torque = STATES[i], 0.7 * (i - 2)
    tdd, pdd = M.dynamics(*x, torque, 0.0, R)
    expected = state_derivative(ROBOT, x, torque)
    assert tdd == pytest.approx(expected[1], rel=1e-12, abs=1e-12)
    assert pdd == pytest.approx(expected[3], rel=1e-12, abs=1e-12)


def test_disturbance_torque_enters_through_the_inverse_mass_matrix():
    x = STATES[3]
    tdd0, pdd0 = M.dynamics(*x, 0.2, 0.0, R)
    tdd1, pdd1 = M.dynamics(*x, 0.2, 1.0, R)
    from ranger_est.model import mass_matrix

    minv_e1 = np.linalg.solve(mass_matrix(ROBOT, x[2]), [1.0, 0.0])
    np.testing.assert_allclose([tdd1 - tdd0, pdd1 - pdd0], minv_e1, rtol=1e-10)


@pytest.mark.parametrize("i", range(8))
def test_dynamics_jacobian_against_finite_differences(i):
    # Columns [theta, theta_dot, phi, phi_dot, tau, T_e]; T_e adds to the hip torque.
    x, torque, tau = STATES[i], 0.3, 0.05
    A = np.zeros((4, M.N_DYNAMIC))
    M.dynamics_jacobian(*x, torque, tau, R, A)
    eps = 1e-6
    fd = np.zeros((4, M.N_DYNAMIC))

    def deriv(y):
        tdd, pdd = M.dynamics(*y[:4], torque + y[5], y[4], R)
        return np.r_[y[1], tdd, y[3], pdd]

    for j in range(M.N_DYNAMIC):
        d = np.zeros(M.N_DYNAMIC)
        d[j] = eps
        y = np.r_[x, tau, 0.0]
        fd[:, j] = (deriv(y + d) - deriv(y - d)) / (2 * eps)
    np.testing.assert_allclose(A, fd, rtol=1e-6, atol=1e-6)


def test_jacobian_at_upright_is_eq_5():
    A = np.zeros((4, M.N_DYNAMIC))
    M.dynamics_jacobian(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, R, A)
    A5, B5 = linearize(ROBOT)
    np.testing.assert_allclose(A[:, :4], A5, rtol=1e-12, atol=1e-12)
    # The tau column is M^-1 e_1; B (the hip torque input) is M^-1 e_2.
    from ranger_est.model import linearized_mass_matrix

    minv = np.linalg.inv(linearized_mass_matrix(ROBOT))
    np.testing.assert_allclose(A[[1, 3], 4], minv[:, 0], rtol=1e-12)
    np.testing.assert_allclose(B5[[1, 3]], minv[:, 1], rtol=1e-12)
    # The hip torque error's column is the hip torque's input, B.
    np.testing.assert_allclose(A[:, M.X_HIP_TORQUE], B5, rtol=1e-12, atol=1e-15)


def _step(x, torque, dt, kind):
    xn = np.zeros(M.N_STATE)
    F = np.zeros((M.N_STATE, M.N_STATE))
    M.transition(x, torque, dt, kind, R, NOISE, xn, F, np.zeros((4, M.N_DYNAMIC)))
    return xn, F


@pytest.mark.parametrize("i", range(4))
def test_transition_mean_is_rk4_and_jacobian_matches_finite_differences(i):
    x, torque, dt = _full(STATES[i], 0.1, -0.2), 0.4, 0.001
    xn, F = _step(x, torque, dt, M.DYNAMIC)
    # Independent RK4 with the model package's state derivative and tau folded in as a torque
    # on theta: M q_ddot = [tau, T] - ...; reproduce with state_derivative and M^-1 e1 tau.
    from ranger_est.model import mass_matrix

    def f(y):
        d = state_derivative(ROBOT, y, torque + x[M.X_HIP_TORQUE])
        g = np.linalg.solve(mass_matrix(ROBOT, y[2]), [x[M.X_TORQUE], 0.0])
        return d + np.array([0.0, g[0], 0.0, g[1]])

    y = x[:4]
    k1 = f(y)
    k2 = f(y + dt / 2 * k1)
    k3 = f(y + dt / 2 * k2)
    k4 = f(y + dt * k3)
    np.testing.assert_allclose(xn[:4], y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), rtol=1e-12, atol=1e-15)
    a = np.exp(-dt / NOISE[M.Q_TORQUE_TIME])
    assert xn[M.X_TORQUE] == pytest.approx(a * x[M.X_TORQUE], rel=1e-14)
    a_hip = np.exp(-dt / NOISE[M.Q_HIP_TIME])
    assert xn[M.X_HIP_TORQUE] == pytest.approx(a_hip * x[M.X_HIP_TORQUE], rel=1e-14)
    eps = 1e-6
    fd = np.zeros_like(F)
    for j in range(M.N_STATE):
        d = np.zeros(M.N_STATE)
        d[j] = eps
        fd[:, j] = (_step(x + d, torque, dt, M.DYNAMIC)[0] - _step(x - d, torque, dt, M.DYNAMIC)[0]) / (2 * eps)
    # F (second-order, A at the midpoint) matches the RK4 map's derivative to O(dt^3), here
    # (|A| dt)^3 / 6 ~ 1e-8 at 1 kHz with rates of 1 rad/s; the central difference is good to
    # about 1e-10.
    np.testing.assert_allclose(F, fd, rtol=0, atol=6e-8)
    assert np.all(F[M.N_DYNAMIC:, :M.N_DYNAMIC] == 0.0) and np.all(F[:M.N_DYNAMIC, M.N_DYNAMIC:] == 0.0)


def test_kinematic_transition_and_noise_are_the_white_acceleration_model():
    x = _full(STATES[0])
    dt = 0.002
    xn, F = _step(x, 0.0, dt, M.KINEMATIC)
    assert xn[0] == x[0] + dt * x[1] and xn[2] == x[2] + dt * x[3] and xn[1] == x[1]
    Q = np.zeros((M.N_STATE, M.N_STATE))
    M.process_noise(dt, M.KINEMATIC, NOISE, Q, NOISE[M.Q_HIP_VAR])
    q = NOISE[M.Q_WALK_THETA]
    np.testing.assert_allclose(Q[:2, :2], q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]), rtol=1e-14)
    # OU disturbance: stationary variance kept, sigma^2 (1 - a^2) added per tick.
    a = np.exp(-dt / NOISE[M.Q_TORQUE_TIME])
    assert Q[M.X_TORQUE, M.X_TORQUE] == pytest.approx(NOISE[M.Q_TORQUE_VAR] * (1 - a * a), rel=1e-14)
    # The hip torque error's stationary variance is the one passed in (the kernel adapts it).
    a_hip = np.exp(-dt / NOISE[M.Q_HIP_TIME])
    Q2 = np.zeros_like(Q)
    M.process_noise(dt, M.KINEMATIC, NOISE, Q2, 0.25)
    assert Q2[M.X_HIP_TORQUE, M.X_HIP_TORQUE] == pytest.approx(0.25 * (1 - a_hip * a_hip), rel=1e-14)
    assert np.all(np.linalg.eigvalsh(Q) >= -1e-18)


def test_accelerometer_rows_equal_the_sensor_specific_force_for_a_pinned_foot():
    # Independent: model.balance_truth computes the hip acceleration of the pinned outer leg,
    # and sensors.specific_force turns it into the reading.
    x4 = STATES[5]
    torque, tau = 0.5, 0.02
    x = _full(x4, tau)
    tdd, pdd = M.dynamics(*x4, torque, tau, R)
    tr = balance_truth(ROBOT, np.zeros(1), x4[None], np.array([[x4[1], tdd, x4[3], pdd]]), np.array([torque]))[0]
    f_z, f_x = specific_force(tr["theta_outer"], tr["theta_outer_dot"], tr["theta_outer_ddot"],
                              tr["hip_x_ddot"], tr["hip_y_ddot"], ACC.leg_length_m - ACC.distance_from_foot_m,
                              ACC.gravity_m_s2)
    h = np.zeros(M.N_ROWS)
    H = np.zeros((M.N_ROWS, M.N_STATE))
    x[M.X_ACCEL_Z], x[M.X_ACCEL_X] = 0.1, -0.2
    M.measure(x, torque, 1.0, 0.0, M.DYNAMIC, True, R, h, H, np.zeros((4, M.N_DYNAMIC)))
    assert h[M.Y_ACCEL_Z] == pytest.approx(f_z + 0.1, abs=1e-12)
    assert h[M.Y_ACCEL_X] == pytest.approx(f_x - 0.2, abs=1e-12)
    # Reduced forms: f_z = g cos th - d thd^2, f_x = g sin th - d tdd (d: sensor to foot).
    d, g = ACC.distance_from_foot_m, ACC.gravity_m_s2
    assert f_z == pytest.approx(g * np.cos(x4[0]) - d * x4[1] ** 2, abs=1e-12)
    assert f_x == pytest.approx(g * np.sin(x4[0]) - d * tdd, abs=1e-12)


@pytest.mark.parametrize("kind", [M.DYNAMIC, M.KINEMATIC])
def test_measurement_jacobian_against_finite_differences(kind):
    x = _full(STATES[6], 0.04)
    x[M.X_BIAS_OUTER] = 0.01
    x[M.X_SCALE_OUTER], x[M.X_SCALE_INNER] = 0.02, -0.03

    def meas(xx):
        h = np.zeros(M.N_ROWS)
        H = np.zeros((M.N_ROWS, M.N_STATE))
        M.measure(xx, 0.3, -1.0, 0.45, kind, True, R, h, H, np.zeros((4, M.N_DYNAMIC)))
        return h, H

    h, H = meas(x)
    eps = 1e-6
    fd = np.zeros_like(H)
    for j in range(M.N_STATE):
        d = np.zeros(M.N_STATE)
        d[j] = eps
        fd[:, j] = (meas(x + d)[0] - meas(x - d)[0]) / (2 * eps)
    np.testing.assert_allclose(H, fd, rtol=1e-6, atol=1e-7)
    assert h[M.Y_HIP] == pytest.approx(x[M.X_PHI] - x[M.X_BACKLASH])
    assert h[M.Y_GYRO_INNER] == pytest.approx(0.97 * (x[1] + x[3]) + x[M.X_BIAS_INNER])
    assert h[M.Y_GYRO_OUTER] == pytest.approx(1.02 * x[1] + 0.01)
    assert h[M.Y_DOUBLE_STANCE] == pytest.approx(x[0] - 0.45 * x[2])
