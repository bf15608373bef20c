"""Balance-pose kinematics of the double pendulum: hip and centre of mass (paper, Fig. 1b, A-8).

Frame: origin at the outer foot contact O, x horizontal (positive to the right), y up. Angles in
the model convention of :mod:`ranger_est.model.dynamics`.
"""

from __future__ import annotations

import numpy as np

from .parameters import RobotParameters


def hip_position(params: RobotParameters, theta: np.ndarray | float) -> np.ndarray:
    """Hip A relative to the foot contact O, m, shape ``theta.shape + (2,)``."""
    return params.l * np.stack([-np.sin(theta), np.cos(theta)], axis=-1)


def centre_of_mass(
    params: RobotParameters, theta: np.ndarray | float, phi: np.ndarray | float
) -> np.ndarray:
    """Whole-robot centre of mass relative to O, m, shape ``theta.shape + (2,)``.

    Computed from the geometry (outer CoM at ``a`` along the outer leg from O, inner CoM at ``b``
    from the hip along the inner leg towards its foot). Its linearization in x is Eq. A-8.
    """
    p = params
    th = np.asarray(theta, dtype=float)
    ps = th + np.asarray(phi, dtype=float)
    outer = p.a * np.stack([-np.sin(th), np.cos(th)], axis=-1)
    inner = hip_position(p, th) + p.b * np.stack([np.sin(ps), -np.cos(ps)], axis=-1)
    return (p.m_a * outer + p.m_b * inner) / p.total_mass
