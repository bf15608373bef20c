"""What the robot is: parameters (Table 1), nonlinear dynamics (Eqs. 1-2), linearization
(Eqs. 3-5) and kinematics. Reads no logs and no sensors."""

from .dynamics import (
    accelerations,
    kinetic_energy,
    mass_matrix,
    potential_energy,
    state_derivative,
    total_energy,
)
from .kinematics import centre_of_mass, hip_position
from .linear import linearize, linearized_mass_matrix, stiffness_matrix
from .parameters import RobotParameters

__all__ = [
    "RobotParameters",
    "accelerations",
    "centre_of_mass",
    "hip_position",
    "kinetic_energy",
    "linearize",
    "linearized_mass_matrix",
    "mass_matrix",
    "potential_energy",
    "state_derivative",
    "stiffness_matrix",
    "total_energy",
]
