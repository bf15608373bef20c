"""Linearization of the double pendulum about upright (paper, Eqs. 3-5).

Eq. 3:  [[I11, I12], [I12, I22]] q_ddot + [[Mg1, Mg2], [Mg2, Mg2]] q = [0, T]
Eq. 4-5: the first-order form x_dot = A x + B T with x = [theta, theta_dot, phi, phi_dot].

Note: Mg2 is g b m_b (the paper prints b m_b; see :attr:`RobotParameters.Mg2`).
"""

from __future__ import annotations

import numpy as np

from .parameters import RobotParameters


def stiffness_matrix(params: RobotParameters) -> np.ndarray:
    """Linearized gravity matrix [[Mg1, Mg2], [Mg2, Mg2]] of Eq. 3, N m/rad, shape (2, 2)."""
    return np.array([[params.Mg1, params.Mg2], [params.Mg2, params.Mg2]])


def linearized_mass_matrix(params: RobotParameters) -> np.ndarray:
    """Mass matrix at phi = 0, [[I11, I12], [I12, I22]] of Eq. 3, kg m^2, shape (2, 2)."""
    return np.array([[params.I11, params.I12], [params.I12, params.I22]])


def linearize(params: RobotParameters) -> tuple[np.ndarray, np.ndarray]:
    """State-space matrices (A, B) of Eq. 5 about upright.

    Returns
    -------
    A : ndarray, shape (4, 4)
        State matrix for x = [theta, theta_dot, phi, phi_dot], 1/s and 1/s^2.
    B : ndarray, shape (4,)
        Input vector for the hip torque T, rad/(s^2 N m) in the acceleration rows.
    """
    M = linearized_mass_matrix(params)
    K = stiffness_matrix(params)
    minv_k = np.linalg.solve(M, K)
    minv_e2 = np.linalg.solve(M, np.array([0.0, 1.0]))
    A = np.zeros((4, 4))
    A[0, 1] = 1.0
    A[2, 3] = 1.0
    A[1, [0, 2]] = -minv_k[0]
    A[3, [0, 2]] = -minv_k[1]
    B = np.array([0.0, minv_e2[0], 0.0, minv_e2[1]])
    return A, B
