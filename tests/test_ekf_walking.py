"""The EKF while walking (kinematic model, double stance via the general solver): accuracy of the
stance and swing leg angles against the legacy estimator, no drift between double stances, heel
landings, the stance label, and step == run with double-stance events."""

from __future__ import annotations

import numpy as np
import pytest

from ranger_est.fusion import create
from ranger_est.fusion.base import Estimates, EstimatorContext
from ranger_est.fusion.ekf import ExtendedKalmanEstimator
from ranger_est.model.parameters import RobotParameters
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import SensorSuite, SensorSuiteParameters
from ranger_est.sim.gait import GaitParameters, walking_truth

CONTEXT = EstimatorContext(robot=RobotParameters(), sensors=SensorSuiteParameters(), mode="walking")
SETTLE = 5000  # the first 5 s: the filter finds its gyro biases and scales


def walking_case(seconds: float, seed: int, heel: float = 0.0):
    truth = walking_truth(seconds, np.random.default_rng(seed), gait=GaitParameters(heel_landing_probability=heel))
    frames = SensorSuite(CONTEXT.sensors).frames(truth, np.random.default_rng(seed + 1))
    frames["robot_mode"] = ROBOT_MODES["walk"]
    return truth, frames


def leg_errors(est: Estimates, truth: np.ndarray):
    """Errors of the stance and swing leg angles, the legs labelled by the truth's stance."""
    outer = est["theta"] - truth["theta_outer"]
    inner = est["theta"] + est["phi"] - truth["theta_inner"]
    on_inner = truth["stance"] == 1
    return np.where(on_inner, inner, outer), np.where(on_inner, outer, inner)


def single_stance_drift_rates(err: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Change of the error from the start to the end of each single stance, per second."""
    single = truth["contact_outer"] != truth["contact_inner"]
    edges = np.flatnonzero(np.diff(single.astype(int))) + 1
    starts = edges[~single[edges - 1]]
    rates = []
    for a in starts:
        b = a
        while b < len(single) and single[b]:
            b += 1
        if b - a > 200 and b < len(single):
            rates.append((err[b - 1] - err[a]) / ((b - a) * 1e-3))
    return np.array(rates)


@pytest.fixture(scope="module")
def walk():
    truth, frames = walking_case(45.0, 3)
    return truth, frames, ExtendedKalmanEstimator(CONTEXT).run(frames), create("legacy", CONTEXT).run(frames)


def test_walking_rms_beats_legacy_and_does_not_drift(walk):
    truth, _, ekf, legacy = walk
    stance, swing = leg_errors(ekf, truth)
    l_stance, l_swing = leg_errors(legacy, truth)
    rms = lambda e: float(np.sqrt(np.mean(e[SETTLE:] ** 2)))  # noqa: E731
    assert rms(stance) < 0.002 and rms(swing) < 0.002
    assert rms(stance) < rms(l_stance) / 5 and rms(swing) < rms(l_swing) / 5
    # The legacy estimator integrates a biased gyro between heel-strike resets; the EKF's error
    # wanders about zero within a step instead of ramping.
    ekf_drift = single_stance_drift_rates(stance, truth)
    legacy_drift = single_stance_drift_rates(l_stance, truth)
    assert len(ekf_drift) > 50
    assert abs(np.median(legacy_drift)) > 0.005
    assert abs(np.median(ekf_drift)) < abs(np.median(legacy_drift)) / 5
    # No growth over the run.
    assert rms(stance[-15000:]) < 0.002


def test_double_stance_is_measured_once_per_step(walk):
    truth, frames, _, _ = walk
    est = ExtendedKalmanEstimator(CONTEXT)
    both = (frames["contact_outer"] == 1) & (frames["contact_inner"] == 1)
    starts = np.flatnonzero(both[1:] & ~both[:-1])
    est.run(frames)
    # One event per double stance that lasts past the settle time.
    lengths = [np.argmin(both[s + 1:]) for s in starts]
    expected = sum(1 for n in lengths if n >= est.settle_ticks)
    from ranger_est.fusion import ekf_kernel, frontend

    Z = np.empty((len(frames), frontend.N_MEASUREMENTS))
    events = np.zeros(len(frames), dtype=bool)
    ds_z, ds_slope = np.empty(len(frames)), np.empty(len(frames))
    est.reset()
    ekf_kernel.front_batch(frames, est.memory, est.consts, Z, events, ds_z, ds_slope)
    assert events.sum() == expected and expected > 60
    assert np.isnan(ds_z[~events]).all() and np.isfinite(ds_z[events]).mean() > 0.95


def test_heel_landings_are_handled_by_the_general_solver():
    truth, frames = walking_case(30.0, 5, heel=1.0)
    assert truth["heel_contact_outer"].any() and truth["heel_contact_inner"].any()
    ekf = ExtendedKalmanEstimator(CONTEXT).run(frames)
    stance, swing = leg_errors(ekf, truth)
    assert np.sqrt(np.mean(stance[SETTLE:] ** 2)) < 0.002
    assert np.sqrt(np.mean(swing[SETTLE:] ** 2)) < 0.002


def test_stance_label_follows_heel_strike(walk):
    truth, _, ekf, _ = walk
    # The contact bits lag the loads by the 10 Hz contact filter; outside a few tens of ms after
    # each heel-strike the label is the truth's.
    assert np.mean(ekf["stance"] == truth["stance"]) > 0.9


def test_step_equals_run_with_double_stance_events(walk):
    _, frames, _, _ = walk
    frames = frames[:6000]
    est = ExtendedKalmanEstimator(CONTEXT)
    batch = est.run(frames)
    est.reset()
    stepped = Estimates.from_steps([est.step(f) for f in frames])
    for name in batch.records.dtype.names:
        assert np.array_equal(batch[name], stepped[name], equal_nan=True), name
    assert np.array_equal(batch.covariance, stepped.covariance)


def _row_from_the_array_solver(params, z, torque_outer_nm, torque_inner_nm):
    """The double-stance row through the numpy solver API (the streaming path before the row
    was compiled into the tick): ankles corrected (C-2.2.3), three resting solves, a central
    difference."""
    from ranger_est.fusion import frontend
    from ranger_est.model.double_stance import solve_double_stance_resting

    def corrected(psi, torque):
        if not np.isfinite(torque):
            return psi
        return psi - params.ankle_compliance_rad_per_nm * torque - np.sign(torque) * params.ankle_half_backlash_rad

    phi = z[frontend.M_HIP]
    psi_o = corrected(z[frontend.M_ANKLE_OUTER], torque_outer_nm)
    psi_i = corrected(z[frontend.M_ANKLE_INNER], torque_inner_nm)
    eps = 1e-5
    sol = solve_double_stance_resting(params.geometry, np.array([phi - eps, phi, phi + eps]), psi_o, psi_i)
    same = np.all(sol.part_outer == sol.part_outer[1]) and np.all(sol.part_inner == sol.part_inner[1])
    if not (np.all(sol.consistent) and same):
        return np.nan, np.nan
    slope = (sol.theta_outer[2] - sol.theta_outer[0]) / (2.0 * eps)
    return sol.theta_outer[1] - slope * phi, slope


def test_compiled_double_stance_row_equals_the_array_solver(walk):
    # The row the fused ticks compute equals the one from the numpy solver API, bit for bit, at
    # every double-stance event of the walk (with commanded ankle torques of both signs).
    from ranger_est.fusion import ekf_kernel, frontend

    _, frames, _, _ = walk
    frames = frames.copy()
    rng = np.random.default_rng(8)
    frames["ankle_outer_torque_cmd_nm"] = rng.uniform(-3.0, 3.0, len(frames))
    frames["ankle_inner_torque_cmd_nm"] = rng.uniform(-3.0, 3.0, len(frames))
    est = ExtendedKalmanEstimator(CONTEXT)
    n = len(frames)
    Z, events = np.empty((n, frontend.N_MEASUREMENTS)), np.zeros(n, dtype=bool)
    ds_z, ds_slope = np.empty(n), np.empty(n)
    ekf_kernel.front_batch(frames, est.memory, est.consts, Z, events, ds_z, ds_slope)
    assert events.sum() > 60
    for k in np.flatnonzero(events):
        t_o, t_i = frames["ankle_outer_torque_cmd_nm"][k], frames["ankle_inner_torque_cmd_nm"][k]
        expected = _row_from_the_array_solver(est.params, Z[k], t_o, t_i)
        assert np.array_equal((ds_z[k], ds_slope[k]), expected, equal_nan=True), k
        assert np.array_equal(est.double_stance_measurement(Z[k], t_o, t_i), expected, equal_nan=True), k
    assert np.isfinite(ds_z[events]).mean() > 0.95
