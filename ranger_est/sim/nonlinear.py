"""A single closed-loop nonlinear trial with hip-torque saturation (paper, Section 4.2).

The plant is the nonlinear double pendulum of Eqs. 1-2 (:func:`ranger_est.model.state_derivative`)
and the controller the LQR law of Eq. 8 with the sign of docs/model.md,
T = clip(-K (x + delta), -T_max, T_max), delta being a constant measurement offset (zero unless
given). The law is applied continuously; ``scipy.integrate.solve_ivp`` integrates with tight
tolerances and stops at the fall event |theta| = fall angle. This is the reference the batch
engine (:mod:`ranger_est.sim.batch`) is tested against.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from ..control.lqr import DEFAULT_DESIGN, BalanceDesign
from ..model.dynamics import state_derivative
from ..model.parameters import TABLE1_ROBOT, RobotParameters
from .batch import DEFAULT_CRITERION, BalanceCriterion


@dataclass(frozen=True)
class Response:
    """Time series of one closed-loop trial, sampled every ``dt_s`` from t = 0.

    Attributes
    ----------
    t_s : (n,) array, s
    state : (n, 4) array
        [theta, theta_dot, phi, phi_dot], rad and rad/s (model convention).
    torque_command_nm : (n,) array
        Commanded hip torque -K (x + delta), N m (before saturation).
    torque_applied_nm : (n,) array
        Torque the motor applies: the command clipped to +-``saturation_nm`` (nonlinear trial) or
        the command itself (linear model, which has no saturation).
    fall_time_s : float or None
        First time |theta| exceeded the fall angle, s (0 for a start beyond it); None when the
        trial balanced. The series ends at the fall.
    saturation_nm : float
        The design's torque limit, N m.
    """

    t_s: np.ndarray
    state: np.ndarray
    torque_command_nm: np.ndarray
    torque_applied_nm: np.ndarray
    fall_time_s: float | None
    saturation_nm: float

    @property
    def theta(self) -> np.ndarray:
        """Stance-leg angle theta, rad, (n,)."""
        return self.state[:, 0]

    @property
    def theta_dot(self) -> np.ndarray:
        """theta_dot, rad/s, (n,)."""
        return self.state[:, 1]

    @property
    def phi(self) -> np.ndarray:
        """Inner leg relative to the outer, phi, rad, (n,)."""
        return self.state[:, 2]

    @property
    def phi_dot(self) -> np.ndarray:
        """phi_dot, rad/s, (n,)."""
        return self.state[:, 3]

    @property
    def balanced(self) -> bool:
        """True when the trial did not fall within the horizon."""
        return self.fall_time_s is None

    @property
    def peak_torque_nm(self) -> float:
        """Largest |commanded| torque over the samples, N m."""
        return float(np.max(np.abs(self.torque_command_nm)))

    @property
    def peak_applied_nm(self) -> float:
        """Largest |applied| torque over the samples (the command after saturation), N m."""
        return float(np.max(np.abs(self.torque_applied_nm)))

    @property
    def saturated(self) -> bool:
        """True when the command exceeded the torque limit at some sample."""
        return self.peak_torque_nm > self.saturation_nm


def _as_state(name: str, value) -> np.ndarray:
    arr = np.zeros(4) if value is None else np.asarray(value, dtype=float)
    if arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 4 finite numbers [theta, theta_dot, phi, phi_dot], got {value!r}")
    return arr


def closed_loop_rhs(
    params: RobotParameters, gain: np.ndarray, offset: np.ndarray, saturation_nm: float
) -> Callable[[float, np.ndarray], np.ndarray]:
    """f(t, x) of the saturated closed loop, for ``solve_ivp``; x is (4,)."""

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        torque = float(np.clip(-gain @ (x + offset), -saturation_nm, saturation_nm))
        return state_derivative(params, x, torque)

    return rhs


def simulate_nonlinear(
    x0,
    design: BalanceDesign = DEFAULT_DESIGN,
    params: RobotParameters = TABLE1_ROBOT,
    *,
    offset=None,
    dt_s: float = 1e-3,
    criterion: BalanceCriterion = DEFAULT_CRITERION,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> Response:
    """Closed-loop nonlinear response from ``x0`` (Section 4.2), integrated by ``solve_ivp``.

    Parameters
    ----------
    x0 : (4,) array-like
        Initial state [theta, theta_dot, phi, phi_dot], rad and rad/s.
    design : BalanceDesign
        R, output, foot mass and torque limit (default: the paper's R = 0.03, theta output).
    params : RobotParameters
        The robot before the design's foot mass is added (default: Table 1).
    offset : (4,) array-like, optional
        Constant measurement offset delta seen by the controller (Section 4.4.3).
    dt_s : float
        Sample interval of the returned series, s.
    criterion : BalanceCriterion
        Fall angle and horizon (the horizon is the simulated duration).
    rtol, atol : float
        ``solve_ivp`` tolerances (DOP853).

    Returns
    -------
    Response
    """
    x0 = _as_state("x0", x0)
    delta = _as_state("offset", offset)
    n_steps = criterion.n_steps(dt_s)
    robot = design.plant(params)
    gain = design.gain(params)
    sat = design.saturation_nm

    def fall_event(t: float, x: np.ndarray) -> float:
        return criterion.fall_angle_rad - abs(x[0])

    if not abs(x0[0]) <= criterion.fall_angle_rad:
        # Already beyond the fall angle: a fall at t = 0 (the event below fires on a crossing only).
        x = x0[None, :]
        command = -(x + delta) @ gain
        return Response(np.zeros(1), x, command, np.clip(command, -sat, sat), 0.0, sat)
    fall_event.terminal = True
    fall_event.direction = -1.0
    t_end = n_steps * dt_s
    sol = solve_ivp(
        closed_loop_rhs(robot, gain, delta, sat), (0.0, t_end), x0, method="DOP853",
        t_eval=np.arange(n_steps + 1) * dt_s, events=fall_event, rtol=rtol, atol=atol,
    )
    if sol.status < 0:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    t = sol.t
    x = sol.y.T
    fall_time = None
    if sol.t_events[0].size:
        fall_time = float(sol.t_events[0][0])
        t = np.append(t, fall_time)
        x = np.vstack([x, sol.y_events[0][0]])
    command = -(x + delta) @ gain
    return Response(t, x, command, np.clip(command, -sat, sat), fall_time, sat)
