"""Discrete-time building blocks of the balance designs: zero-order hold, the delay-aware LQR,
and the steady-state Kalman gain (the loop has one tick of computation delay)."""

from __future__ import annotations

import numpy as np
import scipy.linalg


def zero_order_hold(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization with the input held over each tick: (Phi, Gamma).

    ``Phi = expm(A dt)``, ``Gamma = int_0^dt expm(A s) ds B``, from one matrix exponential of
    the augmented matrix [[A, B], [0, 0]] (Van Loan).

    Parameters
    ----------
    A : (n, n) array
    B : (n,) or (n, m) array
    dt_s : float, s

    Returns
    -------
    Phi : (n, n) array
    Gamma : same shape as ``B``
    """
    b = np.asarray(B, dtype=float)
    b2 = b.reshape(b.shape[0], -1)
    n, m = b2.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = b2
    E = scipy.linalg.expm(M * dt_s)
    return E[:n, :n], E[:n, n:].reshape(b.shape)


def delayed_lqr_gain(
    Phi: np.ndarray, Gamma: np.ndarray, Q: np.ndarray, R: float, rate_weight: float = 0.0
) -> np.ndarray:
    """Discrete LQR for the loop with one tick of computation delay and a torque-change weight.

    State z_k = [x_k, a_k]: a_k is the torque applied during tick k (computed at tick k - 1).
    Dynamics z_{k+1} = [Phi x_k + Gamma a_k, c_k], c_k the command computed at tick k. Stage cost
    ``x^T Q x + R c^2 + rate_weight (c - a)^2`` (the weights are per tick). Solved with the cross
    term of ``scipy.linalg.solve_discrete_are``.

    Returns
    -------
    K : (5,) array, the law c_k = -K z_k (the last entry multiplies a_k).
    """
    n = Phi.shape[0]
    F = np.zeros((n + 1, n + 1))
    F[:n, :n] = Phi
    F[:n, n] = Gamma
    G = np.zeros((n + 1, 1))
    G[n, 0] = 1.0
    Qz = np.zeros((n + 1, n + 1))
    Qz[:n, :n] = Q
    Qz[n, n] = rate_weight
    Rc = np.array([[R + rate_weight]])
    N = np.zeros((n + 1, 1))
    N[n, 0] = -rate_weight
    P = scipy.linalg.solve_discrete_are(F, G, Qz, Rc, s=N)
    K = np.linalg.solve(Rc + G.T @ P @ G, G.T @ P @ F + N.T)
    return K.ravel()


def delayed_closed_loop(Phi: np.ndarray, Gamma: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Closed-loop matrix of z_k = [x_k, a_k] under c_k = -K z_k (K of length n + 1)."""
    n = Phi.shape[0]
    F = np.zeros((n + 1, n + 1))
    F[:n, :n] = Phi
    F[:n, n] = Gamma
    F[n, :] = -np.asarray(K, dtype=float)
    return F


def steady_state_kalman_gain(
    F: np.ndarray, H: np.ndarray, W: np.ndarray, V: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state Kalman gain of x_{k+1} = F x_k + w, y_k = H x_k + v (current-estimate form).

    The prior covariance P solves the filter DARE ``P = F P F^T - F P H^T (H P H^T + V)^-1 H P
    F^T + W`` (``solve_discrete_are`` on the dual system); the gain is ``L = P H^T (H P H^T +
    V)^-1``, computed by a solve, not an inverse.

    Returns
    -------
    L : (n, p) array
    P : (n, n) array, the prior covariance
    """
    P = scipy.linalg.solve_discrete_are(F.T, H.T, W, V)
    S = H @ P @ H.T + V
    L = np.linalg.solve(S, H @ P).T  # S symmetric: (P H^T S^-1)^T = S^-1 H P
    return L, P
