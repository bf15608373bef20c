"""Import of the lab's telemetry text: channel tables in the real format, the built-in ids."""

import numpy as np
import pytest

from ranger_est.datasets.dataset import read_dataset
from ranger_est.datasets.mcap_log import LogReader
from ranger_est.datasets.ranger_daq import (
    BUILTIN_CHANNELS,
    BUILTIN_TABLE_SOURCE,
    MAPPING,
    import_daq,
    read_channel_table,
)
from ranger_est.errors import LogError
from ranger_est.records import FRAME_FIELDS, FRESH_BITS, FRESH_FIELDS, new_readings
from ranger_est.sensors.encoder import counts_to_rad, rate_counts_to_rad_s
from ranger_est.sensors.gyro import gyro_codes_to_rate_rad_s
from ranger_est.sensors.profiles import hardware_profile

#: Channels of the lab's table of 2015-09-27 (ranger-can-table-2015-09-27.csv), id -> (name,
#: default, source board, destination boards, comment) as the file has them, written here from
#: the file by hand (the tests do not read the file: a user's clone does not have it).
REAL_ROWS = {
    0: ("TIMESTAMP", "0", "2", "1", "Timestamp"),
    11: ("MCH_MOTOR_CURRENT", "0", "3", "1", ""),
    14: ("MCH_ANGLE", "0", "3", "1", ""),
    18: ("MCH_COMMAND_CURRENT", "0", "1", "3", ""),
    21: ("MCH_ANG_RATE", "0", "3", "1", ""),
    37: ("MCFO_RIGHT_ANKLE_ANGLE", "0", "4", "1", ""),
    45: ("MCFO_COMMAND_CURRENT", "0", "1", "4", ""),
    49: ("MCFO_LEFT_HEEL_SENSE", "0", "4", "1", ""),
    50: ("MCFO_RIGHT_HEEL_SENSE", "0", "4", "1", ""),
    59: ("MCFO_RIGHT_ANKLE_RATE", "0", "4", "1", ""),
    65: ("MCFI_MID_ANKLE_ANGLE", "0", "5", "1", ""),
    73: ("MCFI_COMMAND_CURRENT", "0", "1", "5", ""),
    77: ("MCFI_LEFT_HEEL_SENSE", "0", "5", "1", ""),
    78: ("MCFI_RIGHT_HEEL_SENSE", "0", "5", "1", ""),
    87: ("MCFI_ANKLE_RATE", "0", "5", "1", ""),
    142: ("UI_ROLL", "0", "8", "1", ""),
    143: ("UI_PITCH", "0", "8", "1", ""),
    145: ("UI_ANG_RATE_X", "0", "8", "1", ""),
    146: ("UI_ANG_RATE_Y", "0", "8", "1", ""),
    147: ("UI_ANG_RATE_Z", "0", "8", "1", ""),
    # The file's quirk: a trailing space after the name.
    175: ("E_MCFO_RIGHT_ANKLE_RATE ", "0", "1", "0", "estimated rate of the outer ankles (STATE=dq0)"),
    177: ("EST_CONTACT_OUTER", "0", "1", "0", "Filtered sum of both outer foot contact sensors"),
    178: ("EST_CONTACT_INNER", "0", "1", "0", "Filtered sum of both inner foot contact sensors"),
    179: ("EST_STATE_TH0", "0", "1", "0", "abs angle outer legs"),
    180: ("EST_STATE_TH1", "0", "1", "0", "abs angle inner legs"),
    181: ("EST_STATE_PHI0", "0", "1", "0", "abs angle outer feet"),
    182: ("EST_STATE_PHI1", "0", "1", "0", "abs angle inner feet"),
    183: ("EST_STATE_DTH0", "0", "1", "0", "abs rate outer legs"),
    184: ("EST_STATE_DTH1", "0", "1", "0", "abs rate inner legs"),
    185: ("EST_STATE_DPHI0", "0", "1", "0", "abs rate outer feet"),
    186: ("EST_STATE_DPHI1", "0", "1", "0", "abs rate inner feet"),
    188: ("EST_STATE_TH0_GYRO", "0", "1", "0", "outer leg angle based on integral of rate gyro"),
    189: ("EST_STATE_TH0_IMU", "0", "1", "0", "outer leg angle based on IMU sensor fusion "),
    192: ("EST_LAST_STEP_LENGTH", "0", "1", "0", "step length that was computed at the previous heel-strike"),
    193: ("EST_LAST_STEP_ANGLE", "0", "1", "0",
          "the absolute angle of the outer leg that was computed at the previous heel-strike"),
    282: ("LV_VERSION", "", "", "", ""),
}

#: The file's opening comment lines (each padded to five cells with commas, as the lab's
#: spreadsheet export wrote them) and section comments between channels.
HEADER = [
    "# All lines beginning with '#' are commented out (ignored) by the parser.,,,,",
    "# Multiple Boards are separated with ';',,,,",
    "#,,,,",
    "# ID Name (All UPPERCASE!),Default Val,Source Num,Dest Num(s),Comment",
]
SECTIONS = {1: "#Errors,,,,", 10: "#Hip MC,,,,", 30: "#Outer Foot MC,,,,", 142: "#UI,,,,"}


def write_real_format_table(path, rows=REAL_ROWS):
    """A channel table in the lab's format: channel ``i`` on the i-th non-comment line; the ids
    the test does not care about are spare channels (the lab's table has EMPTY_TX ids)."""
    lines = list(HEADER)
    for i in range(max(rows) + 1):
        if i in SECTIONS:
            lines += [SECTIONS[i], ""] if i == 30 else [SECTIONS[i]]
        lines.append(",".join(rows.get(i, (f"SPARE_EMPTY_TX{i}", "0", "1", "0", ""))))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def table_path(tmp_path):
    return write_real_format_table(tmp_path / "ranger-can-table.csv")


def test_channel_ids_are_positions_among_non_comment_lines(table_path):
    table = read_channel_table(table_path)
    # The ids the hardware facts sheet quotes.
    expected = {0: "TIMESTAMP", 14: "MCH_ANGLE", 21: "MCH_ANG_RATE", 142: "UI_ROLL", 143: "UI_PITCH",
                145: "UI_ANG_RATE_X", 146: "UI_ANG_RATE_Y", 147: "UI_ANG_RATE_Z",
                49: "MCFO_LEFT_HEEL_SENSE", 50: "MCFO_RIGHT_HEEL_SENSE",
                77: "MCFI_LEFT_HEEL_SENSE", 78: "MCFI_RIGHT_HEEL_SENSE"}
    assert {i: table[i].name for i in expected} == expected
    assert table[175].name == "E_MCFO_RIGHT_ANKLE_RATE"  # trailing space in the file stripped
    assert table[177].comment == "Filtered sum of both outer foot contact sensors"
    assert max(table) == 282 and table[282].name == "LV_VERSION" and table[282].source == ""


def test_builtin_ids_are_those_of_a_table_in_the_real_format(table_path):
    table = read_channel_table(table_path)
    assert {i: table[i].name for i in BUILTIN_CHANNELS} == BUILTIN_CHANNELS
    mapped = {name for _, channels, _ in MAPPING for name in channels}
    assert mapped <= set(BUILTIN_CHANNELS.values())
    assert "ranger-can-table-2015-09-27.csv" in BUILTIN_TABLE_SOURCE


def _write_log(path, lines):
    path.write_text("".join(f"{c}\t{v}\t{t}\n" for c, v, t in lines))


WALK = [
    (145, 0.25, 1000),    # UI_ANG_RATE_X, rad/s
    (14, 0.3, 1000),      # MCH_ANGLE, rad
    (21, -1.5, 1000),     # MCH_ANG_RATE, rad/s
    (49, 3000, 1000),     # outer left heel: waits for its partner
    (11, 1.2, 1000),      # MCH_MOTOR_CURRENT: no frame field -> extra
    (50, 3500, 1002),     # outer right heel: the pair sum is 6500
    (65, 1.73, 1002),     # MCFI_MID_ANKLE_ANGLE: 0.1 rad from the retracted stop (2015 zero 1.63)
    (177, 7000, 1002),    # EST_CONTACT_OUTER > 850
    (18, 2.0, 1002),      # MCH_COMMAND_CURRENT, A
    (145, 0, 1004),       # idle zero: not a reading
    (301, 5.5, 1004),     # an id missing from the table keeps its number
    (142, -0.01, 1006),   # UI_ROLL: extra
    (14, 0.31, 1006),
]


def test_import_maps_converts_and_keeps_extra_channels(tmp_path, table_path):
    text = tmp_path / "walk.txt"
    _write_log(text, WALK)
    out = tmp_path / "walk.mcap"
    report = import_daq(text, out, channel_table=table_path)
    assert report["ticks"] == 3 and report["readings"] == 13 and report["idle_zeros"] == 1
    assert report["extra_channels"] == {"MCH_MOTOR_CURRENT": 1, "UI_ROLL": 1, "301": 1}
    assert report["unknown_ids"] == [301]
    filled = {"t_ms", "gyro_outer_adc", "hip_counts", "hip_rate_counts_s", "contact_outer_raw",
              "ankle_inner_counts", "contact_outer", "hip_torque_cmd_nm", "fresh"}
    assert report["empty_frame_fields"] == [f.name for f in FRAME_FIELDS if f.name not in filled]
    assert report["mapped_channels"]["UI_ANG_RATE_X"] == "gyro_outer_adc"

    data = read_dataset(out)
    f = data.frames
    np.testing.assert_array_equal(f["t_ms"], [1000, 1002, 1006])
    nominal = hardware_profile("ranger-2015").nominal  # the default profile of a DAQ import
    assert nominal.loop_rate_hz == 500.0
    # The sensor package's own conversions give back the logged physical values (the ankle
    # angle counted from the retracted stop: the 2015 firmware reads 1.63 rad there).
    assert gyro_codes_to_rate_rad_s(f["gyro_outer_adc"][0], nominal.gyro) == pytest.approx(0.25, abs=1e-12)
    hip_lsb = 1 / nominal.hip_encoder.counts_per_rad
    assert counts_to_rad(f["hip_counts"][[0, 2]], nominal.hip_encoder) == pytest.approx([0.3, 0.31], abs=hip_lsb)
    assert rate_counts_to_rad_s(f["hip_rate_counts_s"][0], nominal.hip_encoder) == pytest.approx(-1.5)
    assert counts_to_rad(f["ankle_inner_counts"][1], nominal.ankle_encoder) == pytest.approx(
        0.1, abs=1 / nominal.ankle_encoder.counts_per_rad)
    assert f["contact_outer_raw"][1] == 6500 and np.isnan(f["contact_outer_raw"][0])
    assert f["contact_outer"][1] == 1.0
    assert f["hip_torque_cmd_nm"][1] == pytest.approx(2.0 * 0.018 * 66)
    assert np.isnan(f["gyro_outer_adc"][1:]).all()  # not held: no reading at 1002 or 1006
    # Freshness: exactly the fields a reading filled at each timestamp.
    new = {n: new_readings(f, n).tolist() for n in FRESH_FIELDS if new_readings(f, n).any()}
    assert new == {"gyro_outer_adc": [True, False, False], "hip_counts": [True, False, True],
                   "hip_rate_counts_s": [True, False, False], "contact_outer_raw": [False, True, False],
                   "ankle_inner_counts": [False, True, False], "contact_outer": [False, True, False],
                   "hip_torque_cmd_nm": [False, True, False]}
    assert f["fresh"][2] == FRESH_BITS["hip_counts"]

    reader = LogReader(out)
    assert sorted(reader.topics) == ["/ranger/extra/301", "/ranger/extra/MCH_MOTOR_CURRENT",
                                     "/ranger/extra/UI_ROLL", "/ranger/frames"]
    extra = reader.read_topic("/ranger/extra/301")
    assert extra["t_ms"].tolist() == [1004] and extra["value"].tolist() == [5.5]
    assert reader.metadata.source == "ranger-daq" and reader.metadata.nominal_sensors.nominal == nominal
    assert report["channel_table"] == str(table_path)
    assert reader.metadata.notes["channel_table"] == str(table_path)


def test_import_without_a_table_uses_the_builtin_ids(tmp_path, table_path):
    text = tmp_path / "walk.txt"
    _write_log(text, WALK)
    with_table = import_daq(text, tmp_path / "table.mcap", channel_table=table_path)
    builtin = import_daq(text, tmp_path / "builtin.mcap")
    # The frames are the same; only a channel the built-in table does not name keeps its id.
    a, b = read_dataset(tmp_path / "table.mcap").frames, read_dataset(tmp_path / "builtin.mcap").frames
    assert a.tobytes() == b.tobytes()
    assert builtin["mapped_channels"] == with_table["mapped_channels"]
    assert builtin["extra_channels"] == {"11": 1, "UI_ROLL": 1, "301": 1}
    assert builtin["unknown_ids"] == [11, 301]
    assert builtin["channel_table"] == f"built-in: {BUILTIN_TABLE_SOURCE}"
    assert LogReader(tmp_path / "builtin.mcap").metadata.notes["channel_table"] == builtin["channel_table"]


def test_a_table_lacking_a_mapped_channel_is_named(tmp_path):
    rows = {i: row for i, row in REAL_ROWS.items() if row[0] != "MCH_ANG_RATE"}
    table = write_real_format_table(tmp_path / "old.csv", rows)
    text = tmp_path / "walk.txt"
    _write_log(text, WALK)
    with pytest.raises(LogError, match=r"old.csv: the channel table lacks MCH_ANG_RATE, which maps to hip_rate_counts_s"):
        import_daq(text, tmp_path / "x.mcap", channel_table=table)
    assert not (tmp_path / "x.mcap").exists()


def test_bad_telemetry_lines_are_named(tmp_path):
    text = tmp_path / "bad.txt"
    text.write_text("145\t0.1\t1000\n145 0.2 1002\n")
    with pytest.raises(LogError, match=r"bad.txt:2: expected 3 tab-separated fields"):
        import_daq(text, tmp_path / "x.mcap")
    text.write_text("145\tabc\t1000\n")
    with pytest.raises(LogError, match=r"bad.txt:1: .* is not 'id<TAB>value<TAB>ms'"):
        import_daq(text, tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()
