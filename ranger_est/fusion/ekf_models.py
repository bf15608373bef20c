"""Process and measurement models of the EKF, written once as numba-compilable functions.

Every function here is a plain Python function registered with
:func:`numba.extending.register_jitable`: the compiled kernel (:mod:`.ekf_kernel`) inlines it,
and the filterpy reference path (:mod:`.ekf`) calls the same code compiled one function at a time.
Arrays are 1-D state vectors and small dense matrices; scratch arrays are passed in, so nothing
allocates inside a tick.

State (:data:`STATE_NAMES`, n = 13)
-----------------------------------
``x = [theta, theta_dot, phi, phi_dot, tau, T_e, b_outer, b_inner, c_z, c_x, beta, g_outer,
g_inner]``: the
model-convention angles and rates (paper, Section 2); the unknown generalized force on theta
``tau`` (N m: ground and ankle compliance, a tug, pushes); the hip torque error ``T_e`` (N m:
what reaches the inner legs minus the command: the drive's friction, the backlash crossings,
a wrong mass model's gravity on the inner legs); the residual biases of the two gyros
after the at-rest calibration (rad/s); the offsets of the accelerometer's Z and X axes (m/s^2;
they absorb the 0 g offset, the gain error on the +g that Z reads upright and, on X, the mounting
misalignment times g); half the hip gearbox backlash (rad); and the relative scale errors of
the two gyros (the sensitivity spread of C-3.3's automatic gyro calibration: a 2 % error on the
stance leg's 0.4 rad sweep of a step is 0.008 rad, the largest error left in walking). The
first six are the
*dynamic block* (:data:`N_DYNAMIC`): the process model couples them; the rest are constants
driven by random walks.

With both torques unknown and constant, a tilt is unobservable (a constant tau holds it, a
constant T_e keeps the inner legs where they were: ``tests/test_balance_physics.py``); what
separates them is that tau is a zero-mean disturbance (an OU process) while T_e has the
variance the data demand (covariance matching, :mod:`.ekf_kernel`): with a frictionless drive
it shrinks and Eq. 2 holds theta; with friction it stays large and theta comes from Eq. 1,
the momentum about the foot, which no hip torque enters (:mod:`ranger_est.model.balance_point`).

Process models
--------------
* **dynamic** (balance): the nonlinear double pendulum of Eqs. 1-2,
  ``M(phi) q_ddot = [tau, T + T_e] - c(q, q_dot) - G(q)``, with the commanded hip torque T,
  tau and T_e held over the tick (the truth generator's zero-order hold). One step is classical RK4 over the
  tick (the truth generator's own integrator); its Jacobian is the transition matrix
  ``I + A dt + A^2 dt^2 / 2`` of the analytic Jacobian ``A`` of Eqs. 1-2 at the tick's midpoint
  (:func:`dynamics_jacobian`; tested against finite differences of the RK4 map and Eq. 5),
  accurate to O(dt^3). ``tau`` is a
  first-order Gauss-Markov process (an Ornstein-Uhlenbeck torque): after the step it decays by
  ``a = exp(-dt / T_c)`` and gains variance ``sigma^2 (1 - a^2)``. Modelling it as a state
  rather than as white noise matters for the accelerometer's X axis, whose tangential term
  ``d theta_ddot`` carries it at low frequency, where it would otherwise read as tilt. T_e is
  an OU torque as well, its stationary variance set each tick by the kernel.
* **kinematic** (walking): ``theta_ddot`` and ``phi_ddot`` white (the rates are random walks);
  tau takes no part (it keeps its stationary prior).

Process noise: the acceleration noise covariance ``Qa`` (2 x 2 over theta_ddot, phi_ddot) is
``q_accel I`` (dynamic; model error) or ``diag(q_walk_theta, q_walk_phi)`` (kinematic),
discretized for each (angle, rate) pair as the integrated white acceleration
``[[dt^3/3, dt^2/2], [dt^2/2, dt]] Qa`` (exact for the kinematic model; for the dynamic one the
neglected terms are of relative order |A| dt ~ 0.005 at 1 kHz). Biases, offsets and backlash
are random walks.

Measurements (rows :data:`MEASUREMENT_ROWS`)
-------------------------------------------
* gyros: ``(1 + g_outer) theta_dot + b_outer`` and ``(1 + g_inner) (theta_dot + phi_dot) +
  b_inner`` (the inner gyro reads the inner leg's absolute rate);
* hip encoder: ``phi + s beta`` with ``s = sign(T_cmd)`` (the commanded torque presses the gears
  to one side, C-2.2.1); with ``s = 0`` the play is unknown and enters the noise;
* accelerometer: the full specific force of
  :func:`ranger_est.sensors.accelerometer.specific_force` at its mounting point, with the hip
  acceleration of the outer leg pinned at its foot (gravity, centripetal and tangential terms;
  theta_ddot from Eqs. 1-2 with this tick's torque and tau in the dynamic model, zero in the
  kinematic one), plus the offsets;
* double stance: ``theta - slope * phi`` where the general solver gave the outer leg angle
  ``Theta(phi_enc, psi_outer, psi_inner)`` and its slope in phi (see :mod:`.ekf`).
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from ..model.dynamics import accelerations_libm, plant_coefficients
from ..model.dynamics import dynamics_jacobian as model_jacobian
from ..model.integrators import rk4_increment, rk4_stage2, rk4_stage3, rk4_stage4
from ..sensors.accelerometer import specific_force

STATE_NAMES = ("theta", "theta_dot", "phi", "phi_dot", "disturbance_torque", "hip_torque_error",
               "gyro_bias_outer", "gyro_bias_inner", "accel_offset_z", "accel_offset_x",
               "hip_half_backlash", "gyro_scale_outer", "gyro_scale_inner")
(X_THETA, X_THETA_DOT, X_PHI, X_PHI_DOT, X_TORQUE, X_HIP_TORQUE, X_BIAS_OUTER, X_BIAS_INNER,
 X_ACCEL_Z, X_ACCEL_X, X_BACKLASH, X_SCALE_OUTER, X_SCALE_INNER) = range(13)
N_STATE = 13
#: Size of the dynamic block [theta, theta_dot, phi, phi_dot, tau, T_e].
N_DYNAMIC = 6

MEASUREMENT_ROWS = ("gyro_outer", "gyro_inner", "hip_encoder", "accel_z", "accel_x", "double_stance")
Y_GYRO_OUTER, Y_GYRO_INNER, Y_HIP, Y_ACCEL_Z, Y_ACCEL_X, Y_DOUBLE_STANCE = range(6)
N_ROWS = 6

#: Process-model codes.
DYNAMIC, KINEMATIC = 0, 1

# Packed robot and sensor geometry (:func:`pack_robot`).
R_C0, R_M22, R_LB, R_GA, R_GB, R_LEG, R_BELOW_HIP, R_G = range(8)
N_ROBOT = 8

# Packed process-noise parameters (``ekf.pack_process_noise``).
(Q_TORQUE_VAR, Q_TORQUE_TIME, Q_ACCEL, Q_WALK_THETA, Q_WALK_PHI, Q_BIAS_OUTER, Q_BIAS_INNER,
 Q_ACCEL_OFFSET, Q_BACKLASH, Q_SCALE, Q_HIP_VAR, Q_HIP_TIME) = range(12)
N_PROCESS = 12


def pack_robot(robot, accelerometer) -> np.ndarray:
    """Robot coefficients of Eqs. 1-2 and the accelerometer geometry, shape (N_ROBOT,).

    Parameters
    ----------
    robot : RobotParameters
        The estimator's nominal model (with any foot mass of the balance design).
    accelerometer : AccelerometerNominal
        Mounting point (``leg_length_m - distance_from_foot_m`` below the hip) and gravity.
    """
    out = np.empty(N_ROBOT)
    out[R_C0:R_GB + 1] = plant_coefficients(robot)
    out[R_LEG] = robot.l
    out[R_BELOW_HIP] = accelerometer.leg_length_m - accelerometer.distance_from_foot_m
    out[R_G] = accelerometer.gravity_m_s2
    return out


@register_jitable
def dynamics(th, thd, ph, phd, torque, tau, R):
    """Accelerations (theta_ddot, phi_ddot), rad/s^2, of Eqs. 1-2 with hip torque T and force tau
    on theta (:func:`ranger_est.model.dynamics.accelerations_libm` on the packed robot ``R``)."""
    return accelerations_libm(th, thd, ph, phd, torque, tau, R[R_C0], R[R_M22], R[R_LB], R[R_GA],
                              R[R_GB])


@register_jitable
def dynamics_jacobian(th, thd, ph, phd, torque, tau, R, A):
    """Jacobian ``A`` (4, 6) of the mechanical derivative with respect to [theta, theta_dot, phi,
    phi_dot, tau, T_e], in place; returns (theta_ddot, phi_ddot)
    (:func:`ranger_est.model.dynamics.dynamics_jacobian` on the packed robot ``R``, whose first
    five columns these are; ``torque`` is the hip torque with T_e included). The T_e column is
    that of the hip torque, ``M^-1 e_2``."""
    tdd, pdd = model_jacobian(th, thd, ph, phd, torque, tau, R[R_C0], R[R_M22], R[R_LB], R[R_GA],
                              R[R_GB], A)
    lb_c = R[R_LB] * math.cos(ph)
    m11 = R[R_C0] - 2.0 * lb_c
    m12 = R[R_M22] - lb_c
    det = m11 * R[R_M22] - m12 * m12
    A[0, X_HIP_TORQUE] = 0.0
    A[1, X_HIP_TORQUE] = -m12 / det
    A[2, X_HIP_TORQUE] = 0.0
    A[3, X_HIP_TORQUE] = m11 / det
    return tdd, pdd


@register_jitable
def torque_decay(dt, N):
    """OU decay factor ``a = exp(-dt / T_c)`` of the disturbance torque over a tick."""
    return math.exp(-dt / N[Q_TORQUE_TIME])


@register_jitable
def hip_torque_decay(dt, N):
    """OU decay factor ``exp(-dt / T_c)`` of the hip torque error over a tick."""
    return math.exp(-dt / N[Q_HIP_TIME])


@register_jitable
def transition(x, torque, dt, kind, R, N, x_next, F, work_A):
    """Discrete process model: the prior ``x_next`` (N_STATE,) and its Jacobian ``F`` (in place).

    Dynamic model: the mechanical state advances by classical RK4 with T + T_e and tau held over
    the tick (:mod:`ranger_est.model.integrators`, dividing by 6); ``F`` is the transition matrix
    ``Phi = I + A dt + A^2 dt^2 / 2`` of the linearization along the step, with A the analytic
    Jacobian of Eqs. 1-2 and its tau column (:func:`dynamics_jacobian`) taken at the tick's
    midpoint (RK4's second stage point). Its error against the derivative of the RK4 map is
    O(dt^3), about 1e-8 at 1 kHz (tested against finite differences).
    ``F`` is block diagonal: the dynamic block (N_DYNAMIC x N_DYNAMIC), identity elsewhere.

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
    N : (N_PROCESS,) array
        Process-noise parameters (the disturbance torque's correlation time).
    work_A : (4, N_DYNAMIC) array
        Scratch: the continuous Jacobian.
    """
    for i in range(N_STATE):
        x_next[i] = x[i]
        for j in range(N_STATE):
            F[i, j] = 1.0 if i == j else 0.0
    a = torque_decay(dt, N)
    x_next[X_TORQUE] = a * x[X_TORQUE]
    F[X_TORQUE, X_TORQUE] = a
    a_hip = hip_torque_decay(dt, N)
    x_next[X_HIP_TORQUE] = a_hip * x[X_HIP_TORQUE]
    F[X_HIP_TORQUE, X_HIP_TORQUE] = a_hip
    if kind == KINEMATIC:
        x_next[X_THETA] = x[X_THETA] + dt * x[X_THETA_DOT]
        x_next[X_PHI] = x[X_PHI] + dt * x[X_PHI_DOT]
        F[X_THETA, X_THETA_DOT] = dt
        F[X_PHI, X_PHI_DOT] = dt
        return
    tau = x[X_TORQUE]
    torque = torque + x[X_HIP_TORQUE]
    A = work_A
    th, thd, ph, phd = x[X_THETA], x[X_THETA_DOT], x[X_PHI], x[X_PHI_DOT]
    half_dt = 0.5 * dt
    a1, b1 = dynamics(th, thd, ph, phd, torque, tau, R)
    th2, thd2 = rk4_stage2(th, thd, half_dt, a1)
    ph2, phd2 = rk4_stage2(ph, phd, half_dt, b1)
    # The second stage point x + dt/2 f(x) is the tick's midpoint to O(dt^2): A there.
    a2, b2 = dynamics_jacobian(th2, thd2, ph2, phd2, torque, tau, R, A)
    th3, thd3 = rk4_stage3(th, thd, half_dt, a1, a2)
    ph3, phd3 = rk4_stage3(ph, phd, half_dt, b1, b2)
    a3, b3 = dynamics(th3, thd3, ph3, phd3, torque, tau, R)
    th4, thd4 = rk4_stage4(th, thd, dt, half_dt, a2, a3)
    ph4, phd4 = rk4_stage4(ph, phd, dt, half_dt, b2, b3)
    a4, b4 = dynamics(th4, thd4, ph4, phd4, torque, tau, R)
    # Angles from their stage rates, rates from their stage accelerations (textbook RK4 on x).
    x_next[X_THETA] = rk4_increment(th, dt, thd, thd2, thd3, thd4, False)
    x_next[X_THETA_DOT] = rk4_increment(thd, dt, a1, a2, a3, a4, False)
    x_next[X_PHI] = rk4_increment(ph, dt, phd, phd2, phd3, phd4, False)
    x_next[X_PHI_DOT] = rk4_increment(phd, dt, b1, b2, b3, b4, False)
    # Phi = I + A dt + (A dt)^2 / 2 over the dynamic block; A's tau and T_e rows are zero (both
    # are held over the tick; their decay is F's diagonal).
    half = 0.5 * dt * dt
    for i in range(4):
        for j in range(N_DYNAMIC):
            acc = 0.0
            for m in range(4):
                acc += A[i, m] * A[m, j]
            F[i, j] += dt * A[i, j] + half * acc


@register_jitable
def process_noise(dt, kind, N, Q, hip_var):
    """Discrete process-noise covariance ``Q`` (N_STATE, N_STATE), in place (module docstring).

    ``hip_var`` is this tick's stationary variance of the hip torque error, (N m)^2
    (:func:`ranger_est.fusion.ekf_hip_torque.hip_torque_variance`)."""
    for i in range(N_STATE):
        for j in range(N_STATE):
            Q[i, j] = 0.0
    if kind == DYNAMIC:
        qa_theta = N[Q_ACCEL]
        qa_phi = N[Q_ACCEL]
    else:
        qa_theta = N[Q_WALK_THETA]
        qa_phi = N[Q_WALK_PHI]
    c_pp = dt * dt * dt / 3.0
    c_pv = dt * dt / 2.0
    Q[X_THETA, X_THETA] = c_pp * qa_theta
    Q[X_THETA, X_THETA_DOT] = c_pv * qa_theta
    Q[X_THETA_DOT, X_THETA] = c_pv * qa_theta
    Q[X_THETA_DOT, X_THETA_DOT] = dt * qa_theta
    Q[X_PHI, X_PHI] = c_pp * qa_phi
    Q[X_PHI, X_PHI_DOT] = c_pv * qa_phi
    Q[X_PHI_DOT, X_PHI] = c_pv * qa_phi
    Q[X_PHI_DOT, X_PHI_DOT] = dt * qa_phi
    a = torque_decay(dt, N)
    Q[X_TORQUE, X_TORQUE] = N[Q_TORQUE_VAR] * (1.0 - a * a)
    a_hip = hip_torque_decay(dt, N)
    Q[X_HIP_TORQUE, X_HIP_TORQUE] = hip_var * (1.0 - a_hip * a_hip)
    Q[X_BIAS_OUTER, X_BIAS_OUTER] = N[Q_BIAS_OUTER] * dt
    Q[X_BIAS_INNER, X_BIAS_INNER] = N[Q_BIAS_INNER] * dt
    Q[X_ACCEL_Z, X_ACCEL_Z] = N[Q_ACCEL_OFFSET] * dt
    Q[X_ACCEL_X, X_ACCEL_X] = N[Q_ACCEL_OFFSET] * dt
    Q[X_BACKLASH, X_BACKLASH] = N[Q_BACKLASH] * dt
    Q[X_SCALE_OUTER, X_SCALE_OUTER] = N[Q_SCALE] * dt
    Q[X_SCALE_INNER, X_SCALE_INNER] = N[Q_SCALE] * dt


@register_jitable
def predict(P, F, Q, T):
    """Covariance prediction ``P = F P F^T + Q`` in place, for the ``F`` of
    :func:`ekf_models.transition`: identity outside the dynamic block, and in it the mechanical
    rows (the first four) full while the torque states' rows are their decay alone, so the
    products are taken over those entries only (the others are exact zeros). ``T`` (N_STATE,
    N_STATE) is scratch."""
    nd = N_DYNAMIC
    for i in range(4):
        for j in range(N_STATE):
            acc = 0.0
            for m in range(nd):
                acc += F[i, m] * P[m, j]
            T[i, j] = acc
    for i in range(4, nd):
        f = F[i, i]
        for j in range(N_STATE):
            T[i, j] = f * P[i, j]
    for i in range(nd, N_STATE):
        for j in range(N_STATE):
            T[i, j] = P[i, j]
    for i in range(N_STATE):
        for j in range(4):
            acc = 0.0
            for m in range(nd):
                acc += T[i, m] * F[j, m]
            P[i, j] = acc + Q[i, j]
        for j in range(4, nd):
            P[i, j] = T[i, j] * F[j, j] + Q[i, j]
        for j in range(nd, N_STATE):
            P[i, j] = T[i, j] + Q[i, j]


@register_jitable
def measure(x, torque, backlash_sign, ds_slope, kind, tangential, R, h, H, work_A):
    """Predicted measurements ``h`` (N_ROWS,) and Jacobian ``H`` (N_ROWS, N_STATE), in place.

    Parameters
    ----------
    x : (N_STATE,) array
        Prior state.
    torque : float
        This tick's commanded hip torque, N m (with T_e, the theta_ddot of the accelerometer's
        tangential term, dynamic model).
    backlash_sign : float
        sign(T_cmd): +1, -1, or 0 when no torque presses the gears.
    ds_slope : float
        d Theta / d phi of the double-stance solution (0 when there is none this tick).
    kind : int
        DYNAMIC or KINEMATIC.
    tangential : bool
        Whether to evaluate theta_ddot for the X row (dynamic model; f_z does not depend on it,
        so without an X axis it is skipped and the X row is left with theta_ddot = 0).
    R : (N_ROBOT,) array
    work_A : (4, N_DYNAMIC) array
        Scratch for the dynamics Jacobian.
    """
    for i in range(N_ROWS):
        for j in range(N_STATE):
            H[i, j] = 0.0
    th = x[X_THETA]
    thd = x[X_THETA_DOT]
    scale_o = 1.0 + x[X_SCALE_OUTER]
    scale_i = 1.0 + x[X_SCALE_INNER]
    rate_i = thd + x[X_PHI_DOT]
    h[Y_GYRO_OUTER] = scale_o * thd + x[X_BIAS_OUTER]
    H[Y_GYRO_OUTER, X_THETA_DOT] = scale_o
    H[Y_GYRO_OUTER, X_BIAS_OUTER] = 1.0
    H[Y_GYRO_OUTER, X_SCALE_OUTER] = thd
    h[Y_GYRO_INNER] = scale_i * rate_i + x[X_BIAS_INNER]
    H[Y_GYRO_INNER, X_THETA_DOT] = scale_i
    H[Y_GYRO_INNER, X_PHI_DOT] = scale_i
    H[Y_GYRO_INNER, X_BIAS_INNER] = 1.0
    H[Y_GYRO_INNER, X_SCALE_INNER] = rate_i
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
    A = work_A
    if kind == DYNAMIC and tangential:
        tdd, _ = dynamics_jacobian(th, thd, x[X_PHI], x[X_PHI_DOT], torque + x[X_HIP_TORQUE],
                                   x[X_TORQUE], R, A)
    else:
        tdd = 0.0
        for i in range(4):
            for j in range(N_DYNAMIC):
                A[i, j] = 0.0
    hip_x_ddot = -leg * (c * tdd - s * thd * thd)
    hip_y_ddot = -leg * (s * tdd + c * thd * thd)
    f_z, f_x = specific_force(th, thd, tdd, hip_x_ddot, hip_y_ddot, R[R_BELOW_HIP], g)
    h[Y_ACCEL_Z] = f_z + x[X_ACCEL_Z]
    H[Y_ACCEL_Z, X_THETA] = -g * s
    H[Y_ACCEL_Z, X_THETA_DOT] = -2.0 * d * thd
    H[Y_ACCEL_Z, X_ACCEL_Z] = 1.0
    h[Y_ACCEL_X] = f_x + x[X_ACCEL_X]
    for j in range(N_DYNAMIC):
        H[Y_ACCEL_X, j] = -d * A[1, j]
    H[Y_ACCEL_X, X_THETA] += g * c
    H[Y_ACCEL_X, X_ACCEL_X] = 1.0
    h[Y_DOUBLE_STANCE] = th - ds_slope * x[X_PHI]
    H[Y_DOUBLE_STANCE, X_THETA] = 1.0
    H[Y_DOUBLE_STANCE, X_PHI] = -ds_slope
