"""Closed-loop response of the linearized model (paper, Section 4.1, MATLAB's ``lsim``).

x' = (A - B K) x - B K delta, the linearization of Eq. 5 under T = -K (x + delta), with no torque
limit. The response is exact at the samples: the state is propagated by the matrix exponential
of the augmented system [[A - B K, -B K delta], [0, 0]] over one sample interval.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ..control.lqr import DEFAULT_DESIGN, BalanceDesign
from ..model.linear import linearize
from ..model.parameters import TABLE1_ROBOT, RobotParameters
from .batch import DEFAULT_CRITERION, BalanceCriterion
from .nonlinear import Response, _as_state


def closed_loop_matrix(design: BalanceDesign, params: RobotParameters) -> np.ndarray:
    """A - B K of the linearized closed loop (4, 4), 1/s and 1/s^2 (Section 4.1)."""
    A, B = linearize(design.plant(params))
    return A - np.outer(B, design.gain(params))


def _propagate(phi_step: np.ndarray, z0: np.ndarray, n: int) -> np.ndarray:
    """Rows z_k = Phi^k z0 for k = 0..n-1, by doubling (log2 n matrix products)."""
    out = np.empty((n, z0.size))
    out[0] = z0
    filled = 1
    power = phi_step  # Phi^filled
    while filled < n:
        m = min(filled, n - filled)
        out[filled : filled + m] = out[:m] @ power.T
        filled += m
        power = power @ power if filled < n else power
    return out


def simulate_linear(
    x0,
    design: BalanceDesign = DEFAULT_DESIGN,
    params: RobotParameters = TABLE1_ROBOT,
    *,
    offset=None,
    dt_s: float = 1e-3,
    criterion: BalanceCriterion = DEFAULT_CRITERION,
) -> Response:
    """Linear closed-loop response from ``x0`` (Section 4.1).

    Parameters
    ----------
    x0 : (4,) array-like
        Initial state [theta, theta_dot, phi, phi_dot], rad and rad/s.
    design : BalanceDesign
        R, output and foot mass (the torque limit only sets ``Response.saturated``).
    params : RobotParameters
        The robot before the design's foot mass is added.
    offset : (4,) array-like, optional
        Constant measurement offset delta seen by the controller.
    dt_s : float
        Sample interval, s.
    criterion : BalanceCriterion
        Fall angle and horizon; the series ends at the first sample beyond the fall angle.

    Returns
    -------
    Response
        With ``torque_applied_nm`` equal to the command (the linear model has no limit).
    """
    x0 = _as_state("x0", x0)
    delta = _as_state("offset", offset)
    n_steps = criterion.n_steps(dt_s)
    A, B = linearize(design.plant(params))
    gain = design.gain(params)
    augmented = np.zeros((5, 5))
    augmented[:4, :4] = A - np.outer(B, gain)
    augmented[:4, 4] = -B * (gain @ delta)
    z = _propagate(scipy.linalg.expm(augmented * dt_s), np.append(x0, 1.0), n_steps + 1)
    x = z[:, :4]
    t = np.arange(n_steps + 1) * dt_s
    beyond = np.flatnonzero(~(np.abs(x[:, 0]) <= criterion.fall_angle_rad))
    fall_time = None
    if beyond.size:
        k = int(beyond[0])
        fall_time = float(t[k])
        t, x = t[: k + 1], x[: k + 1]
    command = -(x + delta) @ gain
    return Response(t, x, command, command.copy(), fall_time, design.saturation_nm)
