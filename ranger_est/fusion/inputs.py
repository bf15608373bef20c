"""What an estimator needs from a log: which frame fields, read how often.

An estimator names the frame fields it takes measurements from with an ``input_fields()``
method (tuple of :data:`ranger_est.records.FRAME_FIELDS` names; commands and the robot mode are
not measurements). Every field it uses must be read at least once per
:func:`max_input_interval_ms`: an estimator that integrates rates or tracks angles between
readings cannot follow a motion faster than its readings, and the fastest open-loop motion of
the robot standing on its outer legs is its fall, whose time constant is 1 / lambda, lambda the
largest real part among the eigenvalues of the linearized model (paper, Eq. 5): about 0.30 s for
Table 1 (0.304 s; 0.301 s with the later robot's 0.96 m legs). A log whose readings are further
apart is too sparse for that estimator (:mod:`ranger_est.datasets.sparse`). An estimator
without ``input_fields`` declares nothing and is never judged too sparse.
"""

from __future__ import annotations

import numpy as np

from ..model.linear import linearize
from ..model.parameters import RobotParameters


def input_fields(estimator) -> tuple[str, ...]:
    """The frame fields an estimator takes measurements from (empty when it declares none)."""
    declared = getattr(estimator, "input_fields", None)
    return tuple(declared()) if callable(declared) else ()


def max_input_interval_ms(robot: RobotParameters | None = None) -> float:
    """Longest interval between readings an estimator can use: the fall time constant, ms.

    Parameters
    ----------
    robot : RobotParameters, optional
        Nominal model (default Table 1).

    Returns
    -------
    float
        1000 / max Re(eig(A)) with A of Eq. 5 about upright (module docstring).
    """
    A, _ = linearize(robot if isinstance(robot, RobotParameters) else RobotParameters())
    fastest = float(np.max(np.linalg.eigvals(A).real))
    return 1000.0 / fastest
