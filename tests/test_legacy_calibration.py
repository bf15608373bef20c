"""Calibration routines of the legacy estimator: encoder calibration (C-3.1) and automatic gyro
calibration (C-3.3, Figure C-13).

Independent answers: the sensor suite's true backlash and cable compliance (its hardware
parameters and hidden motor angles), the calibration truth's own command schedule
(``sim.encoder_calibration``), and the nominal gyro gain.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ranger_est.fusion.encoder_calibration import (
    PHASE_NAMES,
    EncoderCalibration,
    EncoderCalibrationSchedule,
)
from ranger_est.fusion.legacy import LegacyEstimator, LegacyParameters
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import SensorSuite, SensorSuiteParameters
from ranger_est.sensors.gyro import gyro_codes_to_rate_rad_s
from ranger_est.sensors.suite import COMMAND_DTYPE, commands_from_truth
from ranger_est.sim.encoder_calibration import encoder_calibration_truth
from ranger_est.sim.gait import walking_truth
from ranger_est.sim.rest import rest_truth

PARAMS = SensorSuiteParameters()
HIP_COUNTS_PER_RAD = PARAMS.nominal.hip_encoder.counts_per_rad
TRUE_HALF_BACKLASH_COUNTS = 0.5 * PARAMS.hardware.hip_encoder.backlash_rad * HIP_COUNTS_PER_RAD
TRUE_COMPLIANCE = {"Inner": PARAMS.hardware.ankle_inner_encoder.compliance_rad_per_nm,
                   "Outer": PARAMS.hardware.ankle_outer_encoder.compliance_rad_per_nm}


def calibration_frames(seed: int, params: SensorSuiteParameters = PARAMS):
    run = encoder_calibration_truth()
    sim = SensorSuite(params).simulate(run.truth, np.random.default_rng(seed), run.commands)
    return run, sim


@pytest.fixture(scope="module", params=[11, 12, 13])
def calibrated(request):
    run, sim = calibration_frames(request.param)
    legacy = LegacyEstimator(PARAMS.nominal).run_variables(sim.frames)
    return run, sim, legacy.variables


def test_hip_backlash_within_one_count(calibrated):
    run, sim, v = calibrated
    end = int(np.flatnonzero(sim.frames["robot_mode"] == ROBOT_MODES["cal_encoders"])[-1])
    assert v["Calibrated"][end] == 1
    half = v["GBL_Hip_Backlash"][end]
    assert abs(half - TRUE_HALF_BACKLASH_COUNTS) < 1.0
    # The full backlash the two readings span, against the hidden motor-side angles.
    motor = sim.hidden["hip_motor_rad"]
    reading_1, reading_2 = run.phases[0], run.phases[1]
    span = (motor[reading_1.last_ms] - motor[reading_2.last_ms]) * HIP_COUNTS_PER_RAD
    assert span == pytest.approx(2 * TRUE_HALF_BACKLASH_COUNTS, abs=1e-9)
    assert abs(2 * half - span) < 2.0


def test_hip_counter_reinitialised_so_the_backlash_centre_reads_zero(calibrated):
    run, sim, v = calibrated
    reading_2, test_1, test_2 = run.phases[1], run.phases[2], run.phases[3]
    t2 = reading_2.last_ms
    routine = EncoderCalibration(PARAMS.nominal)
    frames = sim.frames
    for k in range(run.phases[0].first_ms - 1, t2 + 1):
        routine.step(frames["t_ms"][k], frames["hip_counts"][k], frames["ankle_inner_counts"][k],
                     frames["ankle_outer_counts"][k])
    counters = routine.firmware_counters(frames["hip_counts"][t2], frames["ankle_inner_counts"][t2],
                                         frames["ankle_outer_counts"][t2])
    assert counters[0] == -routine.result.hip_backlash_counts == -v["GBL_Hip_Backlash"][t2]
    # Test phases (Figure C-9): the motor swings across the backlash, the hip does not move;
    # the uncorrected angle jumps by the backlash, the corrected one stays at zero.
    for phase in (test_1, test_2):
        settled = slice(phase.first_ms + 100, phase.last_ms + 1)
        assert np.all(np.abs(v["CorrectedAngleEncoderHip"][settled]) * HIP_COUNTS_PER_RAD <= 1.5)
        assert np.all(np.abs(v["AngleEncoderHip"][settled]) * HIP_COUNTS_PER_RAD >= TRUE_HALF_BACKLASH_COUNTS - 1.5)
    # With no PWM the shaft side is unknown: the corrected angle is the uncorrected one.
    idle = sim.frames["hip_pwm"] == 0
    assert np.array_equal(v["CorrectedAngleEncoderHip"][idle], v["AngleEncoderHip"][idle])


def test_cable_stiffness_within_five_percent(calibrated):
    _, _, v = calibrated
    for leg, compliance in TRUE_COMPLIANCE.items():
        measured = v[f"AngleEncoderStiffness{leg}"][-1]
        assert measured == pytest.approx(compliance, rel=0.05)
        # Resolution: one count over a 0.95 N m step.
        assert measured == pytest.approx(compliance, abs=1.5 / PARAMS.nominal.ankle_encoder.counts_per_rad / 0.95)


def test_literal_stiffness_is_the_paper_five_percent_low():
    _, sim = calibration_frames(11)
    literal = LegacyParameters(calibration=EncoderCalibrationSchedule(literal_stiffness=True))
    v = LegacyEstimator(PARAMS.nominal, literal).run_variables(sim.frames).variables
    step_nm = 1.0 - 0.05
    for leg, compliance in TRUE_COMPLIANCE.items():
        assert v[f"AngleEncoderStiffness{leg}"][-1] == pytest.approx(step_nm * compliance, rel=0.02)


def test_second_run_corrects_the_cable_stretch():
    """Figure C-10: once the stiffness is known, a second run's high torque stretches the
    cables and moves the uncorrected ankle angle, while the corrected one stays put."""
    first = encoder_calibration_truth()
    second = encoder_calibration_truth()
    n = len(first.truth)
    truth = np.concatenate([first.truth, second.truth])
    truth["t_s"][n:] += n / 1000
    commands = np.concatenate([first.commands, second.commands])
    frames = SensorSuite(PARAMS).frames(truth, np.random.default_rng(21), commands)
    v = LegacyEstimator(PARAMS.nominal).run_variables(frames).variables
    reading_1, reading_2 = (n + p.last_ms for p in second.phases[:2])
    step_nm = 1.0 - 0.05
    ankle_res = 1.0 / PARAMS.nominal.ankle_encoder.counts_per_rad
    for leg, compliance in TRUE_COMPLIANCE.items():
        low = v[f"AngleEncoder{leg}"][reading_1]
        high = v[f"AngleEncoder{leg}"][reading_2]
        assert high - low == pytest.approx(step_nm * compliance, abs=2 * ankle_res)
        corrected_low = v[f"CorrectedAngleEncoder{leg}"][reading_1]
        corrected_high = v[f"CorrectedAngleEncoder{leg}"][reading_2]
        assert corrected_high - corrected_low == pytest.approx(0.0, abs=3 * ankle_res)
        # Corrected = Encoder - stiffness * torque, each tick (ReadSensors() runs before the
        # routine, so the measuring tick still uses the previous stiffness).
        expected = v[f"AngleEncoder{leg}"] - v[f"AngleEncoderStiffness{leg}"] * v[f"Torque{leg}"]
        ticks = np.r_[n:reading_2, reading_2 + 1:len(v)]
        np.testing.assert_array_equal(v[f"CorrectedAngleEncoder{leg}"][ticks], expected[ticks])


def test_state_machine_commands_match_the_calibration_truth():
    run = encoder_calibration_truth()
    routine = EncoderCalibration(PARAMS.nominal)
    cal = np.flatnonzero(run.commands["robot_mode"] == ROBOT_MODES["cal_encoders"])
    phases = []
    for k in cal:
        cmd = routine.step(int(round(run.truth["t_s"][k] * 1000)), 0, -25000, -25000)
        phases.append(cmd.phase)
        assert cmd.hip_pwm == run.commands["hip_pwm"][k]
        assert cmd.torque_inner_nm == run.commands["ankle_inner_torque_cmd_nm"][k]
        assert cmd.torque_outer_nm == run.commands["ankle_outer_torque_cmd_nm"][k]
    assert phases[0] == "start" and phases[-1] == "done"
    assert [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]] == list(PHASE_NAMES[1:])


def test_closed_loop_routine_recovers_backlash_and_stiffness():
    """Commands from the routine drive the simulated sensors one tick later (closed loop)."""
    run = encoder_calibration_truth()
    truth = run.truth.copy()
    stream = SensorSuite(PARAMS).stream(np.random.default_rng(5))
    routine = EncoderCalibration(PARAMS.nominal)
    command = np.zeros(1, dtype=COMMAND_DTYPE)[0]
    command["robot_mode"] = ROBOT_MODES["cal_encoders"]
    for k in range(len(truth)):
        truth["hip_torque_nm"][k] = command["hip_torque_cmd_nm"]
        truth["ankle_inner_torque_nm"][k] = command["ankle_inner_torque_cmd_nm"]
        truth["ankle_outer_torque_nm"][k] = command["ankle_outer_torque_cmd_nm"]
        frame = stream.step(truth[k], command)
        out = routine.step(frame["t_ms"], frame["hip_counts"], frame["ankle_inner_counts"],
                           frame["ankle_outer_counts"])
        command["hip_pwm"] = out.hip_pwm
        command["hip_torque_cmd_nm"] = out.hip_pwm / PARAMS.nominal.hip_drive.pwm_per_nm
        command["ankle_inner_torque_cmd_nm"] = out.torque_inner_nm
        command["ankle_outer_torque_cmd_nm"] = out.torque_outer_nm
        if out.phase == "done":
            break
    result = routine.result
    assert result.calibrated
    assert abs(result.hip_backlash_counts - TRUE_HALF_BACKLASH_COUNTS) < 1.0
    assert result.hip_half_backlash_rad == pytest.approx(0.5 * PARAMS.hardware.hip_encoder.backlash_rad,
                                                         abs=1.0 / HIP_COUNTS_PER_RAD)
    assert result.stiffness_inner_rad_per_nm == pytest.approx(TRUE_COMPLIANCE["Inner"], rel=0.05)
    assert result.stiffness_outer_rad_per_nm == pytest.approx(TRUE_COMPLIANCE["Outer"], rel=0.05)


# --------------------------------------------------------------------------------------------
# Automatic gyro calibration (C-3.3)
# --------------------------------------------------------------------------------------------

CAL_TICKS, STANDBY_TICKS = 1000, 100


def walk_frames(sensors: SensorSuiteParameters, seconds: float, seed: int):
    rest = rest_truth(CAL_TICKS / 1000)
    walk = walking_truth(seconds, seed)
    walk["t_s"] += CAL_TICKS / 1000
    frames = SensorSuite(sensors).frames(np.concatenate([rest, walk]), np.random.default_rng(seed))
    frames["robot_mode"] = ROBOT_MODES["walk"]
    frames["robot_mode"][:CAL_TICKS] = ROBOT_MODES["cal_gyros"]
    frames["robot_mode"][CAL_TICKS:CAL_TICKS + STANDBY_TICKS] = ROBOT_MODES["standby"]
    return frames


def nominal_gain(nominal) -> float:
    """Legacy GyroGain (+ as the leg moves back) of the nominal transduction, (rad/s)/code."""
    zero = nominal.gyro.zero_code
    return -float(gyro_codes_to_rate_rad_s(zero + 1.0, nominal.gyro, zero_code=zero))


def steps_to_converge(gains: np.ndarray, tolerance: float) -> int:
    """Heel-strikes after which the gain stays within ``tolerance`` of 1."""
    outside = np.flatnonzero(np.abs(gains - 1.0) > tolerance)
    return int(outside[-1] + 1) if len(outside) else 0


NO_GAIN_ERROR = replace(
    PARAMS,
    hardware=replace(PARAMS.hardware, gyro_outer=replace(PARAMS.hardware.gyro_outer, gain_error_std=0.0),
                     gyro_inner=replace(PARAMS.hardware.gyro_inner, gain_error_std=0.0)),
)


@pytest.mark.parametrize(("sensors", "max_steps"), [(SensorSuiteParameters.ideal(), 12), (NO_GAIN_ERROR, 12)],
                         ids=["ideal", "noisy"])
def test_auto_calibration_recovers_half_inner_gain(sensors, max_steps):
    """Figure C-13: from half its nominal value the inner gain is within 5 % in 12 steps."""
    frames = walk_frames(sensors, 20.0, seed=3)
    params = LegacyParameters(auto_gyro_calibration=True, gyro_gain_scale_inner=0.5)
    v = LegacyEstimator(sensors.nominal, params).run_variables(frames).variables
    resets = np.flatnonzero(v["GyroReset"] == 1)
    assert len(resets) >= 30
    gains = v["GyroGainInner"][resets] / nominal_gain(sensors.nominal)
    assert gains[0] == 0.5
    assert steps_to_converge(gains, 0.05) <= max_steps
    outer = v["GyroGainOuter"][resets] / nominal_gain(sensors.nominal)
    assert np.all(np.abs(outer - 1.0) < 0.05)


def test_auto_calibration_is_off_by_default():
    frames = walk_frames(SensorSuiteParameters.ideal(), 6.0, seed=3)
    v = LegacyEstimator(params=LegacyParameters(gyro_gain_scale_inner=0.5)).run_variables(frames).variables
    walking = slice(CAL_TICKS, None)
    assert np.all(v["GyroGainInner"][walking] == 0.5 * nominal_gain(PARAMS.nominal))
    assert np.all(v["OffsetGyroInner"][walking] == v["OffsetGyroInner"][CAL_TICKS - 1])
    # Half the gain halves the inner leg's integrated swing back over its stance: at the outer
    # heel-strike the integrated inner angle misses the kinematic one by half the step angle.
    outer_resets = np.flatnonzero((v["GyroReset"] == 1) & (v["StanceLeg"] == 0))[1:]
    miss = v["AngleGyroInner"][outer_resets] - v["AngleSwingLeg"][outer_resets]
    step_angle = np.abs(v["CorrectedAngleEncoderHip"][outer_resets])
    np.testing.assert_allclose(np.abs(miss), 0.5 * step_angle, rtol=0.1)


# --------------------------------------------------------------------------------------------
# The whole sequence with default sensors: encoder calibration, gyro calibration, walk
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def calibrated_walk():
    cal = encoder_calibration_truth()
    rest = rest_truth(CAL_TICKS / 1000)
    walk = walking_truth(12.0, 3)
    n0 = len(cal.truth)
    rest["t_s"] += n0 / 1000
    walk["t_s"] += (n0 + len(rest)) / 1000
    tail = np.concatenate([rest, walk])
    modes = np.full(len(tail), float(ROBOT_MODES["walk"]))
    modes[:CAL_TICKS] = ROBOT_MODES["cal_gyros"]
    modes[CAL_TICKS:CAL_TICKS + STANDBY_TICKS] = ROBOT_MODES["standby"]
    commands = np.concatenate([cal.commands, commands_from_truth(tail, PARAMS.nominal, robot_mode=modes)])
    truth = np.concatenate([cal.truth, tail])
    frames = SensorSuite(PARAMS).frames(truth, np.random.default_rng(3), commands)
    return truth, frames


def test_calibrated_walk_backlash_and_stretch_corrections(calibrated_walk):
    """Faithful defaults: AngleHip from the uncorrected encoder is off by half the backlash, and
    Eq. C-2 fed the uncorrected ankle angles (C-2.2.3) is biased by the stance cable's stretch;
    the corrections the calibration measured remove both."""
    truth, frames = calibrated_walk
    phi = truth["theta_inner"] - truth["theta_outer"]
    swing = -np.where(truth["stance"] == 1, truth["theta_outer"], truth["theta_inner"])
    faithful = LegacyEstimator(PARAMS.nominal).run_variables(frames)
    improved = LegacyEstimator(PARAMS.nominal, LegacyParameters(hip_angle_source="corrected",
                                                                reset_uses_corrected_ankles=True)).run_variables(frames)
    half_backlash = 0.5 * PARAMS.hardware.hip_encoder.backlash_rad
    results = {}
    for name, run in (("faithful", faithful), ("improved", improved)):
        v, est = run.variables, run.estimates
        resets = np.flatnonzero(v["GyroReset"] == 1)[1:]
        walking = slice(resets[0], None)
        phi_rms = np.sqrt(np.mean((est["phi"][walking] - phi[walking]) ** 2))
        reset_err = v["AngleSwingLeg"][resets] - swing[resets]
        results[name] = (phi_rms, reset_err)
    assert results["faithful"][0] == pytest.approx(half_backlash, rel=0.05)
    assert results["improved"][0] < 0.05 * half_backlash
    assert abs(np.mean(results["faithful"][1])) > 0.005
    assert np.sqrt(np.mean(results["improved"][1] ** 2)) < 0.002
