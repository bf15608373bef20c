"""The operator's hold: still for the calibration, then balance or a walk brought up to speed."""

import numpy as np
import pytest

from ranger_est.errors import ParameterError
from ranger_est.sim.gait import GaitParameters, plan_steps, truth_at_times
from ranger_est.sim.hold import _warp, held_then_balancing, held_then_walking


def test_warp_is_a_smooth_clock_from_rest_to_real_time():
    t = np.linspace(0.0, 5.0, 50001)
    elapsed, rate, accel = _warp(t, 2.0, 1.0)
    assert np.all(elapsed[t <= 2.0] == 0.0) and np.all(rate[t <= 2.0] == 0.0)
    np.testing.assert_allclose(rate[t >= 3.0], 1.0)
    np.testing.assert_allclose(elapsed[-1], 5.0 - 2.0 - 0.5, rtol=1e-12)  # half the ramp is lost
    np.testing.assert_allclose(np.gradient(elapsed, t), rate, atol=1e-4)
    np.testing.assert_allclose(np.gradient(rate, t), accel, atol=1e-3)


def test_walk_accelerations_follow_the_chain_rule():
    """d2/dt2 of the warped angle = s'^2 d2/ds2 + s'' d/ds, checked against the unwarped walk."""
    gait = GaitParameters()
    truth = held_then_walking(5.0, np.random.default_rng(4), hold_s=1.0, ramp_s=2.0)
    steps = plan_steps(5.0 + 4.0 * gait.step_period_s, np.random.default_rng(4), gait)
    t = truth["t_s"]
    elapsed, rate, accel = _warp(t, 1.0, 2.0)
    plain = truth_at_times(steps, _s0(steps, gait) + elapsed, gait=gait)
    np.testing.assert_array_equal(plain["theta_inner"], truth["theta_inner"])
    expected = plain["theta_inner_ddot"] * rate**2 + plain["theta_inner_dot"] * accel
    np.testing.assert_allclose(truth["theta_inner_ddot"], expected, rtol=0, atol=1e-12)
    weight = gait.robot.total_mass * gait.robot.g
    np.testing.assert_allclose(truth["load_outer_n"][:1000] + truth["load_inner_n"][:1000], weight)


def _s0(steps, gait):
    landing = next(s for s in steps[2:] if s.leg == 1)
    return landing.t_heel_strike_s + 0.5 * gait.double_stance_s


def test_balance_hold_is_still_then_released_from_the_held_lean():
    x0 = np.array([0.008, 0.0, -0.01, 0.0])
    truth = held_then_balancing(4.0, np.random.default_rng(1), x0=x0, hold_s=1.0)
    assert len(truth) == 4000
    assert np.all(truth["theta_outer"][:1000] == 0.008)
    assert np.all(truth["theta_inner"][:1000] == pytest.approx(-0.002))
    assert np.all(truth["hip_torque_nm"][:1000] == 0.0)
    assert abs(truth["theta_outer_ddot"][1000]) > 0.01  # gravity acts once released


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"x0": np.array([0.01, 0.1, 0.0, 0.0])}, "x0"),
        ({"x0": np.zeros(4), "hold_s": 5.0}, "longer than the hold"),
        ({"x0": np.zeros(4), "hold_s": -1.0}, "hold_s"),
    ],
)
def test_bad_balance_hold_parameters_are_named(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        held_then_balancing(3.0, np.random.default_rng(0), **kwargs)


def test_bad_walking_hold_parameters_are_named():
    with pytest.raises(ParameterError, match="ramp"):
        held_then_walking(3.0, np.random.default_rng(0), hold_s=1.0, ramp_s=2.5)
