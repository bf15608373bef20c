"""Simulation: batch engine vs solve_ivp, numba vs numpy, linear lsim, Section 4.3 (Figure 3)."""

import numba
import numpy as np
import pytest
import scipy.signal

from ranger_est.control import DEFAULT_DESIGN, PAPER_FINAL_DESIGN, BalanceDesign
from ranger_est.model import RobotParameters, linearize, plant_coefficients
from ranger_est.model.trig import sincos
from ranger_est.sim import (
    BalanceCriterion,
    closed_loop_matrix,
    simulate_batch,
    simulate_linear,
    simulate_nonlinear,
)

P = RobotParameters()
K = DEFAULT_DESIGN.gain(P)
SHORT = BalanceCriterion(horizon_s=8.0)


def test_sincos_kernel_within_one_ulp_of_libm():
    rng = np.random.default_rng(0)
    x = np.concatenate([np.linspace(-60.0, 60.0, 200_001), rng.uniform(-1.0, 1.0, 50_000),
                        [0.0, np.pi / 4, np.pi / 2, -np.pi, 1e4]])
    s = np.empty_like(x)
    c = np.empty_like(x)
    _fill(x, s, c)
    np.testing.assert_array_less(np.abs(s - np.sin(x)), 2.3e-16)
    np.testing.assert_array_less(np.abs(c - np.cos(x)), 2.3e-16)


@numba.njit(error_model="numpy", fastmath={"contract"})  # as the plant kernels compile it
def _fill(v, s, c):
    for i in range(v.size):
        s[i], c[i] = sincos(v[i])


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_batch_agrees_with_solve_ivp_unsaturated(engine):
    """theta0 = 0.02 never saturates: RK4 at 1 ms matches DOP853 at rtol 1e-10 to 1e-9."""
    ref = simulate_nonlinear([0.02, 0, 0, 0], criterion=SHORT)
    got = simulate_batch(np.array([[0.02, 0.0, 0.0, 0.0]]), K, criterion=SHORT, engine=engine)
    assert got.balanced[0] and ref.balanced
    np.testing.assert_allclose(got.final_state[0], ref.state[-1], rtol=0, atol=1e-9)
    assert got.peak_torque_nm[0] == pytest.approx(ref.peak_torque_nm, rel=1e-9)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_batch_agrees_with_solve_ivp_with_saturation_offset_and_foot_mass(engine):
    design = BalanceDesign(R=0.1, output="com", foot_mass_kg=0.15, saturation_nm=4.0)
    x0 = np.array([0.028, -0.01, 0.02, 0.05])
    delta = np.array([0.004, 0.002, -0.01, 0.01])
    ref = simulate_nonlinear(x0, design, offset=delta, criterion=SHORT)
    assert ref.saturated and ref.balanced
    got = simulate_batch(
        x0[None], design.gain(P), plants=design.plant(P), offsets=delta, saturation_nm=4.0,
        criterion=SHORT, engine=engine,
    )
    # The saturation corner makes the right-hand side only Lipschitz: RK4 drops to low order at
    # each corner crossing, hence the looser tolerance.
    np.testing.assert_allclose(got.final_state[0], ref.state[-1], rtol=0, atol=1e-6)
    assert got.peak_torque_nm[0] == pytest.approx(ref.peak_torque_nm, rel=1e-6)


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_batch_fall_time_within_one_step_of_the_event(engine):
    ref = simulate_nonlinear([0.04, 0, 0, 0])
    got = simulate_batch(np.array([[0.04, 0.0, 0.0, 0.0]]), K, engine=engine)
    assert not ref.balanced and not got.balanced[0]
    assert ref.fall_time_s <= got.fall_time_s[0] < ref.fall_time_s + 1e-3 + 1e-12


def _mixed_batch(n, rng):
    """Trials with different gains (R), plants (foot mass), offsets and limits; some fall."""
    designs = [
        BalanceDesign(R=r, output=o, foot_mass_kg=m, saturation_nm=s)
        for r, o, m, s in zip(
            rng.choice([0.01, 0.03, 0.3, 3.0], n), rng.choice(["theta", "com"], n),
            rng.choice([0.0, 0.1, 0.2], n), rng.choice([4.0, 5.0, 6.0], n), strict=True,
        )
    ]
    x0 = rng.normal(0.0, [0.03, 0.05, 0.1, 0.4], (n, 4))
    offsets = rng.normal(0.0, [0.004, 0.01, 0.03, 0.1], (n, 4))
    return dict(
        x0=x0, gains=np.array([d.gain(P) for d in designs]), plants=[d.plant(P) for d in designs],
        offsets=offsets, saturation_nm=np.array([d.saturation_nm for d in designs]),
    )


def test_numba_and_numpy_paths_are_equal():
    rng = np.random.default_rng(7)
    args = _mixed_batch(40, rng)
    crit = BalanceCriterion(horizon_s=6.0)
    a = simulate_batch(**args, criterion=crit, engine="numba")
    b = simulate_batch(**args, criterion=crit, engine="numpy")
    assert 5 < a.balanced.sum() < 35  # both outcomes are exercised
    np.testing.assert_array_equal(a.fall_time_s, b.fall_time_s)
    np.testing.assert_allclose(a.final_state, b.final_state, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(a.peak_torque_nm, b.peak_torque_nm, rtol=1e-10)


def test_numba_result_of_a_trial_does_not_depend_on_its_batch():
    rng = np.random.default_rng(3)
    args = _mixed_batch(37, rng)
    crit = BalanceCriterion(horizon_s=3.0)
    whole = simulate_batch(**args, criterion=crit)
    i = 23
    alone = simulate_batch(
        args["x0"][i : i + 1], args["gains"][i], plants=args["plants"][i], offsets=args["offsets"][i],
        saturation_nm=args["saturation_nm"][i], criterion=crit,
    )
    np.testing.assert_array_equal(alone.final_state[0], whole.final_state[i])
    np.testing.assert_array_equal(alone.fall_time_s[0], whole.fall_time_s[i])


def test_plant_coefficients_reproduce_the_mass_matrix():
    from ranger_est.model import mass_matrix

    robot = P.with_foot_mass(0.2)
    c0, m22, lb, _, _ = plant_coefficients(robot)
    phi = 0.3
    M = mass_matrix(robot, phi)
    np.testing.assert_allclose([M[0, 0], M[0, 1], M[1, 1]],
                               [c0 - 2 * lb * np.cos(phi), m22 - lb * np.cos(phi), m22], rtol=1e-14)


def test_linear_response_matches_scipy_lsim():
    A_cl = closed_loop_matrix(DEFAULT_DESIGN, P)
    _, B = linearize(P)
    resp = simulate_linear([0.04, 0, 0, 0], criterion=BalanceCriterion(horizon_s=5.0), dt_s=0.01)
    t = resp.t_s
    _, _, x = scipy.signal.lsim((A_cl, B[:, None], np.eye(4), np.zeros((4, 1))), np.zeros_like(t), t,
                                X0=[0.04, 0, 0, 0])
    np.testing.assert_allclose(resp.state, x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(resp.torque_command_nm, -x @ K, rtol=0, atol=1e-10)


def test_linear_response_with_offset_settles_at_the_equilibrium():
    """x' = (A - BK) x - BK delta settles at x_ss = (A - BK)^-1 B K delta."""
    delta = np.array([0.005, 0.0, 0.0, 0.0])
    resp = simulate_linear(np.zeros(4), offset=delta, criterion=BalanceCriterion(horizon_s=200.0),
                           dt_s=0.01)
    A_cl = closed_loop_matrix(DEFAULT_DESIGN, P)
    _, B = linearize(P)
    x_ss = np.linalg.solve(A_cl, B * (K @ delta))
    np.testing.assert_allclose(resp.state[-1], x_ss, atol=1e-6)


def test_nonlinear_minus_linear_is_third_order_in_the_initial_condition():
    """The model is odd about upright, so the nonlinear response differs from lsim by O(|x0|^3)."""
    crit = BalanceCriterion(horizon_s=5.0)
    gaps = []
    for a in (1e-4, 1e-5):
        x0 = np.array([a, 0, 0, 0])
        lin = simulate_linear(x0, criterion=crit)
        non = simulate_nonlinear(x0, criterion=crit, rtol=1e-12, atol=1e-16)
        gaps.append(np.max(np.abs(non.state - lin.state), axis=0))
    np.testing.assert_allclose(gaps[0] / gaps[1], 1000.0, rtol=0.05)


# --- Section 4.3 / Figures 3, B-1, B-2 ---------------------------------------------------------


def test_section_4_3_theta0_002_balances_just_under_the_limit():
    lin = simulate_linear([0.02, 0, 0, 0])
    non = simulate_nonlinear([0.02, 0, 0, 0])
    assert lin.balanced and non.balanced
    assert 4.9 < non.peak_torque_nm < 5.0 and not non.saturated
    np.testing.assert_array_equal(non.torque_applied_nm, non.torque_command_nm)


def test_section_4_3_theta0_003_balances_with_saturation():
    non = simulate_nonlinear([0.03, 0, 0, 0])
    assert non.balanced and non.saturated
    assert np.max(np.abs(non.torque_applied_nm)) == pytest.approx(5.0)
    assert simulate_linear([0.03, 0, 0, 0]).balanced


def test_section_4_3_theta0_004_stable_linear_falls_nonlinear():
    lin = simulate_linear([0.04, 0, 0, 0])
    # Stable: the last second's amplitude is a small fraction of the peak (slow mode: -0.13 1/s).
    assert lin.balanced and np.max(np.abs(lin.theta[-1000:])) < 0.05 * np.max(np.abs(lin.theta))
    non = simulate_nonlinear([0.04, 0, 0, 0])
    assert not non.balanced and non.fall_time_s < 5.0
    got = simulate_batch(np.array([[0.02, 0, 0, 0], [0.03, 0, 0, 0], [0.04, 0, 0, 0]]), K)
    np.testing.assert_array_equal(got.balanced, [True, True, False])
    np.testing.assert_array_equal(got.saturated, [False, True, True])


def test_final_design_balances_a_small_lean():
    assert simulate_nonlinear([0.03, 0, 0, 0], PAPER_FINAL_DESIGN).balanced


# --- input validation --------------------------------------------------------------------------


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="x0 must have shape"):
        simulate_batch(np.zeros(4), K)
    with pytest.raises(ValueError, match="gains has shape"):
        simulate_batch(np.zeros((3, 4)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="unknown engine"):
        simulate_batch(np.zeros((1, 4)), K, engine="cuda")
    with pytest.raises(ValueError, match="plants has 2 entries"):
        simulate_batch(np.zeros((1, 4)), K, plants=[P, P])
    with pytest.raises(ValueError, match="saturation_nm must be positive"):
        simulate_batch(np.zeros((1, 4)), K, saturation_nm=0.0)
    with pytest.raises(ValueError, match="fall_angle_rad"):
        BalanceCriterion(fall_angle_rad=0.0)
    with pytest.raises(ValueError, match="horizon_s"):
        BalanceCriterion(horizon_s=-1.0)
    with pytest.raises(ValueError, match="dt_s"):
        simulate_batch(np.zeros((1, 4)), K, dt_s=0.0)
    with pytest.raises(ValueError, match="x0 must be 4 finite numbers"):
        simulate_nonlinear([0.1, 0.0])


def test_empty_batch():
    got = simulate_batch(np.zeros((0, 4)), K)
    assert got.final_state.shape == (0, 4) and got.balanced.shape == (0,)


# --- balance truth generator (issue 4) ---------------------------------------------------------


def test_balance_truth_does_not_fall_in_ten_minutes_at_default_settings():
    from ranger_est.model.truth_record import model_state
    from ranger_est.sim import generate_balance_truth

    truth = generate_balance_truth(600.0, np.random.default_rng(0))
    assert truth.shape == (600_000,)
    x = model_state(truth)
    assert np.max(np.abs(x[:, 0])) < 0.05  # a tenth of the fall angle, near theta*/2
    assert np.max(np.abs(truth["hip_torque_nm"])) < 0.5 * PAPER_FINAL_DESIGN.saturation_nm
    assert np.std(x[:, 0]) > 1e-3 and np.std(x[:, 2]) > 1e-2  # it does move
    assert np.all(truth["contact_outer"] == 1) and np.all(truth["contact_inner"] == 0)
    assert np.all(truth["stance"] == 0)
    np.testing.assert_allclose(np.diff(truth["t_s"]), 1e-3)


def test_balance_truth_is_deterministic_per_seed():
    from ranger_est.sim import generate_balance_truth

    a = generate_balance_truth(5.0, np.random.default_rng(11))
    b = generate_balance_truth(5.0, np.random.default_rng(11))
    c = generate_balance_truth(5.0, np.random.default_rng(12))
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def _trajectory(seconds=20.0, seed=5, **kwargs):
    from ranger_est.sim import BalanceDisturbance, simulate_balance

    dist = BalanceDisturbance(torque_std_nm=0.05, push_rate_hz=0.5, push_impulse_ns=0.05)
    return simulate_balance(seconds, np.random.default_rng(seed), disturbance=dist, **kwargs)


def test_balance_state_derivative_matches_the_model_with_the_external_force():
    from ranger_est.model import mass_matrix, state_derivative

    traj = _trajectory()
    robot = PAPER_FINAL_DESIGN.plant(P)
    expected = state_derivative(robot, traj.state, traj.hip_torque_nm)
    # The generalized force Q on theta adds M^-1 [Q, 0] to the accelerations.
    M = mass_matrix(robot, traj.state[:, 2])
    extra = np.linalg.solve(M, np.stack([traj.generalized_force_nm, np.zeros(len(M))], -1)[..., None])
    expected[:, 1] += extra[:, 0, 0]
    expected[:, 3] += extra[:, 1, 0]
    np.testing.assert_allclose(traj.state_dot, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        traj.generalized_force_nm,
        traj.disturbance_torque_nm - traj.push_force_n * robot.l * np.cos(traj.state[:, 0]),
    )


def test_balance_energy_changes_by_the_work_of_the_torques_and_the_push():
    """Held over a tick, T does work T dphi, tau does tau dtheta, and F at the hip F dx_hip."""
    from ranger_est.model import total_energy

    traj = _trajectory()
    robot = PAPER_FINAL_DESIGN.plant(P)
    x = traj.state
    th, ph = x[:, 0], x[:, 2]
    work = (traj.hip_torque_nm[:-1] * np.diff(ph) + traj.disturbance_torque_nm[:-1] * np.diff(th)
            + traj.push_force_n[:-1] * np.diff(-robot.l * np.sin(th)))
    energy = total_energy(robot, x)
    np.testing.assert_allclose(energy[1:] - energy[0], np.cumsum(work), rtol=0,
                               atol=1e-9 * np.sum(np.abs(work)))
    assert np.sum(np.abs(work)) > 0.1  # the disturbances do real work


def test_disturbance_statistics():
    from ranger_est.sim import BalanceDisturbance, disturbance_signals, push_events

    dist = BalanceDisturbance(torque_std_nm=0.2, torque_bandwidth_hz=2.0, push_rate_hz=0.2,
                              push_impulse_ns=0.3, push_duration_s=0.1)
    dt = 1e-3
    tau, force = disturbance_signals(2_000_000, dt, np.random.default_rng(2), dist)
    # OU correlation time 1/(2 pi fc): about 25,000 independent samples in 2000 s, so the
    # relative standard error of the standard deviation is ~0.45 %; allow 6 of them.
    assert np.std(tau) == pytest.approx(0.2, rel=0.03)
    lag = int(round(1.0 / (2 * np.pi * 2.0) / dt))
    rho = np.corrcoef(tau[:-lag], tau[lag:])[0, 1]
    assert rho == pytest.approx(np.exp(-1.0), abs=0.03)
    # Pushes: a Poisson count (mean 400, sd 20), magnitudes within [J/2, J], both signs.
    starts, impulses = push_events(2000.0, np.random.default_rng(3), dist)
    assert 400 - 6 * 20 < starts.size < 400 + 6 * 20
    assert np.all(np.diff(starts) >= 0.0) and np.all((starts >= 0.0) & (starts < 2000.0))
    assert np.all((np.abs(impulses) >= 0.15) & (np.abs(impulses) <= 0.3))
    assert 0.4 < np.mean(impulses > 0.0) < 0.6


def test_push_force_integrates_to_the_impulse():
    from ranger_est.sim import push_force

    dt = 1e-3
    t = np.arange(3000) * dt
    force = push_force(t, np.array([0.5004, 2.0]), np.array([0.2, -0.1]), 0.1)
    # Trapezoid on a half-sine sampled at 1 ms: exact to O(dt^2).
    np.testing.assert_allclose([force[t < 1.0].sum() * dt, force[t > 1.0].sum() * dt], [0.2, -0.1],
                               rtol=1e-4)
    assert np.all(force[(t < 0.5004) | ((t > 0.6004) & (t < 2.0)) | (t > 2.1)] == 0.0)


def test_balance_with_quiet_disturbance_stays_at_rest():
    from ranger_est.sim import QUIET, simulate_balance

    traj = simulate_balance(2.0, np.random.default_rng(0), disturbance=QUIET)
    assert np.all(traj.state == 0.0) and np.all(traj.hip_torque_nm == 0.0)


def test_balance_too_strong_disturbance_raises():
    from ranger_est.sim import BalanceDisturbance, simulate_balance

    with pytest.raises(ValueError, match="the robot fell at t ="):
        simulate_balance(60.0, np.random.default_rng(0), disturbance=BalanceDisturbance(torque_std_nm=1.0))
    with pytest.raises(ValueError, match="torque_std_nm"):
        BalanceDisturbance(torque_std_nm=-1.0)
    with pytest.raises(ValueError, match="seconds must be"):
        simulate_balance(0.0, np.random.default_rng(0))
