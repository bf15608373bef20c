"""Offline replay: streaming step calls, estimates and errors written, scores, bad input, CLI."""

import json
import os

import numpy as np
import pytest
from synthetic_logs import make_dataset

from ranger_est.cli.main import main
from ranger_est.datasets.dataset import write_dataset
from ranger_est.datasets.error_score import SCORE_NAMES
from ranger_est.datasets.mcap_log import LogReader
from ranger_est.datasets.metadata import LogMetadata
from ranger_est.datasets.replay import estimator_context, replay
from ranger_est.errors import LogError
from ranger_est.fusion import registry
from ranger_est.fusion.base import Estimate, Estimator, empty_estimates
from ranger_est.fusion.oracle import TruthPassthrough
from ranger_est.model import RobotParameters
from ranger_est.model.truth_record import model_state
from ranger_est.sensors.parameters import SensorSuiteParameters

SEEN: list = []
N = 15500  # ticks of the shared log


class Constant(Estimator):
    """Test estimator: a fixed state, and a record of every frame it was given."""

    name = "test_constant"

    def reset(self) -> None:
        SEEN.clear()

    def step(self, frame):
        SEEN.append(frame.copy())
        out = empty_estimates(1)[0]
        out["t_ms"] = frame["t_ms"]
        out["theta"], out["theta_dot"], out["phi"], out["phi_dot"] = 0.01, 0.0, 0.0, 0.0
        return Estimate(out, np.eye(4) * 1e-4)


class Exploding(Constant):
    name = "test_exploding"

    def step(self, frame):
        if frame["t_ms"] >= 1000:
            raise RuntimeError("estimator crashed")
        return super().step(frame)


for _cls in (Constant, Exploding):
    if _cls.name not in registry.available():
        registry.register(_cls.name, lambda context, c=_cls: c(), "test only")


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    data = make_dataset(N, dt_ms=4, seed=5)  # 62 s at 4 ms
    path = tmp_path_factory.mktemp("replay") / "log.mcap"
    write_dataset(path, data)
    return path, data


def test_truth_replay_writes_exact_estimates_and_zero_errors(log, tmp_path):
    path, data = log
    out = tmp_path / "out.mcap"
    result = replay(path, ["truth"], out)
    doc = result.as_json()
    assert doc["ticks"] == N and list(doc["estimators"]["truth"]) == list(SCORE_NAMES)
    assert all(v == 0.0 for v in doc["estimators"]["truth"].values())
    reader = LogReader(out)
    est = reader.read_topic("/ranger/estimate/truth")
    np.testing.assert_array_equal(
        np.stack([est[n] for n in ("theta_rad", "theta_dot_rad_s", "phi_rad", "phi_dot_rad_s")], axis=-1),
        model_state(data.truth),
    )
    np.testing.assert_array_equal(est["t_ms"], data.frames["t_ms"])
    err = reader.read_topic("/ranger/error/truth")
    assert len(err) == N and not err["theta_rad"].any()
    assert reader.metadata.source == "replay" and reader.metadata.seed == 5


def test_block_run_of_a_stateless_estimator_equals_the_step_loop(log, tmp_path, monkeypatch):
    path, _ = log
    replay(path, ["truth"], tmp_path / "block.mcap")
    monkeypatch.setattr(TruthPassthrough, "stateless", False)
    replay(path, ["truth"], tmp_path / "step.mcap")
    a = LogReader(tmp_path / "block.mcap").read_topic("/ranger/estimate/truth")
    b = LogReader(tmp_path / "step.mcap").read_topic("/ranger/estimate/truth")
    assert a.tobytes() == b.tobytes()


def test_scores_match_an_independent_computation(log, tmp_path):
    path, data = log
    result = replay(path, ["test_constant", "truth"], tmp_path / "out.mcap")
    assert len(SEEN) == N  # step called once per frame, streaming
    x = model_state(data.truth)
    e = np.array([0.01, 0.0, 0.0, 0.0]) - x
    s = result.scores["test_constant"]
    assert s["rmse_theta_rad"] == pytest.approx(np.sqrt(np.mean(e[:, 0] ** 2)), rel=1e-12)
    assert s["rmse_theta_dot_rad_s"] == pytest.approx(np.sqrt(np.mean(e[:, 1] ** 2)), rel=1e-12)
    assert s["rmse_phi_rad"] == pytest.approx(np.sqrt(np.mean(e[:, 2] ** 2)), rel=1e-12)
    assert s["rmse_phi_dot_rad_s"] == pytest.approx(np.sqrt(np.mean(e[:, 3] ** 2)), rel=1e-12)
    assert s["max_abs_theta_rad"] == pytest.approx(np.abs(e[:, 0]).max(), rel=1e-12)
    t = data.frames["t_ms"]
    assert s["abs_theta_at_10s_rad"] == pytest.approx(abs(e[np.argmax(t >= 10000), 0]), rel=1e-12)
    assert s["abs_theta_at_60s_rad"] == pytest.approx(abs(e[np.argmax(t >= 60000), 0]), rel=1e-12)
    assert s["abs_theta_at_end_rad"] == pytest.approx(abs(e[-1, 0]), rel=1e-12)
    est = LogReader(tmp_path / "out.mcap").read_topic("/ranger/estimate/test_constant")
    assert est["cov_theta_theta"][0] == 1e-4 and est["cov_theta_phi"][0] == 0.0


def test_short_log_and_log_without_truth_give_nulls(tmp_path):
    short = tmp_path / "short.mcap"
    write_dataset(short, make_dataset(3000))  # 6 s
    s = replay(short, ["test_constant"], tmp_path / "o1.mcap").scores["test_constant"]
    assert s["abs_theta_at_10s_rad"] is None and s["abs_theta_at_60s_rad"] is None
    assert s["rmse_theta_rad"] is not None
    bare = tmp_path / "bare.mcap"
    write_dataset(bare, make_dataset(100, truth=False))
    result = replay(bare, ["test_constant"], tmp_path / "o2.mcap")
    assert result.scores["test_constant"] == dict.fromkeys(SCORE_NAMES)
    assert list(LogReader(tmp_path / "o2.mcap").topics) == ["/ranger/estimate/test_constant"]
    with pytest.raises(LogError, match="'truth' estimator needs truth records"):
        replay(bare, ["truth"], tmp_path / "o3.mcap")
    assert not (tmp_path / "o3.mcap").exists()


def test_bad_input_policy_drops_flags_and_never_passes_infinities(tmp_path):
    data = make_dataset(400, seed=3)
    t = data.frames["t_ms"]
    t[50] = t[49]  # duplicate: dropped
    t[60] = t[59] - 4  # out of order: dropped
    t[200:] += 100  # gap before tick 200: flagged
    data.frames["gyro_outer_adc"][120] = np.nan  # present field missing: flagged
    data.frames["hip_counts"][130] = np.inf  # infinite: NaN for the estimator, flagged
    path = tmp_path / "bad.mcap"
    write_dataset(path, data)
    result = replay(path, ["test_constant", "truth"], tmp_path / "out.mcap")
    assert result.ticks == 398
    assert result.input["duplicate_timestamps"] == 1 and result.input["out_of_order_timestamps"] == 1
    assert result.input["gaps"] == 1 and result.input["ticks_flagged_input_missing"] == 3
    step = int(t[199] - t[198])
    assert result.as_json()["time_gaps"] == {"count": 1, "max_gap_ms": 100 + step, "threshold_ms": 20.0}
    seen = np.array(SEEN)
    assert len(seen) == 398 and np.all(np.diff(seen["t_ms"]) > 0)
    assert not np.isinf(seen["hip_counts"]).any() and np.isnan(seen["hip_counts"]).sum() == 1
    est = LogReader(tmp_path / "out.mcap").read_topic("/ranger/estimate/test_constant")
    flagged = est["t_ms"][est["input_missing"] == 1]
    np.testing.assert_array_equal(flagged, [t[120], t[130], t[200]])
    oracle = LogReader(tmp_path / "out.mcap").read_topic("/ranger/estimate/truth")
    assert len(oracle) == 398 and np.isfinite(oracle["theta_rad"]).all()


def test_existing_output_and_interrupted_run(log, tmp_path):
    path, _ = log
    out = tmp_path / "out.mcap"
    out.write_bytes(b"keep")
    with pytest.raises(ValueError, match="already exists"):
        replay(path, ["truth"], out)
    assert out.read_bytes() == b"keep"
    with pytest.raises(RuntimeError, match="estimator crashed"):
        replay(path, ["test_exploding"], out, force=True)
    assert out.read_bytes() == b"keep" and sorted(os.listdir(tmp_path)) == ["out.mcap"]


def test_replay_of_a_truncated_log_needs_salvage(log, tmp_path):
    path, _ = log
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: os.path.getsize(path) // 3])
    with pytest.raises(LogError, match="truncated"):
        replay(cut, ["truth"], tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()
    result = replay(cut, ["truth"], tmp_path / "out.mcap", salvage=True)
    assert N / 3 - 600 < result.ticks < N / 3 + 600 and result.salvage["truncated"]
    assert result.scores["truth"]["rmse_theta_rad"] == 0.0


def test_cli_json_is_exactly_the_documented_document(log, tmp_path, capsys):
    path, _ = log
    out = tmp_path / "cli.mcap"
    assert main(["replay", str(path), "--estimators", "truth,test_constant", "--out", str(out), "--json",
                 "--quiet"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert set(doc) == {"ticks", "estimators", "consistency"} and doc["ticks"] == N
    assert list(doc["estimators"]) == ["truth", "test_constant"] == list(doc["consistency"])
    assert list(doc["estimators"]["test_constant"]) == list(SCORE_NAMES)
    # Neither reports innovations; the constant's covariance gives a NEES, far outside its band.
    assert doc["consistency"]["test_constant"]["nis_in_band_fraction"] is None
    assert doc["consistency"]["test_constant"]["flags"] == ["nees_outside_band"]
    assert captured.err == ""  # --quiet: no progress lines on stderr
    assert main(["replay", str(path), "--estimators", "truth", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["replay", str(path), "--estimators", "nope", "--out", str(out), "--force"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown estimator(s) nope" in err


def test_estimator_context_prefers_the_recorded_nominal_parameters():
    true_robot, believed = RobotParameters().with_foot_mass(0.2), RobotParameters()
    suite = SensorSuiteParameters()
    ctx = estimator_context(LogMetadata(source="scenario", robot=true_robot, nominal_robot=believed,
                                        sensors=suite, mode="walking"))
    assert ctx.robot == believed and ctx.sensors == suite and ctx.mode == "walking"
    ctx = estimator_context(None)
    assert ctx.robot == RobotParameters() and ctx.sensors == SensorSuiteParameters()
