"""Calibration from a log (fusion.calibration, fusion.calibration_fits): independent answers.

The fits against closed forms (a straight line against numpy's polyfit, the balance reference
against the centre of mass), and the whole
calibration against the simulated truth of short seeded logs (the 10-seed, 10-minute figures:
benchmarks/bench_calibration.py and docs/fusion.md).
"""

import math

import numpy as np
import pytest

from ranger_est.datasets.calibration_truth import true_calibration
from ranger_est.datasets.replay import estimator_context
from ranger_est.datasets.scenarios import generate
from ranger_est.fusion.calibration import calibrate
from ranger_est.fusion.calibration_fits import balance_reference, gyro_scale_fit, line_fit
from ranger_est.fusion.calibration_record import PARAMETERS, CalibratedValue, Calibration
from ranger_est.model.parameters import RobotParameters


def test_line_fit_equals_polyfit_and_its_covariance():
    rng = np.random.default_rng(3)
    x = np.array([0.0, 0.05, 1.0, 0.5, 0.2])
    y = 0.3 + 0.03 * x + rng.normal(0.0, 1e-4, x.size)
    intercept, slope = line_fit(x, y, 1e-4)
    coeffs, cov = np.polyfit(x, y, 1, cov="unscaled")
    assert slope.value == pytest.approx(coeffs[0], rel=1e-12)
    assert intercept.value == pytest.approx(coeffs[1], rel=1e-12)
    assert slope.sigma == pytest.approx(1e-4 * math.sqrt(cov[0, 0]), rel=1e-12)
    assert intercept.sigma == pytest.approx(1e-4 * math.sqrt(cov[1, 1]), rel=1e-12)


def test_gyro_scale_fit_recovers_a_synthetic_gain_and_equals_lstsq():
    # A leg swinging 0.3 rad at 1.6 Hz seen by a gyro 2 % fast with a 0.01 rad/s bias and white
    # noise; events every 0.3 s with 1 mrad of angle error. Independent answer: numpy's lstsq
    # through the origin on the same sums, and the truth within 4 sigma.
    rng = np.random.default_rng(8)
    dt, n = 1e-3, 60_000
    t = np.arange(n) * dt
    angle = 0.3 * np.sin(2 * np.pi * 1.6 * t)
    rate = 1.02 * 0.3 * 2 * np.pi * 1.6 * np.cos(2 * np.pi * 1.6 * t) + 0.01 + rng.normal(0.0, 0.016, n)
    events = np.arange(0, n, 300)
    seen = angle + rng.normal(0.0, 1e-3, n)
    fit = gyro_scale_fit(rate, np.full(n, 0.01), seen, dt, events)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * ((rate - 0.01)[1:] + (rate - 0.01)[:-1]) * dt)])
    x = seen[events[1:]] - seen[events[:-1]]
    y = integral[events[1:]] - integral[events[:-1]]
    (slope,), *_ = np.linalg.lstsq(x[:, None], y, rcond=None)
    assert fit.value == pytest.approx(slope - 1.0, abs=1e-12)
    assert abs(fit.value - 0.02) < 4.0 * fit.sigma and fit.sigma < 0.002


def test_balance_reference_puts_the_centre_of_mass_over_the_foot():
    from ranger_est.model.balance_point import centre_of_mass_offset_m

    robot = RobotParameters()
    theta = balance_reference(robot, 0.1)
    assert centre_of_mass_offset_m(robot, np.array([theta, 0.0, 0.1, 0.0])) == pytest.approx(0.0, abs=1e-12)
    assert balance_reference(robot, 0.0) == 0.0


def test_a_record_needs_every_parameter_and_a_reason_for_each_gap():
    values = {n: CalibratedValue(0.0, 1.0, "m") for n in PARAMETERS}
    Calibration(values, "ranger-2008")
    with pytest.raises(ValueError, match="missing"):
        Calibration({k: v for k, v in values.items() if k != "hip_backlash_rad"}, "ranger-2008")
    with pytest.raises(ValueError, match="reason"):
        CalibratedValue(None, None, "m")
    with pytest.raises(ValueError, match="finite"):
        CalibratedValue(math.nan, 1.0, "m")


# ------------------------------------------------------------------ against the simulated truth
def _calibrated(name, seed, seconds, **kwargs):
    dataset = generate(name, seed, seconds, **kwargs)
    cal = calibrate(dataset.frames, estimator_context(dataset.metadata))
    return dataset, cal, true_calibration(dataset, cal.release_tick)


@pytest.fixture(scope="module")
def walking():
    return _calibrated("walking", 2, 40.0)


@pytest.fixture(scope="module")
def balance():
    return _calibrated("balance", 2, 40.0)


#: What each log reveals (docs/fusion.md, the table of logs and parameters).
WALKING_REVEALS = {"gyro_offset_outer_rad_s", "gyro_offset_inner_rad_s", "gyro_scale_error_outer",
                   "gyro_scale_error_inner", "hip_backlash_rad", "accel_offset_z_m_s2"}
BALANCE_REVEALS = WALKING_REVEALS | {"com_offset_outer_m", "com_offset_inner_m", "balance_reference_theta_rad"}
ROUTINE_REVEALS = {"hip_backlash_rad", "ankle_compliance_outer_rad_per_nm", "ankle_compliance_inner_rad_per_nm"}


def _normalized_errors(cal, truth):
    return {n: (v.value - truth[n]) / v.sigma for n, v in cal.values.items() if v.identified}


@pytest.mark.parametrize("which, reveals", [("walking", WALKING_REVEALS), ("balance", BALANCE_REVEALS)])
def test_each_log_reveals_its_parameters_within_4_sigma_of_the_truth(which, reveals, request):
    _, cal, truth = request.getfixturevalue(which)
    identified = {n for n, v in cal.values.items() if v.identified}
    assert identified == reveals
    z = _normalized_errors(cal, truth)
    # Seeded: each |z| < 4 (a 6e-5 two-sided tail for an honest sigma).
    assert max(abs(v) for v in z.values()) < 4.0, z
    for v in cal.values.values():
        if not v.identified:
            assert v.reason and v.value is None and v.sigma is None


def test_the_encoder_routine_reveals_backlash_and_compliance():
    _, cal, truth = _calibrated("encoder-calibration", 4, 2.6)
    z = _normalized_errors(cal, truth)
    assert ROUTINE_REVEALS <= set(z)
    assert max(abs(z[n]) for n in ROUTINE_REVEALS) < 4.0, z
    # The routine resolves the compliance to about a thousandth of its value (a count of the
    # ankle encoder over the 0.95 N m torque step).
    assert cal.values["ankle_compliance_outer_rad_per_nm"].sigma < 2e-3 * 0.03


def test_a_centre_of_mass_error_of_the_inner_legs_is_seen_in_balance():
    # The log's model keeps Table 1's b while the simulated robot's inner legs carry theirs 3 cm
    # lower (2.8 cm with the balance design's foot mass, control.lqr): the fit must move b by
    # that, within its uncertainty.
    _, cal, truth = _calibrated("balance", 6, 60.0, overrides={"robot.b": 0.247, "nominal_robot.b": 0.217})
    assert truth["com_offset_inner_m"] == pytest.approx(0.03, abs=0.003)
    v = cal.values["com_offset_inner_m"]
    assert abs(v.value - truth["com_offset_inner_m"]) < 4.0 * v.sigma
    assert v.sigma < 0.03, v  # the offset is seen, not only bounded
