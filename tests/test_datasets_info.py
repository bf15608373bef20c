"""``info``: channels, counts, time range, truth, and every kind of bad input counted."""

import json

import numpy as np
from synthetic_logs import make_dataset

from ranger_est.cli.main import main
from ranger_est.datasets.dataset import write_dataset
from ranger_est.datasets.info import log_info
from ranger_est.datasets.quality import InputMonitor, InputPolicy
from ranger_est.datasets.schema import SCHEMA_VERSION


def _bad_log(tmp_path):
    data = make_dataset(1000, seed=2)
    t = data.frames["t_ms"]
    t[100] = t[99]  # duplicate
    t[200] = t[199] - 10  # out of order
    t[300:] += 50  # a 52 ms gap before tick 300
    data.frames["gyro_outer_adc"][400:403] = np.nan
    data.frames["gyro_inner_adc"][500] = np.inf
    path = tmp_path / "bad.mcap"
    write_dataset(path, data)
    return path, data


def test_info_counts_channels_and_bad_input(tmp_path):
    path, data = _bad_log(tmp_path)
    info = log_info(path)
    assert info["schema_version"] == SCHEMA_VERSION and info["truth"] is True
    assert {c["topic"]: c["messages"] for c in info["channels"]} == {
        "/ranger/frames": 1000,
        "/ranger/truth": 1000,
    }
    f = info["frames"]
    assert f["count"] == 1000 and f["time_range_ms"] == [0, int(data.frames["t_ms"].max())]
    assert f["duplicate_timestamps"] == 1 and f["out_of_order_timestamps"] == 1
    assert f["gaps"] == 1 and f["max_gap_ms"] == 52
    assert f["tick_period_ms"] == 2.0
    assert f["nan_readings"]["gyro_outer_adc"] == 3 and f["inf_readings"] == {"gyro_inner_adc": 1}
    assert f["empty_fields"] == ["accel_x_adc", "accel_x_filtered"]
    assert info["metadata"]["seed"] == 2


def test_info_cli_json_and_text(tmp_path, capsys):
    path, _ = _bad_log(tmp_path)
    assert main(["dataset", "info", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["frames"]["gaps"] == 1
    assert main(["dataset", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "duplicate timestamps 1, out of order 1, gaps > 20 ms 1 (longest 52 ms)" in text


def test_monitor_policy_decisions_split_across_blocks():
    data = make_dataset(12)
    frames = data.frames
    frames["t_ms"] = [0, 2, 2, 4, 1, 6, 40, 42, 44, 44, 46, 48]
    frames["gyro_outer_adc"][8] = np.nan
    frames["hip_counts"][10] = np.inf
    whole = InputMonitor(InputPolicy(gap_ms=20)).check(frames)
    monitor = InputMonitor(InputPolicy(gap_ms=20))
    parts = [monitor.check(frames[a:b]) for a, b in ((0, 5), (5, 9), (9, 12))]
    accept = np.concatenate([p.accept for p in parts])
    missing = np.concatenate([p.input_missing for p in parts])
    np.testing.assert_array_equal(accept, whole.accept)
    np.testing.assert_array_equal(missing, whole.input_missing)
    np.testing.assert_array_equal(accept, [1, 1, 0, 1, 0, 1, 1, 1, 1, 0, 1, 1])
    # Tick 6 follows a 34 ms gap; tick 8 lost its gyro; tick 10's infinite counter became NaN.
    np.testing.assert_array_equal(np.flatnonzero(missing), [6, 8, 10])
    assert np.isnan(np.concatenate([p.frames for p in parts])["hip_counts"][10])
    assert (monitor.duplicates, monitor.out_of_order, monitor.gaps) == (2, 1, 1)
