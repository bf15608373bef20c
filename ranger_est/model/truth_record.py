"""Truth records of the robot balancing on its outer legs, written once (records.TRUTH_FIELDS).

The outer foot is pinned at the world origin (it is the stance foot, ``stance = 0``, its contact
set, the inner feet in the air); the model state x = [theta, theta_dot, phi, phi_dot] and its
accelerations give every field: theta_outer = theta, theta_inner = theta + phi, the hip at
l (-sin theta, cos theta) and its derivatives, and the normal force on the outer foot, the total
weight plus the total mass times the vertical acceleration of the centre of mass
(y_com = [m_a a cos theta + m_b (l cos theta - b cos(theta + phi))] / M).

:func:`write_balance_truth` is registered with :func:`numba.extending.register_jitable`: the
closed loop's compiled tick writes one record with it (``k`` an index), and :func:`balance_truth`
calls the same function from Python on whole columns (``k = slice(None)``), so both round alike.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from ..records import empty_truth
from .parameters import RobotParameters


def truth_geometry(params: RobotParameters) -> tuple[float, ...]:
    """The constants :func:`write_balance_truth` needs: (l, g, m_a, a, m_b, b, m_a + m_b)."""
    p = params
    return (p.l, p.g, p.m_a, p.a, p.m_b, p.b, p.total_mass)


@register_jitable
def write_balance_truth(truth, k, t_s, theta, theta_dot, theta_ddot, phi, phi_dot, phi_ddot,
                        hip_torque_nm, geometry):
    """Fill ``truth[k]`` (records of TRUTH_DTYPE) for balance on the outer legs.

    Parameters
    ----------
    truth : ndarray of TRUTH_DTYPE
    k : int or slice
        The record (compiled) or the records (``slice(None)``, from Python with array inputs).
    t_s : s
    theta, theta_dot, theta_ddot, phi, phi_dot, phi_ddot : rad, rad/s, rad/s^2
        Model state and accelerations.
    hip_torque_nm : N m
        Torque applied at the hip.
    geometry : tuple
        :func:`truth_geometry`.
    """
    l, g, m_a, a, m_b, b, total_mass = geometry
    tr = truth[k]
    th, thd, thdd = theta, theta_dot, theta_ddot
    ps, psd, psdd = th + phi, thd + phi_dot, thdd + phi_ddot
    tr["t_s"] = t_s
    tr["theta_outer"] = th
    tr["theta_inner"] = ps
    tr["theta_outer_dot"] = thd
    tr["theta_inner_dot"] = psd
    tr["theta_outer_ddot"] = thdd
    tr["theta_inner_ddot"] = psdd
    s = np.sin(th)
    c = np.cos(th)
    tr["hip_x"] = -l * s
    tr["hip_y"] = l * c
    tr["hip_x_dot"] = -l * c * thd
    tr["hip_y_dot"] = -l * s * thd
    tr["hip_x_ddot"] = -l * (c * thdd - s * thd**2)
    tr["hip_y_ddot"] = -l * (s * thdd + c * thd**2)
    y_acc_outer = -(s * thdd + c * thd**2)
    y_acc_inner_rel = np.sin(ps) * psdd + np.cos(ps) * psd**2
    m_y_com_ddot = m_a * a * y_acc_outer + m_b * (l * y_acc_outer + b * y_acc_inner_rel)
    tr["load_outer_n"] = total_mass * g + m_y_com_ddot
    tr["contact_outer"] = 1
    tr["stance"] = 0
    tr["hip_torque_nm"] = hip_torque_nm


def balance_truth(
    params: RobotParameters,
    t_s: np.ndarray,
    x: np.ndarray,
    x_dot: np.ndarray,
    hip_torque_nm: np.ndarray,
) -> np.ndarray:
    """Truth records for balance on the outer legs (outer foot pinned at the world origin).

    Parameters
    ----------
    params : RobotParameters
        Model parameters (leg length, masses and centre-of-mass distances for the foot load).
    t_s : (n,) array, s
    x : (n, 4) array
        Model state [theta, theta_dot, phi, phi_dot]; theta_outer = theta and
        theta_inner = theta + phi.
    x_dot : (n, 4) array
        Its time derivative (gives the angular accelerations).
    hip_torque_nm : (n,) array
        Applied hip torque, N m.
    """
    truth = empty_truth(len(t_s))
    write_balance_truth(truth, slice(None), t_s, x[:, 0], x[:, 1], x_dot[:, 1], x[:, 2], x[:, 3],
                        x_dot[:, 3], hip_torque_nm, truth_geometry(params))
    return truth


def model_state(truth: np.ndarray) -> np.ndarray:
    """Model state [theta, theta_dot, phi, phi_dot] of the outer legs as stance, shape (n, 4)."""
    return np.stack(
        [
            truth["theta_outer"],
            truth["theta_outer_dot"],
            truth["theta_inner"] - truth["theta_outer"],
            truth["theta_inner_dot"] - truth["theta_outer_dot"],
        ],
        axis=-1,
    )
