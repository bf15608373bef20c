"""The ``robust`` controller's design: delay-aware discrete LQR with swing damping and a
torque-rate weight (frequency-shaped LQR)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..model.linear import linearize
from ..model.parameters import RobotParameters
from .discrete import delayed_lqr_gain, zero_order_hold
from .lqr import PAPER_FINAL_DESIGN, BalanceDesign
from .outputs import state_weight


@dataclass(frozen=True)
class RobustDesign:
    """Delay-aware discrete LQR with swing damping and a torque-rate weight (``robust``).

    Why this one. Section 7 diagnoses the robot's failure as sensor noise amplified by the damping
    gain, through lag (filtering), discrete time, delay and backlash, "rendering the controller
    completely ineffective", and calls the paper's LQR "not particularly suited to making the
    closed loop stable in the presence of uncertainties like sensor noise". Three properties of the
    paper's final design make it fragile, and this design changes exactly those, keeping its
    output (centre of mass), R and foot mass so that the comparison isolates them:

    * it ignores the tick of computation delay: here the LQR is solved for the sampled loop with
      the delay in the model (state [x_k, a_k]), so the phase the delay costs is paid for in the
      gains instead of being discovered on the robot;
    * its slow pair, the inner legs' pendulum swing (-0.024 +- 3.71j 1/s), is almost undamped,
      because the centre-of-mass cost hardly sees that mode: any lag or gain error in the loop
      (a 4 % gyro scale error is enough, docs/closed_loop.md) tips it unstable. A weight on
      phi_dot^2 damps it (-0.27 1/s with the default weight) at a 6 % larger theta gain;
    * its theta_dot gain passes the gyro noise straight to the motor at every frequency: the cost
      adds rho (dT/dt)^2, which makes the optimal law a first-order low-pass on top of state
      feedback, so the torque follows the noise less and reverses (crosses the backlash) less.

    H-infinity or loop-transfer recovery would need an uncertainty model we would have to invent;
    these weights have physical meanings (a damping, a torque bandwidth) whose effects are
    measured in the loop.

    Attributes
    ----------
    base : BalanceDesign
        Output, R, foot mass and torque limit (default: the paper's final design).
    torque_rate_weight : float
        rho, weight on (dT/dt)^2 in the continuous cost, in R's units times s^2 (assumption:
        2e-4 R, a torque bandwidth sqrt(R / rho) / (2 pi) = 11 Hz: far above the 0.6 Hz swing
        mode, below the band where the gyro noise dominates).
    swing_rate_weight : float
        Weight on phi_dot^2 added to Q = C^T C, (m/(rad/s))^2 like the output's (assumption:
        0.03, which puts the swing pair at -0.27 +- 3.70j 1/s, damping ratio 0.07).
    """

    base: BalanceDesign = PAPER_FINAL_DESIGN
    torque_rate_weight: float = 2e-4 * PAPER_FINAL_DESIGN.R
    swing_rate_weight: float = 0.03

    def __post_init__(self) -> None:
        for name in ("torque_rate_weight", "swing_rate_weight"):
            value = getattr(self, name)
            if not (value >= 0.0) or not np.isfinite(value):
                raise ParameterError(f"RobustDesign.{name} must be >= 0, got {value!r}")

    def state_weight(self, robot: RobotParameters) -> np.ndarray:
        """Q of the continuous cost: the base output's C^T C plus the swing-rate weight on phi_dot."""
        Q = state_weight(robot, self.base.output).copy()
        Q[3, 3] += self.swing_rate_weight
        return Q

    def gain(self, params: RobotParameters, dt_s: float) -> np.ndarray:
        """Gain (5,) of c_k = -K [x_k, a_k] for the robot with the base design's foot mass."""
        robot = self.base.plant(params)
        A, B = linearize(robot)
        Phi, Gamma = zero_order_hold(A, B, dt_s)
        Q = self.state_weight(robot) * dt_s
        return delayed_lqr_gain(Phi, Gamma, Q, self.base.R * dt_s, self.torque_rate_weight / dt_s)
