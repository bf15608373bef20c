"""What the robot is: parameters (Table 1), and the physics written once: nonlinear dynamics
(Eqs. 1-2) and their Jacobian, linearization (Eqs. 3-5), the RK4 step, kinematics (hip, centre of
mass, feet, double stance) and the truth record of balance. Reads no logs and no sensors.

The per-tick functions are registered with :func:`numba.extending.register_jitable`: the compiled
kernels of ``sim``, ``fusion`` and ``loop`` inline them, and from Python they run as plain code.
"""

from .dynamics import (
    COEFFICIENT_NAMES,
    accelerations,
    kinetic_energy,
    mass_matrix,
    plant_coefficients,
    potential_energy,
    state_derivative,
    total_energy,
)
from .kinematics import centre_of_mass, hip_position
from .linear import linearize, linearized_mass_matrix, stiffness_matrix
from .parameters import TABLE1_ROBOT, RobotParameters
from .truth_record import balance_truth, model_state

__all__ = [
    "COEFFICIENT_NAMES",
    "TABLE1_ROBOT",
    "RobotParameters",
    "accelerations",
    "balance_truth",
    "centre_of_mass",
    "hip_position",
    "kinetic_energy",
    "linearize",
    "linearized_mass_matrix",
    "mass_matrix",
    "model_state",
    "plant_coefficients",
    "potential_energy",
    "state_derivative",
    "stiffness_matrix",
    "total_energy",
]
