"""Balance control: outputs (Eq. 6, A-8), LQR design (Eq. 8) and the controllers of the loop.

Knows nothing about sensors. The paper's tuning analyses run the batch simulator, so they live
beside it (:mod:`ranger_est.sim.analyses`).
"""

from .lqr import DEFAULT_DESIGN, PAPER_FINAL_DESIGN, BalanceDesign, lqr_gain, riccati_residual
from .outputs import OUTPUTS, output_row, state_weight

__all__ = [
    "DEFAULT_DESIGN",
    "OUTPUTS",
    "PAPER_FINAL_DESIGN",
    "BalanceDesign",
    "lqr_gain",
    "output_row",
    "riccati_residual",
    "state_weight",
]
