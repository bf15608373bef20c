"""Truth of the gyro-calibration pose (Appendix C-2.2.2): isosceles triangle, both feet down."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ranger_est.model.kinematics import centre_of_mass
from ranger_est.model.parameters import RobotParameters
from ranger_est.records import TRUTH_DTYPE
from ranger_est.sim.rest import rest_truth


def test_isosceles_pose_with_the_inner_stance_leg_in_front():
    truth = rest_truth(2.0, hip_angle_rad=0.4)
    assert truth.dtype == TRUTH_DTYPE and len(truth) == 2000
    np.testing.assert_allclose(truth["t_s"][:3], [0.0, 0.001, 0.002])
    np.testing.assert_array_equal(truth["theta_inner"], 0.2)
    np.testing.assert_array_equal(truth["theta_outer"], -0.2)
    p = RobotParameters()
    hip = np.array([truth["hip_x"][0], truth["hip_y"][0]])
    inner_foot = hip - p.l * np.array([-math.sin(0.2), math.cos(0.2)])
    assert abs(inner_foot[1]) < 1e-15 and inner_foot[0] > 0  # on the ground, in front (x forward)
    assert np.all(truth["stance"] == 1)
    assert np.all(truth["contact_outer"] == 1) and np.all(truth["contact_inner"] == 1)
    for name in ("theta_outer_dot", "theta_inner_dot", "hip_x_ddot", "hip_y_ddot", "hip_torque_nm"):
        assert np.all(truth[name] == 0.0)


def test_loads_balance_the_weight_and_its_moment():
    p = RobotParameters()
    truth = rest_truth(0.01)
    outer, inner = truth["load_outer_n"][0], truth["load_inner_n"][0]
    assert math.isclose(outer + inner, p.total_mass * p.g, rel_tol=1e-12)
    com_x = centre_of_mass(p, truth["theta_outer"][0], 0.35)[0]
    inner_foot_x = 2 * p.l * math.sin(0.175)
    assert math.isclose(inner * inner_foot_x, p.total_mass * p.g * com_x, rel_tol=1e-12)
    assert outer > 0 and inner > 0


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="seconds"):
        rest_truth(0.0)
    with pytest.raises(ValueError, match="hip_angle_rad"):
        rest_truth(1.0, hip_angle_rad=-0.1)
    with pytest.raises(ValueError, match="dt_s"):
        rest_truth(1.0, dt_s=0.0)
