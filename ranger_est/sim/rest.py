"""Truth for the robot held still in the gyro-calibration pose (Appendix C-2.2.2).

The calibration routine assumes the inner (stance) leg in front, the feet fully retracted and
both feet on the ground, so that the two legs form an isosceles triangle with the ground. In the
model convention (origin at the outer foot, angles CCW + from vertical, foot in front of its hip
means theta > 0) that is theta_inner = +phi/2, theta_outer = -phi/2 with the hip at
l (sin(phi/2), cos(phi/2)) and the inner foot at (2 l sin(phi/2), 0). Everything is still;
the weight is shared between the feet by the moment balance about the outer foot.
"""

from __future__ import annotations

import numpy as np

from ..model.kinematics import centre_of_mass
from ..model.parameters import RobotParameters
from ..records import empty_truth

#: Default hip angle of the calibration pose, rad (assumption: a step of about 0.35 m with
#: 1 m legs, a typical double-stance hip angle of the Ranger).
CALIBRATION_HIP_ANGLE_RAD = 0.35


def rest_truth(
    seconds: float,
    *,
    dt_s: float = 0.001,
    hip_angle_rad: float = CALIBRATION_HIP_ANGLE_RAD,
    params: RobotParameters | None = None,
) -> np.ndarray:
    """Truth records of the robot standing still in the gyro-calibration pose.

    Parameters
    ----------
    seconds : float
        Duration, s (> 0); ``round(seconds / dt_s)`` records at t = 0, dt, 2 dt, ...
    dt_s : float
        Tick, s (the sensor loop period; default 1 ms, the paper's 1 kHz loop).
    hip_angle_rad : float
        phi = theta_inner - theta_outer, rad, in (0, pi/2): the inner leg is in front.
    params : RobotParameters, optional
        Leg length and masses (default: Table 1).

    Returns
    -------
    truth : ndarray of records.TRUTH_DTYPE, (n,)
        Both feet in contact on their sole arcs (no heel corner), inner leg the stance leg
        (``stance = 1``), feet at their retracted stops (psi = 0), no torques, all rates and
        accelerations zero, loads from statics (summing to the weight).
    """
    if not (np.isfinite(seconds) and seconds > 0.0):
        raise ValueError(f"seconds must be a positive duration, got {seconds!r}")
    if not (np.isfinite(dt_s) and dt_s > 0.0):
        raise ValueError(f"dt_s must be a positive time step, got {dt_s!r}")
    if not (0.0 < hip_angle_rad < np.pi / 2):
        raise ValueError(
            f"hip_angle_rad must lie in (0, pi/2) with the inner leg in front, got {hip_angle_rad!r}"
        )
    p = params or RobotParameters()
    n = int(round(seconds / dt_s))
    if n < 1:
        raise ValueError(f"{seconds} s at dt_s = {dt_s} s gives no ticks")
    half = 0.5 * hip_angle_rad
    theta_outer, theta_inner = -half, half
    com_x = float(centre_of_mass(p, theta_outer, hip_angle_rad)[0])
    inner_foot_x = 2.0 * p.l * np.sin(half)
    weight = p.total_mass * p.g
    load_inner = weight * com_x / inner_foot_x
    truth = empty_truth(n)
    truth["t_s"] = np.arange(n) * dt_s
    truth["theta_outer"] = theta_outer
    truth["theta_inner"] = theta_inner
    truth["hip_x"] = p.l * np.sin(half)
    truth["hip_y"] = p.l * np.cos(half)
    truth["load_outer_n"] = weight - load_inner
    truth["load_inner_n"] = load_inner
    truth["contact_outer"] = 1
    truth["contact_inner"] = 1
    truth["stance"] = 1
    return truth
