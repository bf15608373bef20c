"""Scenario registry: deterministic datasets through the sensor suite, and the CLI round trip."""

import json

import numpy as np
import pytest

from ranger_est.cli.main import main
from ranger_est.datasets import scenarios
from ranger_est.datasets.dataset import read_dataset, write_dataset
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import SensorSuite, SensorSuiteParameters
from ranger_est.sim.balance_truth import generate_balance_truth

NAMES = list(scenarios.available())


def test_registry_names():
    assert set(NAMES) >= {"walking", "rest", "balance"}
    assert set(NAMES) <= {"walking", "rest", "encoder-calibration", "balance"}


@pytest.mark.parametrize("name", NAMES)
def test_scenarios_are_deterministic_and_span_zero_to_seconds(name, tmp_path):
    a = scenarios.generate(name, seed=3, seconds=2.0)
    dt_ms = 1000.0 / SensorSuiteParameters().nominal.loop_rate_hz
    assert len(a) == round(2000 / dt_ms) + 1
    assert a.frames["t_ms"][0] == 0 and a.frames["t_ms"][-1] == 2000
    np.testing.assert_allclose(a.truth["t_s"], a.frames["t_ms"] / 1000.0, atol=1e-12)
    write_dataset(tmp_path / "a.mcap", a)
    write_dataset(tmp_path / "b.mcap", scenarios.generate(name, seed=3, seconds=2.0))
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    c = scenarios.generate(name, seed=4, seconds=2.0)
    assert c.frames.tobytes() != a.frames.tobytes()
    back = read_dataset(tmp_path / "a.mcap")
    assert back.metadata == a.metadata
    assert back.metadata.scenario == name and back.metadata.seed == 3 and back.metadata.seconds == 2.0
    assert back.metadata.sensors == SensorSuiteParameters()
    assert set(np.unique(a.frames["robot_mode"])) <= set(ROBOT_MODES.values())


def test_balance_scenario_is_the_generator_through_the_suite():
    data = scenarios.generate("balance", seed=8, seconds=1.0)
    truth_seq, sensor_seq = np.random.SeedSequence(8).spawn(2)
    truth = generate_balance_truth(1.001, np.random.default_rng(truth_seq), dt_s=0.001)
    assert data.truth.tobytes() == truth.tobytes()
    frames = SensorSuite(SensorSuiteParameters()).frames(truth, np.random.default_rng(sensor_seq))
    frames["robot_mode"] = ROBOT_MODES["balance"]
    assert data.frames.tobytes() == frames.tobytes()
    assert data.metadata.mode == "balance" and data.metadata.robot.m_b == pytest.approx(2.6015)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="unknown scenario 'wobble'; registered: "):
        scenarios.generate("wobble", seed=1, seconds=1.0)
    with pytest.raises(ValueError, match="seconds must be a positive"):
        scenarios.generate("rest", seed=1, seconds=0.0)
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        scenarios.generate("rest", seed=-1, seconds=1.0)


def test_cli_generate_info_replay(tmp_path, capsys):
    log = tmp_path / "bal.mcap"
    assert main(["dataset", "list", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert [s["name"] for s in listed["scenarios"]] == NAMES
    assert main(["dataset", "generate", "balance", "--seed", "2", "--seconds", "10", "--out", str(log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ticks"] == 10001
    assert main(["dataset", "generate", "balance", "--seed", "2", "--seconds", "10", "--out", str(log)]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["dataset", "info", str(log), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["truth"] and info["frames"]["count"] == 10001 and info["frames"]["gaps"] == 0
    assert info["metadata"]["scenario"] == "balance"
    out = tmp_path / "est.mcap"
    assert main(["replay", str(log), "--estimators", "truth", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    scores = doc["estimators"]["truth"]
    assert doc["ticks"] == 10001 and scores["abs_theta_at_10s_rad"] == 0.0
    assert scores["abs_theta_at_60s_rad"] is None
