"""Closed loop: fused == plain, an independent ZOH + delay reference, the Section 5 procedure."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ranger_est.control import PAPER_FINAL_DESIGN, designs
from ranger_est.errors import ParameterError
from ranger_est.loop.actuator import ActuatorParameters
from ranger_est.loop.config import ClosedLoopConfig, HandlingProcedure, TrialSeeds
from ranger_est.loop.engines import run_trial
from ranger_est.loop.spectra import dominant_frequency_hz
from ranger_est.model import RobotParameters, state_derivative
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import SensorSuiteParameters

SHORT = ClosedLoopConfig(balance_s=0.6, procedure=HandlingProcedure(calibration_s=0.3))


def _registered(name):
    from ranger_est.fusion import available

    return name in available()


@pytest.mark.parametrize(
    ("estimator", "controller", "engine"),
    [("truth", "lqr", "fused"), ("legacy", "lqr", "fused"), ("ekf", "robust", "fused"),
     ("legacy", "lqg", "fused"), ("complementary", "lqr", "fused"),
     ("truth", "lqr-relaxed", "compiled"), ("legacy", "lqr", "compiled"),
     ("ekf", "lqr", "compiled"), ("complementary", "robust", "compiled"), ("ekf", "lqg", "compiled"),
     ("legacy", "robust", "compiled"), ("truth", "lqg", "compiled"), ("legacy", "standby", "compiled")],
)
def test_fast_engines_equal_the_plain_engine(estimator, controller, engine):
    if not _registered(estimator):
        pytest.skip(f"estimator {estimator} not registered")
    plain = run_trial(SHORT, estimator, controller, seed=3, engine="plain", record=True)
    fused = run_trial(SHORT, estimator, controller, seed=3, engine=engine, record=True)
    p, f = plain.series, fused.series
    assert p.frames.tobytes() == f.frames.tobytes()
    np.testing.assert_array_equal(p.command_nm, f.command_nm)
    assert p.estimates.tobytes() == f.estimates.tobytes()
    for name in p.truth.dtype.names:
        np.testing.assert_allclose(p.truth[name], f.truth[name], rtol=1e-15, atol=1e-15)
    assert plain.summary() == pytest.approx(fused.summary(), nan_ok=True)


def test_truth_oracle_loop_equals_zoh_delay_reference_by_solve_ivp():
    """Ideal sensors and actuator, the oracle: the loop is Eqs. 1-2 with T_k = -K x_{k-1} held.

    Reference: solve_ivp (DOP853) tick by tick with the torque held, computed independently.
    """
    sensors = SensorSuiteParameters.ideal()
    config = ClosedLoopConfig(
        sensors=sensors, actuator=ActuatorParameters.ideal(), balance_s=1.0,
        procedure=HandlingProcedure(calibration_s=0.01, hold_theta_std_rad=0.02,
                                    hold_phi_std_rad=0.0),
    )
    result = run_trial(config, "truth", "lqr", seed=11, record=True)
    s = result.series
    robot = RobotParameters().with_foot_mass(0.2)
    K = PAPER_FINAL_DESIGN.gain(RobotParameters())
    seeds = TrialSeeds.draw(11, 0, config.procedure)
    x = np.array([seeds.hold_theta_rad, 0.0, seeds.hold_phi_rad, 0.0])
    dt, n_cal = config.dt_s, s.release_tick
    previous = 0.0  # command computed at the tick before (one tick of delay)
    states = []
    for _ in range(n_cal, len(s.truth)):
        states.append(x.copy())
        applied = previous
        previous = float(np.clip(-K @ x, -5.0, 5.0))
        sol = solve_ivp(lambda t, y, T=applied: state_derivative(robot, y, T), (0.0, dt), x,
                        method="DOP853", rtol=1e-12, atol=1e-14)
        x = sol.y[:, -1]
    states = np.array(states)
    got = np.stack([s.truth["theta_outer"], s.truth["theta_outer_dot"],
                    s.truth["theta_inner"] - s.truth["theta_outer"],
                    s.truth["theta_inner_dot"] - s.truth["theta_outer_dot"]], axis=1)[n_cal:]
    np.testing.assert_allclose(got, states, rtol=0, atol=1e-10)
    np.testing.assert_allclose(s.applied_nm[n_cal + 1:], np.clip(-states[:-1] @ K, -5, 5), atol=1e-9)


def test_procedure_hold_then_balance_mode():
    result = run_trial(SHORT, "truth", "lqr", seed=5, record=True)
    s = result.series
    n_cal = s.release_tick
    assert n_cal == 300
    modes = s.frames["robot_mode"]
    assert np.all(modes[:n_cal] == ROBOT_MODES["cal_gyros"])
    assert np.all(modes[n_cal:] == ROBOT_MODES["balance"])
    seeds = TrialSeeds.draw(5, 0, SHORT.procedure)
    np.testing.assert_array_equal(s.truth["theta_outer"][: n_cal + 1], seeds.hold_theta_rad)
    np.testing.assert_array_equal(s.truth["theta_outer_dot"][: n_cal + 1], 0.0)
    np.testing.assert_array_equal(s.applied_nm[: n_cal + 1], 0.0)
    # The first command acts one tick after it is computed.
    assert s.applied_nm[n_cal + 1] == s.command_nm[n_cal] != 0.0
    np.testing.assert_array_equal(s.frames["hip_torque_cmd_nm"], s.applied_nm)


def test_common_random_numbers_across_controllers():
    a = run_trial(SHORT, "legacy", "lqr", seed=9, trial=4, record=True).series
    b = run_trial(SHORT, "legacy", "robust", seed=9, trial=4, record=True).series
    n_cal = a.release_tick
    assert a.frames[: n_cal + 1].tobytes() == b.frames[: n_cal + 1].tobytes()
    c = run_trial(SHORT, "legacy", "lqr", seed=9, trial=5, record=True).series
    assert a.frames[:n_cal].tobytes() != c.frames[:n_cal].tobytes()


def test_same_seed_same_bytes():
    a = run_trial(SHORT, "ekf", "lqr", seed=2, record=True)
    b = run_trial(SHORT, "ekf", "lqr", seed=2, record=True)
    assert a.series.frames.tobytes() == b.series.frames.tobytes()
    assert a.summary() == pytest.approx(b.summary(), nan_ok=True)


def test_standby_falls_and_the_leash_slows_the_fall():
    """Section 6, balance standby: released, the passive robot falls; on the leash, slower."""
    config = replace(SHORT, balance_s=10.0)
    free = run_trial(config, "truth", "standby", seed=1)
    leash = run_trial(replace(config, procedure=replace(config.procedure, release="leash")),
                      "truth", "standby", seed=1)
    assert not free.balanced and not leash.balanced
    assert leash.fall_time_s > 1.5 * free.fall_time_s


def test_backlash_must_match_the_sensor_suite():
    with pytest.raises(ParameterError, match="backlash"):
        ClosedLoopConfig(actuator=ActuatorParameters(backlash_rad=0.0))
    sensors = SensorSuiteParameters.ideal()
    config = ClosedLoopConfig().with_sensors(sensors)
    assert config.actuator.backlash_rad == 0.0
    with pytest.raises(ParameterError, match="hip_encoder"):
        ClosedLoopConfig(hip_encoder="wrist")


def test_hip_encoder_reads_the_actuators_motor_shaft():
    """The hip encoder counts phi + mesh side (motor) or phi (joint encoder), tick for tick."""
    from ranger_est.sensors.encoder import counts_to_rad

    nominal = SHORT.sensors.nominal.hip_encoder
    quantum = 1.5 / nominal.counts_per_rad  # one count plus the edge errors
    for site in ("motor", "joint"):
        s = run_trial(replace(SHORT, hip_encoder=site), "truth", "lqr", seed=4, record=True).series
        phi = s.truth["theta_inner"] - s.truth["theta_outer"]
        read = counts_to_rad(s.frames["hip_counts"], nominal)
        expected = phi + (s.gap_rad if site == "motor" else 0.0)
        assert np.max(np.abs(read - expected)) < quantum
    assert np.ptp(s.gap_rad) > 0.5 * SHORT.actuator.backlash_rad  # the gears did cross


def test_unknown_names_are_reported():
    with pytest.raises(ValueError, match="unknown controller 'nope'"):
        run_trial(SHORT, "truth", "nope", seed=0)
    with pytest.raises(ValueError, match="unknown estimator"):
        run_trial(SHORT, "nope", "lqr", seed=0)
    with pytest.raises(ValueError, match="engine"):
        run_trial(SHORT, "truth", "lqr", seed=0, engine="fast")


def test_dominant_frequency_of_a_sine():
    t = np.arange(0, 4.0, 1e-3)
    assert dominant_frequency_hz(np.sin(2 * np.pi * 12.5 * t) + 0.3, 1e-3) == pytest.approx(12.5, abs=0.25)
    assert math.isnan(dominant_frequency_hz(np.ones(100), 1e-3))


def test_relaxed_theta_dot_gain_destabilizes_the_linear_loop():
    """Section 6: relaxing the theta_dot gain leaves the linearized loop unstable."""
    from ranger_est.model import linearize

    p = RobotParameters()
    A, B = linearize(PAPER_FINAL_DESIGN.plant(p))
    full = np.linalg.eigvals(A - np.outer(B, PAPER_FINAL_DESIGN.gain(p)))
    relaxed = np.linalg.eigvals(A - np.outer(B, designs.relaxed_gain(PAPER_FINAL_DESIGN, p)))
    assert full.real.max() < 0 < relaxed.real.max()


def test_balance_closed_loop_scenario_replays(tmp_path):
    """The registered scenario is a closed-loop trial whose log replays through ranger-est replay."""
    from ranger_est.cli.main import main
    from ranger_est.datasets.dataset import write_dataset
    from ranger_est.datasets.scenarios import available, generate

    assert "balance-closed-loop" in available()
    data = generate("balance-closed-loop", 2, 1.0)
    again = generate("balance-closed-loop", 2, 1.0)
    assert data.frames.tobytes() == again.frames.tobytes()
    assert len(data.frames) == 1001 and data.metadata.scenario == "balance-closed-loop"
    modes = data.frames["robot_mode"]
    assert modes[0] == ROBOT_MODES["cal_gyros"] and modes[-1] == ROBOT_MODES["balance"]
    assert np.any(data.frames["hip_torque_cmd_nm"] != 0.0)
    log = tmp_path / "cl.mcap"
    write_dataset(log, data)
    assert main(["replay", str(log), "--estimators", "truth,legacy", "--out", str(tmp_path / "r.mcap"),
                 "--json"]) == 0


def test_model_error_perturbs_the_plant_per_trial_not_the_model():
    from ranger_est.loop.config import ModelError

    config = replace(SHORT, model_error=ModelError(mass_fraction=0.1, com_offset_m=0.01))
    plants = [config.trial_plant(TrialSeeds.draw(1, t, config.procedure)) for t in range(40)]
    base = RobotParameters()
    ratio_a = np.array([p.m_a for p in plants]) / base.m_a
    assert np.all(np.abs(ratio_a - 1.0) <= 0.1) and np.ptp(ratio_a) > 0.1
    foot = RobotParameters().with_foot_mass(0.2)
    assert all(abs(p.a - base.a) <= 0.01 for p in plants)
    assert config.nominal_plant == foot
    # Same draws whatever the pair (common random numbers), none without a model error.
    assert SHORT.trial_plant(TrialSeeds.draw(1, 3, SHORT.procedure)) == foot
    a = run_trial(config, "truth", "lqr", seed=1, trial=3, record=True).series
    b = run_trial(config, "truth", "robust", seed=1, trial=3, record=True).series
    n = a.release_tick
    assert a.truth[: n + 1].tobytes() == b.truth[: n + 1].tobytes()
    # The truth's foot load is the perturbed robot's weight.
    plant = config.trial_plant(TrialSeeds.draw(1, 3, config.procedure))
    assert a.truth["load_outer_n"][0] == pytest.approx(plant.total_mass * plant.g)


def test_scaled_gyros_scale_noise_and_walk_only():
    from ranger_est.loop.monte_carlo import scaled_gyros

    sensors = SensorSuiteParameters()
    scaled = scaled_gyros(sensors, 0.1, 0.0)
    g0, g1 = sensors.hardware.gyro_outer, scaled.hardware.gyro_outer
    assert g1.noise_density_rad_s_rthz == pytest.approx(0.1 * g0.noise_density_rad_s_rthz)
    assert g1.bias_random_walk_rad_s_rts == 0.0
    assert g1.turn_on_offset_std_rad_s == g0.turn_on_offset_std_rad_s
    assert scaled.hardware.gyro_inner.noise_density_rad_s_rthz == pytest.approx(
        0.1 * sensors.hardware.gyro_inner.noise_density_rad_s_rthz)


def test_relaxed_gain_oscillation_grows_at_the_linear_rate_in_the_loop():
    """Section 6 in the loop (oracle, ideal sensors and actuator): a small lean oscillates and
    grows at the real part of the relaxed design's eigenvalue (0.185 1/s), within 3 %."""
    from scipy.signal import find_peaks

    from ranger_est.model import linearize

    config = ClosedLoopConfig(
        balance_s=12.0, sensors=SensorSuiteParameters.ideal(), actuator=ActuatorParameters.ideal(),
        procedure=HandlingProcedure(calibration_s=0.01, hold_theta_std_rad=0.001, hold_phi_std_rad=0.0))
    s = run_trial(config, "truth", "lqr-relaxed", seed=3, record=True).series
    p = RobotParameters()
    A, B = linearize(PAPER_FINAL_DESIGN.plant(p))
    rate = np.linalg.eigvals(A - np.outer(B, designs.relaxed_gain(PAPER_FINAL_DESIGN, p))).real.max()
    theta = np.abs(s.truth["theta_outer"][s.release_tick:])
    t = np.arange(theta.size) * config.dt_s
    peaks, _ = find_peaks(theta)
    keep = (t[peaks] > 3.0) & (t[peaks] < 10.0)
    growth = np.polyfit(t[peaks][keep], np.log(theta[peaks][keep]), 1)[0]
    assert growth == pytest.approx(rate, rel=0.03)


def test_paper_result_legacy_estimate_falls_within_seconds_and_shakes():
    """Section 6 reproduced: the final LQR on the legacy (Table 2) estimate falls within seconds
    of the release (every one of 8 trials, median under 20 s; docs/closed_loop.md: 0 of 50
    balanced, median 10.4 s), and its torque carries far more high-frequency content than the
    same controller on the true state."""
    from ranger_est.loop.monte_carlo import run_study, summarize

    config = replace(ClosedLoopConfig(), balance_s=30.0)
    results = run_study(config, [("legacy", "lqr"), ("truth", "lqr")], seed=21, trials=8, workers=1)
    legacy, oracle = summarize(results[("legacy", "lqr")]), summarize(results[("truth", "lqr")])
    assert legacy.balanced_fraction == 0.0 and legacy.median_time_to_fall_s < 20.0
    assert oracle.balanced_fraction == 1.0
    assert legacy.torque_hf_rms_nm > 5.0 * oracle.torque_hf_rms_nm


def test_fused_estimator_balances_where_the_legacy_one_falls():
    """The fix: the complementary filter in the loop keeps the robot up on the same trials."""
    from ranger_est.loop.monte_carlo import run_study, summarize

    if not _registered("complementary"):
        pytest.skip("complementary filter not registered")
    config = replace(ClosedLoopConfig(), balance_s=20.0)
    results = run_study(config, [("complementary", "robust"), ("complementary", "lqr")], seed=21,
                        trials=4, workers=1)
    for trials in results.values():
        assert summarize(trials).balanced_fraction == 1.0
