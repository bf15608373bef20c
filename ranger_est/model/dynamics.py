"""Nonlinear equations of motion of the double pendulum (paper, Eqs. 1-2), derived by Lagrange.

Coordinates q = [theta, phi]: theta is the outer (stance) leg angle from vertical, positive
counterclockwise; phi is the inner leg relative to the outer, positive counterclockwise. The
state is x = [theta, theta_dot, phi, phi_dot]; the hip torque T (N m) acts on the inner leg,
positive counterclockwise, and its reaction on the outer leg.

With the outer foot at the origin, y up and x to the right, the hip is at l(-sin theta, cos theta)
and the inner centre of mass at the hip plus b(sin(theta + phi), -cos(theta + phi)). Then

    M(phi) q_ddot + c(q, q_dot) + G(q) = [Q, T]

with
    M11 = I_a + I_b + m_a a^2 + m_b (l^2 + b^2 - 2 l b cos phi)
    M12 = I_b + m_b (b^2 - l b cos phi)
    M22 = I_b + m_b b^2
    c   = m_b l b sin phi [2 theta_dot phi_dot + phi_dot^2, -theta_dot^2]
    G   = g [-(m_a a + m_b l) sin theta + m_b b sin(theta + phi), m_b b sin(theta + phi)]

which is Eq. 1 (row 1) and Eq. 2 (row 2) exactly as printed, plus an external generalized force Q
on theta (ground and ankle compliance, a push, a leash; zero in the paper). The derivation is in
docs/model.md.

Written once, used everywhere
-----------------------------
The equations use five combinations of Table 1 (:func:`plant_coefficients`). The scalar functions
below are :func:`ranger_est.jit.inline`: compiled kernels inline them (compiled with the kernel's
options), and their ``py_func`` runs them interpreted, on floats or element-wise on numpy arrays:

* :func:`mass_matrix_terms` and :func:`generalized_forces`: M(phi) and the right-hand side
  r = [Q, T] - c - G of ``M q_ddot = r``;
* :func:`solve_mass` (two divisions by det M) and :func:`solve_mass_reciprocal` (one division,
  then products: the form the vectorized lane loops use), the two roundings of the 2 x 2 solve;
* :func:`plant_accelerations`: the form every plant integrator uses (the batch engine, the
  closed-loop actuator, the balance truth), with the branch-free :func:`~.trig.sincos` and
  sin(theta + phi) by angle addition;
* :func:`accelerations_libm` and :func:`dynamics_jacobian`: the form of the EKF's process model,
  with libm's sine and cosine, and its analytic Jacobian (the linearization along a trajectory;
  about upright it is Eq. 5, :mod:`.linear`);
* :func:`accelerations`, :func:`state_derivative`, :func:`mass_matrix` and the energies: numpy
  functions that broadcast over leading dimensions (``x`` may be ``(4,)`` or ``(n, 4)``), for
  ``solve_ivp`` and analysis.

The generalized force on theta is summed into ``r1`` first by the EKF (its estimated disturbance
torque) and last by the plants (leash, pushes): the same equation in two roundings
(:func:`generalized_forces`' ``force_first``), each kept so that every output stays identical to
the byte. (In the plant kernels, compiled with floating-point contraction, even ``0.0 - x`` in
place of ``-x`` changes which products LLVM fuses, so each form is written exactly as it was.)
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import inline
from .parameters import RobotParameters
from .trig import sincos

#: Names of the plant coefficients (:func:`plant_coefficients`), in order.
COEFFICIENT_NAMES = ("m11_0", "m22", "m_b_l_b", "g_ma_a_mb_l", "g_mb_b")


def plant_coefficients(params: RobotParameters) -> np.ndarray:
    """The five plant constants of Eqs. 1-2 (:data:`COEFFICIENT_NAMES`).

    ``M11 = m11_0 - 2 m_b l b cos(phi)``, ``M12 = m22 - m_b l b cos(phi)``, ``M22 = m22``; gravity
    enters as ``g (m_a a + m_b l) sin(theta)`` and ``g m_b b sin(theta + phi)``.

    Returns
    -------
    (5,) float array: [I_a + I_b + m_a a^2 + m_b (l^2 + b^2) (kg m^2), I_b + m_b b^2 (kg m^2),
    m_b l b (kg m^2), g (m_a a + m_b l) (N m), g m_b b (N m)].
    """
    p = params
    return np.array(
        [
            p.I_a + p.I_b + p.m_a * p.a**2 + p.m_b * (p.l**2 + p.b**2),
            p.I_b + p.m_b * p.b**2,
            p.m_b * p.l * p.b,
            p.g * (p.m_a * p.a + p.m_b * p.l),
            p.g * p.m_b * p.b,
        ]
    )


# ---------------------------------------------------------------------------------------------
# the equations, scalar (jittable)
# ---------------------------------------------------------------------------------------------


@inline
def mass_matrix_terms(cos_phi, m11_0, m22, m_b_l_b):
    """(M11, M12) of M(phi), kg m^2 (M22 is the constant ``m22``)."""
    return m11_0 - 2.0 * m_b_l_b * cos_phi, m22 - m_b_l_b * cos_phi


@inline
def generalized_forces(sin_theta, sin_phi, sin_theta_phi, theta_dot, phi_dot, hip_torque_nm,
                       force_on_theta_nm, m_b_l_b, g_ma_a_mb_l, g_mb_b, force_first):
    """Right-hand side (r1, r2) of ``M q_ddot = r``, N m: Eq. 1 with the generalized force on
    theta, Eq. 2 with the hip torque.

    ``force_first`` only orders the sum of r1 (module docstring): True adds the force first (the
    EKF's rounding), False last (the plants'). Callers pass a constant.
    """
    g_inner = g_mb_b * sin_theta_phi
    r2 = hip_torque_nm + m_b_l_b * sin_phi * theta_dot * theta_dot - g_inner
    if force_first:
        return (force_on_theta_nm - m_b_l_b * sin_phi * (2.0 * theta_dot * phi_dot + phi_dot * phi_dot)
                + g_ma_a_mb_l * sin_theta - g_inner), r2
    return (-m_b_l_b * sin_phi * (2.0 * theta_dot * phi_dot + phi_dot * phi_dot) + g_ma_a_mb_l * sin_theta
            - g_inner + force_on_theta_nm), r2


@inline
def solve_mass(m11, m12, m22, r1, r2):
    """(theta_ddot, phi_ddot) = M^-1 r by Cramer's rule, dividing by det M twice."""
    det = m11 * m22 - m12 * m12
    return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det


@inline
def solve_mass_reciprocal(m11, m12, m22, r1, r2):
    """(theta_ddot, phi_ddot) = M^-1 r by Cramer's rule, with one division (1 / det M)."""
    inv_det = 1.0 / (m11 * m22 - m12 * m12)
    return (m22 * r1 - m12 * r2) * inv_det, (m11 * r2 - m12 * r1) * inv_det


@inline
def plant_accelerations(theta, theta_dot, phi, phi_dot, hip_torque_nm, generalized_force_nm,
                        m11_0, m22, m_b_l_b, g_ma_a_mb_l, g_mb_b):
    """(theta_ddot, phi_ddot), rad/s^2, of the plant integrators (module docstring).

    ``generalized_force_nm`` is the external force on theta, N m; the coefficients are
    :func:`plant_coefficients`.
    """
    s_ph, c_ph = sincos(phi)
    s_th, c_th = sincos(theta)
    s_thph = s_th * c_ph + c_th * s_ph
    m11, m12 = mass_matrix_terms(c_ph, m11_0, m22, m_b_l_b)
    r1, r2 = generalized_forces(s_th, s_ph, s_thph, theta_dot, phi_dot, hip_torque_nm,
                                generalized_force_nm, m_b_l_b, g_ma_a_mb_l, g_mb_b, False)
    return solve_mass_reciprocal(m11, m12, m22, r1, r2)


@inline
def accelerations_libm(theta, theta_dot, phi, phi_dot, hip_torque_nm, disturbance_torque_nm,
                       m11_0, m22, m_b_l_b, g_ma_a_mb_l, g_mb_b):
    """(theta_ddot, phi_ddot), rad/s^2, with libm's sine and cosine and the torque
    ``disturbance_torque_nm`` on theta (the EKF's process model)."""
    c_ph = math.cos(phi)
    m11, m12 = mass_matrix_terms(c_ph, m11_0, m22, m_b_l_b)
    r1, r2 = generalized_forces(math.sin(theta), math.sin(phi), math.sin(theta + phi), theta_dot,
                                phi_dot, hip_torque_nm, disturbance_torque_nm, m_b_l_b, g_ma_a_mb_l,
                                g_mb_b, True)
    return solve_mass(m11, m12, m22, r1, r2)


@inline
def dynamics_jacobian(theta, theta_dot, phi, phi_dot, hip_torque_nm, disturbance_torque_nm,
                      m11_0, m22, m_b_l_b, g_ma_a_mb_l, g_mb_b, A):
    """Jacobian ``A`` (4, 5) of [theta_dot, theta_ddot, phi_dot, phi_ddot] with respect to
    [theta, theta_dot, phi, phi_dot, tau] (tau: the torque on theta), in place.

    ``q_ddot = M^-1 r`` gives ``d q_ddot = M^-1 (d r - (dM/dphi) q_ddot dphi)``; the tau column
    is ``M^-1 e_1``. Returns (theta_ddot, phi_ddot) as :func:`accelerations_libm` computes them.
    """
    s_ph = math.sin(phi)
    c_ph = math.cos(phi)
    c_thph = math.cos(theta + phi)
    lb = m_b_l_b
    m11, m12 = mass_matrix_terms(c_ph, m11_0, m22, lb)
    r1, r2 = generalized_forces(math.sin(theta), s_ph, math.sin(theta + phi), theta_dot, phi_dot,
                                hip_torque_nm, disturbance_torque_nm, lb, g_ma_a_mb_l, g_mb_b, True)
    tdd, pdd = solve_mass(m11, m12, m22, r1, r2)
    det = m11 * m22 - m12 * m12
    thd, phd = theta_dot, phi_dot
    gbc = g_mb_b * c_thph
    # d r / d (theta, theta_dot, phi, phi_dot), with the dM/dphi q_ddot term folded into phi.
    r1_th = g_ma_a_mb_l * math.cos(theta) - gbc
    r1_thd = -2.0 * lb * s_ph * phd
    r1_ph = -lb * c_ph * (2.0 * thd * phd + phd * phd) - gbc - (2.0 * lb * s_ph * tdd + lb * s_ph * pdd)
    r1_phd = -2.0 * lb * s_ph * (thd + phd)
    r2_th = -gbc
    r2_thd = 2.0 * lb * s_ph * thd
    r2_ph = lb * c_ph * thd * thd - gbc - lb * s_ph * tdd
    i11 = m22 / det
    i12 = -m12 / det
    i22 = m11 / det
    for j in range(5):
        A[0, j] = 0.0
        A[2, j] = 0.0
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    A[1, 0] = i11 * r1_th + i12 * r2_th
    A[1, 1] = i11 * r1_thd + i12 * r2_thd
    A[1, 2] = i11 * r1_ph + i12 * r2_ph
    A[1, 3] = i11 * r1_phd
    A[1, 4] = i11
    A[3, 0] = i12 * r1_th + i22 * r2_th
    A[3, 1] = i12 * r1_thd + i22 * r2_thd
    A[3, 2] = i12 * r1_ph + i22 * r2_ph
    A[3, 3] = i12 * r1_phd
    A[3, 4] = i12
    return tdd, pdd


# ---------------------------------------------------------------------------------------------
# numpy forms (broadcast over leading dimensions)
# ---------------------------------------------------------------------------------------------


def mass_matrix(params: RobotParameters, phi: np.ndarray | float) -> np.ndarray:
    """Mass matrix M(phi), kg m^2, shape ``phi.shape + (2, 2)``."""
    c0, m22, lb, _, _ = plant_coefficients(params)
    m11, m12 = mass_matrix_terms.py_func(np.cos(np.asarray(phi, dtype=float)), c0, m22, lb)
    return np.stack([np.stack([m11, m12], -1), np.stack([m12, np.full_like(m11, m22)], -1)], -2)


def accelerations(
    params: RobotParameters, x: np.ndarray, torque_nm: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Angular accelerations (theta_ddot, phi_ddot), rad/s^2, from Eqs. 1-2.

    Parameters
    ----------
    params : RobotParameters
    x : array, shape ``(..., 4)``
        State [theta, theta_dot, phi, phi_dot] in rad and rad/s.
    torque_nm : float or array of shape ``(...)``
        Hip torque T applied to the inner leg, N m, counterclockwise positive.
    """
    c0, m22, lb, ga, gb = plant_coefficients(params)
    th, thd, ph, phd = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    m11, m12 = mass_matrix_terms.py_func(np.cos(ph), c0, m22, lb)
    r1, r2 = generalized_forces.py_func(np.sin(th), np.sin(ph), np.sin(th + ph), thd, phd, torque_nm,
                                        0.0, lb, ga, gb, False)
    return solve_mass.py_func(m11, m12, m22, r1, r2)


def state_derivative(
    params: RobotParameters, x: np.ndarray, torque_nm: np.ndarray | float
) -> np.ndarray:
    """x_dot = f(x, T) for the state x = [theta, theta_dot, phi, phi_dot]; same shape as ``x``."""
    theta_ddot, phi_ddot = accelerations(params, x, torque_nm)
    return np.stack([x[..., 1], theta_ddot, x[..., 3], phi_ddot], axis=-1)


def kinetic_energy(params: RobotParameters, x: np.ndarray) -> np.ndarray:
    """Kinetic energy 0.5 q_dot^T M(phi) q_dot, J; shape ``x.shape[:-1]``."""
    M = mass_matrix(params, x[..., 2])
    qd = np.stack([x[..., 1], x[..., 3]], axis=-1)
    return 0.5 * np.einsum("...i,...ij,...j->...", qd, M, qd)


def potential_energy(params: RobotParameters, x: np.ndarray) -> np.ndarray:
    """Gravitational potential energy relative to the foot contact height, J."""
    p = params
    th, ph = x[..., 0], x[..., 2]
    return p.g * (p.m_a * p.a * np.cos(th) + p.m_b * (p.l * np.cos(th) - p.b * np.cos(th + ph)))


def total_energy(params: RobotParameters, x: np.ndarray) -> np.ndarray:
    """Total mechanical energy, J (conserved when T = 0)."""
    return kinetic_energy(params, x) + potential_energy(params, x)
