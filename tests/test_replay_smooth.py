"""``replay --smooth``: the streamed, spooled smoothing of a log equals the in-memory smoothing of
the same frames (independent path: batch run, records in memory), its scores equal the RMS
against the simulated truth, the filtered topic is unchanged, and bad requests fail in one line."""

import json

import numpy as np
import pytest

from ranger_est.cli.main import main
from ranger_est.datasets.dataset import write_dataset
from ranger_est.datasets.mcap_log import LogReader
from ranger_est.datasets.replay import estimator_context, replay
from ranger_est.datasets.scenarios import generate
from ranger_est.datasets.schema import ESTIMATE_UNIT_NAMES
from ranger_est.errors import ParameterError
from ranger_est.fusion import registry
from ranger_est.fusion.smoothing import smooth_run
from ranger_est.model.truth_record import model_state

STATE = ("theta_rad", "theta_dot_rad_s", "phi_rad", "phi_dot_rad_s")  # as logged


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    data = generate("balance", 4, 9.0)  # 9001 ticks: three chunks of the backward pass
    path = tmp_path_factory.mktemp("smooth") / "balance.mcap"
    write_dataset(path, data)
    return path, data


@pytest.fixture(scope="module")
def replayed(log, tmp_path_factory):
    path, _ = log
    out = tmp_path_factory.mktemp("smooth-out") / "out.mcap"
    result = replay(path, ["ekf"], out, smooth=True)
    return out, result


def test_streamed_smoothing_equals_the_in_memory_smoothing(log, replayed):
    path, data = log
    out, result = replayed
    est = registry.create("ekf", estimator_context(LogReader(path).metadata))
    filtered, smoothed = smooth_run(est, data.frames)
    reader = LogReader(out)
    streamed = reader.read_topic("/ranger/estimate/ekf-smoothed")
    plain = reader.read_topic("/ranger/estimate/ekf")
    assert len(streamed) == len(data.frames) == result.estimates["ekf-smoothed"]["written"]
    for name in ("theta", "theta_dot", "phi", "phi_dot", "stance_leg_angle", "swing_leg_angle",
                 "gyro_bias_outer_rad_s"):
        logged = ESTIMATE_UNIT_NAMES.get(name, name)  # the log's name carries the unit
        np.testing.assert_allclose(streamed[logged], smoothed[name], rtol=0, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(plain[logged], filtered[name], rtol=0, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(streamed["cov_theta_theta"], smoothed.covariance[:, 0, 0], rtol=1e-12, atol=0)
    np.testing.assert_allclose(streamed["cov_theta_phi_dot"], smoothed.covariance[:, 0, 3], rtol=1e-9, atol=1e-18)
    np.testing.assert_array_equal(streamed["t_ms"], data.frames["t_ms"])
    np.testing.assert_array_equal(streamed["reset_applied"], plain["reset_applied"])
    # The filtered topic carries the EKF's innovations (schema v2); the smoothed one has none.
    for name in filtered.innovations.dtype.names:
        np.testing.assert_array_equal(plain[name], filtered.innovations[name], err_msg=name)
        assert np.isnan(streamed[name]).all(), name
    assert np.isfinite(plain["nis"]).mean() > 0.7
    assert result.estimates["ekf-smoothed"]["prior_not_positive_definite"] == 0


def test_smoothed_scores_are_the_rms_against_truth_and_beat_the_filter(log, replayed):
    _, data = log
    out, result = replayed
    x = model_state(data.truth)
    est = LogReader(out).read_topic("/ranger/estimate/ekf-smoothed")
    e = np.stack([est[n] for n in STATE], axis=-1) - x
    s = result.scores["ekf-smoothed"]
    assert s["rmse_theta_rad"] == pytest.approx(np.sqrt(np.mean(e[:, 0] ** 2)), rel=1e-12)
    assert s["rmse_phi_dot_rad_s"] == pytest.approx(np.sqrt(np.mean(e[:, 3] ** 2)), rel=1e-12)
    assert s["max_abs_theta_rad"] == pytest.approx(np.abs(e[:, 0]).max(), rel=1e-12)
    err = LogReader(out).read_topic("/ranger/error/ekf-smoothed")
    np.testing.assert_allclose(err["theta_rad"], e[:, 0], rtol=0, atol=1e-15)
    # The end of the log is the filter's own answer; the rest is better.
    assert s["abs_theta_at_end_rad"] == pytest.approx(result.scores["ekf"]["abs_theta_at_end_rad"], rel=1e-9)
    assert s["rmse_theta_dot_rad_s"] < 0.75 * result.scores["ekf"]["rmse_theta_dot_rad_s"]


def test_smoothing_leaves_the_filtered_topic_unchanged(log, replayed, tmp_path):
    path, _ = log
    out, result = replayed
    replay(path, ["ekf"], tmp_path / "plain.mcap")
    a = LogReader(tmp_path / "plain.mcap").read_topic("/ranger/estimate/ekf")
    b = LogReader(out).read_topic("/ranger/estimate/ekf")
    assert a.tobytes() == b.tobytes()


def test_cli_json_scores_both_and_refuses_an_estimator_without_records(log, tmp_path, capsys):
    path, _ = log
    with pytest.raises(ParameterError, match="'legacy' estimator cannot be smoothed"):
        replay(path, ["legacy"], tmp_path / "x.mcap", smooth=True)
    assert not (tmp_path / "x.mcap").exists()
    assert main(["replay", str(path), "--estimators", "ekf", "--out", str(tmp_path / "o.mcap"), "--smooth",
                 "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert sorted(doc["estimators"]) == ["ekf", "ekf-smoothed"]
    assert doc["estimators"]["ekf-smoothed"]["rmse_theta_rad"] < doc["estimators"]["ekf"]["rmse_theta_rad"]
