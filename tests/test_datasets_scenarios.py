"""Scenario registry: deterministic datasets through the sensor suite, and the CLI round trip."""

import json

import numpy as np
import pytest

from ranger_est.cli.main import main
from ranger_est.datasets import scenarios
from ranger_est.datasets.dataset import read_dataset, write_dataset
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import SensorSuite, SensorSuiteParameters
from ranger_est.sim.hold import held_then_balancing

NAMES = list(scenarios.available())


def test_registry_names():
    assert set(NAMES) >= {"walking", "rest", "balance"}
    assert set(NAMES) <= {"walking", "rest", "encoder-calibration", "balance", "balance-closed-loop"}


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


def test_balance_scenario_is_the_hold_then_the_generator_through_the_suite():
    data = scenarios.generate("balance", seed=8, seconds=10.0)
    truth_seq, sensor_seq = np.random.SeedSequence(8).spawn(2)
    truth_rng = np.random.default_rng(truth_seq)
    lean = truth_rng.normal(0.0, scenarios.HOLD_LEAN_STD_RAD)
    x0 = np.array([lean[0], 0.0, lean[1], 0.0])
    truth = held_then_balancing(10.001, truth_rng, x0=x0, hold_s=scenarios.HOLD_S, dt_s=0.001)
    assert data.truth.tobytes() == truth.tobytes()
    frames = SensorSuite(SensorSuiteParameters()).frames(truth, np.random.default_rng(sensor_seq))
    frames["robot_mode"] = ROBOT_MODES["balance"]
    frames["robot_mode"][: int(scenarios.HOLD_S * 1000)] = ROBOT_MODES["cal_gyros"]
    assert data.frames.tobytes() == frames.tobytes()
    assert data.metadata.mode == "balance" and data.metadata.robot.m_b == pytest.approx(2.6015)
    held = slice(0, int(scenarios.HOLD_S * 1000))
    assert np.all(data.truth["theta_outer"][held] == x0[0])
    assert np.all(data.truth["theta_outer_dot"][held] == 0.0)
    # released at the end of the hold: the robot moves, and the truth-fed LQR catches it
    assert data.truth["theta_outer_dot"][int(scenarios.HOLD_S * 1000) + 50] != 0.0
    assert np.max(np.abs(data.truth["theta_outer"])) < 0.1


def test_walking_scenario_holds_still_then_walks_on_a_consistent_path():
    data = scenarios.generate("walking", seed=2, seconds=8.0)
    held = slice(0, int(scenarios.HOLD_S * 1000))
    truth = data.truth
    assert np.all(data.frames["robot_mode"][held] == ROBOT_MODES["cal_gyros"])
    assert np.all(truth["theta_outer_dot"][held] == 0.0) and np.all(truth["hip_x_dot"][held] == 0.0)
    assert np.all(truth["contact_outer"][held] == 1) and np.all(truth["contact_inner"][held] == 1)
    assert np.all(truth["stance"][held] == 1)  # inner (stance) leg in front, C-2.2.2
    assert truth["theta_inner"][0] > truth["theta_outer"][0]
    # rates are the time derivatives of the warped angles (central differences, 1 ms ticks)
    dt = 1e-3
    for name in ("theta_outer", "theta_inner", "hip_x", "hip_y"):
        fd = (truth[name][2:] - truth[name][:-2]) / (2 * dt)
        np.testing.assert_allclose(fd, truth[f"{name}_dot"][1:-1], atol=2e-3)
    # and the walk reaches its own speed after the ramp
    assert np.mean(truth["hip_x_dot"][-3000:]) > 0.3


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
