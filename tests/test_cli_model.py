"""CLI: ``simulate``, ``analyze`` and ``figures`` (JSON, readable output, errors, files)."""

import json

import numpy as np
import pytest

from ranger_est.cli.main import main
from ranger_est.control import DEFAULT_DESIGN
from ranger_est.model import RobotParameters
from ranger_est.reports.paper_figures import (
    QUICK_SETTINGS,
    FigureSettings,
    figure_builders,
    write_paper_figures,
)
from ranger_est.sim import BalanceCriterion

P = RobotParameters()


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def run_json(capsys, *argv):
    code, out, err = run(capsys, *argv, "--json")
    assert code == 0, err
    return json.loads(out)


def test_simulate_section_4_3_cases(capsys):
    r = run_json(capsys, "simulate", "--theta0", "0.02")
    assert r["balanced"] and not r["saturated"] and r["fall_time_s"] is None
    assert r["peak_command_nm"] == pytest.approx(4.978, abs=1e-3)
    assert r["peak_applied_nm"] == r["peak_command_nm"]  # within the 5 N m limit
    np.testing.assert_allclose(r["gain"], DEFAULT_DESIGN.gain(P), rtol=1e-12)
    ev = np.array(r["closed_loop_eigenvalues"])
    assert ev.shape == (4, 2) and np.all(ev[:, 0] < 0)
    r = run_json(capsys, "simulate", "--theta0", "0.03")
    assert r["balanced"] and r["saturated"]
    r = run_json(capsys, "simulate", "--theta0", "0.04")
    assert not r["balanced"] and 1.9 < r["fall_time_s"] < 2.1
    r = run_json(capsys, "simulate", "--theta0", "0.04", "--linear")
    assert r["balanced"] and r["model"] == "linear" and r["saturated"]


def test_simulate_options_reach_the_design(capsys):
    r = run_json(capsys, "simulate", "--theta0", "0.03", "--R", "0.3", "--output", "com",
                 "--foot-mass", "0.2", "--saturation", "6", "--seconds", "5", "--phi0", "0.1",
                 "--theta-dot0", "0.01", "--phi-dot0", "-0.1")
    assert r["balanced"]
    from ranger_est.control import BalanceDesign

    np.testing.assert_allclose(r["gain"], BalanceDesign(R=0.3, output="com", foot_mass_kg=0.2).gain(P))


def test_simulate_readable_output(capsys):
    code, out, _ = run(capsys, "simulate", "--theta0", "0.04")
    assert code == 0
    assert "falls at t = 1.98" in out and "saturates the hip motor" in out and "gain K" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["simulate", "--R", "-1"], "BalanceDesign.R must be a positive"),
        (["simulate", "--seconds", "0"], "horizon_s must be positive"),
        (["simulate", "--theta0", "nan"], "x0 must be 4 finite numbers"),
        (["simulate", "--foot-mass", "-0.1"], "foot_mass_kg"),
        (["analyze", "basin", "--R", "0.03,abc"], "'abc' is not a number"),
        (["analyze", "robustness", "--R", "0.03,-1"], "--R values must be positive"),
        (["analyze", "basin", "--R", "0.03", "--tol", "0"], "tol must be positive"),
    ],
)
def test_bad_input_is_one_line_naming_the_problem(capsys, argv, message):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert message in err and len(err.strip().splitlines()) == 1


def test_analyze_damping(capsys):
    rows = run_json(capsys, "analyze", "damping", "--R", "0.01,0.03,1")
    assert [row["R"] for row in rows] == [0.01, 0.03, 1.0]
    re_parts = np.array([[e[0] for e in row["eigenvalues"]] for row in rows])
    assert np.all(re_parts < 0.0)
    assert np.all(np.diff(re_parts.min(axis=1)) > 0.0)  # fastest pair slows as R grows


def test_analyze_basin_and_robustness(capsys):
    rows = run_json(capsys, "analyze", "basin", "--R", "0.03")
    assert rows[0]["R"] == 0.03 and 0.03 <= rows[0]["max_initial"] < 0.04
    assert rows[0]["state"] == "theta" and rows[0]["unit"] == "rad"
    rows = run_json(capsys, "analyze", "robustness", "--R", "0.3", "--output", "com",
                    "--foot-mass", "0.2", "--tol", "1e-5")
    assert rows[0]["max_offset"] == pytest.approx(0.013, rel=0.1)
    rows = run_json(capsys, "analyze", "basin", "--R", "0.03,0.3", "--state", "phi_dot",
                    "--engine", "numpy", "--seconds", "1", "--tol", "1e-2")
    assert rows[0]["unit"] == "rad/s" and len(rows) == 2


def test_analyze_readable_output(capsys):
    code, out, _ = run(capsys, "analyze", "robustness", "--R", "0.03", "--state", "phi", "--tol", "1e-3")
    assert code == 0 and "delta-phi* (rad)" in out and "0.03" in out


def test_figures_command_writes_every_png_and_refuses_to_overwrite(capsys, tmp_path):
    out_dir = tmp_path / "figs"
    result = run_json(capsys, "figures", "--out", str(out_dir), "--quick")
    names = {p.split("/")[-1] for p in result["files"]}
    expected = {"fig3.png", "fig4.png", "fig5.png"} | {f"figB-{k}.png" for k in range(1, 9)}
    assert names == expected
    for name in expected:
        assert (out_dir / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, _, err = run(capsys, "figures", "--out", str(out_dir), "--quick", "--only", "fig4")
    assert code == 2 and "already exist" in err
    before = (out_dir / "fig4.png").read_bytes()
    code, _, _ = run(capsys, "figures", "--out", str(out_dir), "--quick", "--only", "fig4", "--force")
    assert code == 0
    assert (out_dir / "fig4.png").read_bytes() == before  # deterministic bytes
    assert not list(out_dir.glob("*.tmp"))
    code, _, err = run(capsys, "figures", "--out", str(out_dir), "--only", "fig9")
    assert code == 2 and "unknown figure(s) fig9" in err


def test_every_axis_is_labelled_with_units():
    tiny = FigureSettings(R_values=(0.03, 0.3), foot_masses_kg=(0.0, 0.2), R_for_mass_curves=(0.03,),
                          tol_rad=1e-2, criterion=BalanceCriterion(horizon_s=2.0))
    for name, build in figure_builders(tiny).items():
        fig = build()
        for ax in fig.axes:
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                assert "(" in label and label.rstrip().endswith(")"), (name, label)


def test_write_paper_figures_subset(tmp_path):
    paths = write_paper_figures(tmp_path, settings=QUICK_SETTINGS, only=["figB-4"])
    assert [p.name for p in paths] == ["figB-4.png"] and paths[0].stat().st_size > 10_000
