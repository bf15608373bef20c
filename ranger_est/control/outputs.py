"""Balance outputs y = C x (paper, Eq. 6 and Eq. A-8), with Q = C^T C."""

from __future__ import annotations

import numpy as np

from ..model.parameters import RobotParameters

#: Names accepted by :func:`output_row`.
OUTPUTS = ("theta", "com")


def output_row(params: RobotParameters, output: str) -> np.ndarray:
    """The row C of the balance output, shape (4,), for x = [theta, theta_dot, phi, phi_dot].

    ``"theta"``: the stance-leg angle, C = [1, 0, 0, 0] (Eq. 6), rad.
    ``"com"``: the horizontal centre-of-mass position relative to the foot, linearized (Eq. A-8),
    C = [(-m_a a - m_b l + m_b b)/(m_a + m_b), 0, m_b b/(m_a + m_b), 0], m.
    """
    if output == "theta":
        return np.array([1.0, 0.0, 0.0, 0.0])
    if output == "com":
        p = params
        m = p.total_mass
        return np.array([(-p.m_a * p.a - p.m_b * p.l + p.m_b * p.b) / m, 0.0, p.m_b * p.b / m, 0.0])
    raise ValueError(f"unknown balance output {output!r}; expected one of {', '.join(OUTPUTS)}")


def state_weight(params: RobotParameters, output: str) -> np.ndarray:
    """Q = C^T C for the chosen output, shape (4, 4)."""
    c = output_row(params, output)
    return np.outer(c, c)
