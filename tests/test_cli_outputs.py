"""What users parse and read: strict JSON from every command and file, readable numbers, and the
small user-visible bugs of issue 15 (Figure 3's title, info's "None", a start past the fall
angle, the commanded vs applied peak torque, the overwrite message)."""

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.text import Text
from synthetic_logs import make_dataset

from ranger_est import strict_json
from ranger_est.cli.common import human_number
from ranger_est.cli.main import main
from ranger_est.control import DEFAULT_DESIGN
from ranger_est.datasets.dataset import write_dataset
from ranger_est.loop.config import ClosedLoopConfig, HandlingProcedure
from ranger_est.loop.monte_carlo import compare
from ranger_est.model import RobotParameters
from ranger_est.reports.closed_loop import write_comparison
from ranger_est.reports.paper_figures import figure_builders
from ranger_est.sim import BalanceCriterion
from ranger_est.sim.batch import simulate_batch
from ranger_est.sim.nonlinear import simulate_nonlinear

PACKAGE = Path(__file__).resolve().parents[1] / "ranger_est"


def strict(text: str):
    """json.loads that rejects NaN/Infinity tokens (as jq and browsers do)."""
    return strict_json.loads(text)


def run_json(capsys, argv):
    code = main(argv + ["--json"])
    out, err = capsys.readouterr()
    assert code == 0, f"{argv}: {err}"
    return strict(out)


# --- strict JSON -----------------------------------------------------------------------------


def test_strict_json_writes_null_for_non_finite_numbers():
    doc = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": np.float64("nan"),
           "d": np.array([1.0, np.nan]), "e": (1, np.int64(2)), 3: np.bool_(True)}
    text = strict_json.dumps(doc)
    assert "NaN" not in text and "Infinity" not in text
    assert strict(text) == {"a": None, "b": [None, None, 1.5], "c": None, "d": [1.0, None],
                            "e": [1, 2], "3": True}
    assert json.dumps({"x": math.nan}) == '{"x": NaN}'  # what the standard library would write
    with pytest.raises(ValueError, match="NaN is not JSON"):
        strict('{"x": NaN}')
    with pytest.raises(ValueError, match="Infinity is not JSON"):
        strict("[-Infinity]")


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "synthetic.mcap"
    write_dataset(path, make_dataset(600, seed=3))
    return path


def test_every_command_prints_strict_json(capsys, tmp_path, log_path):
    """One cheap call of every subcommand with --json, parsed by a strict parser."""
    out = str(tmp_path)
    commands = [
        ["simulate", "--theta0", "0.04"],
        ["simulate", "--theta0", "0.6"],
        ["analyze", "damping", "--R", "0.03"],
        ["analyze", "basin", "--R", "0.03", "--tol", "1e-2", "--seconds", "2"],
        ["analyze", "robustness", "--R", "0.03", "--tol", "1e-2", "--seconds", "2"],
        ["figures", "--quick", "--only", "figB-4", "--out", f"{out}/figures"],
        ["sensors", "noise", "--trials", "2", "--seconds", "1"],
        ["dataset", "list"],
        ["dataset", "generate", "rest", "--seed", "1", "--seconds", "1", "--out", f"{out}/rest.mcap"],
        ["dataset", "info", str(log_path)],
        ["dataset", "export", str(log_path), "--format", "csv", "--out", f"{out}/log.csv"],
        ["dataset", "import", f"{out}/log.csv", "--format", "csv", "--out", f"{out}/again.mcap"],
        ["dataset", "example", "telemetry", "--seconds", "1", "--out", f"{out}/telemetry.txt"],
        ["dataset", "import", f"{out}/telemetry.txt", "--format", "ranger-daq", "--out", f"{out}/lab.mcap"],
        ["dataset", "example", "damaged", "--seconds", "1", "--out", f"{out}/damaged.mcap"],
        ["dataset", "import", f"{out}/damaged.mcap", "--format", "mcap", "--salvage",
         "--out", f"{out}/recovered.mcap"],
        ["replay", str(log_path), "--estimators", "truth,legacy", "--out", f"{out}/estimates.mcap"],
        ["balance", "--estimator", "truth", "--controller", "standby", "--trials", "1",
         "--seconds", "1", "--workers", "1"],
        ["bench", "--quick", "--datasets", "rest", "--estimators", "truth", "--controllers", "none",
         "--trials", "1", "--out", f"{out}/bench"],
    ]
    for argv in commands:
        run_json(capsys, argv)
    # The standby controller commands nothing: no torque spectrum peak, null (was NaN).
    doc = run_json(capsys, ["balance", "--estimator", "truth", "--controller", "standby",
                            "--trials", "1", "--seconds", "1", "--workers", "1"])
    assert doc["torque_hf_peak_hz"] is None
    assert strict((tmp_path / "bench" / "results.json").read_text())


def test_compare_json_file_is_strict(tmp_path):
    config = ClosedLoopConfig(balance_s=0.5, procedure=HandlingProcedure(calibration_s=0.2))
    comparison = compare(config, ["truth"], ["standby", "lqr"], seed=1, trials=1, workers=1)
    assert math.isnan(comparison.summaries[("truth", "standby")].torque_hf_peak_hz)
    write_comparison(tmp_path, comparison)
    written = strict((tmp_path / "compare.json").read_text())
    standby = [r for r in written["results"] if r["controller"] == "standby"]
    assert standby[0]["torque_hf_peak_hz"] is None


# --- readable numbers ------------------------------------------------------------------------


def test_human_numbers_drop_binary_round_off():
    assert human_number(22.115000000000002) == "22.115"
    assert human_number(0.1 + 0.2) == "0.3"
    assert human_number(2.0) == "2" and human_number(60000) == "60000"
    assert human_number(1234567.25) == "1234567.25"
    assert human_number(None) == "-" and human_number(math.nan) == "-"
    assert human_number(1e-7) == "1e-07"


def test_info_without_gaps_prints_no_none(capsys, log_path):
    assert main(["dataset", "info", str(log_path)]) == 0
    text = capsys.readouterr().out
    assert "None" not in text and "longest" not in text
    assert "gaps > 20 ms 0\n" in text and "tick 2 ms" in text


# --- Figure 3, a start past the fall angle, peak torques, the overwrite message ------------


def test_no_mathtext_string_in_the_package_holds_a_control_character():
    """A ``\\t`` in a non-raw string turns ``$\\theta$`` into a tab and "heta" (Figure 3's title)."""
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and "$" in node.value:
                if any(c in node.value for c in "\t\b\f\a\v\r"):
                    bad.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}")
    assert not bad


def test_figure_3_titles_render_theta():
    fig = figure_builders()["fig3"]()
    texts = [t.get_text() for t in fig.findobj(Text) if t.get_text()]
    assert not [t for t in texts if any(c in t for c in "\t\b\f\a\v")]
    assert any(r"($|\theta| > 0.5$ rad)" in t for t in texts)  # the nonlinear panel falls


@pytest.mark.parametrize("engine", ["numba", "numpy"])
def test_a_start_beyond_the_fall_angle_is_a_fall_at_t0(engine):
    gain = DEFAULT_DESIGN.gain(RobotParameters())
    x0 = np.array([[0.6, 0, 0, 0], [-0.6, 0, 0, 0], [0.5, 0, 0, 0], [0.01, 0, 0, 0]])
    criterion = BalanceCriterion(horizon_s=2.0)
    r = simulate_batch(x0, gain, criterion=criterion, engine=engine)
    assert r.fall_time_s[0] == 0.0 and r.fall_time_s[1] == 0.0
    np.testing.assert_array_equal(r.final_state[:2], x0[:2])
    np.testing.assert_allclose(r.peak_torque_nm[:2], np.abs(x0[:2] @ gain))  # the one command
    assert r.fall_time_s[2] > 0.0  # exactly at the fall angle is not beyond it: it falls later
    assert r.balanced[3]
    resp = simulate_nonlinear([0.6, 0, 0, 0], criterion=criterion)
    assert resp.fall_time_s == 0.0 and not resp.balanced and len(resp.t_s) == 1


def test_simulate_cli_past_the_fall_angle(capsys):
    doc = run_json(capsys, ["simulate", "--theta0", "0.6"])
    assert doc["balanced"] is False and doc["fall_time_s"] == 0.0
    assert main(["simulate", "--theta0", "0.6"]) == 0
    text = capsys.readouterr().out
    assert "balances" not in text and "fallen at t = 0 s" in text
    doc = run_json(capsys, ["simulate", "--theta0", "0.6", "--linear"])
    assert doc["balanced"] is False and doc["fall_time_s"] == 0.0


def test_simulate_reports_commanded_and_applied_peaks(capsys):
    doc = run_json(capsys, ["simulate", "--theta0", "0.04"])
    assert "peak_torque_nm" not in doc
    resp = simulate_nonlinear([0.04, 0, 0, 0])
    assert doc["peak_command_nm"] == pytest.approx(float(np.max(np.abs(resp.torque_command_nm))))
    assert doc["peak_command_nm"] > 100.0  # the command runs away as the robot falls
    assert doc["peak_applied_nm"] == pytest.approx(DEFAULT_DESIGN.saturation_nm)  # the motor's limit
    assert doc["saturated"] is True


def test_overwrite_message_fits_the_caller(capsys, tmp_path):
    out = tmp_path / "rest.mcap"
    argv = ["dataset", "generate", "rest", "--seed", "1", "--seconds", "1", "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"ranger-est dataset: error: output {out} already exists; use --force to overwrite"
    from ranger_est.datasets.scenarios import generate

    with pytest.raises(ValueError, match=r"already exists; pass force=True to overwrite$"):
        write_dataset(out, generate("rest", seed=1, seconds=1.0))
