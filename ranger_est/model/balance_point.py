"""The whole robot's angular momentum about the stance foot, and the balance point it reveals.

Take the outer foot as the pivot O (paper, Figure 2(a)). The generalized momentum conjugate to
theta, ``p = dL/d(theta_dot) = M11(phi) theta_dot + M12(phi) phi_dot``, is the angular momentum
of both leg pairs about O (theta turns the whole robot about O with phi held). The kinetic energy
does not depend on theta, and the hip torque T does no work on theta (it acts between the legs,
on phi only), so Lagrange's equation for theta is

    dp/dt = G(theta, phi) + Q,     G = g (m_a a + m_b l) sin(theta) - g m_b b sin(theta + phi)
                                     = -(m_a + m_b) g x_c,

with ``x_c`` the horizontal offset of the centre of mass from the foot and Q any external torque
about the foot (zero for a robot on a point foot; a push, a leash). Expanded, dp/dt is the left
side of Eq. 1, ``M11 theta_ddot + M12 phi_ddot + m_b l b sin(phi) (2 theta_dot phi_dot +
phi_dot^2)``: the same equation, with the torque term absent. Hip friction, the gearbox backlash
and the rotor are internal too: whatever torque really reaches the legs, the momentum about the
foot changes only by gravity. So the rates (gyros) and phi (encoder) give the centre of mass over
the foot, the balance point, without a torque model; what the equation cannot give is a constant
Q, which is indistinguishable from a tilt (``dG/dtheta`` times an offset).

All functions broadcast over leading dimensions of ``x = [theta, theta_dot, phi, phi_dot]``
(model convention, rad and rad/s).
"""

from __future__ import annotations

import numpy as np

from .parameters import RobotParameters


def angular_momentum_about_foot(params: RobotParameters, x: np.ndarray) -> np.ndarray:
    """p = M11(phi) theta_dot + M12(phi) phi_dot, kg m^2/s (CCW positive)."""
    x = np.asarray(x, dtype=float)
    p = params
    lb = p.m_b * p.l * p.b
    c = np.cos(x[..., 2])
    m11 = p.I_a + p.I_b + p.m_a * p.a**2 + p.m_b * (p.l**2 + p.b**2) - 2.0 * lb * c
    m12 = p.I_b + p.m_b * p.b**2 - lb * c
    return m11 * x[..., 1] + m12 * x[..., 3]


def momentum_rate_about_foot(params: RobotParameters, x: np.ndarray, theta_ddot, phi_ddot) -> np.ndarray:
    """dp/dt from the motion: M11 theta_ddot + M12 phi_ddot + m_b l b sin(phi) (2 theta_dot
    phi_dot + phi_dot^2), N m (the left side of Eq. 1)."""
    x = np.asarray(x, dtype=float)
    p = params
    lb = p.m_b * p.l * p.b
    c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
    m11 = p.I_a + p.I_b + p.m_a * p.a**2 + p.m_b * (p.l**2 + p.b**2) - 2.0 * lb * c
    m12 = p.I_b + p.m_b * p.b**2 - lb * c
    thd, phd = x[..., 1], x[..., 3]
    return m11 * theta_ddot + m12 * phi_ddot + lb * s * (2.0 * thd * phd + phd**2)


def gravity_moment_about_foot(params: RobotParameters, x: np.ndarray) -> np.ndarray:
    """G = g (m_a a + m_b l) sin(theta) - g m_b b sin(theta + phi), N m: gravity's torque about
    the foot, the only torque that changes the momentum about it (module docstring)."""
    x = np.asarray(x, dtype=float)
    p = params
    return p.g * (p.m_a * p.a + p.m_b * p.l) * np.sin(x[..., 0]) - p.g * p.m_b * p.b * np.sin(x[..., 0] + x[..., 2])


def centre_of_mass_offset_m(params: RobotParameters, x: np.ndarray) -> np.ndarray:
    """Horizontal offset of the centre of mass from the foot, m (+x to the right; the balance
    point is x_c = 0): ``x_c = -G / ((m_a + m_b) g)``."""
    return -gravity_moment_about_foot(params, x) / (params.total_mass * params.g)
