"""The EKF across time gaps in a log (issue 15, item 3): a gap up to ``max_gap_s`` is predicted
as the ticks it lost; a longer one restarts the motion states, keeps the sensor states, and is
flagged; both recover the filter's nominal accuracy."""

from __future__ import annotations

import numpy as np
import pytest

from ranger_est.datasets.dataset import Dataset
from ranger_est.datasets.scenarios import generate
from ranger_est.fusion.ekf import EKFParameters, ExtendedKalmanEstimator
from ranger_est.records import FRESH_FIELDS
from ranger_est.reports.scoring import estimator_context, state_errors

#: A 2 s and a 5 s gap (frames removed), s: (start, end).
GAPS = ((10.0, 12.0), (18.0, 23.0))


@pytest.fixture(scope="module")
def balance():
    return generate("balance", 3, 30.0)


def _without(data, spans):
    t = data.frames["t_ms"] / 1000.0
    keep = np.ones(len(t), bool)
    for a, b in spans:
        keep &= ~((t > a) & (t < b))
    return Dataset(data.truth[keep], data.frames[keep], data.metadata)


def _rms_theta(data, est, a, b):
    t = data.frames["t_ms"] / 1000.0
    err = state_errors(est, data.truth)[:, 0]
    window = (t >= a) & (t < b)
    return float(np.sqrt(np.mean(err[window] ** 2)))


def test_long_gaps_restart_flag_and_recover_nominal_accuracy(balance):
    """Before: 6.7 rad of error after the 2 s gap and 47 rad after the 5 s one, never recovered.
    Now: one restart per gap (reset_applied on the first tick after it), and from 1 s after the
    gap the theta error is the gapless run's to within 0.5 mrad RMS (measured: about 1.0 vs 0.9
    and 0.8 vs 0.7 mrad)."""
    context = estimator_context(balance.metadata)
    gapped = _without(balance, GAPS)
    full = ExtendedKalmanEstimator(context).run(balance.frames)
    est = ExtendedKalmanEstimator(context).run(gapped.frames)
    t = gapped.frames["t_ms"] / 1000.0
    after_gap = np.flatnonzero(np.diff(t) > 0.1) + 1
    assert t[after_gap].tolist() == pytest.approx([12.0, 23.0], abs=0.002)
    restarts = np.flatnonzero(est["reset_applied"])
    assert set(after_gap) <= set(restarts) and len(restarts) <= len(after_gap) + 1  # + the start
    for _, end in GAPS:
        nominal = _rms_theta(balance, full, end + 1.0, end + 5.0)
        assert _rms_theta(gapped, est, end + 1.0, end + 5.0) < nominal + 5e-4
        assert _rms_theta(gapped, est, end + 1.0, end + 5.0) < 2e-3
    # The sensor states survive a restart: the gyro bias estimate jumps by less than 1 mrad/s.
    k = after_gap[1]
    assert abs(est["gyro_bias_outer_rad_s"][k] - est["gyro_bias_outer_rad_s"][k - 1]) < 1e-3


def test_a_short_gap_is_predicted_as_the_ticks_it_lost(balance):
    """A 60 ms gap (below max_gap_s) gives, within 1e-9, the estimates of the same log with the
    60 ms kept but every reading absent (each lost tick a prediction without an update, the
    hip torque command held), on the ticks after it; and the filterpy path agrees."""
    frames = balance.frames[:12000]
    t = frames["t_ms"] / 1000.0
    lost = (t > 8.0) & (t < 8.061)
    assert lost.sum() == 60
    absent = frames.copy()
    for name in FRESH_FIELDS:
        if name not in ("hip_torque_cmd_nm", "robot_mode", "contact_outer", "contact_inner",
                        "ankle_outer_torque_cmd_nm", "ankle_inner_torque_cmd_nm"):
            absent[name][lost] = np.nan
    before = np.flatnonzero(lost)[0] - 1
    absent["hip_torque_cmd_nm"][lost] = frames["hip_torque_cmd_nm"][before]
    absent["hip_pwm"][lost] = frames["hip_pwm"][before]
    context = estimator_context(balance.metadata)
    # Without the hip-torque variance adaptation (a running mean updated once per tick, so once
    # for the whole gap) the two agree to rounding; with it, to 1e-4.
    fixed = EKFParameters(hip_torque_adapt_s=0.0)
    gap = ExtendedKalmanEstimator(context, fixed).run(frames[~lost])
    ref = ExtendedKalmanEstimator(context, fixed).run(absent)
    assert not gap["reset_applied"][before + 1:].any()
    np.testing.assert_allclose(gap.states, ref.states[~lost], rtol=0, atol=1e-9)
    adapted = ExtendedKalmanEstimator(context).run(frames[~lost])
    np.testing.assert_allclose(adapted.states, ExtendedKalmanEstimator(context).run(absent).states[~lost],
                               rtol=0, atol=1e-4)
    filterpy = ExtendedKalmanEstimator(context, EKFParameters(backend="filterpy")).run(frames[~lost][:8200])
    np.testing.assert_allclose(filterpy.states, adapted.states[:8200], rtol=0, atol=1e-9)


def test_max_gap_is_a_checked_setting():
    from ranger_est.errors import ParameterError

    with pytest.raises(ParameterError, match="max_gap_s"):
        EKFParameters(max_gap_s=float("nan"))
    with pytest.raises(ParameterError, match="max_gap_s must be > 0"):
        EKFParameters(max_gap_s=0.0)
