"""Estimators started from a calibration (EKFParameters.with_calibration, --calibration FILE)."""

import json
from dataclasses import replace

import numpy as np
import pytest

from ranger_est.cli.main import main
from ranger_est.datasets.calibration_file import (
    CalibrationFile,
    read_calibration,
    write_calibration,
)
from ranger_est.datasets.dataset import write_dataset
from ranger_est.datasets.replay import estimator_context
from ranger_est.datasets.scenarios import generate
from ranger_est.fusion.calibration import calibrate
from ranger_est.fusion.calibration_record import PARAMETERS, CalibratedValue, Calibration
from ranger_est.fusion.ekf import ExtendedKalmanEstimator
from ranger_est.model.truth_record import model_state


@pytest.fixture(scope="module")
def walking():
    dataset = generate("walking", 3, 30.0)
    context = estimator_context(dataset.metadata)
    return dataset, context, calibrate(dataset.frames, context)


def _theta_rms(context, dataset, start):
    theta = ExtendedKalmanEstimator(context).run(dataset.frames).records["theta"]
    return float(np.sqrt(np.mean((theta[start:] - model_state(dataset.truth)[start:, 0]) ** 2)))


def test_a_sure_calibration_is_the_filters_state_at_the_release(walking):
    # Offsets and scales given with a sigma of 1e-9: the filter starts from them and no update can
    # move them in one tick, so the release tick's bias estimate is the calibrated offset (the
    # absolute offset, though the state is what is left after the at-rest mean).
    dataset, context, cal = walking
    values = {n: CalibratedValue.not_identified("m", "test") for n in PARAMETERS}
    values["gyro_offset_outer_rad_s"] = CalibratedValue(0.0123, 1e-9, "m")
    values["gyro_scale_error_inner"] = CalibratedValue(-0.0345, 1e-9, "m")
    sure = Calibration(values, "ranger-2008")
    ekf = ExtendedKalmanEstimator(replace(context, calibration=sure))
    k = cal.release_tick
    for frame in dataset.frames[: k + 1]:
        estimate = ekf.step(frame)
    assert float(estimate.record["gyro_bias_outer_rad_s"]) == pytest.approx(0.0123, abs=1e-8)
    assert ekf.state[12] == pytest.approx(-0.0345, abs=1e-8)
    # Set at the first tick; the scale's random walk (gyro_scale_walk_rts) widens it over the hold.
    held_s = cal.release_tick * context.sensors.nominal.dt_s
    walk = ekf.params.gyro_scale_walk_rts
    assert ekf.state_covariance[12, 12] == pytest.approx(1e-18 + walk**2 * held_s, rel=0.01)
    # The backlash and compliance follow the calibration; what it lacks stays nominal.
    assert ekf.params.half_backlash_rad == ExtendedKalmanEstimator(context).params.half_backlash_rad


def test_the_calibrated_filter_is_at_least_as_accurate(walking):
    dataset, context, cal = walking
    start = cal.release_tick
    nominal = _theta_rms(context, dataset, start)
    calibrated = _theta_rms(replace(context, calibration=cal), dataset, start)
    assert calibrated <= nominal, (calibrated, nominal)


def _log_and_calibration(walking, tmp_path):
    """The walking log written to ``walk.mcap`` and its calibration to ``cal.json``."""
    dataset, _, cal = walking
    log = tmp_path / "walk.mcap"
    write_dataset(log, dataset)
    path = tmp_path / "cal.json"
    write_calibration(path, CalibrationFile(cal, "walk.mcap", "0" * 64))
    return log, path, cal


def test_replay_records_the_calibration_and_refuses_a_bad_one(walking, tmp_path, capsys):
    log, path, cal = _log_and_calibration(walking, tmp_path)
    out = tmp_path / "out.mcap"
    assert main(["replay", str(log), "--estimators", "ekf", "--out", str(out), "--json", "--quiet",
                 "--calibration", str(path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["calibration"]["file"] == str(path) and len(doc["calibration"]["sha256"]) == 64
    path.write_text(path.read_text().replace('"version": 1', '"version": 7'))
    assert main(["replay", str(log), "--estimators", "ekf", "--out", str(out), "--force", "--quiet",
                 "--calibration", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and str(path) in err and "version" in err
    other = Calibration(cal.values, "ranger-2015", cal.release_tick)
    write_calibration(path, CalibrationFile(other, "walk.mcap", "0" * 64), force=True)
    assert main(["replay", str(log), "--estimators", "ekf", "--out", str(out), "--force", "--quiet",
                 "--calibration", str(path)]) == 2
    assert "ranger-2015" in capsys.readouterr().err


def test_bench_log_records_the_calibration(walking, tmp_path, capsys):
    log, path, _ = _log_and_calibration(walking, tmp_path)
    assert main(["bench", "--log", str(log), "--estimators", "ekf", "--out", str(tmp_path / "rep"),
                 "--json", "--quiet", "--calibration", str(path)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["log"]["calibration"]["file"] == str(path)
    assert main(["bench", "--quick", "--out", str(tmp_path / "rep2"), "--quiet", "--calibration", str(path)]) == 2
    assert "--calibration needs --log" in capsys.readouterr().err


def test_balance_trials_take_the_robots_part_of_a_calibration(walking, tmp_path, capsys):
    from ranger_est.cli.balance import _config
    from ranger_est.cli.main import build_parser as parser
    from ranger_est.loop.engines import nominal_context

    _, _, cal = walking
    path = tmp_path / "cal.json"
    write_calibration(path, CalibrationFile(cal, "walk.mcap", "0" * 64))
    args = parser().parse_args(["balance", "--estimator", "ekf", "--calibration", str(path)])
    context = nominal_context(_config(args, 5.0), "ekf")
    # Another power-on: the offsets stay out, the scales and the backlash come in.
    assert not context.calibration.values["gyro_offset_outer_rad_s"].identified
    assert context.calibration.values["gyro_scale_error_outer"] == cal.values["gyro_scale_error_outer"]
    assert args.calibration_used["sha256"] == read_calibration(path).sha256
    path.write_text("{}")
    assert main(["balance", "--estimator", "ekf", "--trials", "1", "--calibration", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "format" in err and str(path) in err


def test_both_backends_start_from_the_calibration_alike(walking):
    dataset, context, cal = walking
    frames = dataset.frames[: cal.release_tick + 300]
    calibrated = replace(context, calibration=cal)
    compiled = ExtendedKalmanEstimator(calibrated).run(frames)
    reference = ExtendedKalmanEstimator(replace(calibrated, options={"backend": "filterpy"})).run(frames)
    np.testing.assert_allclose(compiled.states, reference.states, atol=1e-9)
    np.testing.assert_allclose(compiled.records["gyro_bias_outer_rad_s"],
                               reference.records["gyro_bias_outer_rad_s"], atol=1e-9)
