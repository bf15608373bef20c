"""Truth of the encoder calibration routine (C-3.1): phases, commands, PWM to torque."""

import numpy as np
import pytest

from ranger_est.errors import ParameterError
from ranger_est.records import ROBOT_MODES, TRUTH_DTYPE
from ranger_est.sim.encoder_calibration import (
    COMMAND_DTYPE,
    EncoderCalibrationParameters,
    HipMotor,
    encoder_calibration_schedule,
    encoder_calibration_truth,
)


def test_four_phases_of_500_ms_with_the_firmware_boundaries():
    phases = encoder_calibration_schedule()
    assert [p.name for p in phases] == ["reading_1", "reading_2", "test_1", "test_2"]
    # t0 = 500 ms; the measurement ticks t1, t2 keep the commands of the phase ending there,
    # t3 belongs to test 2, t4 ends the routine.
    assert [(p.first_ms, p.last_ms) for p in phases] == [(501, 1000), (1001, 1500), (1501, 1999), (2000, 2499)]
    assert [p.hip_pwm_counts for p in phases] == [75, -75, 75, -75]
    assert [p.ankle_torque_nm for p in phases] == [0.05, 1.0, 0.0, 0.0]


def test_commands_and_truth_per_tick():
    run = encoder_calibration_truth()
    truth, cmd = run.truth, run.commands
    assert truth.dtype == TRUTH_DTYPE and cmd.dtype == COMMAND_DTYPE
    assert len(truth) == 3000  # 500 ms standby, 2 s routine, 500 ms standby
    ms = np.rint(truth["t_s"] * 1000).astype(int)
    expect_pwm = np.select(
        [(ms > 500) & (ms <= 1000), (ms > 1000) & (ms <= 1500), (ms > 1500) & (ms < 2000), (ms >= 2000) & (ms < 2500)],
        [75.0, -75.0, 75.0, -75.0],
        0.0,
    )
    np.testing.assert_array_equal(cmd["hip_pwm"], expect_pwm)
    expect_ankle = np.select([(ms > 500) & (ms <= 1000), (ms > 1000) & (ms <= 1500)], [0.05, 1.0], 0.0)
    for name in ("outer", "inner"):
        np.testing.assert_array_equal(cmd[f"ankle_{name}_torque_cmd_nm"], expect_ankle)
        np.testing.assert_array_equal(truth[f"ankle_{name}_torque_nm"], expect_ankle)
    # Hip torque follows the PWM's sign, and the truth applies what is commanded.
    np.testing.assert_array_equal(np.sign(truth["hip_torque_nm"]), np.sign(expect_pwm))
    np.testing.assert_array_equal(truth["hip_torque_nm"], cmd["hip_torque_cmd_nm"])
    mode = np.where((ms >= 500) & (ms <= 2500), ROBOT_MODES["cal_encoders"], ROBOT_MODES["standby"])
    np.testing.assert_array_equal(cmd["robot_mode"], mode)
    # Nothing moves: legs parallel and upright, ankles at their stops, standing on the arcs.
    for name in TRUTH_DTYPE.names:
        if name.endswith(("_dot", "_ddot")) or name.startswith(("theta_", "psi_")):
            assert np.all(truth[name] == 0.0), name
    assert np.all(truth["hip_y"] == pytest.approx(1.02, abs=1e-12))
    assert np.all(truth["contact_outer"] == 1) and np.all(truth["contact_inner"] == 1)
    assert np.allclose(truth["load_outer_n"] + truth["load_inner_n"], (3.135 + 2.4015) * 9.81)


def test_stall_torque_from_the_motor_facts():
    motor = HipMotor()
    # 75 of 1000 counts at 24 V: 1.8 V, minus 0.7 V contact drop, over 1.3 Ohm; 0.018 N m/A,
    # gear 66, 10 % current-dependent friction.
    expected = 66 * 0.018 * (1.8 - 0.7) / 1.3 * 0.9
    assert motor.stall_torque_nm(75) == pytest.approx(expected, rel=1e-12)
    assert motor.stall_torque_nm(-75) == pytest.approx(-expected, rel=1e-12)
    assert motor.stall_torque_nm(20) == 0.0  # below the contact drop
    assert motor.stall_torque_nm(5000) == motor.stall_torque_nm(1000)  # full duty


def test_commands_match_the_sensor_suite_record():
    sensors = pytest.importorskip("ranger_est.sensors")
    assert COMMAND_DTYPE.names == sensors.COMMAND_DTYPE.names
    assert COMMAND_DTYPE == sensors.COMMAND_DTYPE


def test_tick_of_2_ms_and_bad_ticks():
    run = encoder_calibration_truth(dt_s=0.002)
    assert len(run.truth) == 1500
    assert run.commands["hip_pwm"][500] == 75.0  # t = 1000 ms: reading 1's measurement tick
    with pytest.raises(ParameterError, match="whole number of milliseconds"):
        encoder_calibration_truth(dt_s=0.0015)
    with pytest.raises(ParameterError, match="divide"):
        encoder_calibration_truth(dt_s=0.003)
    with pytest.raises(ParameterError, match="phase_ms"):
        EncoderCalibrationParameters(phase_ms=0)
