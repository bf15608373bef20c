"""``ranger-est sensors noise``: JSON keys, readable tables, errors in one line."""

from __future__ import annotations

import json

from ranger_est.cli.main import main

KEYS = {
    "drift_theta_mean_rad", "drift_theta_max_rad", "drift_phi_mean_rad", "drift_phi_max_rad",
    "rate_noise_theta_p60", "rate_noise_theta_p90", "rate_noise_phi_p60", "rate_noise_phi_p90", "trials",
}


def test_noise_json_has_exactly_the_issue_keys(capsys):
    assert main(["sensors", "noise", "--trials", "3", "--seconds", "2", "--seed", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == KEYS and out["trials"] == 3
    assert all(out[k] > 0 for k in KEYS)


def test_noise_readable_tables_show_the_paper_beside(capsys):
    assert main(["sensors", "noise", "--trials", "2", "--seconds", "1"]) == 0
    text = capsys.readouterr().out
    assert "Table 3" in text and "Table 4" in text and "0.0750" in text and "0.0175" in text


def test_bad_input_is_one_line_with_exit_code_2(capsys):
    assert main(["sensors", "noise", "--trials", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--trials" in err
