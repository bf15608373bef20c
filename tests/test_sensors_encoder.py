"""Encoders: exact counts, 16-bit wrap, backlash, cable stretch, edge-timed rate."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ranger_est.records import empty_truth
from ranger_est.sensors import (
    COMMAND_DTYPE,
    EXTERNAL_BACKLASH_FIELD,
    EncoderImperfections,
    EncoderNominal,
    SensorSuite,
    SensorSuiteParameters,
    counts_to_rad,
    empty_commands,
    rate_counts_to_rad_s,
    unwrap_counts,
)
from ranger_est.sensors.encoder import wrap_counter

HIP = EncoderNominal()
ANKLE = EncoderNominal(gear_ratio=34.0, initial_counts=-25000)


def truth_with(n=1000, **fields):
    truth = empty_truth(n)
    truth["t_s"] = np.arange(n) * 1e-3
    for name, value in fields.items():
        truth[name] = value
    return truth


def suite_with(**encoders) -> SensorSuite:
    params = SensorSuiteParameters.ideal()
    params = replace(params, hardware=replace(params.hardware, **encoders))
    return SensorSuite(params)


def test_counts_per_radian_from_lines_and_gears():
    assert math.isclose(HIP.counts_per_rad, 4 * 500 * 66 / (2 * math.pi))
    assert math.isclose(ANKLE.counts_per_rad, 4 * 500 * 34 / (2 * math.pi))


def test_counter_is_exact_and_starts_at_the_firmware_initial_values():
    phi = np.linspace(-0.3, 0.4, 1000)
    psi = np.linspace(0.0, 1.2, 1000)
    truth = truth_with(theta_inner=phi, psi_outer=psi, psi_inner=0.0)
    run = SensorSuite(SensorSuiteParameters.ideal()).simulate(truth, np.random.default_rng(9))
    phase = run.realization.encoder_phase_counts
    expected_hip = np.floor(HIP.counts_per_rad * phi + phase[0]) - math.floor(phase[0])
    np.testing.assert_array_equal(run.frames["hip_counts"], expected_hip)
    expected_ankle = -25000 + np.floor(ANKLE.counts_per_rad * psi + phase[1]) - math.floor(phase[1])
    np.testing.assert_array_equal(run.frames["ankle_outer_counts"], expected_ankle)
    np.testing.assert_array_equal(run.frames["ankle_inner_counts"], -25000.0)
    assert np.max(np.abs(counts_to_rad(run.frames["hip_counts"], HIP) - phi)) < 1.0 / HIP.counts_per_rad


def test_sixteen_bit_counter_wraps_around():
    phi = np.linspace(0.0, 2.5, 2000)  # 2.5 rad x 21008 counts/rad > 32767
    run = SensorSuite(SensorSuiteParameters.ideal()).simulate(truth_with(2000, theta_inner=phi), 4)
    counts = run.frames["hip_counts"]
    phase = run.realization.encoder_phase_counts[0]
    unwrapped = np.floor(HIP.counts_per_rad * phi + phase) - math.floor(phase)
    expected = (unwrapped.astype(np.int64) + 32768) % 65536 - 32768
    np.testing.assert_array_equal(counts, expected)
    assert counts.min() < -30000 and counts.max() > 32000
    np.testing.assert_array_equal(unwrap_counts(counts), unwrapped)
    assert wrap_counter(32768, 16) == -32768 and wrap_counter(-32769, 16) == 32767
    assert wrap_counter(-25000, 16) == -25000


def test_reversing_torque_moves_the_reading_by_the_full_backlash_while_the_leg_is_still():
    backlash = math.radians(1.0)
    suite = suite_with(hip_encoder=EncoderImperfections(backlash, 0.0, 0.0, 0.0))
    n = 600
    torque = np.where(np.arange(n) < 200, 1.0, np.where(np.arange(n) < 400, -1.0, 0.0))
    truth = truth_with(n, theta_inner=0.1, hip_torque_nm=torque)
    run = suite.simulate(truth, 2)
    counts = run.frames["hip_counts"]
    jump = counts[199] - counts[200]
    assert abs(jump - backlash * HIP.counts_per_rad) <= 1.0
    np.testing.assert_array_equal(counts[400:], counts[399])  # no torque: the gears stay where they were
    np.testing.assert_allclose(run.hidden["hip_motor_rad"][:200], 0.1 + backlash / 2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(run.hidden["hip_motor_rad"][200:], 0.1 - backlash / 2, rtol=0, atol=1e-15)


def test_backlash_follows_the_command_sign_when_commands_are_given():
    backlash = math.radians(2.0)
    suite = suite_with(hip_encoder=EncoderImperfections(backlash, 0.0, 0.0, 0.0))
    truth = truth_with(300, theta_inner=0.0)
    commands = empty_commands(300)
    commands["hip_pwm"] = np.where(np.arange(300) < 150, 75.0, -75.0)
    commands["hip_torque_cmd_nm"] = commands["hip_pwm"] / 100.0
    frames = suite.frames(truth, 0, commands)
    assert abs((frames["hip_counts"][149] - frames["hip_counts"][150]) - backlash * HIP.counts_per_rad) <= 1.0
    np.testing.assert_array_equal(frames["hip_pwm"], commands["hip_pwm"])


def test_without_torque_the_joint_drags_the_motor_across_the_play():
    backlash = math.radians(1.0)
    suite = suite_with(hip_encoder=EncoderImperfections(backlash, 0.0, 0.0, 0.0))
    phi = np.concatenate([np.linspace(0.0, 0.05, 500), np.linspace(0.05, 0.0, 500)])
    run = suite.simulate(truth_with(1000, theta_inner=phi), 7)
    lag = run.hidden["hip_motor_rad"] - phi
    assert np.all(np.abs(lag) <= backlash / 2 + 1e-15)
    assert math.isclose(lag[499], -backlash / 2, abs_tol=1e-12)  # moving up: the motor trails
    assert math.isclose(lag[-1], backlash / 2, abs_tol=1e-12)  # moving down: it trails the other way


def test_cable_stretch_reading_changes_by_torque_times_compliance():
    compliance = 0.03
    suite = suite_with(ankle_inner_encoder=EncoderImperfections(0.0, compliance, 0.0, 0.0))
    torque = np.where(np.arange(400) < 200, 0.05, 1.0)  # C-3.1: small, then "considerable" torque
    frames = suite.frames(truth_with(400, psi_inner=0.3, ankle_inner_torque_nm=torque), 0)
    change = frames["ankle_inner_counts"][300] - frames["ankle_inner_counts"][100]
    assert abs(change - compliance * 0.95 * ANKLE.counts_per_rad) <= 1.0
    psi = counts_to_rad(frames["ankle_inner_counts"][300], ANKLE)
    assert abs(psi - (0.3 + compliance * 1.0)) < 1.0 / ANKLE.counts_per_rad


def test_rate_from_edge_times_at_constant_speed():
    omega = 0.5  # rad/s at the hip: 10.5 counts per loop tick
    t = np.arange(2000) * 1e-3
    frames = SensorSuite(SensorSuiteParameters.ideal()).frames(truth_with(2000, theta_inner=omega * t), 1)
    rate = rate_counts_to_rad_s(frames["hip_rate_counts_s"][10:], HIP)
    # stamps are quantized to the 1 us timer over ~1 ms of edges
    assert np.max(np.abs(rate / omega - 1.0)) < 2e-3


def test_rate_is_noisy_at_low_speed_and_clean_at_high_speed():
    params = SensorSuiteParameters()  # default edge-position errors
    params = replace(params, hardware=replace(params.hardware,
                                              hip_encoder=replace(params.hardware.hip_encoder, backlash_rad=0.0)))
    suite = SensorSuite(params)
    spreads = {}
    for omega in (0.005, 0.5):  # 0.1 and 10.5 counts per tick
        t = np.arange(20000) * 1e-3
        frames = suite.frames(truth_with(20000, theta_inner=omega * t), 3)
        rate = rate_counts_to_rad_s(frames["hip_rate_counts_s"][1000:], HIP)
        spreads[omega] = np.std(rate / omega)
    assert spreads[0.005] > 0.1  # single-edge intervals carry the edge-position errors
    assert spreads[0.5] < 0.05 and spreads[0.005] > 4 * spreads[0.5]  # ~10 edges averaged per tick


def test_rate_decays_and_times_out_after_the_joint_stops():
    omega = 0.5
    t = np.arange(1000) * 1e-3
    phi = np.minimum(omega * t, omega * 0.3)  # moves for 0.3 s, then stops
    frames = SensorSuite(SensorSuiteParameters.ideal()).frames(truth_with(1000, theta_inner=phi), 0)
    rate = frames["hip_rate_counts_s"]
    assert rate[290] > 0.9 * omega * HIP.counts_per_rad
    assert np.all(np.diff(rate[305:395]) <= 0.0)  # bounded by one count per elapsed time
    np.testing.assert_array_equal(rate[402:], 0.0)  # 0.1 s timeout


def test_an_external_actuator_gap_replaces_the_backlash_model():
    backlash = math.radians(1.0)
    suite = suite_with(hip_encoder=EncoderImperfections(backlash, 0.0, 0.0, 0.0))
    n = 400
    truth = truth_with(n, theta_inner=0.2)
    commands = empty_commands(n, external_backlash=True)
    commands["hip_torque_cmd_nm"] = 1.0  # would press the gears to +backlash/2
    gap = np.where(np.arange(n) < 200, -0.4 * backlash, np.nan)  # the actuator decides, then not
    commands[EXTERNAL_BACKLASH_FIELD] = gap
    run = suite.simulate(truth, 3, commands)
    np.testing.assert_array_equal(run.hidden["hip_motor_rad"][:200], 0.2 + gap[:200])
    np.testing.assert_array_equal(run.hidden["hip_motor_rad"][200:], 0.2 + backlash / 2)
    stream = suite.stream(3)
    streamed = np.array([stream.step(r, c) for r, c in zip(truth, commands, strict=True)])
    assert streamed.tobytes() == run.frames.tobytes()
    plain = suite.stream(3, compiled=False)
    head = np.array([plain.step(r, c) for r, c in zip(truth[:250], commands[:250], strict=True)])
    assert head.tobytes() == run.frames[:250].tobytes()
    # zero-filled commands of the plain dtype carry no external gap: the play model stays on
    zeros = np.zeros(n, dtype=COMMAND_DTYPE)
    zeros["hip_torque_cmd_nm"] = 1.0
    pressed = suite.simulate(truth, 3, zeros).hidden["hip_motor_rad"]
    np.testing.assert_array_equal(pressed, 0.2 + backlash / 2)
