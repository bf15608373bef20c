"""Benchmark report: known errors scored exactly end to end, tables, files, determinism, CLI, logs."""

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from ranger_est.cli.main import main
from ranger_est.datasets import scenarios
from ranger_est.datasets.dataset import Dataset, write_dataset
from ranger_est.fusion import registry
from ranger_est.fusion.base import Estimates, Estimator, empty_estimates
from ranger_est.model.truth_record import model_state
from ranger_est.reports import document
from ranger_est.reports.bench import bench
from ranger_est.reports.log_report import bench_log
from ranger_est.reports.render import render_markdown, write_report
from ranger_est.reports.report import EXPECTED_ESTIMATORS, BenchSettings
from ranger_est.reports.scoring import resolve_estimators
from ranger_est.reports.standard_datasets import (
    DERIVED_DATASETS,
    generate_dataset,
    resolve_datasets,
)
from ranger_est.sensors.gyro_noise import PAPER_TABLE3, PAPER_TABLE4

DRIFT_THETA = 0.002  # rad/s: theta error grows as 0.002 t
DRIFT_PHI = -0.0035  # rad/s
RATE_BIAS = 0.004  # rad/s, constant theta_dot error
RATE_NOISE = 0.012  # rad/s, +- alternating phi_dot error
SIGMA = np.array([0.01, 0.004, 0.02, 0.012])  # covariance diagonal of test_drift, sqrt


class KnownDrift(Estimator):
    """Test estimator: truth plus a known error, with a constant diagonal covariance."""

    name = "test_drift"
    needs_truth = True
    stateless = True

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, frame, truth=None):
        raise NotImplementedError("batch only")

    def run(self, frames, truth=None):
        n = len(frames)
        t = (frames["t_ms"] - frames["t_ms"][0]) / 1000.0
        out = empty_estimates(n)
        out["t_ms"] = frames["t_ms"]
        x = model_state(truth)
        out["theta"] = x[:, 0] + DRIFT_THETA * t
        out["theta_dot"] = x[:, 1] + RATE_BIAS
        out["phi"] = x[:, 2] + DRIFT_PHI * t
        out["phi_dot"] = x[:, 3] + RATE_NOISE * (-1.0) ** np.arange(n)
        out["stance_leg_angle"] = truth["theta_outer"]
        out["swing_leg_angle"] = truth["theta_inner"]
        out["gated"] = (np.arange(n) % 1000 == 0) * 2
        out["reset_applied"] = np.arange(n) % 500 == 0
        return Estimates(out, np.broadcast_to(np.diag(SIGMA**2), (n, 4, 4)).copy())


class FromFrames(Estimator):
    """Test estimator that needs no truth: a constant angle, an alternating rate, resets."""

    name = "test_frames"
    offset = 0.01

    def reset(self) -> None:
        """Nothing to forget."""

    def step(self, frame):
        raise NotImplementedError("batch only")

    def run(self, frames):
        n = len(frames)
        out = empty_estimates(n)
        out["t_ms"] = frames["t_ms"]
        k = np.arange(n)
        out["theta"] = self.offset + 0.05 * (k >= n // 2)  # one reset jump of 0.05 rad
        out["theta_dot"] = 0.0
        out["phi"] = 0.2
        out["phi_dot"] = 0.003 * (-1.0) ** k
        out["reset_applied"] = k == n // 2
        return Estimates(out)


class FromFramesShifted(FromFrames):
    name = "test_frames_b"
    offset = 0.03


class Failing(FromFrames):
    name = "test_failing"

    def run(self, frames):
        raise RuntimeError("cannot run here")


for _cls in (KnownDrift, FromFrames, FromFramesShifted, Failing):
    if _cls.name not in registry.available():
        registry.register(_cls.name, lambda context, c=_cls: c(), "test only")

SETTINGS = BenchSettings(
    datasets=("rest", "balance"),
    estimators=("test_drift", "truth", "test_failing"),
    trials=2,
    seed=4,
    seconds=12.0,
    drift_marks_s=(10.0, 60.0),
    closed_loop_controllers=(),
)


@pytest.fixture(scope="module")
def report():
    return bench(SETTINGS)


def _start_of_integration(name):
    """Independent answer: the first tick after the scenario's leading calibration hold."""
    data = scenarios.generate(name, SETTINGS.seed, SETTINGS.seconds)
    t = (data.frames["t_ms"] - data.frames["t_ms"][0]) / 1000.0
    holding = data.frames["robot_mode"] == 1
    return float(t[np.argmax(~holding)]) if not holding.all() else 0.0


def test_known_error_is_scored_exactly(report):
    for name in ("rest", "balance"):
        s0 = _start_of_integration(name)  # rest: 0 (held throughout); balance: after the hold
        s = report.results["datasets"][name]["estimators"]["test_drift"]
        assert s["status"] == "ok" and s["trials"] == 2
        assert s["integration_start_s"] == {"min": s0, "max": s0}
        d = s["drift"]
        # the test error grows from t = 0, so 10 s after the start it is DRIFT (s0 + 10)
        assert d["theta"]["10s"]["mean_rad"] == pytest.approx((s0 + 10) * DRIFT_THETA, rel=1e-9)
        assert d["theta"]["10s"]["max_rad"] == pytest.approx((s0 + 10) * DRIFT_THETA, rel=1e-9)
        assert d["phi"]["10s"]["mean_rad"] == pytest.approx((s0 + 10) * abs(DRIFT_PHI), rel=1e-9)
        assert d["theta"]["10s"]["change_mean_rad"] == pytest.approx(10 * DRIFT_THETA, rel=1e-9)
        if s0 + 10 <= SETTINGS.seconds:
            assert d["theta"]["60s"]["trials"] == 0 and math.isnan(d["theta"]["60s"]["mean_rad"])
        n = s["rate_noise"]
        assert n["theta_dot"]["p60_rad_s"] == pytest.approx(RATE_BIAS)
        assert n["theta_dot"]["p90_rad_s"] == pytest.approx(RATE_BIAS)
        assert n["phi_dot"]["p90_rad_s"] == pytest.approx(RATE_NOISE)
        assert n["theta_dot"]["samples"] == 2 * 10_000  # ticks with s0 <= t < s0 + 10 s at 1 kHz
        # RMSE of a ramp a t over the ticks t = s0, s0 + 1 ms, ..., 12 s: independent numpy
        t = np.arange(int(round(s0 * 1000)), 12_001) / 1000.0
        assert s["rmse"]["theta_rad"] == pytest.approx(DRIFT_THETA * np.sqrt(np.mean(t**2)), rel=1e-9)
        assert s["rmse"]["theta_dot_rad_s"] == pytest.approx(RATE_BIAS)
        assert s["rmse"]["phi_dot_rad_s"] == pytest.approx(RATE_NOISE)
        assert s["max_abs_error"]["phi_rad"] == pytest.approx(12 * abs(DRIFT_PHI))
        # NEES of a diagonal covariance: sum of squared errors over variances, averaged
        e = np.column_stack([DRIFT_THETA * t, np.full_like(t, RATE_BIAS), DRIFT_PHI * t, np.full_like(t, RATE_NOISE)])
        assert s["nees"]["mean_nees"] == pytest.approx(np.mean(np.sum(e**2 / SIGMA**2, axis=1)), rel=1e-9)
        assert s["nees"]["n_runs"] == 2 and s["nees"]["ticks"] == len(t)
        assert s["gated"] == {"gated_measurements": 2 * 2 * 13, "ticks_with_gating": 2 * 13}
        assert s["resets"] == 2 * 25
        oracle = report.results["datasets"][name]["estimators"]["truth"]
        assert oracle["drift"]["theta"]["10s"]["max_rad"] == 0.0
        assert oracle["rmse"]["phi_dot_rad_s"] == 0.0 and oracle["nees"] is None


def test_failing_estimator_is_reported_not_fatal(report):
    s = report.results["datasets"]["rest"]["estimators"]["test_failing"]
    assert s == {"status": "failed", "message": "RuntimeError: cannot run here"}
    md = render_markdown(report.blocks)
    assert "RuntimeError: cannot run here" in md


def test_every_registered_estimator_is_picked_up_and_missing_ones_are_listed():
    names, absent = resolve_estimators()
    assert names == list(registry.available())
    assert absent == [n for n in EXPECTED_ESTIMATORS if n not in registry.available()]
    with pytest.raises(ValueError, match="unknown estimator"):
        resolve_estimators(["no_such_estimator"])
    datasets = resolve_datasets()
    assert [d for d in datasets if d not in DERIVED_DATASETS] == list(scenarios.available())
    assert datasets.index("rest-standby") == datasets.index("rest") + 1
    with pytest.raises(ValueError, match="unknown dataset"):
        resolve_datasets(["nowhere"])


def test_tables_hold_the_numbers_and_the_paper_values(report):
    md = render_markdown(report.blocks)
    assert "| paper, Table 3 | Average | 0.02 | 0.035 | — | — |" in md
    assert "| paper, Table 4 | 90 % | 0.007 | 0.0175 |" in md
    assert f"| `test_drift` | Average | {10 * DRIFT_THETA:.3g} | {10 * abs(DRIFT_PHI):.3g} | — | — |" in md
    for name in report.results["absent_estimators"]:
        assert f"| `{name}` | absent: not registered in this library |" in md


def test_report_opens_with_its_summary_and_contents_and_flags_no_oracle_zero(report):
    md = render_markdown(report.blocks)
    head = md[:md.index("## Estimators")]
    assert head.index("## Summary") < head.index("**Contents**")
    for name in SETTINGS.datasets:
        assert f"- [Dataset `{name}`](#dataset-{name})" in head
        assert f"- `{name}`: RMSE θ (rad), best first: `test_drift`" in head
    assert "| `truth` | 60 % | 0 | 0 |" in md  # the oracle's zeros are exact, not flagged
    # test_drift's NEES rows, one per dataset: the verdict column and the flag follow the band.
    rows = [line for line in md.splitlines() if line.startswith("| `test_drift` | ") and " – " in line]
    assert len(rows) == len(SETTINGS.datasets)
    for row, d in zip(rows, report.results["datasets"].values(), strict=True):
        nees = d["estimators"]["test_drift"]["nees"]
        inside = nees["band_lower"] <= nees["mean_nees"] <= nees["band_upper"]
        assert row.endswith("| consistent |") == inside
        assert ("⚠" in row) == (not inside)


def test_paper_rows_follow_the_legacy_rows():
    ok = {"status": "ok", "drift": {a: {"10s": {"mean_rad": 0.01, "max_rad": 0.03, "trials": 1}} for a in ("theta", "phi")},
          "rate_noise": {r: {"p60_rad_s": 0.001, "p90_rad_s": 0.002} for r in ("theta_dot", "phi_dot")}}
    paper3 = document._table3_rows("paper, Table 3", PAPER_TABLE3, (10.0, 60.0))
    assert paper3[1] == ["paper, Table 3", "Max", "0.075", "0.04", "—", "—"]
    table = document._drift_table({"ekf": ok, "legacy": ok, "truth": ok}, (10.0,), paper3)
    labels = [row[0] for row in table[2]]
    assert labels == ["`ekf`", "`ekf`", "`legacy`", "`legacy`", "paper, Table 3", "paper, Table 3", "`truth`", "`truth`"]
    noise = document._noise_table({"legacy": ok}, document._table4_rows("paper, Table 4", PAPER_TABLE4))
    assert [row[0] for row in noise[2]] == ["`legacy`", "`legacy`", "paper, Table 4", "paper, Table 4"]
    assert document._noise_table({"ekf": ok}, ["ref"])[2][-1] == "ref"  # no legacy: references last


def test_files_are_written_atomically_self_contained_and_never_overwritten(report, tmp_path):
    out = tmp_path / "rep"
    paths = write_report(report, out)
    assert [p.name for p in paths[:3]] == ["report.md", "report.html", "results.json"]
    assert sorted(p.name for p in paths[3:]) == report.results["figures"]
    for p in paths[3:]:
        assert p.read_bytes().startswith(b"\x89PNG")
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == len(report.pngs)
    assert 'src="' not in page.replace('src="data:image/png;base64,', "")
    results = json.loads((out / "results.json").read_text())
    assert results["datasets"]["rest"]["estimators"]["test_drift"]["drift"]["theta"]["60s"]["mean_rad"] is None
    assert results["datasets"]["rest"]["seeds"] == [4, 5]
    assert results["datasets"]["rest"]["provenance"]["sensors"]["__dataclass__"].endswith("SensorSuiteParameters")
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left
    with pytest.raises(ValueError, match="already exists"):
        write_report(report, out)
    write_report(report, out, force=True)


def test_same_settings_give_the_same_bytes(tmp_path):
    names = ("test_drift", "legacy") if "legacy" in registry.available() else ("test_drift",)
    settings = BenchSettings(datasets=("walking",), estimators=names, trials=1, seconds=11.0,
                                drift_marks_s=(10.0,), closed_loop_controllers=())
    a = write_report(bench(settings), tmp_path / "a")
    b = write_report(bench(settings), tmp_path / "b")
    assert len(a) == len(b) and {p.name for p in a} >= {"error_walking.png", "rate_noise_walking.png"}
    for pa, pb in zip(a, b, strict=True):
        assert pa.read_bytes() == pb.read_bytes(), pa.name


def test_cli_quick_twice_gives_identical_files_and_refuses_to_overwrite(tmp_path, capsys):
    args = ["bench", "--quick", "--trials", "1", "--datasets", "rest", "--estimators", "truth,test_drift"]
    assert main(args + ["--out", str(tmp_path / "a"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["settings"]["trials"] == 1 and list(doc["datasets"]) == ["rest"]
    assert main(args + ["--out", str(tmp_path / "b")]) == 0
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b").iterdir())
    for n in names:
        assert (tmp_path / "a" / n).read_bytes() == (tmp_path / "b" / n).read_bytes(), n
    capsys.readouterr()
    assert main(args + ["--out", str(tmp_path / "a")]) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(["bench", "--quick", "--datasets", "nowhere", "--out", str(tmp_path / "c")]) == 2
    assert "unknown dataset" in capsys.readouterr().err
    assert main(["bench", "--quick", "--controllers", "pid", "--out", str(tmp_path / "c")]) == 2
    assert "unknown controller(s) pid" in capsys.readouterr().err


def test_log_with_truth_gives_the_errors(tmp_path):
    path = tmp_path / "rest.mcap"
    write_dataset(path, scenarios.generate("rest", 2, 11.0))
    rep = bench_log(path, ["test_drift", "truth"], BenchSettings(drift_marks_s=(10.0, 60.0)))
    log = rep.results["log"]
    assert log["has_truth"] and log["ticks"] == 11_001 and log["path"] == "rest.mcap"
    s = log["estimators"]["test_drift"]
    assert s["drift"]["theta"]["10s"]["mean_rad"] == pytest.approx(10 * DRIFT_THETA, rel=1e-9)
    assert s["rate_noise"]["phi_dot"]["p60_rad_s"] == pytest.approx(RATE_NOISE)
    assert log["estimators"]["truth"]["rmse"]["theta_rad"] == 0.0
    assert "error_log.png" in rep.pngs
    write_report(rep, tmp_path / "out")


def test_log_without_truth_gives_noise_innovations_and_agreement(tmp_path):
    data = scenarios.generate("rest", 3, 4.0)
    path = tmp_path / "notruth.mcap"
    write_dataset(path, Dataset(None, data.frames, data.metadata))
    rep = bench_log(path, ["test_frames", "test_frames_b", "truth"], highpass_window_s=0.005)
    log = rep.results["log"]
    assert not log["has_truth"] and log["highpass_window_ticks"] == 5
    assert log["skipped"] == {"truth": "needs truth; this log has none"}
    s = log["estimators"]["test_frames"]
    # alternating +-0.003 minus the mean of 5 of them (+-0.003 / 5): 0.0024 everywhere
    assert s["rate_noise_highpass"]["phi_dot"]["p90_rad_s"] == pytest.approx(0.0024)
    assert s["rate_noise_highpass"]["theta_dot"]["p90_rad_s"] == 0.0
    assert s["reset_corrections"]["theta"] == {"resets": 1, "rms_correction_rad": pytest.approx(0.05),
                                               "max_abs_correction_rad": pytest.approx(0.05)}
    agree = rep.results["agreement"]["test_frames vs test_frames_b"]
    assert agree["theta_rad"] == pytest.approx(0.02) and agree["phi_rad"] == 0.0
    md = render_markdown(rep.blocks)
    assert "| test_frames vs test_frames_b | 0.02 |" in md
    write_report(rep, tmp_path / "out")


def test_rest_standby_calibrates_then_integrates():
    data = generate_dataset("rest-standby", 1, 3.0)
    t = (data.frames["t_ms"] - data.frames["t_ms"][0]) / 1000.0
    assert t[-1] == pytest.approx(5.0)  # 2 s of calibration, then the 3 s asked for
    assert np.all(data.frames["robot_mode"][t < 2.0] == 1) and np.all(data.frames["robot_mode"][t >= 2.0] == 0)
    plain = scenarios.generate("rest", 1, 5.0)
    for name in data.frames.dtype.names:
        if name != "robot_mode":
            assert np.array_equal(data.frames[name], plain.frames[name], equal_nan=True), name
    assert np.array_equal(data.truth, plain.truth)
    s = bench(BenchSettings(datasets=("rest-standby",), estimators=("test_drift",), trials=1,
                                  seconds=3.0, drift_marks_s=(1.0,), closed_loop_controllers=()))
    est = s.results["datasets"]["rest-standby"]["estimators"]["test_drift"]
    assert est["integration_start_s"]["min"] == 2.0
    assert est["drift"]["theta"]["1s"]["mean_rad"] == pytest.approx(3.0 * DRIFT_THETA)  # at t = 3 s


@pytest.mark.skipif("legacy" not in registry.available(), reason="the legacy estimator is not registered")
def test_report_reproduces_the_papers_table_3_with_the_legacy_estimator():
    settings = BenchSettings(datasets=("rest-standby",), estimators=("legacy",), trials=40, seconds=10.0,
                                drift_marks_s=(10.0,), closed_loop_controllers=())
    rep = bench(settings)
    d = rep.results["datasets"]["rest-standby"]["estimators"]["legacy"]["drift"]
    # issue 3: the means within +-25 % of the paper's 0.02 rad and 0.035 rad
    assert d["theta"]["10s"]["mean_rad"] == pytest.approx(PAPER_TABLE3["theta"]["mean_rad"], rel=0.25)
    assert d["phi"]["10s"]["mean_rad"] == pytest.approx(PAPER_TABLE3["phi"]["mean_rad"], rel=0.25)
    study = rep.results["noise_study"]
    assert study["status"] == "ok" and study["trials"] == 40 and study["calibration_s"] == 2.0
    md = render_markdown(rep.blocks)
    theta = study["table3"]["theta"]["mean_rad"]
    assert f"| sensors.noise_study | Average | {theta:.3g} |" in md


def test_closed_loop_section_scores_each_estimator_and_reports_failures():
    settings = BenchSettings(datasets=("rest",), estimators=("truth", "test_drift"), trials=1, seconds=1.0,
                                drift_marks_s=(0.5,), closed_loop_trials=2, closed_loop_seconds=1.5,
                                closed_loop_controllers=("lqr",))
    rep = bench(settings)
    closed = rep.results["closed_loop"]
    assert closed["status"] == "ok" and closed["balance_s"] == 1.5
    truth, drift = closed["results"]
    assert (truth["estimator"], truth["controller"], truth["status"]) == ("truth", "lqr", "ok")
    assert truth["trials"] == 2 and truth["balanced_fraction"] == 1.0 and truth["median_time_to_fall_s"] is None
    assert truth["theta_error_rms_rad"] == 0.0 and truth["falls"] == 0 and truth["fall_times_s"] == []
    lo, hi = truth["balanced_ci95"]
    assert hi == 1.0 and lo == pytest.approx(2 / (2 + 1.959964**2))  # Wilson interval, 2 of 2
    assert drift["status"] == "failed" and "NotImplementedError" in drift["message"]
    assert "closed_loop.png" in rep.pngs
    md = render_markdown(rep.blocks)
    assert "| `truth` | lqr | 1 | 0.34 – 1 | — | — |" in md
    skipped = bench(replace(settings, closed_loop_controllers=())).results["closed_loop"]
    assert skipped["status"] == "skipped"


def test_readme_python_example_runs(capsys):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("## Python example", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    assert len(code.strip().splitlines()) <= 11
    exec(compile(code, "README.md", "exec"), {})
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("estimator")
    for line, name in zip(lines[1:], ("legacy", "ekf"), strict=True):
        label, dtheta, dphi = line.split()
        assert label == name and 0.0 <= float(dtheta) < 1.0 and 0.0 <= float(dphi) < 1.0
