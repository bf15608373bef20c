"""Rate gyro model: exact quantization, sign, saturation, noise and bias statistics, filter."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import scipy.signal

from ranger_est.records import empty_truth
from ranger_est.sensors import (
    GyroImperfections,
    GyroNominal,
    HardwareImperfections,
    SensorSuite,
    SensorSuiteParameters,
    gyro_codes_to_rate_rad_s,
)
from ranger_est.sensors.adc import adc_code
from ranger_est.sensors.filters import DigitalFilter

NOMINAL = GyroNominal()


def constant_rate_truth(rate_outer, rate_inner=0.0, n=200):
    truth = empty_truth(n)
    truth["t_s"] = np.arange(n) * 1e-3
    truth["theta_outer_dot"] = rate_outer
    truth["theta_inner_dot"] = rate_inner
    return truth


def ideal_suite(**gyro_outer) -> SensorSuite:
    params = SensorSuiteParameters.ideal()
    if gyro_outer:
        hw = replace(params.hardware, gyro_outer=replace(params.hardware.gyro_outer, **gyro_outer))
        params = replace(params, hardware=hw)
    return SensorSuite(params)


def test_nominal_constants_follow_from_the_datasheet_and_adc():
    assert NOMINAL.zero_code == 2048.0  # 1.65 V on a 12-bit 3.3 V ADC
    # 12.5 mV/(deg/s) x 3.3/5 at the ADC input, 4096 codes per 3.3 V
    expected = 0.0125 * 0.66 * 180.0 / math.pi * 4096 / 3.3
    assert math.isclose(NOMINAL.codes_per_rad_s, expected, rel_tol=1e-12)


def test_quantization_is_exact_at_and_between_code_transitions():
    lsb = NOMINAL.adc.lsb_v
    suite = ideal_suite()
    for code_offset, fraction, expected_offset in [(0, 0.25, 0), (7, -0.4, 7), (-300, 0.49, -300),
                                                   (11, 0.51, 12), (-5, -0.51, -6)]:
        volts = (2048 + code_offset + fraction) * lsb
        rate = (volts - NOMINAL.zero_v) / (NOMINAL.mounting_sign * NOMINAL.sensitivity_v_per_rad_s)
        frames = suite.frames(constant_rate_truth(rate), 0)
        np.testing.assert_array_equal(frames["gyro_outer_adc"], 2048 + expected_offset)
    assert adc_code(-0.2, lsb, 4095.0) == 0.0
    assert adc_code(3.5, lsb, 4095.0) == 4095.0
    assert adc_code(10 * lsb, lsb, 4095.0) == 10.0
    assert adc_code(10.5 * lsb, lsb, 4095.0) == 11.0  # floor(x + 1/2)


def test_mounting_sign_and_conversion_give_model_convention_rates():
    for rate in (0.7, -1.3, 0.01):
        frames = ideal_suite().frames(constant_rate_truth(rate), 0)
        code = frames["gyro_outer_adc"][0]
        # the voltage rises as the leg moves back (clockwise): CCW-positive rates read low
        assert (code < 2048) == (rate > 0)
        back = gyro_codes_to_rate_rad_s(code, NOMINAL)
        assert abs(back - rate) <= 0.5 / NOMINAL.codes_per_rad_s
        assert math.isclose(gyro_codes_to_rate_rad_s(frames["gyro_outer_filtered"][-1], NOMINAL), back,
                            abs_tol=1e-9)


def test_saturation_at_the_datasheet_range():
    frames = ideal_suite().frames(constant_rate_truth(10.0, -10.0), 0)
    expected_low = math.floor((NOMINAL.zero_v - NOMINAL.sensitivity_v_per_rad_s * NOMINAL.range_rad_s)
                              / NOMINAL.adc.lsb_v + 0.5)
    np.testing.assert_array_equal(frames["gyro_outer_adc"], expected_low)
    np.testing.assert_array_equal(frames["gyro_inner_adc"], 4096 - expected_low)


def test_gain_error_scales_the_rate():
    suite = ideal_suite(gain_error_std=0.05)
    run = suite.simulate(constant_rate_truth(1.0), np.random.default_rng(4))
    gain = run.realization.gyro_outer_gain_error
    assert gain != 0.0
    measured = gyro_codes_to_rate_rad_s(run.frames["gyro_outer_adc"][0], NOMINAL)
    assert abs(measured - (1.0 + gain)) <= 0.5 / NOMINAL.codes_per_rad_s


def test_white_noise_level_matches_the_density():
    density = 2e-3
    suite = ideal_suite(noise_density_rad_s_rthz=density)
    n = 40000
    frames = suite.frames(constant_rate_truth(0.0, n=n), np.random.default_rng(8))
    rates = gyro_codes_to_rate_rad_s(frames["gyro_outer_adc"], NOMINAL)
    lsb = 1.0 / NOMINAL.codes_per_rad_s
    sigma = math.sqrt(density**2 * 1000.0 / 2.0 + lsb**2 / 12.0)
    assert abs(rates.std() / sigma - 1.0) < 6.0 / math.sqrt(2.0 * n)
    # the firmware filter passes the fraction of the white noise given by its noise gain
    gain = DigitalFilter.butterworth(2, 20.0, 1000.0).noise_gain()
    filtered = gyro_codes_to_rate_rad_s(frames["gyro_outer_filtered"], NOMINAL)
    # about 40 independent samples per correlation time of the 20 Hz filter -> looser bound
    assert abs(filtered.std() / (sigma * gain) - 1.0) < 0.06


def test_bias_random_walk_and_turn_on_offset():
    walk = 5e-3
    params = SensorSuiteParameters.ideal()
    hw = replace(params.hardware, gyro_inner=GyroImperfections(0.0, walk, 0.03, 0.0, 0.0))
    suite = SensorSuite(replace(params, hardware=hw))
    n = 20000
    run = suite.simulate(constant_rate_truth(0.0, n=n), np.random.default_rng(3))
    bias = run.hidden["gyro_bias_inner_rad_s"]
    steps = np.diff(np.concatenate([[run.realization.gyro_inner_offset_rad_s], bias]))
    assert abs(steps.std() / (walk * math.sqrt(1e-3)) - 1.0) < 6.0 / math.sqrt(2.0 * n)
    measured = gyro_codes_to_rate_rad_s(run.frames["gyro_inner_adc"], NOMINAL)
    assert np.max(np.abs(measured - bias)) <= 0.5 / NOMINAL.codes_per_rad_s + 1e-12
    assert run.realization.gyro_inner_offset_rad_s != 0.0


def test_firmware_filter_output_equals_scipy_lfilter_bit_for_bit():
    suite = SensorSuite()
    t = np.arange(3000) * 1e-3
    truth = constant_rate_truth(0.0, n=3000)
    truth["theta_outer_dot"] = 0.8 * np.sin(2 * np.pi * 3 * t)
    frames = suite.frames(truth, np.random.default_rng(2))
    design = DigitalFilter.butterworth(2, 20.0, 1000.0)
    b, a = scipy.signal.butter(2, 20.0, fs=1000.0)
    np.testing.assert_allclose(design.b, b, rtol=1e-15)
    np.testing.assert_allclose(design.a, a, rtol=1e-15)
    raw = frames["gyro_outer_adc"]
    reference, _ = scipy.signal.lfilter(b, a, raw, zi=scipy.signal.lfilter_zi(b, a) * raw[0])
    assert frames["gyro_outer_filtered"].tobytes() == reference.tobytes()
    assert design.apply(raw).tobytes() == reference.tobytes()
    # -3 dB at the cut-off: the filter's phase lag is what the firmware adds
    _, h = scipy.signal.freqz(b, a, worN=[20.0], fs=1000.0)
    assert math.isclose(abs(h[0]), 1 / math.sqrt(2), rel_tol=1e-9)


def test_cross_axis_pick_up_of_out_of_plane_rotation():
    params = SensorSuiteParameters.ideal()
    hw = replace(params.hardware, gyro_outer=replace(params.hardware.gyro_outer, cross_axis_sensitivity=0.1),
                 out_of_plane=replace(params.hardware.out_of_plane, rate_std_rad_s=0.2))
    run = SensorSuite(replace(params, hardware=hw)).simulate(constant_rate_truth(0.0, n=20000), 5)
    roll = run.hidden["out_of_plane_rate_rad_s"]
    measured = gyro_codes_to_rate_rad_s(run.frames["gyro_outer_adc"], NOMINAL)
    assert np.max(np.abs(measured - 0.1 * roll)) <= 0.5 / NOMINAL.codes_per_rad_s + 1e-12
    np.testing.assert_array_equal(run.frames["gyro_inner_adc"], 2048.0)  # no pick-up configured
    assert 0.1 < roll.std() < 0.3


def test_ideal_hardware_has_no_imperfections():
    hw = HardwareImperfections.ideal()
    for gyro in (hw.gyro_outer, hw.gyro_inner):
        assert all(getattr(gyro, f) == 0.0 for f in gyro.__dataclass_fields__)
