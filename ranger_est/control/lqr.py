"""LQR design for the balance controller (paper, Section 3, Eqs. 7-8).

The control law is T = -K x (the paper's Eq. 9 prints the opposite sign; see docs/model.md),
saturated at the hip motor's limit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import ParameterError
from ..model.linear import linearize
from ..model.parameters import RobotParameters
from .outputs import OUTPUTS, state_weight


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-time LQR for a single input (Eq. 8).

    Solves A^T P + P A - P B R^-1 B^T P + Q = 0 with scipy's ``solve_continuous_are`` and
    returns K = R^-1 B^T P.

    Parameters
    ----------
    A : (n, n) array
    B : (n,) array, the single input's column
    Q : (n, n) array, symmetric positive semi-definite
    R : float, > 0, weight on the input squared

    Returns
    -------
    K : (n,) array, the gain of u = -K x
    P : (n, n) array, the stabilizing Riccati solution
    """
    if not (R > 0.0) or not np.isfinite(R):
        raise ParameterError(f"the control weight R must be a positive finite number, got {R!r}")
    b = np.asarray(B, dtype=float).reshape(-1, 1)
    P = scipy.linalg.solve_continuous_are(A, b, Q, np.array([[R]]))
    K = (b.T @ P).ravel() / R
    return K, P


def riccati_residual(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float, P: np.ndarray) -> float:
    """Relative residual ||A^T P + P A - P B R^-1 B^T P + Q|| / ||P||-scale of Eq. 8."""
    b = np.asarray(B, dtype=float).reshape(-1, 1)
    res = A.T @ P + P @ A - (P @ b) @ (b.T @ P) / R + Q
    scale = np.linalg.norm(A.T @ P) + np.linalg.norm(Q) + np.linalg.norm((P @ b) @ (b.T @ P)) / R
    return float(np.linalg.norm(res) / scale)


@dataclass(frozen=True)
class BalanceDesign:
    """An LQR balance design: the paper's tuning knobs.

    Attributes
    ----------
    R : float
        Control-effort weight (Section 3, footnote 1: default 0.03).
    output : str
        Balance output regulated: ``"theta"`` (Eq. 6, default) or ``"com"`` (Eq. A-8).
    foot_mass_kg : float
        Mass added at the bottom of the swing leg, delta m2 (Section 4.5), kg.
    saturation_nm : float
        Hip torque limit, N m (Section 4.2: "approximately 5 Nm").
    """

    R: float = 0.03
    output: str = "theta"
    foot_mass_kg: float = 0.0
    saturation_nm: float = 5.0

    def __post_init__(self) -> None:
        if not (self.R > 0.0) or not np.isfinite(self.R):
            raise ParameterError(f"BalanceDesign.R must be a positive finite number, got {self.R!r}")
        if self.output not in OUTPUTS:
            raise ParameterError(f"BalanceDesign.output must be one of {OUTPUTS}, got {self.output!r}")
        if not (self.foot_mass_kg >= 0.0):
            raise ParameterError(f"BalanceDesign.foot_mass_kg must be >= 0, got {self.foot_mass_kg!r}")
        if not (self.saturation_nm > 0.0):
            raise ParameterError(f"BalanceDesign.saturation_nm must be > 0, got {self.saturation_nm!r}")

    def plant(self, params: RobotParameters) -> RobotParameters:
        """The robot this design is for: ``params`` with the foot mass added."""
        return params.with_foot_mass(self.foot_mass_kg)

    def gain(self, params: RobotParameters) -> np.ndarray:
        """LQR gain K (4,) for the robot with this design's foot mass, law T = -K x."""
        robot = self.plant(params)
        A, B = linearize(robot)
        K, _ = lqr_gain(A, B, state_weight(robot, self.output), self.R)
        return K

    def closed_loop_eigenvalues(self, params: RobotParameters) -> np.ndarray:
        """Eigenvalues of A - B K of the linearized closed loop (Section 4.4.1), sorted."""
        robot = self.plant(params)
        A, B = linearize(robot)
        ev = np.linalg.eigvals(A - np.outer(B, self.gain(params)))
        return np.sort_complex(ev)


#: The paper's first design: theta output, R = 0.03, 5 N m (Sections 3-4.3).
DEFAULT_DESIGN = BalanceDesign()
#: The paper's final design (Section 4.5): dm2 = 0.2 kg, centre-of-mass output, R = 0.3.
PAPER_FINAL_DESIGN = BalanceDesign(R=0.3, output="com", foot_mass_kg=0.2)
