"""Complementary filter: loop gains against the pole placement they claim, the compiled
double-stance solver against the model's, step == run, walking against the legacy estimator,
balance with and without an absolute reference, bias convergence to the simulated biases,
NaN handling, gating, the contact rule of C-4 and the parameter record."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
import scipy.signal

from ranger_est.control.lqr import PAPER_FINAL_DESIGN
from ranger_est.errors import ParameterError
from ranger_est.fusion import create
from ranger_est.fusion.base import EstimatorContext
from ranger_est.fusion.complementary import (
    ComplementaryFilter,
    ComplementaryParameters,
    error_budget,
    pi_gains,
)
from ranger_est.fusion.legacy import LegacyEstimator
from ranger_est.model.double_stance import solve_double_stance_resting, solve_outer_resting
from ranger_est.model.feet import WalkerGeometry
from ranger_est.model.parameters import RobotParameters
from ranger_est.model.truth_record import balance_truth
from ranger_est.records import ROBOT_MODES, empty_frames
from ranger_est.sensors import SensorSuite, SensorSuiteParameters
from ranger_est.sensors.gyro import gyro_codes_to_rate_rad_s
from ranger_est.sim.balance_truth import generate_balance_truth
from ranger_est.sim.gait import GaitParameters, walking_truth
from ranger_est.sim.rest import rest_truth

DT = 0.001
BALANCE_ROBOT = PAPER_FINAL_DESIGN.plant(RobotParameters())


def _joined(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    out = np.concatenate([first, second])
    out["t_s"] = np.arange(len(out)) * DT
    return out


def _walking(seconds, seed, sensors=None, gait=None, cal_s=1.5):
    """Calibration pose (cal_gyros) then a walk; frames with robot_mode set, hidden truth."""
    rng = np.random.default_rng(seed)
    rest = rest_truth(cal_s, dt_s=DT)
    truth = _joined(rest, walking_truth(seconds, rng, dt_s=DT, gait=gait or GaitParameters()))
    run = SensorSuite(sensors or SensorSuiteParameters()).simulate(truth, rng)
    run.frames["robot_mode"] = ROBOT_MODES["walk"]
    run.frames["robot_mode"][: len(rest)] = ROBOT_MODES["cal_gyros"]
    return truth, run, len(rest)


def _balance(seconds, seed, sensors=None, cal_s=1.5):
    """Held upright on the outer feet (cal_gyros), then the balance scenario's motion."""
    rng = np.random.default_rng(seed)
    n = int(round(cal_s / DT))
    rest = balance_truth(BALANCE_ROBOT, np.arange(n) * DT, np.zeros((n, 4)), np.zeros((n, 4)), np.zeros(n))
    truth = _joined(rest, generate_balance_truth(seconds, rng, dt_s=DT))
    run = SensorSuite(sensors or SensorSuiteParameters()).simulate(truth, rng)
    run.frames["robot_mode"] = ROBOT_MODES["balance"]
    run.frames["robot_mode"][:n] = ROBOT_MODES["cal_gyros"]
    return truth, run, n


@pytest.fixture(scope="module")
def walk():
    return _walking(120.0, 3)


@pytest.fixture(scope="module")
def walk_filter(walk):
    _, run, _ = walk
    cf = ComplementaryFilter(SensorSuiteParameters(), mode="walking")
    return cf, cf.run(run.frames)


@pytest.fixture(scope="module")
def walk_estimates(walk_filter):
    return walk_filter[1]


@pytest.fixture(scope="module")
def balance():
    return _balance(60.0, 5)


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


# ---------------------------------------------------------------------------------------------
# Loop gains and the error budget
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("zeta", [0.4, 1.0 / math.sqrt(2.0), 1.0, 3.0])
@pytest.mark.parametrize("interval_s", [0.001, 0.6])
def test_pi_gains_place_the_discrete_poles(zeta, interval_s):
    omega = 2.0 * math.pi * 0.3
    k_theta, k_bias = pi_gains(omega, zeta, interval_s)
    A = np.array([[1.0 - k_theta, -interval_s * (1.0 - k_theta)], [k_bias, 1.0 - k_bias * interval_s]])
    poles = np.sort_complex(np.linalg.eigvals(A))
    s = np.roots([1.0, 2.0 * zeta * omega, omega**2])
    expected = np.sort_complex(np.exp(s * interval_s))
    np.testing.assert_allclose(poles, expected, rtol=0, atol=1e-6 if zeta == 1.0 else 1e-12)


def test_pi_gains_tend_to_the_continuous_gains():
    omega, zeta, T = 2.0, 0.7, 1e-5
    k_theta, k_bias = pi_gains(omega, zeta, T)
    assert k_theta / T == pytest.approx(2.0 * zeta * omega, rel=1e-4)
    assert k_bias / T == pytest.approx(omega**2, rel=1e-4)


def test_error_budget_matches_a_simulated_loop():
    """The loop of pi_gains driven by white gyro noise, a bias random walk and a white
    reference: its error variance against the closed-form budget (sample-size tolerance)."""
    f_c, dt, n = 0.5, 0.002, 2_000_000
    Ng, B, Nr = 2e-3, 1e-3, 5e-4  # one-sided densities
    rng = np.random.default_rng(1)
    k_theta, k_bias = pi_gains(2 * math.pi * f_c, 1 / math.sqrt(2), dt)
    gyro = rng.standard_normal(n) * Ng * math.sqrt(1 / (2 * dt))
    bias = np.cumsum(rng.standard_normal(n) * B * math.sqrt(dt))
    ref = rng.standard_normal(n) * Nr * math.sqrt(1 / (2 * dt))
    # Error system x = [e_theta, e_bias = b_hat - b]: predict e_theta += dt (gyro noise - e_bias),
    # update with the innovation -e_theta + reference noise; inputs [gyro, ref, bias increment].
    A = np.array([[1 - k_theta, -dt * (1 - k_theta)], [k_bias, 1 - k_bias * dt]])
    Bm = np.array([[(1 - k_theta) * dt, k_theta, 0.0], [k_bias * dt, -k_bias, -1.0]])
    inputs = (gyro, ref, np.diff(bias, prepend=0.0))
    err = np.zeros(n)
    for j, u in enumerate(inputs):
        num, den = scipy.signal.ss2tf(A, Bm[:, [j]], np.array([[1.0, 0.0]]), np.zeros((1, 1)))
        err += scipy.signal.lfilter(num[0], den, u)
    err = err[n // 10:]
    budget = error_budget(f_c, gyro_noise_rad_s_rthz=Ng, bias_walk_rad_s_rts=B,
                          reference_noise_rad_rthz=Nr)
    # Correlation time ~ 1 / omega: about n dt omega independent samples of the variance.
    independent = len(err) * dt * 2 * math.pi * f_c
    assert np.std(err) == pytest.approx(budget.total, rel=6.0 / math.sqrt(independent) + 0.02)


# ---------------------------------------------------------------------------------------------
# Double-stance solver
# ---------------------------------------------------------------------------------------------


def test_compiled_double_stance_equals_the_model_solver():
    geo = WalkerGeometry()
    rng = np.random.default_rng(2)
    n = 3000
    phi = rng.uniform(-0.6, 0.6, n)
    psi_o = rng.uniform(0.0, 0.45, n)
    psi_i = rng.uniform(0.0, 0.45, n)
    model = solve_double_stance_resting(geo, phi, psi_o, psi_i)
    g = geo.compiled()
    solve = numba.njit(solve_outer_resting)  # the scalar form the filter's kernel inlines
    ours = np.array([solve(g, *args) for args in zip(phi, psi_o, psi_i, strict=True)])
    assert set(np.unique(model.part_outer)) >= {0, 1, 2}  # arcs, heels and toes all exercised
    np.testing.assert_array_equal(ours[:, 0], model.theta_outer)
    np.testing.assert_array_equal(ours[:, 1], model.part_outer)
    np.testing.assert_array_equal(ours[:, 3].astype(bool), model.consistent)


# ---------------------------------------------------------------------------------------------
# step == run
# ---------------------------------------------------------------------------------------------


def _assert_same_records(a: np.ndarray, b: np.ndarray) -> None:
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name], equal_nan=True), name


def test_step_equals_run_walking_with_missing_readings(walk):
    _, run, n0 = walk
    frames = run.frames[: n0 + 4000].copy()
    frames["gyro_inner_adc"][n0 + 500: n0 + 510] = np.nan
    frames["accel_z_adc"][n0 + 700] = np.nan
    frames["hip_counts"][n0 + 1500: n0 + 1503] = np.nan
    frames["contact_outer_raw"][n0 + 2000] = np.nan
    cf = ComplementaryFilter(SensorSuiteParameters(), mode="walking")
    batch = cf.run(frames)
    cf.reset()
    stepped = np.array([cf.step(f).record for f in frames])
    _assert_same_records(batch.records, stepped)
    assert batch.covariance is None


def test_compiled_kernel_equals_the_plain_python_tick(walk):
    _, run, n0 = walk
    frames = run.frames[n0 - 200: n0 + 1200]  # end of the calibration, first double stance
    cf = ComplementaryFilter(SensorSuiteParameters(), mode="walking")
    compiled = cf.run(frames)
    cf.reset()
    _assert_same_records(compiled.records, np.array([cf.step_interpreted(f).record for f in frames]))
    assert compiled["reset_applied"].sum() >= 1


def test_step_equals_run_balance_with_x_axis():
    sensors = SensorSuiteParameters().with_x_axis()
    _, run, _ = _balance(4.0, 9, sensors)
    cf = ComplementaryFilter(sensors, robot=BALANCE_ROBOT, mode="balance")
    batch = cf.run(run.frames)
    cf.reset()
    _assert_same_records(batch.records, np.array([cf.step(f).record for f in run.frames]))


# ---------------------------------------------------------------------------------------------
# Walking
# ---------------------------------------------------------------------------------------------


def test_walking_leg_angles_beat_legacy_and_do_not_drift(walk, walk_estimates):
    truth, run, n0 = walk
    est = walk_estimates
    legacy = LegacyEstimator(mode="walking").run(run.frames)
    after = slice(n0 + 2000, None)  # past the first double stance of the walk
    inner = truth["stance"] == 1
    true_stance = np.where(inner, truth["theta_inner"], truth["theta_outer"])
    true_swing = np.where(inner, truth["theta_outer"], truth["theta_inner"])

    def errors(e):
        return {
            "outer": e["theta"][after] - truth["theta_outer"][after],
            "inner": (e["theta"] + e["phi"])[after] - truth["theta_inner"][after],
            "stance": e["stance_leg_angle"][after] - true_stance[after],
            "swing": e["swing_leg_angle"][after] - true_swing[after],
        }

    ours, theirs = errors(est), errors(legacy)
    # Label-free leg angles: millirad, several times better than the legacy estimator.
    assert _rms(ours["outer"]) < 0.003 and _rms(ours["inner"]) < 0.003
    assert _rms(theirs["outer"]) > 4 * _rms(ours["outer"])
    # Stance/swing by the truth's labels: where the estimator's label agrees with the truth,
    # millirad again; the labels themselves lag each touchdown by the contact sensing (the raw
    # deflection, about 8 ms, against the legacy estimator's filtered bit, about 23 ms).
    for e, errs in ((est, ours), (legacy, theirs)):
        agree = e["stance"][after] == truth["stance"][after]
        errs["agree"] = agree
    for leg in ("stance", "swing"):
        assert _rms(ours[leg][ours["agree"]]) < 0.003
        assert _rms(theirs[leg][theirs["agree"]]) > 4 * _rms(ours[leg][ours["agree"]])
        assert _rms(ours[leg]) < 0.75 * _rms(theirs[leg])
    assert np.mean(~ours["agree"]) < 0.5 * np.mean(~theirs["agree"])
    # No drift: the last 30 s are no worse than the first 30 s.
    first, last = ours["outer"][:30000], ours["outer"][-30000:]
    assert _rms(last) < 1.5 * _rms(first) + 5e-4
    # The legacy estimator drifts between its resets: its error just before a reset exceeds the
    # error just after it by the integrated drift; ours has nothing to remove at a correction.
    resets = np.flatnonzero(legacy["reset_applied"][n0:] == 1) + n0
    resets = resets[resets > n0 + 2000]
    jump_legacy = np.abs(legacy["theta"][resets] - legacy["theta"][resets - 1])
    ours_resets = np.flatnonzero(est["reset_applied"][n0 + 2000:] == 1) + n0 + 2000
    jump_ours = np.abs(est["theta"][ours_resets] - est["theta"][ours_resets - 1])
    assert len(ours_resets) > 150
    assert np.median(jump_ours) < 0.2 * np.median(jump_legacy[jump_legacy > 0])


def test_walking_biases_converge_to_the_simulated_ones(walk, walk_estimates):
    _, run, n0 = walk
    late = slice(n0 + 60000, None)
    for leg in ("outer", "inner"):
        err = walk_estimates[f"gyro_bias_{leg}_rad_s"][late] - run.hidden[f"gyro_bias_{leg}_rad_s"][late]
        # The bias walks by 1.3-1.7e-3 rad/s per sqrt(s) (about 0.015 over the minute); the
        # estimate follows it within a few 1e-3.
        assert _rms(err) < 0.004, leg
        assert abs(np.mean(err)) < 0.002, leg


def test_walking_gyro_gains_converge_to_the_simulated_ones(walk, walk_filter):
    """C-3.3 in continuous form: the scale corrections approach 1 / (1 + gain error)."""
    _, run, _ = walk
    cf, _ = walk_filter
    outer, inner = cf.gyro_gains
    r = run.realization
    assert outer == pytest.approx(1.0 / (1.0 + r.gyro_outer_gain_error), abs=2e-3)
    assert inner == pytest.approx(1.0 / (1.0 + r.gyro_inner_gain_error), abs=2e-3)
    assert abs(r.gyro_inner_gain_error) > 0.01  # this realization has a gain error to find


def test_one_kinematic_correction_per_double_stance(walk, walk_estimates):
    truth, _, n0 = walk
    both = (truth["contact_outer"] == 1) & (truth["contact_inner"] == 1)
    starts = np.count_nonzero(np.diff(both[n0:].astype(int)) == 1)
    assert abs(int(walk_estimates["reset_applied"][n0:].sum()) - starts) <= 2
    assert walk_estimates["gated"].sum() == 0


def test_heel_corner_landings_are_solved():
    """C-4: with every step landing on the heel corner, Eq. C-2 is wrong; the general solver
    (resting on the lowest part) keeps the kinematic reference right."""
    gait = GaitParameters(heel_landing_probability=1.0)
    truth, run, n0 = _walking(30.0, 4, gait=gait)
    assert truth["heel_contact_outer"].any() and truth["heel_contact_inner"].any()
    est = ComplementaryFilter(SensorSuiteParameters(), mode="walking").run(run.frames)
    after = slice(n0 + 2000, None)
    assert _rms(est["theta"][after] - truth["theta_outer"][after]) < 0.004


def test_standing_on_both_feet_keeps_resampling_the_kinematic_angle():
    """The encoder-calibration routine (C-3.1) holds the robot on both feet for seconds while it
    drives the hip and ankles: the double-stance reference is taken again every half second."""
    from ranger_est.datasets.replay import estimator_context
    from ranger_est.datasets.scenarios import generate

    ds = generate("encoder-calibration", 2, 12.0)
    est = create("complementary", estimator_context(ds.metadata)).run(ds.frames)
    assert est["reset_applied"].sum() >= 15
    assert _rms(est["theta"] - ds.truth["theta_outer"]) < 0.005


def test_corrupt_double_stance_is_gated_and_counted(walk):
    truth, run, n0 = walk
    frames = run.frames[: n0 + 20000].copy()
    clean = ComplementaryFilter(SensorSuiteParameters(), mode="walking").run(frames)
    # A 0.3 rad error on the outer ankle encoder through one double stance (late in the run,
    # after the first few corrections have settled).
    both = (truth["contact_outer"] == 1) & (truth["contact_inner"] == 1)
    k = n0 + 15000 + int(np.argmax(both[n0 + 15000:]))
    bad = slice(k, k + 60)
    per_rad = SensorSuiteParameters().nominal.ankle_encoder.counts_per_rad
    frames["ankle_outer_counts"][bad] += np.round(0.3 * per_rad)
    est = ComplementaryFilter(SensorSuiteParameters(), mode="walking").run(frames)
    assert est["gated"][bad].sum() == 1 and est["gated"].sum() == 1
    assert np.max(np.abs(est["theta"][bad] - clean["theta"][bad])) < 1e-3


# ---------------------------------------------------------------------------------------------
# Balance
# ---------------------------------------------------------------------------------------------


def test_balance_z_only_holds_theta_with_the_swing_leg_pendulum(balance):
    truth, run, n0 = balance
    est = ComplementaryFilter(SensorSuiteParameters(), robot=BALANCE_ROBOT, mode="balance").run(run.frames)
    err = np.abs(est["theta"] - truth["theta_outer"])[n0:]
    assert np.mean(err[10000:20000]) < 0.002
    assert np.mean(err[-10000:]) < 0.002  # no growth


def test_balance_z_only_without_pendulum_drifts_as_the_legacy_estimator(balance):
    """The honest limit: with Z alone and no double stance, nothing absolute remains; the error
    is the integral of the bias random walk left after the at-rest calibration, like the
    legacy estimator's."""
    truth, run, n0 = balance
    params = ComplementaryParameters(use_pendulum=False)
    est = ComplementaryFilter(SensorSuiteParameters(), params, BALANCE_ROBOT, mode="balance").run(run.frames)
    legacy = LegacyEstimator(mode="balance").run(run.frames)
    ours = (est["theta"] - truth["theta_outer"])[n0:]
    theirs = (legacy["theta"] - truth["theta_outer"])[n0:]
    assert abs(ours[-1]) > 0.01
    assert abs(ours[-1] - theirs[-1]) < 0.3 * abs(theirs[-1])


def test_pendulum_reference_rests_on_the_applied_hip_torque(balance):
    """The pendulum reads the gravity torque through the commanded hip torque: a friction model
    the (frictionless) drive does not have biases it by about friction / (g m_b b). The momentum
    about the foot has no torque term: the same friction model leaves it bit for bit alone."""
    truth, run, n0 = balance
    late = slice(n0 + 10000, None)

    def theta(**options):
        cf = ComplementaryFilter(SensorSuiteParameters(), ComplementaryParameters(**options), BALANCE_ROBOT,
                                 mode="balance")
        return cf.run(run.frames)["theta"]

    def mean_error(**options):
        return np.mean(np.abs(theta(**options) - truth["theta_outer"])[late])

    friction = dict(hip_friction_nm=0.66, hip_friction_ratio=0.1)
    assert mean_error(balance_reference="pendulum", **friction) > 4 * mean_error(balance_reference="pendulum")
    np.testing.assert_array_equal(theta(**friction), theta())
    assert mean_error() < 0.003


def test_balance_x_axis_holds_theta_and_the_outer_bias():
    sensors = SensorSuiteParameters().with_x_axis()
    truth, run, n0 = _balance(40.0, 6, sensors)
    est = ComplementaryFilter(sensors, robot=BALANCE_ROBOT, mode="balance").run(run.frames)
    err = np.abs(est["theta"] - truth["theta_outer"])[n0:]
    assert np.mean(err[10000:]) < 0.0015
    bias_err = (est["gyro_bias_outer_rad_s"] - run.hidden["gyro_bias_outer_rad_s"])[n0 + 10000:]
    assert _rms(bias_err) < 0.003


def test_balance_dataset_through_the_registry():
    """The registered filter on the ``balance`` dataset (calibration hold at an operator's lean,
    then balance) removes the lean's error and holds theta."""
    from ranger_est.datasets.replay import estimator_context
    from ranger_est.datasets.scenarios import generate

    ds = generate("balance", 3, 30.0)
    est = create("complementary", estimator_context(ds.metadata)).run(ds.frames)
    err = np.abs(est["theta"] - ds.truth["theta_outer"])
    assert np.mean(err[10000:]) < 0.002


def test_balance_without_calibration_finds_the_turn_on_offsets():
    """No cal_gyros frames: the 0.02 rad/s turn-on offsets stay in the rates until the pendulum
    loop's integral term removes them."""
    rng = np.random.default_rng(8)
    truth = generate_balance_truth(40.0, rng, dt_s=DT)
    run = SensorSuite().simulate(truth, rng)
    run.frames["robot_mode"] = ROBOT_MODES["balance"]
    est = ComplementaryFilter(SensorSuiteParameters(), robot=BALANCE_ROBOT, mode="balance").run(run.frames)
    assert abs(run.realization.gyro_outer_offset_rad_s) > 0.005
    bias_err = (est["gyro_bias_outer_rad_s"] - run.hidden["gyro_bias_outer_rad_s"])[20000:]
    assert _rms(bias_err) < 0.003
    assert np.mean(np.abs(est["theta"] - truth["theta_outer"])[20000:]) < 0.002


def test_balance_x_axis_offset_is_held_by_the_pendulum():
    """Calibrated at an assumed upright pose while the operator holds a 0.008 rad lean, the X
    axis alone keeps that error; with the pendulum its tilt offset is found and X carries theta."""
    from ranger_est.sim.hold import held_then_balancing

    rng = np.random.default_rng(12)
    truth = held_then_balancing(60.0, rng, x0=np.array([0.008, 0.0, 0.0, 0.0]), hold_s=2.0, dt_s=DT)
    sensors = SensorSuiteParameters().with_x_axis()
    run = SensorSuite(sensors).simulate(truth, rng)
    run.frames["robot_mode"] = ROBOT_MODES["balance"]
    run.frames["robot_mode"][:2000] = ROBOT_MODES["cal_gyros"]
    late = slice(30000, None)

    def late_error(**options):
        params = ComplementaryParameters(**options)
        est = ComplementaryFilter(sensors, params, BALANCE_ROBOT, mode="balance").run(run.frames)
        return np.mean(np.abs(est["theta"] - truth["theta_outer"])[late])

    assert late_error(use_pendulum=False) > 0.005
    assert late_error() < 0.0012


# ---------------------------------------------------------------------------------------------
# Inputs, flags, modes
# ---------------------------------------------------------------------------------------------


def test_nan_readings_set_input_missing_and_keep_integrating(balance):
    truth, run, n0 = balance
    frames = run.frames[: n0 + 8000].copy()
    hit = np.arange(n0 + 3000, n0 + 3050)
    frames["gyro_outer_adc"][hit[:5]] = np.nan
    frames["accel_z_adc"][hit[10:20]] = np.nan
    frames["hip_counts"][hit[20:30]] = np.nan
    frames["hip_torque_cmd_nm"][hit[30:40]] = np.nan
    frames["hip_pwm"][hit[30:40]] = np.nan
    clean = ComplementaryFilter(SensorSuiteParameters(), robot=BALANCE_ROBOT, mode="balance").run(run.frames[: n0 + 8000])
    est = ComplementaryFilter(SensorSuiteParameters(), robot=BALANCE_ROBOT, mode="balance").run(frames)
    flagged = np.flatnonzero(est["input_missing"])
    np.testing.assert_array_equal(flagged, np.concatenate([hit[:5], hit[10:20], hit[20:30], hit[30:40]]))
    assert np.all(np.isfinite(est.states))
    assert np.max(np.abs(est["theta"] - clean["theta"])) < 5e-4
    # The X axis is absent by design: NaN, not flagged.
    assert np.all(np.isnan(frames["accel_x_adc"])) and not clean["input_missing"].any()


def test_integrates_without_a_loaded_foot_and_flags_it():
    """A robot carried (no foot loaded): the paper stops integrating (C-4), which freezes theta at
    a value that no longer means anything; the filter integrates the gyros on, exactly (no
    reference pulls it: each tick adds dt * rate), keeps phi on the hip encoder, and flags
    every such tick ``no_ground_reference``."""
    nominal = SensorSuiteParameters().nominal
    n = 400
    frames = empty_frames(n)
    frames["t_ms"] = np.arange(n)
    rate = 0.5  # rad/s, CCW
    code = nominal.gyro.zero_code + nominal.gyro.mounting_sign * rate * nominal.gyro.codes_per_rad_s
    for name in ("gyro_outer_adc", "gyro_inner_adc", "gyro_outer_filtered", "gyro_inner_filtered"):
        frames[name] = code
    frames["accel_z_adc"] = nominal.accelerometer.zero_code + 9.81 * nominal.accelerometer.codes_per_m_s2
    frames["hip_counts"] = 0.0
    frames["hip_torque_cmd_nm"] = 0.0
    frames["contact_outer_raw"] = 7000.0
    frames["contact_inner_raw"] = 700.0
    frames["contact_outer_raw"][200:] = 700.0  # lifted off the ground
    frames["contact_outer"] = (frames["contact_outer_raw"] > 850).astype(float)
    frames["contact_inner"] = 0.0
    frames["robot_mode"] = ROBOT_MODES["standby"]
    est = ComplementaryFilter(nominal, ComplementaryParameters(use_pendulum=False)).run(frames)
    theta = est["theta"]
    assert theta[199] == pytest.approx(200 * nominal.dt_s * rate, rel=0.02)
    measured = float(gyro_codes_to_rate_rad_s(code, nominal.gyro))  # the code's rate, quantisation included
    expected = theta[199] + np.arange(1, n - 199) * nominal.dt_s * measured
    np.testing.assert_allclose(theta[200:], expected, rtol=0, atol=1e-12)
    assert est["no_ground_reference"][:200].sum() == 0 and est["no_ground_reference"][200:].all()
    assert np.abs(est["phi"][200:]).max() < 1e-3  # the hip encoder holds phi at its reading, 0


def test_calibration_pose_and_gyro_offsets_in_rad_s(walk, walk_estimates):
    truth, run, n0 = walk
    est = walk_estimates
    # The isosceles calibration pose from the double-stance solver (backlash within +-0.5 deg).
    assert est["theta"][n0 - 1] == pytest.approx(truth["theta_outer"][n0 - 1], abs=0.006)
    assert est["stance"][n0 - 1] == 1
    for leg in ("outer", "inner"):
        true_bias = np.mean(run.hidden[f"gyro_bias_{leg}_rad_s"][:n0])
        noise = SensorSuiteParameters().hardware.gyro_inner.noise_density_rad_s_rthz * math.sqrt(500.0)
        assert est[f"gyro_bias_{leg}_rad_s"][n0 - 1] == pytest.approx(true_bias, abs=6 * noise / math.sqrt(n0))


def test_registered_and_options_validated():
    context = EstimatorContext(robot=RobotParameters(), sensors=SensorSuiteParameters(), mode="balance",
                               options={"double_stance_crossover_hz": 0.1})
    est = create("complementary", context)
    assert isinstance(est, ComplementaryFilter) and est.params.double_stance_crossover_hz == 0.1
    with pytest.raises(ParameterError, match="crossover_hz_typo"):
        create("complementary", EstimatorContext(None, None, options={"crossover_hz_typo": 1.0}))
    with pytest.raises(ParameterError, match="rate_source"):
        ComplementaryParameters(rate_source="smoothed")
    with pytest.raises(ParameterError, match="hip_crossover_hz"):
        ComplementaryParameters(hip_crossover_hz=-1.0)
    with pytest.raises(ParameterError, match="use_accel_x"):
        ComplementaryParameters(use_accel_x=1)
    with pytest.raises(ParameterError, match="mode"):
        ComplementaryFilter(mode="running")
