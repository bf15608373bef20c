"""Example inputs (``ranger-est dataset example``): the telemetry round trip, the damaged log."""

import json

import numpy as np
import pytest

from ranger_est.cli.main import main
from ranger_est.datasets.dataset import read_dataset
from ranger_est.datasets.examples import PERIOD_MS, write_example_damaged, write_example_telemetry
from ranger_est.datasets.ranger_daq import BUILTIN_CHANNELS, import_daq
from ranger_est.datasets.salvage import salvage_log
from ranger_est.datasets.scenarios import generate
from ranger_est.errors import LogError

SECONDS = 3.0


@pytest.fixture(scope="module")
def telemetry(tmp_path_factory):
    path = tmp_path_factory.mktemp("example") / "telemetry.txt"
    return path, write_example_telemetry(path, seed=2, seconds=SECONDS)


def test_telemetry_is_the_labs_format_with_the_2015_ids(telemetry):
    path, doc = telemetry
    lines = path.read_text().splitlines()
    assert len(lines) == doc["lines"]
    rows = [line.split("\t") for line in lines]
    assert all(len(r) == 3 for r in rows)
    ids = {int(r[0]) for r in rows}
    assert ids == {cid for cid, name in BUILTIN_CHANNELS.items() if name in PERIOD_MS}
    t = np.array([int(r[2]) for r in rows])
    assert np.all(np.diff(t) >= 0) and t[-1] == 1000 * SECONDS
    # Each channel at its own period: the hip angle every 2 ms, the contact estimate every 10 ms.
    hip = t[[int(r[0]) == 14 for r in rows]]
    assert set(np.diff(hip)) == {2}
    contact = t[[int(r[0]) == 177 for r in rows]]
    assert set(np.diff(contact)) == {10}


def test_telemetry_imports_back_into_the_scenarios_frames(telemetry, tmp_path):
    path, _ = telemetry
    report = import_daq(path, tmp_path / "lab.mcap")
    assert report["unknown_ids"] == [] and report["extra_channels"] == {"TIMESTAMP": int(SECONDS * 10) + 1}
    imported = read_dataset(tmp_path / "lab.mcap").frames
    original = generate("walking", seed=2, seconds=SECONDS).frames
    at = np.searchsorted(original["t_ms"], imported["t_ms"])
    np.testing.assert_array_equal(original["t_ms"][at], imported["t_ms"])
    original = original[at]
    exact = ("hip_counts", "ankle_outer_counts", "ankle_inner_counts", "contact_outer_raw",
             "contact_inner_raw", "contact_outer", "contact_inner")
    close = ("gyro_outer_adc", "hip_rate_counts_s", "ankle_outer_rate_counts_s",
             "ankle_inner_rate_counts_s", "hip_torque_cmd_nm", "ankle_outer_torque_cmd_nm",
             "ankle_inner_torque_cmd_nm")
    for field in exact + close:
        got = imported[field]
        read = np.isfinite(got)
        assert read.sum() > 100, field  # the field was read at many timestamps
        if field in exact:
            np.testing.assert_array_equal(got[read], original[field][read], err_msg=field)
        else:
            np.testing.assert_allclose(got[read], original[field][read], rtol=1e-12, atol=1e-9,
                                       err_msg=field)
    # Logged zeros are idle channels, not readings: a zero rate never reaches a frame.
    assert not np.any(imported["hip_rate_counts_s"] == 0.0)
    assert report["idle_zeros"] > 0


def test_examples_are_deterministic(telemetry, tmp_path):
    path, _ = telemetry
    again = tmp_path / "again.txt"
    write_example_telemetry(again, seed=2, seconds=SECONDS)
    assert again.read_bytes() == path.read_bytes()
    write_example_damaged(tmp_path / "a.mcap", seconds=SECONDS)
    write_example_damaged(tmp_path / "b.mcap", seconds=SECONDS)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    with pytest.raises(ValueError, match="exists"):
        write_example_telemetry(again, seed=2, seconds=SECONDS)


def test_damaged_log_is_truncated_and_salvage_recovers_the_start(tmp_path):
    damaged = tmp_path / "damaged.mcap"
    doc = write_example_damaged(damaged, seconds=SECONDS, keep_fraction=0.8)
    assert damaged.stat().st_size == doc["bytes_written"] and doc["bytes_cut"] > 0
    with pytest.raises(LogError):
        read_dataset(damaged)
    report = salvage_log(damaged, tmp_path / "recovered.mcap")
    assert report["truncated"]
    recovered = read_dataset(tmp_path / "recovered.mcap")
    whole = generate("balance", seed=1, seconds=SECONDS)
    assert 0 < len(recovered) < doc["ticks"] == len(whole)
    # What was recovered is the log's beginning, bit for bit.
    assert recovered.frames.tobytes() == whole.frames[: len(recovered)].tobytes()
    assert recovered.truth.tobytes() == whole.truth[: len(recovered)].tobytes()
    with pytest.raises(ValueError, match="keep_fraction"):
        write_example_damaged(tmp_path / "x.mcap", keep_fraction=1.0)


def test_cli_readme_commands(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["dataset", "example", "telemetry", "--out", "telemetry.txt", "--seconds", "2"]) == 0
    assert "telemetry lines" in capsys.readouterr().out
    assert main(["dataset", "import", "telemetry.txt", "--format", "ranger-daq", "--out", "lab.mcap"]) == 0
    assert "channel table: built-in" in capsys.readouterr().out
    assert main(["dataset", "example", "damaged", "--out", "damaged.mcap", "--seconds", "2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["out"] == "damaged.mcap" and doc["bytes_cut"] > 0
    assert main(["dataset", "import", "damaged.mcap", "--format", "mcap", "--salvage",
                 "--out", "recovered.mcap"]) == 0
    assert "file truncated" in capsys.readouterr().out
    assert main(["dataset", "example", "damaged", "--out", "damaged.mcap"]) == 2
    assert "already exists" in capsys.readouterr().err
