"""Front-end of the fused estimators: conversions against the sensor helpers, unwrapping, NaN
flags, step == batch, and the at-rest gyro calibration against the simulated offsets."""

from __future__ import annotations

import numpy as np
import pytest

from ranger_est.fusion import frontend as F
from ranger_est.records import FRESH_BITS, ROBOT_MODES, empty_frames
from ranger_est.sensors import (
    NominalConstants,
    SensorSuite,
    SensorSuiteParameters,
    accel_codes_to_specific_force,
    counts_to_rad,
    gyro_codes_to_rate_rad_s,
    rate_counts_to_rad_s,
    unwrap_counts,
)
from ranger_est.sim import generate_balance_truth
from ranger_est.sim.rest import rest_truth


@pytest.fixture(scope="module")
def balance_run():
    truth = generate_balance_truth(4.0, np.random.default_rng(11))
    params = SensorSuiteParameters().with_x_axis(True)
    return truth, params, SensorSuite(params).simulate(truth, np.random.default_rng(12))


def test_conversions_equal_the_sensor_helpers(balance_run):
    truth, params, run = balance_run
    fr, nom = run.frames, params.nominal
    Z = F.FrontEnd(params).convert(fr)
    tol = 1e-12
    for col, code in ((F.M_GYRO_OUTER, "gyro_outer_adc"), (F.M_GYRO_INNER, "gyro_inner_adc"),
                      (F.M_GYRO_OUTER_F, "gyro_outer_filtered"), (F.M_GYRO_INNER_F, "gyro_inner_filtered")):
        np.testing.assert_allclose(Z[:, col], gyro_codes_to_rate_rad_s(fr[code], nom.gyro), rtol=0, atol=tol)
    for col, code in ((F.M_ACCEL_Z, "accel_z_adc"), (F.M_ACCEL_X, "accel_x_adc"),
                      (F.M_ACCEL_Z_F, "accel_z_filtered"), (F.M_ACCEL_X_F, "accel_x_filtered")):
        np.testing.assert_allclose(Z[:, col], accel_codes_to_specific_force(fr[code], nom.accelerometer),
                                   rtol=0, atol=tol)
    np.testing.assert_allclose(Z[:, F.M_HIP], counts_to_rad(unwrap_counts(fr["hip_counts"]), nom.hip_encoder),
                               rtol=0, atol=tol)
    np.testing.assert_allclose(Z[:, F.M_ANKLE_OUTER],
                               counts_to_rad(unwrap_counts(fr["ankle_outer_counts"]), nom.ankle_encoder),
                               rtol=0, atol=tol)
    np.testing.assert_allclose(Z[:, F.M_HIP_RATE], rate_counts_to_rad_s(fr["hip_rate_counts_s"], nom.hip_encoder),
                               rtol=0, atol=tol)
    np.testing.assert_array_equal(Z[:, F.M_TORQUE], fr["hip_torque_cmd_nm"])
    np.testing.assert_array_equal(Z[:, F.M_T], fr["t_ms"] / 1000.0)
    # Physical sense: the gyro reads the outer rate (CCW +) plus a small bias; the hip angle is
    # phi within half the 1 deg backlash plus a count; Z reads about +g upright.
    assert np.mean(np.abs(Z[:, F.M_GYRO_OUTER] - truth["theta_outer_dot"])) < 0.05
    phi = truth["theta_inner"] - truth["theta_outer"]
    assert np.max(np.abs(Z[:, F.M_HIP] - phi)) < np.radians(0.5) + 2.0 / nom.hip_encoder.counts_per_rad
    assert abs(np.mean(Z[:, F.M_ACCEL_Z]) - 9.81) < 0.5


def test_step_equals_batch_bit_for_bit(balance_run):
    _, params, run = balance_run
    frames = run.frames[:1500]
    batch = F.FrontEnd(params).convert(frames)
    fe = F.FrontEnd(params)
    stepped = np.array([fe.step(f) for f in frames])
    assert np.array_equal(batch, stepped, equal_nan=True)


def test_hip_counter_unwraps_across_the_16_bit_wrap():
    n = 200
    frames = empty_frames(n)
    frames["t_ms"] = np.arange(n)
    true_counts = 32000 + 10 * np.arange(n)  # crosses +32767 at tick 77
    frames["hip_counts"] = (true_counts + 32768) % 65536 - 32768
    assert frames["hip_counts"].min() < 0
    nom = NominalConstants()
    Z = F.FrontEnd(nom).convert(frames)
    np.testing.assert_allclose(Z[:, F.M_HIP], counts_to_rad(true_counts, nom.hip_encoder), rtol=0, atol=1e-12)


def test_nan_readings_are_flagged_and_absent_axes_expected():
    frames = empty_frames(3)
    frames["t_ms"] = [0, 1, 2]
    for name in ("gyro_outer_adc", "gyro_inner_adc", "accel_z_adc", "hip_counts", "contact_outer"):
        frames[name] = 2000.0
    frames["gyro_inner_adc"][1] = np.nan
    frames["hip_counts"][2] = np.nan
    fe = F.FrontEnd(SensorSuiteParameters())
    Z = fe.convert(frames)
    masks = Z[:, F.M_MISSING].astype(int)
    assert not masks[0] & F.B_GYRO_INNER and masks[1] & F.B_GYRO_INNER
    assert masks[2] & F.B_HIP and np.isnan(Z[2, F.M_HIP])
    # The X axis is off by default: NaN, flagged, but not expected.
    assert masks[0] & F.B_ACCEL_X and not fe.expected_mask & F.B_ACCEL_X
    assert not fe.unexpected_missing(masks[0], F.B_ACCEL_X | F.B_GYRO_INNER)
    assert fe.unexpected_missing(masks[1], F.B_GYRO_INNER)
    assert F.FrontEnd(SensorSuiteParameters().with_x_axis()).expected_mask & F.B_ACCEL_X


def test_held_readings_are_no_measurement_and_not_missing():
    """A reading whose fresh bit is clear converts to NaN but is not flagged missing; contacts,
    the torque command and the mode pass through held; the hip counter's unwrapping skips it."""
    frames = empty_frames(4)
    frames["t_ms"] = [0, 1, 2, 3]
    for name in ("gyro_outer_adc", "gyro_inner_adc", "accel_z_adc", "contact_outer", "hip_torque_cmd_nm"):
        frames[name] = 2000.0
    frames["hip_counts"] = [32000, 32000, -32000, -31990]  # held at tick 1; wraps by tick 2
    held = FRESH_BITS["gyro_outer_adc"] | FRESH_BITS["hip_counts"] | FRESH_BITS["contact_outer"] \
        | FRESH_BITS["hip_torque_cmd_nm"]
    frames["fresh"][1] &= np.uint32(~held & 0xFFFFFFFF)
    Z = F.FrontEnd(SensorSuiteParameters()).convert(frames)
    masks = Z[:, F.M_MISSING].astype(int)
    assert np.isnan(Z[1, F.M_GYRO_OUTER]) and np.isnan(Z[1, F.M_HIP])
    assert not masks[1] & (F.B_GYRO_OUTER | F.B_HIP | F.B_CONTACT_OUTER | F.B_TORQUE)
    assert Z[1, F.M_GYRO_INNER] == Z[0, F.M_GYRO_INNER] and Z[1, F.M_CONTACT_OUTER] == 2000.0
    assert Z[1, F.M_TORQUE] == 2000.0
    nom = NominalConstants()
    step = counts_to_rad(1.0, nom.hip_encoder) - counts_to_rad(0.0, nom.hip_encoder)
    # 32000 -> -32000 wraps forward by 65536 - 64000 = 1536 counts, then 10 more.
    assert Z[2, F.M_HIP] - Z[0, F.M_HIP] == pytest.approx(1536 * step, rel=1e-9)
    assert Z[3, F.M_HIP] - Z[0, F.M_HIP] == pytest.approx(1546 * step, rel=1e-9)


def test_hip_torque_falls_back_to_the_pwm_command():
    frames = empty_frames(2)
    frames["hip_pwm"] = [75.0, -40.0]
    frames["hip_torque_cmd_nm"] = [np.nan, 0.3]
    nom = NominalConstants()
    Z = F.FrontEnd(nom).convert(frames)
    assert Z[0, F.M_TORQUE] == pytest.approx(75.0 / nom.hip_drive.pwm_per_nm)
    assert Z[1, F.M_TORQUE] == 0.3


def test_bad_sensor_record_is_refused():
    with pytest.raises(ValueError, match="SensorSuiteParameters or NominalConstants"):
        F.FrontEnd(sensors="default")


def test_gyro_calibration_recovers_the_simulated_offsets():
    params = SensorSuiteParameters()
    truth = rest_truth(2.0)
    n_cal = 1500
    mode = np.full(len(truth), float(ROBOT_MODES["balance"]))
    mode[:n_cal] = ROBOT_MODES["cal_gyros"]
    run = SensorSuite(params).simulate(truth, np.random.default_rng(5))
    run.frames["robot_mode"] = mode
    cal = F.GyroCalibration()
    for z in F.FrontEnd(params).convert(run.frames):
        cal.update(z)
    assert cal.samples == n_cal
    hw = params.hardware
    fs = params.nominal.loop_rate_hz
    for which, name, imp in ((0, "gyro_bias_outer_rad_s", hw.gyro_outer), (1, "gyro_bias_inner_rad_s", hw.gyro_inner)):
        # Independent answer: the mean of the hidden bias over the same frames. The white noise
        # of a raw sample (density sqrt(fs/2)) averages down to sigma/sqrt(N); 6 standard errors
        # plus the ADC's half-code quantization bias bound.
        expected = np.mean(run.hidden[name][:n_cal])
        sigma = imp.noise_density_rad_s_rthz * np.sqrt(fs / 2.0)
        half_code = 0.5 / params.nominal.gyro.codes_per_rad_s
        assert abs(cal.offsets_rad_s[which] - expected) < 6 * sigma / np.sqrt(n_cal) + half_code
        assert cal.standard_errors_rad_s[which] == pytest.approx(sigma / np.sqrt(n_cal), rel=0.2)
    assert abs(cal.offsets_rad_s[0]) > 0.0


def test_a_new_calibration_block_restarts_the_average():
    cal = F.GyroCalibration()
    z = np.zeros(F.N_MEASUREMENTS)
    for mode, rate in ((1, 0.1), (1, 0.3), (4, 5.0), (1, -0.2), (1, -0.4)):
        z[F.M_MODE], z[F.M_GYRO_OUTER], z[F.M_GYRO_INNER] = mode, rate, 2 * rate
        cal.update(z)
    assert cal.samples == 2
    assert cal.offsets_rad_s == pytest.approx((-0.3, -0.6))
    z[F.M_MODE], z[F.M_GYRO_OUTER] = 1, np.nan
    assert cal.update(z) and cal.samples == 2  # a NaN frame is skipped
    assert not F.GyroCalibration().calibrated


@pytest.mark.parametrize("name", ["complementary", "ekf"])
def test_estimators_take_only_new_readings(name):
    """A gyro read every 5 ticks and the encoders every 4 (SamplingNominal): the estimator's
    states equal those on the same frames with the held values NaN (absent) instead, and a held
    tick is flagged input_missing exactly when a tick of the same run read every tick is."""
    from dataclasses import replace

    from ranger_est.fusion.base import EstimatorContext
    from ranger_est.fusion.registry import create
    from ranger_est.model import RobotParameters
    from ranger_est.records import ALL_FRESH, FRESH_FIELDS, new_readings
    from ranger_est.sensors import SamplingNominal

    truth = generate_balance_truth(2.0, np.random.default_rng(5))
    base = SensorSuiteParameters()
    params = replace(base, nominal=replace(base.nominal, sampling=SamplingNominal(gyro_ticks=5, encoder_ticks=4)))
    frames = SensorSuite(params).frames(truth, 9)
    assert not new_readings(frames, "gyro_outer_adc")[1:5].any()
    absent = frames.copy()
    for field in FRESH_FIELDS:
        if field.startswith(("gyro", "hip", "ankle")):
            absent[field][~new_readings(frames, field)] = np.nan
    absent["fresh"] = ALL_FRESH
    context = EstimatorContext(robot=RobotParameters(), sensors=params, mode="balance")
    held = create(name, context).run(frames)
    nan = create(name, context).run(absent)
    np.testing.assert_array_equal(held.states, nan.states)
    every_tick = create(name, context).run(SensorSuite(base).frames(truth, 9))
    np.testing.assert_array_equal(held["input_missing"], every_tick["input_missing"])
    assert (nan["input_missing"] >= held["input_missing"]).all() and nan["input_missing"][1:5].all()
