"""Accelerometer: +g along the leg at rest, centripetal and tangential terms, misalignment."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ranger_est.model.parameters import RobotParameters
from ranger_est.model.truth_record import balance_truth
from ranger_est.records import empty_truth
from ranger_est.sensors import (
    AccelerometerNominal,
    SensorSuite,
    SensorSuiteParameters,
    accel_codes_to_specific_force,
    small_tilt_sensitivity,
    specific_force,
)

NOMINAL = AccelerometerNominal()
HALF_LSB = 0.5 / NOMINAL.codes_per_m_s2


def ideal_with_x(**accel_imperfections) -> SensorSuite:
    params = SensorSuiteParameters.ideal().with_x_axis()
    if accel_imperfections:
        hw = replace(params.hardware,
                     accelerometer=replace(params.hardware.accelerometer, **accel_imperfections))
        params = replace(params, hardware=hw)
    return SensorSuite(params)


def read(frames, axis):
    return accel_codes_to_specific_force(frames[f"accel_{axis}_adc"], NOMINAL)


def pinned_leg_truth(theta, theta_dot, theta_ddot):
    """Outer legs pivoting on a fixed foot (balance_truth: hip at l(-sin th, cos th))."""
    n = len(theta)
    x = np.zeros((n, 4))
    x[:, 0], x[:, 1] = theta, theta_dot
    x_dot = np.zeros((n, 4))
    x_dot[:, 1] = theta_ddot
    return balance_truth(RobotParameters(), np.arange(n) * 1e-3, x, x_dot, np.zeros(n))


def test_reads_plus_g_along_the_leg_at_rest_upright():
    truth = empty_truth(100)
    truth["t_s"] = np.arange(100) * 1e-3
    frames = ideal_with_x().frames(truth, 0)
    code = math.floor((NOMINAL.zero_v + NOMINAL.sensitivity_v_per_m_s2 * 9.81) / NOMINAL.adc.lsb_v + 0.5)
    np.testing.assert_array_equal(frames["accel_z_adc"], code)
    assert np.all(np.abs(read(frames, "z") - 9.81) <= HALF_LSB)
    assert np.all(np.abs(read(frames, "x")) <= HALF_LSB)


def test_centripetal_term_for_a_leg_rotating_at_constant_rate():
    omega, d = 2.0, NOMINAL.distance_from_foot_m
    t = np.arange(400) * 1e-3
    theta = -0.4 + omega * t
    frames = ideal_with_x().frames(pinned_leg_truth(theta, np.full_like(t, omega), np.zeros_like(t)), 0)
    expected_z = 9.81 * np.cos(theta) - d * omega**2  # toward the foot: -d omega^2 along the leg
    expected_x = 9.81 * np.sin(theta)
    assert np.all(np.abs(read(frames, "z") - expected_z) <= HALF_LSB + 1e-12)
    assert np.all(np.abs(read(frames, "x") - expected_x) <= HALF_LSB + 1e-12)


def test_tangential_term_for_an_angular_acceleration():
    alpha, d = 3.0, NOMINAL.distance_from_foot_m
    t = np.arange(200) * 1e-3
    theta = 0.1 + 0.5 * alpha * t**2
    theta_dot = alpha * t
    frames = ideal_with_x().frames(pinned_leg_truth(theta, theta_dot, np.full_like(t, alpha)), 0)
    expected_x = 9.81 * np.sin(theta) - d * alpha
    expected_z = 9.81 * np.cos(theta) - d * theta_dot**2
    assert np.all(np.abs(read(frames, "x") - expected_x) <= HALF_LSB + 1e-12)
    assert np.all(np.abs(read(frames, "z") - expected_z) <= HALF_LSB + 1e-12)


def test_specific_force_includes_the_hip_acceleration_given_by_truth():
    # a leg translating (no rotation) with the hip accelerating: the sensor feels that acceleration
    f_z, f_x = specific_force(0.3, 0.0, 0.0, 1.5, -2.0, 0.3, 9.81)
    u = np.array([-math.sin(0.3), math.cos(0.3)])
    e_x = np.array([math.cos(0.3), math.sin(0.3)])
    f = np.array([1.5, -2.0 + 9.81])
    assert math.isclose(f_z, f @ u, rel_tol=1e-14)
    assert math.isclose(f_x, f @ e_x, rel_tol=1e-14)


def test_misalignment_rotates_the_sensing_axes():
    delta = 0.05
    truth = empty_truth(50)
    truth["t_s"] = np.arange(50) * 1e-3
    frames = ideal_with_x(misalignment_rad=delta).frames(truth, 0)
    assert np.all(np.abs(read(frames, "z") - 9.81 * math.cos(delta)) <= HALF_LSB)
    assert np.all(np.abs(read(frames, "x") - 9.81 * math.sin(delta)) <= HALF_LSB)


def test_x_axis_is_absent_by_default():
    frames = SensorSuite().frames(pinned_leg_truth(np.zeros(20), np.zeros(20), np.zeros(20)), 0)
    assert np.all(np.isnan(frames["accel_x_adc"])) and np.all(np.isnan(frames["accel_x_filtered"]))
    assert np.all(np.isfinite(frames["accel_z_adc"]))


def test_small_tilt_sensitivity_z_second_order_x_first_order():
    dz, dx = small_tilt_sensitivity(0.0, NOMINAL)
    assert dz == 0.0 and dx == 9.81
    # Z changes by g th^2 / 2 for a small tilt: 0.013 rad (the paper's delta-theta*) is a tenth of a code
    change = 9.81 * (1.0 - math.cos(0.013))
    assert change * NOMINAL.codes_per_m_s2 < 0.1
    assert 9.81 * math.sin(0.013) * NOMINAL.codes_per_m_s2 > 10.0


def test_offset_and_noise_defaults_are_applied():
    run = SensorSuite().simulate(pinned_leg_truth(np.zeros(5000), np.zeros(5000), np.zeros(5000)),
                                 np.random.default_rng(1))
    z = read(run.frames, "z")
    offset = run.realization.accel_z_offset_m_s2
    gain = run.realization.accel_z_gain_error
    delta = SensorSuiteParameters().hardware.accelerometer.misalignment_rad
    expected_mean = (1.0 + gain) * 9.81 * math.cos(delta) + offset
    hw = SensorSuiteParameters().hardware.accelerometer
    white = math.hypot(hw.noise_density_m_s2_rthz * math.sqrt(500.0), 2 * HALF_LSB / math.sqrt(12))
    # standard error of the mean: white noise over 5000 samples, and the random walk's mean over 5 s
    se = math.hypot(white / math.sqrt(5000), hw.bias_random_walk_m_s2_rts * math.sqrt(5.0 / 3.0))
    assert abs(z.mean() - expected_mean) < 6 * se
