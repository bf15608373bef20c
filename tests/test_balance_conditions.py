"""The closed loop's study conditions and failure accounting: hip friction and model error as
settings, the settings echoed in every JSON document, non-finite estimates counted and warned
about, and the main job's second table (the robot as it is)."""

from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

import ranger_est
from ranger_est import strict_json
from ranger_est.cli.main import main
from ranger_est.fusion import registry
from ranger_est.fusion.base import Estimate, Estimator
from ranger_est.fusion.complementary import ComplementaryFilter
from ranger_est.loop import monte_carlo, run_trial
from ranger_est.loop.actuator import ActuatorParameters
from ranger_est.loop.config import (
    ROBOT_MODEL_ERROR,
    ClosedLoopConfig,
    HandlingProcedure,
    ModelError,
)

CONFIG = ClosedLoopConfig(balance_s=1.0, procedure=HandlingProcedure(calibration_s=0.2))


class GapsEstimator(Estimator):
    """The complementary filter with every 97th estimate NaN (an estimator that fails at times)."""

    name = "test-gaps"
    PERIOD = 97

    def __init__(self, context) -> None:
        self.inner = ComplementaryFilter.from_context(context)
        self.k = 0

    def reset(self) -> None:
        self.inner.reset()
        self.k = 0

    def step(self, frame) -> Estimate:
        record = self.inner.step(frame).record.copy()
        self.k += 1
        if self.k % self.PERIOD == 0:
            record["phi_dot"] = np.nan
        return Estimate(record)

    def run(self, frames):
        raise NotImplementedError


registry.register("test-gaps", GapsEstimator, "test: the complementary filter with NaN gaps")


def test_friction_and_model_error_settings():
    hardware = ActuatorParameters.with_hardware_friction()
    cfg = CONFIG.with_friction("hardware")
    assert (cfg.actuator.coulomb_friction_nm, cfg.actuator.current_friction_ratio) == (0.66, 0.1)
    assert cfg.actuator.backlash_rad == CONFIG.actuator.backlash_rad == hardware.backlash_rad
    assert cfg.friction_setting() == "hardware" and cfg.with_friction("off").friction_setting() == "off"
    assert replace(cfg, actuator=replace(cfg.actuator, coulomb_friction_nm=0.3)).friction_setting() == "custom"
    robot = CONFIG.robot_as_it_is()
    assert robot.friction_setting() == "hardware" and robot.model_error == ROBOT_MODEL_ERROR == ModelError(0.1, 0.01)
    s = robot.settings()
    assert s["friction"] == "hardware" and s["model_error"] == {"mass_fraction": 0.1, "com_offset_m": 0.01}
    assert (s["release"], s["hip_encoder"], s["x_axis"], s["seconds"]) == ("full", "motor", False, 1.0)
    with pytest.raises(ValueError, match="friction must be one of"):
        CONFIG.with_friction("sticky")


def test_nonfinite_estimates_are_counted_and_the_loop_commands_no_torque():
    r = run_trial(CONFIG, "test-gaps", "robust", 3, 0, engine="fused", record=True)
    s = r.series
    bal = slice(s.release_tick, len(s.truth) if r.balanced else len(s.truth) - 1)
    x = np.stack([s.estimates[n][bal] for n in ("theta", "theta_dot", "phi", "phi_dot")], -1)
    bad = ~np.all(np.isfinite(x), axis=-1)
    assert r.nonfinite_estimates == int(bad.sum()) > 5
    # The command computed on a non-finite estimate is zero.
    np.testing.assert_array_equal(s.command_nm[bal][bad], 0.0)
    assert r.summary()["nonfinite_estimates"] == r.nonfinite_estimates
    phi = s.truth["theta_inner"][bal] - s.truth["theta_outer"][bal]
    assert r.hip_swing_rms_rad == pytest.approx(float(np.sqrt(np.mean(phi**2))), rel=1e-12)


def test_nonfinite_estimates_pooled_in_the_summary_and_warned_once(monkeypatch):
    monkeypatch.setattr(monte_carlo, "_NONFINITE_WARNED", set())
    pairs = [("test-gaps", "lqr"), ("truth", "lqr")]
    with pytest.warns(RuntimeWarning, match="'test-gaps' estimator gave non-finite estimates in 2 of 2"):
        results = monte_carlo.run_study(CONFIG, pairs, 3, 2, workers=1, engine="fused")
    gaps = monte_carlo.summarize(results[("test-gaps", "lqr")])
    assert gaps.nonfinite_estimates == sum(r.nonfinite_estimates for r in results[("test-gaps", "lqr")]) > 0
    assert gaps.trials_with_nonfinite == 2
    assert monte_carlo.summarize(results[("truth", "lqr")]).nonfinite_estimates == 0
    doc = gaps.as_json()
    assert doc["nonfinite_estimates"] == gaps.nonfinite_estimates and "hip_swing_rms_rad" in doc
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        monte_carlo.run_study(CONFIG, pairs[:1], 3, 1, workers=1, engine="fused")  # once only


def test_single_study_json_echoes_every_setting(capsys):
    assert main(["balance", "--estimator", "truth", "--controller", "lqr", "--trials", "1", "--seconds", "0.5",
                 "--workers", "1", "--friction", "hardware", "--model-error", "0.1,0.01", "--seed", "4",
                 "--json"]) == 0
    doc = strict_json.loads(capsys.readouterr().out)
    s = doc["settings"]
    assert s["friction"] == "hardware" and s["friction_coulomb_nm"] == 0.66
    assert s["model_error"] == {"mass_fraction": 0.1, "com_offset_m": 0.01}
    assert (s["seed"], s["trials"], s["seconds"], s["release"], s["hip_encoder"], s["x_axis"]) == (
        4, 1, 0.5, "full", "motor", False)
    assert s["estimator_options"] == {} and s["library_version"]
    assert doc["estimator"] == "truth" and doc["nonfinite_estimates"] == 0 and doc["hip_swing_rms_rad"] > 0


def test_main_job_writes_the_nominal_table_and_the_robot_as_it_is(tmp_path, capsys):
    out = tmp_path / "job"
    assert main(["balance", "--compare", "--estimators", "truth,complementary", "--controllers", "lqr,standby",
                 "--trials", "1", "--seconds", "0.5", "--workers", "1", "--out", str(out), "--json"]) == 0
    text = capsys.readouterr().out
    assert "NaN" not in text
    doc = strict_json.loads(text)
    assert doc["settings"]["friction"] == "off" and doc["settings"]["model_error"]["mass_fraction"] == 0.0
    assert [(r["estimator"], r["controller"]) for r in doc["results"]] == [
        ("truth", "lqr"), ("truth", "standby"), ("complementary", "lqr"), ("complementary", "standby")]
    for row in doc["results"]:
        for key in ("estimator", "controller", "trials", "balanced_fraction", "median_time_to_fall_s",
                    "torque_rms_nm", "theta_error_rms_rad", "nonfinite_estimates", "hip_swing_rms_rad"):
            assert key in row
    robot = doc["robot_as_it_is"]
    assert robot["settings"]["friction"] == "hardware"
    assert robot["settings"]["model_error"] == {"mass_fraction": 0.1, "com_offset_m": 0.01}
    # The second table: the robot's estimators with the paper's and the robust controller.
    assert [(r["estimator"], r["controller"]) for r in robot["results"]] == [("truth", "lqr"), ("complementary", "lqr")]
    # The study's size, in both outputs: 2 x 2 pairs and 1 x 2 on the robot as it is, 1 trial each.
    assert doc["study"] == {"tables": 2, "pairs": 6, "trials_per_pair": 1, "seconds_per_trial": 0.5,
                            "trials": 6, "trial_seconds_at_most": 3.0}
    md = (out / "compare.md").read_text()
    assert "## The robot as modelled" in md and "## The robot as it is" in md
    assert md.startswith("Study: 6 trials of 0.5 s after the release (2 estimators x 2 controllers x 1 "
                         "trials + 2 estimators x 1 controllers x 1 trials); balanced means still up 0.5 s")
    assert "`ranger-est balance --compare --full --out DIR`" in md
    assert json.loads((out / "compare.json").read_text())["robot_as_it_is"]["settings"]["friction"] == "hardware"


def _studies_run(monkeypatch, argv):
    """The (config, estimators, controllers, trials) of every comparison ``argv`` runs, without
    running them (``compare_studies`` recorded, ``write_comparison_tables`` skipped)."""
    from ranger_est.cli import balance

    runs = []

    def fake_compare_studies(studies, seed, trials, **_):
        runs.extend((config, list(estimators), list(controllers), trials)
                    for config, estimators, controllers in studies)
        return [None] * len(studies)

    monkeypatch.setattr(balance, "compare_studies", fake_compare_studies)
    monkeypatch.setattr("ranger_est.reports.closed_loop.write_comparison_tables", lambda *a, **k: {})
    monkeypatch.setattr("ranger_est.reports.closed_loop.main_job_json",
                        lambda *a: {"config": {}, "robot_as_it_is": {"config": {}}})
    assert main(argv + ["--json"]) == 0
    return runs


def test_compare_defaults_are_the_small_study_and_full_is_the_full_one(monkeypatch, capsys):
    # The README's first command: lqr and robust, 16 trials of 30 s, then the robot as it is.
    (nominal, robot) = _studies_run(monkeypatch, ["balance", "--compare", "--out", "x"])
    assert nominal[1:] == (["truth", "legacy", "complementary", "ekf"], ["lqr", "robust"], 16)
    assert nominal[0].balance_s == 30.0 and nominal[0].settings()["friction"] == "off"
    assert robot[1:] == (["truth", "complementary", "ekf"], ["lqr", "robust"], 16)
    assert robot[0].balance_s == 30.0 and robot[0].settings()["friction"] == "hardware"
    # --full: every controller and 60 s trials (the robot as it is keeps its two controllers).
    (nominal, robot) = _studies_run(monkeypatch, ["balance", "--compare", "--full", "--out", "x"])
    assert nominal[2] == ["standby", "lqr", "lqr-relaxed", "lqr-theta", "lqg", "robust"]
    assert (nominal[0].balance_s, nominal[3], robot[0].balance_s, robot[2]) == (60.0, 16, 60.0, ["lqr", "robust"])
    # Explicit flags override either study's defaults.
    (nominal, _) = _studies_run(monkeypatch, ["balance", "--compare", "--full", "--seconds", "45", "--trials",
                                              "20", "--controllers", "lqr", "--out", "x"])
    assert (nominal[0].balance_s, nominal[2], nominal[3]) == (45.0, ["lqr"], 20)


def test_full_applies_to_compare_only(capsys):
    assert main(["balance", "--estimator", "truth", "--full"]) == 2
    assert "--full applies to --compare" in capsys.readouterr().err


def test_compare_json_is_strict_and_echoes_every_setting(tmp_path, capsys):
    # The issue's shape: {"settings": {...}, "results": [{...}, ...]}, strict JSON (a pair that
    # never fell has no median time to fall: null, not NaN), every setting of the flags echoed.
    assert main(["balance", "--compare", "--estimators", "truth", "--controllers", "lqr", "--release", "leash",
                 "--hip-encoder", "joint", "--x-axis", "--friction", "hardware", "--model-error", "0.05,0.005",
                 "--seed", "5", "--trials", "1", "--seconds", "0.5", "--workers", "1", "--out", str(tmp_path / "j"),
                 "--json"]) == 0
    text = capsys.readouterr().out
    doc = json.loads(text, parse_constant=lambda name: pytest.fail(f"non-strict JSON token {name}"))
    assert doc["settings"] == {
        "release": "leash", "hip_encoder": "joint", "x_axis": True, "friction": "hardware",
        "friction_coulomb_nm": 0.66, "friction_current_ratio": 0.1,
        "model_error": {"mass_fraction": 0.05, "com_offset_m": 0.005}, "estimator_options": {},
        "seconds": 0.5, "seed": 5, "trials": 1, "library_version": ranger_est.__version__,
    }
    (row,) = doc["results"]
    assert (row["estimator"], row["controller"], row["trials"], row["balanced_fraction"]) == ("truth", "lqr", 1, 1.0)
    assert row["median_time_to_fall_s"] is None and '"median_time_to_fall_s": null' in text
    assert row["nonfinite_estimates"] == 0 and row["torque_rms_nm"] > 0 and row["theta_error_rms_rad"] == 0.0


def test_compare_with_a_condition_flag_writes_one_table(tmp_path, capsys):
    out = tmp_path / "friction"
    assert main(["balance", "--compare", "--estimators", "truth", "--controllers", "lqr", "--friction", "hardware",
                 "--trials", "1", "--seconds", "0.5", "--workers", "1", "--out", str(out), "--json"]) == 0
    doc = strict_json.loads(capsys.readouterr().out)
    assert doc["settings"]["friction"] == "hardware" and "robot_as_it_is" not in doc
    assert main(["balance", "--compare", "--estimators", "truth", "--controllers", "lqr", "--no-robot-table",
                 "--trials", "1", "--seconds", "0.5", "--workers", "1", "--out", str(tmp_path / "b"),
                 "--json"]) == 0
    assert "robot_as_it_is" not in strict_json.loads(capsys.readouterr().out)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["balance", "--estimator", "truth", "--model-error", "0.1"], "--model-error takes MASS_FRACTION,COM_OFFSET_M"),
        (["balance", "--estimator", "truth", "--model-error", "a,b"], "--model-error takes"),
        (["balance", "--estimator", "truth", "--model-error", "1.5,0.01"], "--model-error: ModelError.mass_fraction"),
        (["balance", "--estimator", "truth", "--estimators", "ekf"], "--estimators applies to --compare"),
        (["balance", "--compare", "--out", "x", "--estimators", "ekf,nope"], "unknown estimator 'nope'"),
        (["balance", "--compare", "--out", "x", "--controllers", "lqr,lqr"], "--controllers names a value twice"),
    ],
)
def test_condition_flags_bad_input_is_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_friction_choices_are_argparse_choices(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["balance", "--estimator", "truth", "--friction", "sticky"])
    assert exc.value.code == 2 and "--friction: invalid choice: 'sticky'" in capsys.readouterr().err


def test_the_ekf_balances_the_robot_as_it_is_and_the_old_model_does_not():
    # The robot as it is (hardware friction, +-10 % / +-1 cm model error): the EKF with its
    # defaults keeps every one of these trials up; without the hip torque error state (the old
    # model: the commanded torque taken as exact) every one falls within seconds, as the
    # complementary filter with the old pendulum reference does (docs/closed_loop.md, ablation:
    # 20 / 20 against 0 / 20 and 0 / 20, falls at 2.8 s and 4.0 s median).
    base = replace(ClosedLoopConfig(), balance_s=15.0).robot_as_it_is()
    old_ekf = replace(base, estimator_options={"ekf": {"hip_torque_error_std_nm": 0.0}})
    pendulum = replace(base, estimator_options={"complementary": {"balance_reference": "pendulum"}})
    pairs = [("ekf", "robust")]
    new = monte_carlo.summarize(monte_carlo.run_study(base, pairs, 7, 3, workers=1)[pairs[0]])
    old = monte_carlo.summarize(monte_carlo.run_study(old_ekf, pairs, 7, 3, workers=1)[pairs[0]])
    cf_pairs = [("complementary", "robust")]
    cf = monte_carlo.summarize(monte_carlo.run_study(pendulum, cf_pairs, 7, 3, workers=1)[cf_pairs[0]])
    assert new.balanced_fraction == 1.0 and new.nonfinite_estimates == 0
    assert old.balanced_fraction == 0.0 and old.median_time_to_fall_s < 10.0
    assert cf.balanced_fraction == 0.0 and cf.median_time_to_fall_s < 10.0
