"""The EKF on a robot standing on both feet in walking mode (the report's ``rest-standby``):
absolute angles from the double-stance geometry from the end of the gyro calibration on, the
double stance re-applied while standing, bounded covariance and scale errors over minutes, the
stance label, and the interface contracts (step == run, filterpy == compiled) on this case."""

from __future__ import annotations

import numpy as np
import pytest

from ranger_est.datasets.replay import estimator_context
from ranger_est.fusion.base import Estimates
from ranger_est.fusion.ekf import EKFParameters, ExtendedKalmanEstimator
from ranger_est.fusion.ekf_models import X_SCALE_INNER, X_SCALE_OUTER
from ranger_est.fusion.registry import create
from ranger_est.model.truth_record import model_state
from ranger_est.reports.scoring import state_errors
from ranger_est.reports.standard_datasets import generate_dataset

SECONDS = 125.0
#: Half the simulated hip gearbox backlash (0.5 deg): with no hip torque in standby the gears'
#: side is unknown, and nothing in the frames tells it (the complementary filter's phi shows the
#: same -8.5 mrad), so phi is held only to the encoder's reading within this play.
HALF_BACKLASH = np.radians(0.5)


@pytest.fixture(scope="module")
def standing():
    data = generate_dataset("rest-standby", seed=1, seconds=SECONDS)
    context = estimator_context(data.metadata)
    model = create("ekf", context)
    est = model.run(data.frames)
    return data, context, model, est


def test_absolute_angles_at_10_and_120_s(standing):
    data, _, _, est = standing
    err = est.states - model_state(data.truth)
    for k in (10_000, 120_000):
        # Measured (seed 1): theta 1.7 mrad at 10 s, 2.5 mrad at 120 s (before: 0.175 rad).
        assert abs(err[k, 0]) < 0.004, k
        # Measured: phi -8.2 mrad and -8.6 mrad, the backlash (module constant).
        assert abs(err[k, 2]) < HALF_BACKLASH + 0.002, k
    # No transient after the end of calibration (t = 2 s): the first tick already has the angle.
    assert np.abs(err[2000:, 0]).max() < 0.005
    assert np.abs(err[2000:, 1]).max() < 0.1


def test_stance_and_swing_leg_angles(standing):
    data, _, _, est = standing
    truth = data.truth
    assert np.all(truth["stance"] == 1)  # inner leg in front: the stance leg
    assert np.all(est["stance"][1:] == 1)
    errors = state_errors(est, truth)
    # Stance (inner) leg = theta + phi: carries the phi play; swing (outer) = theta.
    assert np.abs(errors[2000:, 4]).max() < HALF_BACKLASH + 0.005
    assert np.abs(errors[2000:, 5]).max() < 0.005
    assert abs(est["stance_leg_angle"][-1] - truth["theta_inner"][0]) < 0.015


def test_covariance_and_scales_stay_bounded(standing):
    _, _, model, est = standing
    sd = np.sqrt(est.covariance[:, [0, 1], [0, 1]])
    # Steady state: the 0.2 s double-stance repeat holds theta to its 2 mrad noise, the gyro the
    # rate; the same from 10 s to the end (no growth).
    assert np.all(sd[10_000:, 0] < 0.002)
    assert np.all(sd[10_000:, 1] < 0.02)
    assert sd[-1, 1] < 1.01 * sd[10_000, 1]
    x = model.state
    # Scales are not learnt standing (they walked to -0.94 in 60 s before).
    assert abs(x[X_SCALE_OUTER]) < 0.1 and abs(x[X_SCALE_INNER]) < 0.15


def test_first_tick_after_calibration_uses_the_geometry(standing):
    data, _, _, est = standing
    mode = data.frames["robot_mode"]
    first = int(np.flatnonzero(mode == 0)[0])
    # The hold took the standing geometry once; the release goes on from it (no reset).
    assert not est["reset_applied"].any()
    err = est["theta"][first] - data.truth["theta_outer"][first]
    assert abs(err) < 0.005


def test_step_equals_run_and_filterpy_equals_compiled(standing):
    data, context, _, est = standing
    frames = data.frames[:2600]  # calibration, re-initialization, three double-stance repeats
    model = ExtendedKalmanEstimator(context)
    stepped = Estimates.from_steps([model.step(f) for f in frames])
    for name in est.records.dtype.names:
        assert np.array_equal(est[name][:2600], stepped[name], equal_nan=True), name
    assert np.array_equal(est.covariance[:2600], stepped.covariance)
    ref = ExtendedKalmanEstimator(context, EKFParameters(backend="filterpy")).run(frames)
    np.testing.assert_allclose(ref.states, est.states[:2600], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ref.covariance, est.covariance[:2600], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ref["gated"], est["gated"][:2600])
