"""Calibration to the paper: Tables 3 and 4 reproduced by GyroZero + Table 2 integration at rest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ranger_est.fusion.base import Estimates, empty_estimates
from ranger_est.fusion.table_two import TableTwoIntegration
from ranger_est.model.truth_record import model_state
from ranger_est.reports.noise_study import rest_noise_study
from ranger_est.sensors import GyroImperfections, SensorSuiteParameters
from ranger_est.sensors.gyro_noise import (
    PAPER_TABLE3,
    PAPER_TABLE4,
    derive_gyro_noise,
    gaussian_sigma_from_bounds,
)
from ranger_est.sensors.parameters import INNER_GYRO_IMPERFECTIONS
from ranger_est.sim.rest import rest_truth


@pytest.fixture(scope="module")
def paper_study():
    """The acceptance Monte Carlo: 100 seeded ten-second trials at rest, default sensors."""
    return rest_noise_study(trials=100, seconds=10.0, seed=0)


def test_table3_mean_drift_reproduced_within_25_percent(paper_study):
    s = paper_study.summary()
    assert s["trials"] == 100
    assert abs(s["drift_theta_mean_rad"] / PAPER_TABLE3["theta"]["mean_rad"] - 1.0) < 0.25
    assert abs(s["drift_phi_mean_rad"] / PAPER_TABLE3["phi"]["mean_rad"] - 1.0) < 0.25
    # the maxima are reported, not matched: 100 trials against the paper's handful (docs/sensors.md)
    assert s["drift_theta_max_rad"] > s["drift_theta_mean_rad"]
    assert s["drift_phi_max_rad"] > s["drift_phi_mean_rad"]


def test_table4_rate_noise_bounds_reproduced_within_20_percent(paper_study):
    s = paper_study.summary()
    for ours, rate, bound in (("rate_noise_theta_p60", "theta_dot", "p60_rad_s"),
                              ("rate_noise_theta_p90", "theta_dot", "p90_rad_s"),
                              ("rate_noise_phi_p60", "phi_dot", "p60_rad_s"),
                              ("rate_noise_phi_p90", "phi_dot", "p90_rad_s")):
        assert abs(s[ours] / PAPER_TABLE4[rate][bound] - 1.0) < 0.20, (ours, s[ours])


def test_drift_statistics_agree_with_the_derivation(paper_study):
    """The analytic model behind the defaults predicts the Monte Carlo spread (6 standard errors)."""
    d = derive_gyro_noise()
    n = paper_study.trials
    for drift, sigma in ((paper_study.drift_theta_rad, d.sigma_drift_theta),
                         (paper_study.drift_phi_rad, d.sigma_drift_phi)):
        # variance estimate of n Gaussian samples: relative standard error sqrt(2 / n)
        assert abs(np.mean(drift**2) / sigma**2 - 1.0) < 6 * math.sqrt(2.0 / n)
        assert abs(np.mean(drift)) < 6 * sigma / math.sqrt(n)


def test_default_gyro_parameters_are_the_derived_ones():
    d = derive_gyro_noise()
    outer, inner = GyroImperfections(), INNER_GYRO_IMPERFECTIONS
    assert SensorSuiteParameters().hardware.gyro_outer == outer
    assert SensorSuiteParameters().hardware.gyro_inner == inner
    pairs = ((outer.noise_density_rad_s_rthz, d.outer_density_rad_s_rthz),
             (outer.bias_random_walk_rad_s_rts, d.outer_random_walk_rad_s_rts),
             (inner.noise_density_rad_s_rthz, d.inner_density_rad_s_rthz),
             (inner.bias_random_walk_rad_s_rts, d.inner_random_walk_rad_s_rts))
    for default, derived in pairs:
        assert abs(default / derived - 1.0) < 0.005  # defaults are the derivation to 3 digits


def test_gaussian_bounds_fit_misses_both_bounds_by_the_same_factor():
    sigma = gaussian_sigma_from_bounds(0.012, 0.0175)
    p60, p90 = sigma * 0.8416212335729143, sigma * 1.6448536269514722
    assert math.isclose(0.012 / p60, p90 / 0.0175, rel_tol=1e-12)
    assert math.isclose(gaussian_sigma_from_bounds(0.8416212335729143, 1.6448536269514722), 1.0, rel_tol=1e-12)


def test_ideal_sensors_do_not_drift():
    result = rest_noise_study(trials=3, seconds=2.0, params=SensorSuiteParameters.ideal())
    s = result.summary()
    # only the filter's rounding of a constant code remains (it is primed at the first sample)
    assert s["drift_theta_max_rad"] < 1e-10 and s["drift_phi_max_rad"] < 1e-10
    assert s["rate_noise_theta_p90"] < 1e-10 and s["rate_noise_phi_p90"] < 1e-10


def test_table2_integration_starts_from_the_isosceles_assumption():
    from ranger_est.sensors import SensorSuite

    params = SensorSuiteParameters.ideal()
    truth = rest_truth(1.5, hip_angle_rad=0.3)
    frames = SensorSuite(params).frames(truth, 0)
    states = TableTwoIntegration(params.nominal, 1.0)(frames)
    assert states.shape == (len(truth), 4)
    np.testing.assert_allclose(states[:, 0], -0.15, atol=1e-4)  # outer leg behind: theta < 0
    np.testing.assert_allclose(states[:, 2], 0.3, atol=1e-4)
    np.testing.assert_allclose(states[:, [1, 3]], 0.0, atol=1e-10)


def test_any_estimator_callable_or_object_with_run_can_be_studied():
    truth_states = model_state(rest_truth(3.0))

    def oracle(frames):
        return truth_states[: len(frames)]

    class ObjectWithRun:
        def run(self, frames):
            records = empty_estimates(len(frames))
            for i, name in enumerate(("theta", "theta_dot", "phi", "phi_dot")):
                records[name] = truth_states[: len(frames), i] + 0.001 * i
            return Estimates(records)

    for estimator in (oracle, ObjectWithRun()):
        s = rest_noise_study(estimator, trials=2, seconds=2.0).summary()
        assert s["drift_theta_max_rad"] == 0.0 and s["drift_phi_max_rad"] == 0.0
        assert s["rate_noise_theta_p60"] == 0.0 or s["rate_noise_theta_p60"] == pytest.approx(0.001)


def test_bad_estimator_output_and_arguments_are_named():
    with pytest.raises(ValueError, match=r"expected \(3000, 4\) states"):
        rest_noise_study(lambda frames: np.zeros(3), trials=1, seconds=2.0)
    with pytest.raises(ValueError, match="trials"):
        rest_noise_study(trials=0)
    with pytest.raises(ValueError, match="seconds"):
        rest_noise_study(seconds=-1.0)
