"""Nonlinear equations of motion of the double pendulum (paper, Eqs. 1-2), derived by Lagrange.

Coordinates q = [theta, phi]: theta is the outer (stance) leg angle from vertical, positive
counterclockwise; phi is the inner leg relative to the outer, positive counterclockwise. The
state is x = [theta, theta_dot, phi, phi_dot]; the hip torque T (N m) acts on the inner leg,
positive counterclockwise, and its reaction on the outer leg.

With the outer foot at the origin, y up and x to the right, the hip is at l(-sin theta, cos theta)
and the inner centre of mass at the hip plus b(sin(theta + phi), -cos(theta + phi)). Then

    M(phi) q_ddot + c(q, q_dot) + G(q) = [0, T]

with
    M11 = I_a + I_b + m_a a^2 + m_b (l^2 + b^2 - 2 l b cos phi)
    M12 = I_b + m_b (b^2 - l b cos phi)
    M22 = I_b + m_b b^2
    c   = m_b l b sin phi [2 theta_dot phi_dot + phi_dot^2, -theta_dot^2]
    G   = g [-(m_a a + m_b l) sin theta + m_b b sin(theta + phi), m_b b sin(theta + phi)]

which is Eq. 1 (row 1) and Eq. 2 (row 2) exactly as printed. The derivation is in docs/model.md.
Every function broadcasts over leading dimensions: ``x`` may be ``(4,)`` or ``(n, 4)``.
"""

from __future__ import annotations

import numpy as np

from .parameters import RobotParameters


def mass_matrix(params: RobotParameters, phi: np.ndarray | float) -> np.ndarray:
    """Mass matrix M(phi), kg m^2, shape ``phi.shape + (2, 2)``."""
    p = params
    c = np.cos(phi)
    m11 = p.I_a + p.I_b + p.m_a * p.a**2 + p.m_b * (p.l**2 + p.b**2 - 2.0 * p.l * p.b * c)
    m12 = p.I_b + p.m_b * (p.b**2 - p.l * p.b * c)
    m22 = np.full_like(np.asarray(c, dtype=float), p.I_b + p.m_b * p.b**2)
    return np.stack([np.stack([m11, m12], -1), np.stack([m12, m22], -1)], -2)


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
    p = params
    th, thd, ph, phd = x[..., 0], x[..., 1], x[..., 2], x[..., 3]
    s_ph, c_ph = np.sin(ph), np.cos(ph)
    s_thph = np.sin(th + ph)
    lb = p.m_b * p.l * p.b
    m11 = p.I_a + p.I_b + p.m_a * p.a**2 + p.m_b * (p.l**2 + p.b**2) - 2.0 * lb * c_ph
    m12 = p.I_b + p.m_b * p.b**2 - lb * c_ph
    m22 = p.I_b + p.m_b * p.b**2
    gb = p.g * p.m_b * p.b * s_thph
    rhs1 = -(lb * s_ph * (2.0 * thd * phd + phd**2)) + p.g * (p.m_a * p.a + p.m_b * p.l) * np.sin(th) - gb
    rhs2 = torque_nm + lb * s_ph * thd**2 - gb
    det = m11 * m22 - m12 * m12
    theta_ddot = (m22 * rhs1 - m12 * rhs2) / det
    phi_ddot = (m11 * rhs2 - m12 * rhs1) / det
    return theta_ddot, phi_ddot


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
