"""Process and measurement models of the EKF, written once as numba-compilable functions.

Every function here is a plain Python function registered with
:func:`numba.extending.register_jitable`: the compiled kernel (:mod:`.ekf_kernel`) inlines it,
and the filterpy reference path (:mod:`.ekf`) calls the same code compiled one function at a time.
Arrays are 1-D state vectors and small dense matrices; nothing allocates inside a tick except the
temporaries numba keeps on the stack.

State (:data:`STATE_NAMES`, n = 9)
----------------------------------
``x = [theta, theta_dot, phi, phi_dot, b_outer, b_inner, c_z, c_x, beta]``: the model-convention
angles and rates (paper, Section 2), the residual biases of the two gyros after the at-rest
calibration (rad/s), the offsets of the accelerometer's Z and X axes (m/s^2; they absorb the
0 g offset, the gain error on the +g that Z reads upright and, on X, the mounting misalignment
times g), and half the hip gearbox backlash (rad).

Process models
--------------
* **dynamic** (balance): the nonlinear double pendulum of Eqs. 1-2,
  ``M(phi) q_ddot = [Q, T] - c(q, q_dot) - G(q)`` with the commanded hip torque T held over the
  tick and an unknown generalized force Q on theta (ground and ankle compliance, pushes), white
  with spectral density ``q_force``. One step is classical RK4 over the tick (the truth
  generator's own integrator), and its Jacobian is the exact derivative of that RK4 map,
  propagated through the four stages with the analytic Jacobian of Eqs. 1-2
  (:func:`dynamics_jacobian`; tested against finite differences and Eq. 5).
* **kinematic** (walking): ``theta_ddot`` and ``phi_ddot`` white (the rates are random walks).

Process noise: the acceleration noise covariance ``Qa`` (2 x 2 over theta_ddot, phi_ddot) is
``q_force g g^T + q_accel I`` (dynamic; ``g = M^-1 e_1``, the direction Q drives) or
``diag(q_walk_theta, q_walk_phi)`` (kinematic), discretized for each (angle, rate) pair as the
integrated white acceleration ``[[dt^3/3, dt^2/2], [dt^2/2, dt]] Qa`` (exact for the kinematic
model; for the dynamic one the neglected terms are of relative order |A| dt ~ 0.005 at 1 kHz).
Biases, offsets and backlash are random walks.

Measurements (rows :data:`MEASUREMENT_ROWS`)
-------------------------------------------
* gyros: ``theta_dot + b_outer`` and ``theta_dot + phi_dot + b_inner`` (the inner gyro reads the
  inner leg's absolute rate);
* hip encoder: ``phi + s beta`` with ``s = sign(T_cmd)`` (the commanded torque presses the gears
  to one side, C-2.2.1); with ``s = 0`` the play is unknown and enters the noise;
* accelerometer: the full specific force of
  :func:`ranger_est.sensors.accelerometer.specific_force` at its mounting point, with the hip
  acceleration of the outer leg pinned at its foot (gravity, centripetal and tangential terms;
  theta_ddot from Eqs. 1-2 in the dynamic model, zero in the kinematic one), plus the offsets;
* double stance: ``theta - slope * phi`` where the general solver gave the outer leg angle
  ``Theta(phi_enc, psi_outer, psi_inner)`` and its slope in phi (see :mod:`.ekf`).
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from ..sensors.accelerometer import specific_force

STATE_NAMES = ("theta", "theta_dot", "phi", "phi_dot", "gyro_bias_outer", "gyro_bias_inner",
               "accel_offset_z", "accel_offset_x", "hip_half_backlash")
X_THETA, X_THETA_DOT, X_PHI, X_PHI_DOT, X_BIAS_OUTER, X_BIAS_INNER, X_ACCEL_Z, X_ACCEL_X, X_BACKLASH = range(9)
N_STATE = 9

MEASUREMENT_ROWS = ("gyro_outer", "gyro_inner", "hip_encoder", "accel_z", "accel_x", "double_stance")
Y_GYRO_OUTER, Y_GYRO_INNER, Y_HIP, Y_ACCEL_Z, Y_ACCEL_X, Y_DOUBLE_STANCE = range(6)
N_ROWS = 6

#: Process-model codes.
DYNAMIC, KINEMATIC = 0, 1

# Packed robot and sensor geometry (:func:`pack_robot`).
R_C0, R_M22, R_LB, R_GA, R_GB, R_LEG, R_BELOW_HIP, R_G = range(8)
N_ROBOT = 8

# Packed process-noise densities (:func:`pack_process_noise`).
(Q_FORCE, Q_ACCEL, Q_WALK_THETA, Q_WALK_PHI, Q_BIAS_OUTER, Q_BIAS_INNER, Q_ACCEL_OFFSET,
 Q_BACKLASH) = range(8)
N_PROCESS = 8


def pack_robot(robot, accelerometer) -> np.ndarray:
    """Robot coefficients of Eqs. 1-2 and the accelerometer geometry, shape (N_ROBOT,).

    Parameters
    ----------
    robot : RobotParameters
        The estimator's nominal model (with any foot mass of the balance design).
    accelerometer : AccelerometerNominal
        Mounting point (``leg_length_m - distance_from_foot_m`` below the hip) and gravity.
    """
    p = robot
    out = np.empty(N_ROBOT)
    out[R_C0] = p.I_a + p.I_b + p.m_a * p.a**2 + p.m_b * (p.l**2 + p.b**2)
    out[R_M22] = p.I_b + p.m_b * p.b**2
    out[R_LB] = p.m_b * p.l * p.b
    out[R_GA] = p.g * (p.m_a * p.a + p.m_b * p.l)
    out[R_GB] = p.g * p.m_b * p.b
    out[R_LEG] = p.l
    out[R_BELOW_HIP] = accelerometer.leg_length_m - accelerometer.distance_from_foot_m
    out[R_G] = accelerometer.gravity_m_s2
    return out


@register_jitable
def dynamics(th, thd, ph, phd, torque, R):
    """Accelerations (theta_ddot, phi_ddot) of Eqs. 1-2 and the first column of M^-1.

    Returns
    -------
    theta_ddot, phi_ddot : float, rad/s^2
    g_theta, g_phi : float
        ``M^-1 e_1``: the accelerations per N m of generalized force on theta, 1/(kg m^2).
    """
    s_ph = math.sin(ph)
    c_ph = math.cos(ph)
    s_thph = math.sin(th + ph)
    lb = R[R_LB]
    m11 = R[R_C0] - 2.0 * lb * c_ph
    m12 = R[R_M22] - lb * c_ph
    m22 = R[R_M22]
    gb = R[R_GB] * s_thph
    r1 = -(lb * s_ph * (2.0 * thd * phd + phd * phd)) + R[R_GA] * math.sin(th) - gb
    r2 = torque + lb * s_ph * thd * thd - gb
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det, m22 / det, -m12 / det


@register_jitable
def dynamics_jacobian(th, thd, ph, phd, torque, R, A):
    """Continuous Jacobian ``A = d f / d x`` of x_dot = f(x, T) for the 4 mechanical states.

    ``q_ddot = M^-1 r`` gives ``d q_ddot = M^-1 (d r - (dM/dphi) q_ddot dphi)``. ``A`` (4, 4)
    is written in place; returns (theta_ddot, phi_ddot).
    """
    s_ph = math.sin(ph)
    c_ph = math.cos(ph)
    c_thph = math.cos(th + ph)
    lb = R[R_LB]
    m11 = R[R_C0] - 2.0 * lb * c_ph
    m12 = R[R_M22] - lb * c_ph
    m22 = R[R_M22]
    det = m11 * m22 - m12 * m12
    tdd, pdd, _, _ = dynamics(th, thd, ph, phd, torque, R)
    gbc = R[R_GB] * c_thph
    # d r / d (theta, theta_dot, phi, phi_dot), with the dM/dphi q_ddot term folded into phi.
    r1_th = R[R_GA] * math.cos(th) - gbc
    r1_thd = -2.0 * lb * s_ph * phd
    r1_ph = -lb * c_ph * (2.0 * thd * phd + phd * phd) - gbc - (2.0 * lb * s_ph * tdd + lb * s_ph * pdd)
    r1_phd = -2.0 * lb * s_ph * (thd + phd)
    r2_th = -gbc
    r2_thd = 2.0 * lb * s_ph * thd
    r2_ph = lb * c_ph * thd * thd - gbc - lb * s_ph * tdd
    r2_phd = 0.0
    i11 = m22 / det
    i12 = -m12 / det
    i22 = m11 / det
    for j in range(4):
        A[0, j] = 0.0
        A[2, j] = 0.0
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    A[1, 0] = i11 * r1_th + i12 * r2_th
    A[1, 1] = i11 * r1_thd + i12 * r2_thd
    A[1, 2] = i11 * r1_ph + i12 * r2_ph
    A[1, 3] = i11 * r1_phd + i12 * r2_phd
    A[3, 0] = i12 * r1_th + i22 * r2_th
    A[3, 1] = i12 * r1_thd + i22 * r2_thd
    A[3, 2] = i12 * r1_ph + i22 * r2_ph
    A[3, 3] = i12 * r1_phd + i22 * r2_phd
    return tdd, pdd


@register_jitable
def _stage(x0, k, h, J_prev, use_prev, torque, R, xs, A, J):
    """One RK4 stage: xs = x0 + h k, derivative at xs, and its sensitivity J = A(xs)(I + h J_prev)."""
    for i in range(4):
        xs[i] = x0[i] + h * k[i]
    tdd, pdd = dynamics_jacobian(xs[0], xs[1], xs[2], xs[3], torque, R, A)
    for i in range(4):
        for j in range(4):
            acc = A[i, j]
            if use_prev:
                for m in range(4):
                    acc += A[i, m] * h * J_prev[m, j]
            J[i, j] = acc
    k[0] = xs[1]
    k[1] = tdd
    k[2] = xs[3]
    k[3] = pdd


@register_jitable
def transition(x, torque, dt, kind, R, x_next, F):
    """Discrete process model: the prior ``x_next`` (N_STATE,) and its Jacobian ``F`` (in place).

    Parameters
    ----------
    x : (N_STATE,) array
        Posterior of the previous tick.
    torque : float
        Hip torque held over the tick, N m (dynamic model only).
    dt : float
        Tick, s.
    kind : int
        :data:`DYNAMIC` or :data:`KINEMATIC`.
    R : (N_ROBOT,) array
        :func:`pack_robot`.
    """
    for i in range(N_STATE):
        x_next[i] = x[i]
        for j in range(N_STATE):
            F[i, j] = 1.0 if i == j else 0.0
    if kind == KINEMATIC:
        x_next[X_THETA] = x[X_THETA] + dt * x[X_THETA_DOT]
        x_next[X_PHI] = x[X_PHI] + dt * x[X_PHI_DOT]
        F[X_THETA, X_THETA_DOT] = dt
        F[X_PHI, X_PHI_DOT] = dt
        return
    x0 = x[:4].copy()
    xs = np.empty(4)
    A = np.empty((4, 4))
    k1 = x0.copy()
    J1 = np.empty((4, 4))
    _stage(x0, k1, 0.0, J1, False, torque, R, xs, A, J1)
    k2 = k1.copy()
    J2 = np.empty((4, 4))
    _stage(x0, k2, 0.5 * dt, J1, True, torque, R, xs, A, J2)
    k3 = k2.copy()
    J3 = np.empty((4, 4))
    _stage(x0, k3, 0.5 * dt, J2, True, torque, R, xs, A, J3)
    k4 = k3.copy()
    J4 = np.empty((4, 4))
    _stage(x0, k4, dt, J3, True, torque, R, xs, A, J4)
    for i in range(4):
        x_next[i] = x0[i] + dt * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) / 6.0
        for j in range(4):
            F[i, j] += dt * (J1[i, j] + 2.0 * J2[i, j] + 2.0 * J3[i, j] + J4[i, j]) / 6.0


@register_jitable
def process_noise(x, dt, kind, R, N, Q):
    """Discrete process-noise covariance ``Q`` (N_STATE, N_STATE), in place (module docstring).

    ``N`` is :func:`pack_process_noise`'s vector of densities.
    """
    for i in range(N_STATE):
        for j in range(N_STATE):
            Q[i, j] = 0.0
    if kind == DYNAMIC:
        _, _, g_th, g_ph = dynamics(x[0], x[1], x[2], x[3], 0.0, R)
        qa00 = N[Q_FORCE] * g_th * g_th + N[Q_ACCEL]
        qa01 = N[Q_FORCE] * g_th * g_ph
        qa11 = N[Q_FORCE] * g_ph * g_ph + N[Q_ACCEL]
    else:
        qa00 = N[Q_WALK_THETA]
        qa01 = 0.0
        qa11 = N[Q_WALK_PHI]
    c_pp = dt * dt * dt / 3.0
    c_pv = dt * dt / 2.0
    pos = (X_THETA, X_PHI)
    vel = (X_THETA_DOT, X_PHI_DOT)
    qa = ((qa00, qa01), (qa01, qa11))
    for a in range(2):
        for b in range(2):
            Q[pos[a], pos[b]] = c_pp * qa[a][b]
            Q[pos[a], vel[b]] = c_pv * qa[a][b]
            Q[vel[a], pos[b]] = c_pv * qa[a][b]
            Q[vel[a], vel[b]] = dt * qa[a][b]
    Q[X_BIAS_OUTER, X_BIAS_OUTER] = N[Q_BIAS_OUTER] * dt
    Q[X_BIAS_INNER, X_BIAS_INNER] = N[Q_BIAS_INNER] * dt
    Q[X_ACCEL_Z, X_ACCEL_Z] = N[Q_ACCEL_OFFSET] * dt
    Q[X_ACCEL_X, X_ACCEL_X] = N[Q_ACCEL_OFFSET] * dt
    Q[X_BACKLASH, X_BACKLASH] = N[Q_BACKLASH] * dt


@register_jitable
def measure(x, torque, backlash_sign, ds_slope, kind, R, h, H):
    """Predicted measurements ``h`` (N_ROWS,) and Jacobian ``H`` (N_ROWS, N_STATE), in place.

    Parameters
    ----------
    x : (N_STATE,) array
        Prior state.
    torque : float
        This tick's commanded hip torque, N m (the theta_ddot of the accelerometer's tangential
        term, dynamic model).
    backlash_sign : float
        sign(T_cmd): +1, -1, or 0 when no torque presses the gears.
    ds_slope : float
        d Theta / d phi of the double-stance solution (0 when there is none this tick).
    kind : int
        DYNAMIC or KINEMATIC.
    R : (N_ROBOT,) array
    """
    for i in range(N_ROWS):
        for j in range(N_STATE):
            H[i, j] = 0.0
    th = x[X_THETA]
    thd = x[X_THETA_DOT]
    h[Y_GYRO_OUTER] = thd + x[X_BIAS_OUTER]
    H[Y_GYRO_OUTER, X_THETA_DOT] = 1.0
    H[Y_GYRO_OUTER, X_BIAS_OUTER] = 1.0
    h[Y_GYRO_INNER] = thd + x[X_PHI_DOT] + x[X_BIAS_INNER]
    H[Y_GYRO_INNER, X_THETA_DOT] = 1.0
    H[Y_GYRO_INNER, X_PHI_DOT] = 1.0
    H[Y_GYRO_INNER, X_BIAS_INNER] = 1.0
    h[Y_HIP] = x[X_PHI] + backlash_sign * x[X_BACKLASH]
    H[Y_HIP, X_PHI] = 1.0
    H[Y_HIP, X_BACKLASH] = backlash_sign
    # Accelerometer: outer foot pinned, so the hip accelerates as
    # a_hip = -l (cos th tdd - sin th thd^2, sin th tdd + cos th thd^2), and the specific force
    # reduces to f_z = g cos th - d thd^2, f_x = g sin th - d tdd with d = l - r the sensor's
    # distance from the foot (r below the hip).
    leg = R[R_LEG]
    g = R[R_G]
    d = leg - R[R_BELOW_HIP]
    s = math.sin(th)
    c = math.cos(th)
    A = np.zeros((4, 4))
    if kind == DYNAMIC:
        tdd, _ = dynamics_jacobian(th, thd, x[X_PHI], x[X_PHI_DOT], torque, R, A)
    else:
        tdd = 0.0
    hip_x_ddot = -leg * (c * tdd - s * thd * thd)
    hip_y_ddot = -leg * (s * tdd + c * thd * thd)
    f_z, f_x = specific_force(th, thd, tdd, hip_x_ddot, hip_y_ddot, R[R_BELOW_HIP], g)
    h[Y_ACCEL_Z] = f_z + x[X_ACCEL_Z]
    H[Y_ACCEL_Z, X_THETA] = -g * s
    H[Y_ACCEL_Z, X_THETA_DOT] = -2.0 * d * thd
    H[Y_ACCEL_Z, X_ACCEL_Z] = 1.0
    h[Y_ACCEL_X] = f_x + x[X_ACCEL_X]
    for j in range(4):
        H[Y_ACCEL_X, j] = -d * A[1, j]
    H[Y_ACCEL_X, X_THETA] += g * c
    H[Y_ACCEL_X, X_ACCEL_X] = 1.0
    h[Y_DOUBLE_STANCE] = th - ds_slope * x[X_PHI]
    H[Y_DOUBLE_STANCE, X_THETA] = 1.0
    H[Y_DOUBLE_STANCE, X_PHI] = -ds_slope
