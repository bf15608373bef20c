"""The EKF on the balance truth: interface contracts (step == run, filterpy == compiled, linear
case == the linear Kalman filter), accuracy against the legacy estimator, bias convergence,
gating, missing readings, covariance health and NEES consistency over seeded Monte Carlo runs."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.stats import chi2

from ranger_est.control.lqr import PAPER_FINAL_DESIGN
from ranger_est.datasets import scenarios
from ranger_est.datasets.replay import estimator_context
from ranger_est.fusion import create, ekf_kernel, ekf_memory, ekf_models
from ranger_est.fusion import frontend as fe
from ranger_est.fusion.base import Estimates, EstimatorContext
from ranger_est.fusion.ekf import EKFParameters, ExtendedKalmanEstimator
from ranger_est.model.parameters import TABLE1_ROBOT
from ranger_est.model.truth_record import balance_truth, model_state
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import SensorSuite, SensorSuiteParameters
from ranger_est.sim import generate_balance_truth

ROBOT = PAPER_FINAL_DESIGN.plant(TABLE1_ROBOT)
SENSORS = SensorSuiteParameters()
CONTEXT = EstimatorContext(robot=ROBOT, sensors=SENSORS, mode="balance")
N_CAL = 1500  # 1.5 s held still in cal_gyros before balancing


def balance_case(seconds: float, seed: int, sensors: SensorSuiteParameters = SENSORS):
    """Truth (rest in the balance pose, then the balance truth), frames and the sensor run."""
    rest = balance_truth(ROBOT, np.arange(N_CAL) * 0.001, np.zeros((N_CAL, 4)), np.zeros((N_CAL, 4)),
                         np.zeros(N_CAL))
    bal = generate_balance_truth(seconds, np.random.default_rng(seed))
    bal["t_s"] += N_CAL * 0.001
    truth = np.concatenate([rest, bal])
    run = SensorSuite(sensors).simulate(truth, np.random.default_rng(seed + 1000))
    run.frames["robot_mode"] = ROBOT_MODES["balance"]
    run.frames["robot_mode"][:N_CAL] = ROBOT_MODES["cal_gyros"]
    return truth, run


@pytest.fixture(scope="module")
def case():
    truth, run = balance_case(20.0, 1)
    est = ExtendedKalmanEstimator(CONTEXT)
    return truth, run, est, est.run(run.frames)


def test_registered_and_options_validated():
    assert isinstance(create("ekf", CONTEXT), ExtendedKalmanEstimator)
    with pytest.raises(ValueError, match="unknown EKF option"):
        create("ekf", EstimatorContext(ROBOT, SENSORS, options={"gate": 3.0}))
    with pytest.raises(ValueError, match="backend"):
        EKFParameters(backend="cuda")
    with pytest.raises(ValueError, match="gate_threshold"):
        EKFParameters(gate_threshold=0.0)
    est = create("ekf", EstimatorContext(ROBOT, SENSORS, mode="walking", options={"gate_threshold": 9.0}))
    assert est.process_model == "kinematic" and est.params.gate_threshold == 9.0


def test_step_equals_run_bit_for_bit(case):
    _, run, _, _ = case
    frames = run.frames[:4000]  # calibration, initialization, balance
    est = ExtendedKalmanEstimator(CONTEXT)
    batch = est.run(frames)
    est.reset()
    stepped = Estimates.from_steps([est.step(f) for f in frames])
    for name in batch.records.dtype.names:
        assert np.array_equal(batch[name], stepped[name], equal_nan=True), name
    assert np.array_equal(batch.covariance, stepped.covariance)


def test_filterpy_backend_equals_compiled_path(case):
    _, run, _, compiled = case
    n = 2500
    ref = ExtendedKalmanEstimator(CONTEXT, EKFParameters(backend="filterpy")).run(run.frames[:n])
    np.testing.assert_allclose(ref.states, compiled.states[:n], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ref.covariance, compiled.covariance[:n], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ref["gated"], compiled["gated"][:n])
    assert np.all(ref["reset_applied"][:n] == compiled["reset_applied"][:n])


def test_linear_case_equals_the_linear_kalman_filter(case):
    # Kinematic model, gyros and hip encoder only, gyro scales held at zero: a linear model, on
    # which the EKF must be the linear Kalman filter (filterpy.kalman.KalmanFilter with F, Q, H,
    # R built here).
    _, run, _, _ = case
    frames = run.frames[N_CAL:N_CAL + 1500].copy()
    frames["robot_mode"] = np.nan
    params = EKFParameters(process_model="kinematic", use_accel_z=False, gate_threshold=1e12,
                           gyro_scale_std=0.0, gyro_scale_walk_rts=0.0)
    est = ExtendedKalmanEstimator(CONTEXT, params)
    out = est.run(frames)
    Z = fe.FrontEnd(SENSORS).convert(frames)
    n_x = ekf_models.N_STATE
    x0, P0 = np.zeros(n_x), np.zeros((n_x, n_x))
    ekf_kernel.initialize(Z[0], np.zeros(fe.N_CALIBRATION), est.settings, est.noise, x0, P0)
    kf = KalmanFilter(dim_x=n_x, dim_z=3)
    kf.x, kf.P = x0.copy(), P0.copy()
    r = np.diag([est.settings[ekf_memory.CFG_R_GYRO_OUTER], est.settings[ekf_memory.CFG_R_GYRO_INNER],
                 est.settings[ekf_memory.CFG_R_HIP]])
    dt = SENSORS.nominal.dt_s
    M = ekf_models
    a = np.exp(-dt * 2 * np.pi * params.disturbance_torque_bandwidth_hz)
    a_hip = np.exp(-dt * 2 * np.pi * params.hip_torque_error_bandwidth_hz)
    F = np.eye(n_x)
    F[M.X_THETA, M.X_THETA_DOT] = F[M.X_PHI, M.X_PHI_DOT] = dt
    F[M.X_TORQUE, M.X_TORQUE] = a
    F[M.X_HIP_TORQUE, M.X_HIP_TORQUE] = a_hip
    Q = np.zeros((n_x, n_x))
    ekf_models.process_noise(dt, ekf_models.KINEMATIC, est.noise, Q, est.noise[ekf_models.Q_HIP_VAR])
    states = []
    side, side_age = 0.0, 0.0
    for k, z in enumerate(Z):
        if k:
            kf.predict(F=F, Q=Q)
        s = np.sign(z[fe.M_TORQUE])
        # The hip row's play allowance: no torque, or within the crossing time of a side change.
        tick = dt if k == 0 else z[fe.M_T] - Z[k - 1, fe.M_T]  # the kernel's clock
        side_age = 0.0 if s != side else side_age + tick
        side = s
        H = np.zeros((3, n_x))
        H[0, [M.X_THETA_DOT, M.X_BIAS_OUTER]] = 1.0
        H[1, [M.X_THETA_DOT, M.X_PHI_DOT, M.X_BIAS_INNER]] = 1.0
        H[2, M.X_PHI], H[2, M.X_BACKLASH] = 1.0, s
        rk = r.copy()
        if s == 0.0 or side_age < params.backlash_crossing_s:  # the gears float in their play
            rk[2, 2] += est.settings[ekf_memory.CFG_R_HIP_PLAY]
        kf.update(np.array([z[fe.M_GYRO_OUTER], z[fe.M_GYRO_INNER], z[fe.M_HIP]]), R=rk, H=H)
        states.append(kf.x[:4].copy())
    np.testing.assert_allclose(out.states, np.array(states), rtol=0, atol=1e-10)


def test_balance_accuracy_beats_legacy(case):
    truth, run, _, est = case
    x = model_state(truth)
    legacy = create("legacy", CONTEXT).run(run.frames)
    window = slice(N_CAL + 9000, N_CAL + 10000)  # the second before 10 s of balancing
    ekf_err = np.mean(np.abs(est["theta"] - x[:, 0])[N_CAL + 10000:])
    legacy_err = np.mean(np.abs(legacy["theta"] - x[:, 0])[window])
    assert ekf_err <= 0.002
    assert np.mean(np.abs(est["theta"] - x[:, 0])[window]) <= 0.002
    # The paper's estimator is about 0.02 rad off at 10 s (Section 7); ours is 10x better.
    assert legacy_err > 0.01 and ekf_err < legacy_err / 10


def test_balance_ten_minutes_no_growth():
    truth, run = balance_case(600.0, 7)
    x = model_state(truth)
    est = ExtendedKalmanEstimator(CONTEXT).run(run.frames)
    err = np.abs(est["theta"] - x[:, 0])
    start = N_CAL + 10000
    assert np.mean(err[start:]) <= 0.002
    minute_means = [np.mean(err[k:k + 60000]) for k in range(start, len(err) - 59999, 60000)]
    assert max(minute_means) <= 0.002 and minute_means[-1] <= 0.002
    legacy = create("legacy", CONTEXT).run(run.frames)
    lerr = np.abs(legacy["theta"] - x[:, 0])
    assert np.mean(lerr[-60000:]) > 5 * np.mean(lerr[start - 1000:start])


def test_balance_dataset_accuracy_at_10_s_and_10_minutes():
    # The benchmark's figure (benchmarks/bench_complementary.py, balance_figures): |delta theta|
    # of the EKF with its defaults on the standard `balance` dataset (`ranger-est dataset generate
    # balance`, 10 minutes), at 10 s and at the end, averaged over its seeds 0-9. The bound is the
    # issue's: 5e-4 rad at both (measured: 2.9e-4 and 3.6e-4 rad, every seed's ten-minute mean
    # at most 4.1e-4; without the hip torque error state, hip_torque_error_std_nm = 0, 2.5e-4 and
    # 3.0e-4 as before it: the state's price offline, docs/closed_loop.md).
    at_10_s, at_end, after_10_s = [], [], []
    for seed in range(10):
        ds = scenarios.generate("balance", seed, 600.0)
        context = estimator_context(ds.metadata)
        err = np.abs(create("ekf", context).run(ds.frames)["theta"] - ds.truth["theta_outer"])
        at_10_s.append(err[10000])
        at_end.append(err[-1])
        after_10_s.append(np.mean(err[10000:]))
    assert len(err) == 600001
    assert np.mean(at_10_s) <= 5e-4 and np.mean(at_end) <= 5e-4
    assert max(after_10_s) <= 5e-4  # every seed, on average over its ten minutes


def test_gyro_biases_converge_to_the_simulated_ones(case):
    _, run, est_obj, est = case
    P = est_obj.state_covariance
    for name, idx in (("gyro_bias_outer_rad_s", ekf_models.X_BIAS_OUTER),
                      ("gyro_bias_inner_rad_s", ekf_models.X_BIAS_INNER)):
        err = est[name][-1] - run.hidden[name][-1]  # estimate and truth share the name
        sd = np.sqrt(P[idx, idx])
        assert abs(err) <= 4.0 * sd
        # ... and far inside the turn-on spread the calibration started from.
        assert abs(err) < 0.25 * SENSORS.hardware.gyro_outer.turn_on_offset_std_rad_s
    # Without the at-rest calibration the filter finds the turn-on offsets by itself.
    frames = run.frames.copy()
    frames["robot_mode"] = ROBOT_MODES["balance"]
    e = ExtendedKalmanEstimator(CONTEXT)
    out = e.run(frames)
    err = out["gyro_bias_outer_rad_s"][-1] - run.hidden["gyro_bias_outer_rad_s"][-1]
    assert abs(err) <= 4.0 * np.sqrt(e.state_covariance[ekf_models.X_BIAS_OUTER, ekf_models.X_BIAS_OUTER])


def _with_gyro_offset(frames, k, codes):
    out = frames.copy()
    out["gyro_outer_adc"][k] += codes
    return out


def test_spike_above_the_gate_is_rejected_and_counted(case):
    _, run, _, base = case
    k = N_CAL + 8000
    spiked = ExtendedKalmanEstimator(CONTEXT).run(_with_gyro_offset(run.frames, k, 300.0))  # 0.5 rad/s
    missing = run.frames.copy()
    missing["gyro_outer_adc"][k] = np.nan
    dropped = ExtendedKalmanEstimator(CONTEXT).run(missing)
    assert spiked["gated"][k] == 1 and base["gated"][k] == 0
    assert spiked["input_missing"][k] == 0 and dropped["input_missing"][k] == 1
    # A gated reading is exactly a skipped one: same estimate from then on.
    np.testing.assert_array_equal(spiked.states, dropped.states)
    np.testing.assert_array_equal(spiked.covariance, dropped.covariance)


def test_spike_below_the_gate_moves_the_estimate_at_most_as_the_gate_allows(case):
    _, run, est_obj, base = case
    k = N_CAL + 8000
    gate = est_obj.params.gate_threshold
    r_gyro = est_obj.settings[ekf_memory.CFG_R_GYRO_OUTER]
    codes_per_rad_s = SENSORS.nominal.gyro.codes_per_rad_s
    # Largest spike that passes: innovation sqrt(gate S) with S about r + P_theta_dot.
    s = r_gyro + base.covariance[k - 1, 1, 1]
    codes = np.floor(0.9 * np.sqrt(gate * s) * codes_per_rad_s)
    spiked = ExtendedKalmanEstimator(CONTEXT).run(_with_gyro_offset(run.frames, k, codes))
    assert spiked["gated"][k] == 0
    moved = np.abs(spiked.states[k] - base.states[k])
    assert moved[1] > 0.0
    # An accepted row moves state i by |K_i nu| <= sigma_i sqrt(nu^2 / S) <= sigma_i sqrt(gate)
    # (Cauchy-Schwarz on the prior); the prior spread is the last posterior plus one tick of Q.
    prior_sd = np.sqrt(np.diagonal(base.covariance[k - 1]) * 1.05)
    assert np.all(moved <= np.sqrt(gate) * prior_sd)


def test_missing_readings_are_skipped_flagged_and_the_filter_keeps_predicting(case):
    truth, run, _, base = case
    frames = run.frames.copy()
    gap = slice(N_CAL + 12000, N_CAL + 12500)
    frames["gyro_inner_adc"][gap] = np.nan
    frames["hip_torque_cmd_nm"][N_CAL + 13000] = np.nan
    frames["hip_pwm"][N_CAL + 13000] = np.nan
    out = ExtendedKalmanEstimator(CONTEXT).run(frames)
    flagged = np.flatnonzero(out["input_missing"])
    expected = np.r_[np.arange(gap.start, gap.stop), N_CAL + 13000]
    np.testing.assert_array_equal(flagged, expected)
    assert np.all(np.isfinite(out.states))
    x = model_state(truth)
    assert np.mean(np.abs(out["theta"] - x[:, 0])[gap]) <= 0.002
    assert np.array_equal(out.states[: gap.start], base.states[: gap.start])


def test_covariance_stays_symmetric_positive_definite(case):
    _, _, _, est = case
    cov = est.covariance
    assert np.array_equal(cov, np.swapaxes(cov, 1, 2))
    assert np.min(np.linalg.eigvalsh(cov[::50])) > 0.0


def test_estimate_fields_filled(case):
    _, _, _, est = case
    for name in est.records.dtype.names:
        if est.records.dtype[name].kind == "f":
            assert np.all(np.isfinite(est[name])), name
    assert np.all(est["stance"] == 0)
    np.testing.assert_array_equal(est["stance_leg_angle"], est["theta"])
    np.testing.assert_allclose(est["swing_leg_angle"], est["theta"] + est["phi"], rtol=0, atol=1e-15)
    # The release from the calibration hold goes on from the held state: no reset anywhere.
    assert est["reset_applied"].sum() == 0


def test_nees_within_the_95_percent_band_over_monte_carlo_runs():
    # Normalised estimation error squared of [theta, theta_dot, phi, phi_dot] (4 dof) at one
    # sample per second, averaged over N seeded runs. Under a consistent filter N * mean is
    # chi-square(4 N): the two-sided 95 % band below. With 20 sample times, about one falls
    # outside by chance; more than 4 would happen with probability < 0.3 %. Sampled from 30 s on,
    # after the hip torque error's spread has adapted to this drive, which delivers its command
    # (ten adaptation time constants), and without the backlash-crossing allowance: the balance
    # scenario's gears switch sides at once, so the allowance only makes the filter cautious
    # (checked below: then never over-confident).
    n_runs, seconds = 8, 50.0
    times = np.arange(N_CAL + 30000, N_CAL + int(seconds * 1000), 1000)
    nees = np.zeros((n_runs, len(times)))
    cautious = np.zeros_like(nees)
    for i in range(n_runs):
        truth, run = balance_case(seconds, 100 + i)
        for target, params in ((nees, EKFParameters(backlash_crossing_s=0.0)), (cautious, EKFParameters())):
            out = ExtendedKalmanEstimator(CONTEXT, params).run(run.frames)
            err = (out.states - model_state(truth))[times]
            target[i] = np.einsum("ki,kij,kj->k", err, np.linalg.inv(out.covariance[times]), err)
    mean = nees.mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], 4 * n_runs) / n_runs
    assert np.sum((mean < lo) | (mean > hi)) <= 4
    overall_lo, overall_hi = chi2.ppf([0.025, 0.975], 4 * nees.size) / nees.size
    # The overall mean over correlated samples: a band three times wider than the iid one.
    assert overall_lo - 2 * (4 - overall_lo) <= nees.mean() <= overall_hi + 2 * (overall_hi - 4)
    assert cautious.mean() <= nees.mean() and np.sum(cautious.mean(axis=0) > hi) <= 1
