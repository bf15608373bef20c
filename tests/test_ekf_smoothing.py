"""The EKF's smoother records: compiled == filterpy backend, step == run, recording changes no
estimate, the records obey the filter's own prediction (P_prior = F P_post F^T + Q), resets
break the intervals; the smoothed EKF equals a dense RTS on its records and beats the filter."""

from __future__ import annotations

import numpy as np
import pytest

from ranger_est.datasets import scenarios
from ranger_est.datasets.replay import estimator_context
from ranger_est.fusion import ekf_models as models
from ranger_est.fusion import registry
from ranger_est.fusion.ekf import EKFParameters, ExtendedKalmanEstimator
from ranger_est.fusion.smoother import TransitionRecorder, smooth
from ranger_est.fusion.smoothing import smooth_run
from ranger_est.model.truth_record import model_state
from ranger_est.records import ROBOT_MODES
from tests.test_ekf import CONTEXT, N_CAL, balance_case


def recorded(est, frames, *, stepped=False):
    recorder = TransitionRecorder(models.N_STATE, models.N_DYNAMIC, chunk_ticks=len(frames), spool=False)
    est.record_transitions(recorder)
    if stepped:
        est.reset()
        for f in frames:
            est.step(f)
    else:
        est.run(frames)
    est.record_transitions(None)
    return recorder.records(0, len(frames))


@pytest.fixture(scope="module")
def case():
    truth, run = balance_case(12.0, 3)
    return truth, run


def test_compiled_records_equal_filterpy_records_and_step_equals_run(case):
    _, run = case
    frames = run.frames[:2600]  # calibration hold, initialization, balance
    compiled = recorded(ExtendedKalmanEstimator(CONTEXT), frames)
    reference = recorded(ExtendedKalmanEstimator(CONTEXT, EKFParameters(backend="filterpy")), frames)
    np.testing.assert_array_equal(compiled.link, reference.link)
    # The full covariance mixes units: the hip torque error's variance, ~0.25 (N m)^2, carries
    # rounding of ~1e-12 in absolute terms, hence a relative bound beside the absolute one.
    for name, rtol, atol in (("x_prior", 0, 1e-9), ("x_post", 0, 1e-9), ("P_prior", 1e-10, 1e-12),
                             ("P_post", 1e-10, 1e-12), ("F", 0, 1e-12)):
        np.testing.assert_allclose(getattr(compiled, name), getattr(reference, name), rtol=rtol, atol=atol,
                                   err_msg=name)
    stepped = recorded(ExtendedKalmanEstimator(CONTEXT), frames, stepped=True)
    for name in compiled._fields:
        np.testing.assert_array_equal(getattr(compiled, name), getattr(stepped, name), err_msg=name)


def test_recording_changes_no_estimate_and_resets_break_intervals(case):
    _, run = case
    frames = run.frames[:2600]
    est = ExtendedKalmanEstimator(CONTEXT)
    plain = est.run(frames)
    rec = recorded(est, frames)
    again = est.run(frames)
    for name in plain.records.dtype.names:
        assert np.array_equal(plain[name], again[name], equal_nan=True), name
    # The first tick of the calibration hold starts the filter; the hold and its release go on
    # from it (one interval), with no reset.
    assert not rec.link[0] and rec.link[1:].all()
    assert not plain["reset_applied"].any()
    np.testing.assert_array_equal(rec.x_post[:, models.X_THETA], plain["theta"])
    np.testing.assert_array_equal(rec.P_post[:, :4, :4], plain.covariance)


def test_records_obey_the_filters_prediction(case):
    _, run = case
    frames = run.frames[:2600]
    # With the hip torque error's spread fixed (no covariance matching) Q is the same every tick.
    est = ExtendedKalmanEstimator(CONTEXT, EKFParameters(hip_torque_adapt_s=0.0))
    rec = recorded(est, frames)
    Q = np.empty((models.N_STATE, models.N_STATE))
    models.process_noise(0.001, models.DYNAMIC, est.noise, Q, est.noise[models.Q_HIP_VAR])
    F = np.eye(models.N_STATE)
    # Held in cal_gyros: the kinematic transition (no gravity: the operator holds the robot)
    # with the model-error density, the balance model's Q.
    held = np.eye(models.N_DYNAMIC)
    held[models.X_THETA, models.X_THETA_DOT] = held[models.X_PHI, models.X_PHI_DOT] = 0.001
    held[models.X_TORQUE, models.X_TORQUE] = models.torque_decay(0.001, est.noise)
    held[models.X_HIP_TORQUE, models.X_HIP_TORQUE] = models.hip_torque_decay(0.001, est.noise)
    for k in (1, 700, N_CAL - 1):
        np.testing.assert_allclose(rec.F[k], held, rtol=1e-12, atol=0)  # dt from the clock
        F[:models.N_DYNAMIC, :models.N_DYNAMIC] = rec.F[k]
        np.testing.assert_allclose(rec.P_prior[k], F @ rec.P_post[k - 1] @ F.T + Q, rtol=1e-9, atol=1e-15)
    for k in (N_CAL, N_CAL + 2, N_CAL + 500, 2599):
        F[:models.N_DYNAMIC, :models.N_DYNAMIC] = rec.F[k]
        predicted = F @ rec.P_post[k - 1] @ F.T + Q
        np.testing.assert_allclose(rec.P_prior[k], predicted, rtol=1e-9, atol=1e-15)
        # Beyond the dynamic block the states are random walks: the prior keeps the posterior.
        np.testing.assert_array_equal(rec.x_prior[k, models.N_DYNAMIC:], rec.x_post[k - 1, models.N_DYNAMIC:])
    # Adapted (the default): the same prediction but for the hip torque error's own variance,
    # whose process noise is the tick's adapted variance, within [floor, configured] (1 - a^2).
    est = ExtendedKalmanEstimator(CONTEXT)
    rec = recorded(est, frames)
    params, j = est.params, models.X_HIP_TORQUE
    for k in (N_CAL + 2, N_CAL + 500, 2599):
        F[:models.N_DYNAMIC, :models.N_DYNAMIC] = rec.F[k]
        predicted = F @ rec.P_post[k - 1] @ F.T + Q
        added = rec.P_prior[k, j, j] - (predicted[j, j] - Q[j, j])
        predicted[j, j] = rec.P_prior[k, j, j]
        np.testing.assert_allclose(rec.P_prior[k], predicted, rtol=1e-9, atol=1e-15)
        decay = 1.0 - rec.F[k][j, j] ** 2
        assert (params.hip_torque_error_min_std_nm**2 * decay * (1 - 1e-9) <= added
                <= params.hip_torque_error_std_nm**2 * decay * (1 + 1e-9))


def dense_rts(rec, n_block):
    """The RTS written plainly: full F, numpy's solve."""
    n = rec.x_post.shape[1]
    xs, Ps = rec.x_post.copy(), rec.P_post.copy()
    F = np.eye(n)
    for k in range(len(xs) - 2, -1, -1):
        if not rec.link[k + 1]:
            continue
        F[:n_block, :n_block] = rec.F[k + 1]
        C = np.linalg.solve(rec.P_prior[k + 1], F @ rec.P_post[k]).T
        xs[k] = rec.x_post[k] + C @ (xs[k + 1] - rec.x_prior[k + 1])
        Ps[k] = rec.P_post[k] + C @ (Ps[k + 1] - rec.P_prior[k + 1]) @ C.T
    return xs, Ps


def test_smoothed_ekf_equals_dense_rts_on_its_records(case):
    _, run = case
    frames = run.frames[:2600]
    rec = recorded(ExtendedKalmanEstimator(CONTEXT), frames)
    ours = smooth(rec)
    xs, Ps = dense_rts(rec, models.N_DYNAMIC)
    # P_prior's condition number (about 1e10: rates against scale errors) bounds the agreement.
    np.testing.assert_allclose(ours.x, xs, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.P[:, :4, :4], Ps[:, :4, :4], rtol=1e-6, atol=1e-14)
    assert ours.prior_not_positive_definite == 0


@pytest.mark.parametrize("scenario", ["balance", "walking"])
def test_the_smoother_carries_the_release_back_into_the_hold(scenario):
    # Held still in cal_gyros the filter keeps its covariance (rates held at zero), so the
    # information of the first seconds of balance or walking flows back into the hold: the
    # operator's lean (balance) and the ticks before the first double stance (walking) are
    # known afterwards. Measured (seed 4, 12 s), theta RMS over the hold, filtered / smoothed:
    # balance 1.94 / 0.16 mrad, walking 14.2 / 0.12 mrad (the filter's first 9 ticks at its
    # prior, 0.2 rad off, before the first double stance).
    data = scenarios.generate(scenario, seed=4, seconds=12.0)
    filtered, smoothed = smooth_run(registry.create("ekf", estimator_context(data.metadata)), data.frames)
    x = model_state(data.truth)
    hold = data.frames["robot_mode"] == ROBOT_MODES["cal_gyros"]
    err_f = filtered["theta"][hold] - x[hold, 0]
    err_s = smoothed["theta"][hold] - x[hold, 0]
    rms_f, rms_s = np.sqrt(np.mean(err_f**2)), np.sqrt(np.mean(err_s**2))
    assert rms_s < 0.2 * rms_f
    # Within the smoothed covariance (3 sigma at every tick of the hold).
    assert np.all(err_s**2 <= 9.0 * smoothed.covariance[hold, 0, 0])


def test_smoothed_ekf_beats_the_filter_and_stays_consistent(case):
    truth, run = case
    filtered, smoothed = smooth_run(ExtendedKalmanEstimator(CONTEXT), run.frames)
    x = model_state(truth)
    k = slice(N_CAL + 2000, None)  # after the start-up transient
    rms_f = np.sqrt(np.mean((filtered["theta"][k] - x[k, 0]) ** 2))
    rms_s = np.sqrt(np.mean((smoothed["theta"][k] - x[k, 0]) ** 2))
    assert rms_s < 0.75 * rms_f
    # The smoothed covariance is smaller, and theta's error stays within it (the filter's tuning
    # is conservative in theta, docs/fusion.md: the smoothed normalised error is below 1 too).
    assert np.all(smoothed.covariance[k, 0, 0] <= filtered.covariance[k, 0, 0] * (1 + 1e-9))
    z2 = (smoothed["theta"][k] - x[k, 0]) ** 2 / smoothed.covariance[k, 0, 0]
    assert z2.mean() < 1.0
    # Flags and labels are the filter's; the biases are smoothed too.
    np.testing.assert_array_equal(smoothed["reset_applied"], filtered["reset_applied"])
    assert np.all(np.isfinite(smoothed["gyro_bias_outer_rad_s"][N_CAL:]))
