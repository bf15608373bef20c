"""The lab's telemetry as it comes: unsorted lines, in-file tables, hardware profiles, sparse logs.

The files are synthetic (tests/daq_telemetry.py, seeded) with the real format's features.
"""

import json

import numpy as np
import pytest
import scipy.linalg
from daq_telemetry import (
    GYRO_OFFSET_RAD_S,
    ID,
    INNER_ANKLE_READING_RAD,
    ROBOT_THETA_RAD,
    UNKNOWN_ID,
    rest_telemetry,
    walking_snapshot_telemetry,
)
from test_datasets_daq import write_real_format_table

from ranger_est.cli.main import main
from ranger_est.datasets.dataset import read_dataset
from ranger_est.datasets.info import log_info
from ranger_est.datasets.mcap_log import LogReader
from ranger_est.datasets.ranger_daq import MAPPING, import_daq
from ranger_est.datasets.replay import estimator_context, replay
from ranger_est.errors import LogError, ParameterError
from ranger_est.fusion.inputs import max_input_interval_ms
from ranger_est.model.linear import linearized_mass_matrix, stiffness_matrix
from ranger_est.model.parameters import RobotParameters
from ranger_est.sensors.encoder import counts_to_rad
from ranger_est.sensors.gyro import gyro_codes_to_rate_rad_s
from ranger_est.sensors.profiles import PROFILES, hardware_profile

_MAPPED_2015 = {ID[name] for _, channels, _ in MAPPING for name in channels}


@pytest.fixture(scope="module")
def rest(tmp_path_factory):
    """The idle robot's telemetry (22 s) imported with the lab's 2015 table (ids 0-282) and the
    default profile (ranger-2015)."""
    d = tmp_path_factory.mktemp("rest")
    log = rest_telemetry(seed=3)
    text = log.write(d / "rest.txt")
    report = import_daq(text, d / "rest.mcap", channel_table=write_real_format_table(d / "table.csv"))
    return log, text, d / "rest.mcap", report


@pytest.fixture(scope="module")
def walking(tmp_path_factory):
    d = tmp_path_factory.mktemp("walk")
    log = walking_snapshot_telemetry(seed=5)
    text = log.write(d / "walk.txt")
    report = import_daq(text, d / "walk.mcap")
    return log, text, d / "walk.mcap", report


def test_unsorted_lines_become_strictly_increasing_frames(rest):
    log, _, out, report = rest
    times = np.array([t for _, _, t in log.lines])
    assert np.count_nonzero(np.diff(times) < 0) > 1000  # the file steps back in time often
    # Independent answer: one frame per distinct timestamp carrying a non-zero mapped reading
    # (a heel sensor's only once its partner has been read: the pair's sum needs both).
    pairs = {ID["MCFO_LEFT_HEEL_SENSE"]: ID["MCFO_RIGHT_HEEL_SENSE"], ID["MCFI_LEFT_HEEL_SENSE"]: ID["MCFI_RIGHT_HEEL_SENSE"]}
    pairs.update({b: a for a, b in pairs.items()})
    seen, expected = set(), set()
    for c, v, t in sorted(log.lines, key=lambda line: line[2]):
        if c in _MAPPED_2015 and v != 0.0:
            seen.add(c)
            if c not in pairs or pairs[c] in seen:
                expected.add(t)
    expected = sorted(expected)
    frames = read_dataset(out).frames
    assert frames["t_ms"].tolist() == expected
    assert report["ticks"] == len(expected) and report["lines_out_of_order"] > 1000
    assert report["unknown_ids"] == [UNKNOWN_ID] and report["readings"] == len(log.lines)
    # Every gyro reading is in a frame, in time order (stable sort; none dropped).
    gyro = gyro_codes_to_rate_rad_s(frames["gyro_outer_adc"], hardware_profile("ranger-2015").nominal.gyro)
    np.testing.assert_allclose(gyro[np.isfinite(gyro)], log.gyro_readings_rad_s, atol=1e-12)
    assert np.mean(log.gyro_readings_rad_s) == pytest.approx(GYRO_OFFSET_RAD_S, abs=0.002)
    # Extra channels keep every reading, in time order too.
    extra = LogReader(out).read_topic("/ranger/extra/EST_STATE_TH0")
    assert (np.diff(extra["t_ms"]) >= 0).all() and (extra["value"] == ROBOT_THETA_RAD).all()
    assert len(extra) == sum(1 for c, _, _ in log.lines if c == ID["EST_STATE_TH0"])


def test_replay_of_the_unsorted_log_drops_nothing(rest, tmp_path):
    _, _, out, report = rest
    result = replay(out, ["legacy"], tmp_path / "r.mcap")
    assert result.ticks == report["ticks"]
    assert result.input["duplicate_timestamps"] == 0 and result.input["out_of_order_timestamps"] == 0
    assert result.too_sparse == {}  # read every ~185 ms: within the 301 ms the estimators need
    assert "too_sparse" not in result.as_json()


def test_tie_rule_same_millisecond_keeps_file_order(tmp_path):
    text = tmp_path / "ties.txt"
    text.write_text("145\t0.1\t1002\n14\t0.3\t1000\n145\t0.2\t1002\n142\t0.5\t1002\n142\t0.6\t1001\n")
    report = import_daq(text, tmp_path / "t.mcap", hardware="ranger-2008")
    f = read_dataset(tmp_path / "t.mcap").frames
    assert f["t_ms"].tolist() == [1000, 1002]
    nominal = hardware_profile("ranger-2008").nominal
    # The second reading of the same field in the same ms (later line) wins, and is counted.
    assert gyro_codes_to_rate_rad_s(f["gyro_outer_adc"][1], nominal.gyro) == pytest.approx(0.2, abs=1e-12)
    assert report["superseded_readings"] == 1 and report["lines_out_of_order"] == 2
    roll = LogReader(tmp_path / "t.mcap").read_topic("/ranger/extra/UI_ROLL")
    assert roll["t_ms"].tolist() == [1001, 1002] and roll["value"].tolist() == [0.6, 0.5]


@pytest.mark.parametrize("t_text", ["200.7", "inf", "nan", "1e30"])
def test_a_timestamp_that_is_not_a_whole_ms_is_named(tmp_path, t_text):
    text = tmp_path / "bad.txt"
    text.write_text(f"145\t0.1\t100\n145\t0.1\t{t_text}\n")
    with pytest.raises(LogError, match=rf"bad.txt:2: timestamp '{t_text}' is not a whole number of ms"):
        import_daq(text, tmp_path / "x.mcap")


def test_the_files_own_table_is_used_and_named(walking):
    log, text, out, report = walking
    assert report["channel_table"] == "in-file: 24 ID_ lines of the telemetry file"
    assert report["mapped_channels"]["UI_ANG_RATE_X"] == "gyro_outer_adc"
    # The later firmware's id 181 is EST_STATE_TH0 (the 2015 table's EST_STATE_PHI0).
    reader = LogReader(out)
    assert "/ranger/extra/EST_STATE_TH0" in reader.topics and "/ranger/extra/EST_STATE_PHI0" not in reader.topics
    assert reader.metadata.notes["channel_table"] == report["channel_table"]
    th0 = reader.read_topic("/ranger/extra/EST_STATE_TH0")
    assert len(th0) == sum(1 for c, _, _ in log.lines if c == 181)


def test_a_given_table_overrides_the_files_own(walking, tmp_path):
    _, text, _, _ = walking
    table = tmp_path / "t.csv"
    names = {c: n for n, c in __import__("daq_telemetry").LATER_CHANNELS}
    table.write_text("".join(f"{names.get(i, f'SPARE_{i}')},0,1,0,\n" for i in range(200)))
    report = import_daq(text, tmp_path / "w.mcap", channel_table=table)
    assert report["channel_table"] == str(table) and report["in_file_table_ignored"] == 24


@pytest.mark.parametrize("content, message", [
    ("145\t0.1\t100\nID_UI_ROLL\t142\t\n", r"bad.txt:2: a channel-table line after the first reading"),
    ("ID_UI_ROLL\t142\t\nID_UI_PITCH\t142\t\n", r"bad.txt:2: channel id 142 is defined twice"),
    ("ID_UI_ROLL\t142\t\nID_UI_ROLL\t143\t\n", r"bad.txt:2: channel name UI_ROLL is used by ids 142 and 143"),
    ("ID_UI_ROLL\tx\t\n", r"bad.txt:1: channel id 'x' of UI_ROLL is not an integer"),
])
def test_bad_in_file_tables_are_named(tmp_path, content, message):
    text = tmp_path / "bad.txt"
    text.write_text(content)
    with pytest.raises(LogError, match=message):
        import_daq(text, tmp_path / "x.mcap")


def test_in_file_table_without_a_mapped_channel_leaves_its_field_empty(tmp_path):
    text = tmp_path / "few.txt"
    text.write_text("ID_UI_ANG_RATE_X\t7\t\n7\t0.1\t100\n7\t0.2\t102\n")
    report = import_daq(text, tmp_path / "f.mcap")
    assert report["ticks"] == 2 and "hip_counts" in report["unmapped_fields"]


def test_hardware_profile_ankle_zero_and_implausible_readings(rest, tmp_path):
    log, text, out15, report15 = rest
    ankle = hardware_profile("ranger-2015").nominal.ankle_encoder
    f = read_dataset(out15).frames["ankle_inner_counts"]
    psi = counts_to_rad(f[np.isfinite(f)], ankle)
    np.testing.assert_allclose(psi, INNER_ANKLE_READING_RAD - 1.63, atol=1e-3)  # 0.017 rad
    assert report15["implausible_readings"] == {} and report15["hardware"] == "ranger-2015"
    # The paper's robot counts psi from the retracted stop: 1.647 rad is past a right angle.
    report08 = import_daq(text, tmp_path / "r08.mcap", hardware="ranger-2008")
    bad = report08["implausible_readings"]
    n_inner = sum(1 for c, v, _ in log.lines if c == ID["MCFI_MID_ANKLE_ANGLE"] and v != 0.0)
    assert set(bad) == {"ankle_outer_counts", "ankle_inner_counts"}
    assert bad["ankle_inner_counts"]["count"] == n_inner
    assert bad["ankle_inner_counts"]["min"] == pytest.approx(INNER_ANKLE_READING_RAD, abs=1e-3)
    # dataset info counts the same, from the frames and the profile the log declares.
    info = log_info(tmp_path / "r08.mcap")
    assert info["hardware"] == {"profile": "ranger-2008", "declared": True}
    assert info["frames"]["implausible_readings"] == bad
    assert log_info(out15)["frames"]["implausible_readings"] == {}


def test_a_contact_sum_outside_the_sensor_range_is_counted(tmp_path):
    text = rest_telemetry(seed=4, seconds=4.0, heel_glitch=True).write(tmp_path / "g.txt")
    report = import_daq(text, tmp_path / "g.mcap")
    bad = report["implausible_readings"]
    # The glitch and the next sums that pair the partner's readings with it.
    assert set(bad) == {"contact_outer_raw"} and bad["contact_outer_raw"]["min"] > 8190
    assert log_info(tmp_path / "g.mcap")["frames"]["implausible_readings"] == bad


def test_the_profile_reaches_the_estimators_through_the_context(rest):
    reader = LogReader(rest[2])
    assert reader.metadata.notes["hardware"] == "ranger-2015"
    context = estimator_context(reader.metadata)
    assert context.hardware == "ranger-2015"
    assert context.robot.l == 0.96 and context.sensors.nominal.loop_rate_hz == 500.0
    assert reader.metadata.tick_period_ms == 2.0


def test_a_log_declaring_only_its_profile_gets_the_profiles_parameters():
    from ranger_est.datasets.metadata import LogMetadata

    context = estimator_context(LogMetadata(source="csv", notes={"hardware": "ranger-2015"}))
    assert context.robot == PROFILES["ranger-2015"].robot and context.hardware == "ranger-2015"
    assert context.sensors.nominal == PROFILES["ranger-2015"].nominal
    assert estimator_context(LogMetadata(source="csv")).hardware == "ranger-2008"
    with pytest.raises(ParameterError, match=r"unknown hardware profile 'ranger-2099'; known: ranger-2008, ranger-2015"):
        estimator_context(LogMetadata(source="csv", notes={"hardware": "ranger-2099"}))


def test_the_input_limit_is_the_fall_time_constant():
    # Independent answer: the unstable root of det(K - s^2 M) = 0 (Eq. 3 with Mg on the left).
    for robot in (RobotParameters(), PROFILES["ranger-2015"].robot):
        s2 = scipy.linalg.eigvals(-stiffness_matrix(robot), linearized_mass_matrix(robot)).real
        assert max_input_interval_ms(robot) == pytest.approx(1000.0 / np.sqrt(s2.max()), rel=1e-12)
    assert 300.0 < max_input_interval_ms() < 306.0


def test_replay_says_a_snapshot_log_is_too_sparse_and_counts_its_steps(walking, tmp_path, capsys):
    log, _, out, _ = walking
    code = main(["replay", str(out), "--estimators", "legacy,complementary,ekf", "--out",
                 str(tmp_path / "r.mcap"), "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["too_sparse"]) == {"legacy", "complementary", "ekf"}
    assert doc["too_sparse"]["ekf"].startswith("too sparse for ekf: gyro_outer_adc every")
    shows = doc["log_shows"]
    assert shows["contacts"]["steps"] == len(log.heel_strikes_s) == 22
    assert shows["contacts"]["outer"]["source"] == "contact_outer"
    th0 = shows["robot_estimates"]["EST_STATE_TH0"]
    assert th0["readings"] == 30 and 900 < th0["median_interval_ms"] < 1100
    record = LogReader(tmp_path / "r.mcap")
    list(record.messages())
    assert record.records["ranger_est.replay"]["sparse"]["ekf"]["too_sparse"] is True
    code = main(["replay", str(out), "--estimators", "ekf", "--out", str(tmp_path / "r2.mcap")])
    text = capsys.readouterr().out
    assert code == 0 and "too sparse for ekf: gyro_outer_adc every" in text
    assert "the log shows: 22 steps counted from the contact channels" in text


def test_bench_log_flags_the_sparse_log(walking, tmp_path, capsys):
    _, _, out, _ = walking
    code = main(["bench", "--log", str(out), "--estimators", "legacy,ekf", "--out", str(tmp_path / "b"), "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    log = doc["log"]
    assert set(log["too_sparse"]) == {"legacy", "ekf"} and set(log["skipped"]) == {"legacy", "ekf"}
    assert log["log_shows"]["contacts"]["steps"] == 22
    assert "What the sparse log shows" in (tmp_path / "b" / "report.md").read_text()


def test_non_finite_values_are_kept_or_skipped_never_a_crash(tmp_path):
    text = tmp_path / "inf.txt"
    text.write_text("14\tinf\t100\n14\t0.1\t102\n37\t-inf\t104\n145\tnan\t106\n")
    report = import_daq(text, tmp_path / "inf.mcap")
    assert report["ticks"] == 3 and report["nan_values"] == 1
    assert "gyro_outer_adc" in report["empty_frame_fields"]
    info = log_info(tmp_path / "inf.mcap")["frames"]
    assert info["inf_readings"] == {"hip_counts": 1, "ankle_outer_counts": 1}


def test_a_csv_table_naming_a_channel_twice_is_an_error(tmp_path):
    table = tmp_path / "dup.csv"
    table.write_text("TIMESTAMP,0\nUI_ROLL,0\nUI_ROLL,0\n")
    text = tmp_path / "t.txt"
    text.write_text("1\t0.1\t100\n")
    with pytest.raises(LogError, match=r"dup.csv: channel name UI_ROLL is used by ids 1 and 2"):
        import_daq(text, tmp_path / "x.mcap", channel_table=table)
