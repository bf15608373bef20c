"""Import of the lab's telemetry text with the real channel table of 2015-09-27."""

from pathlib import Path

import numpy as np
import pytest

from ranger_est.datasets.dataset import read_dataset
from ranger_est.datasets.mcap_log import LogReader
from ranger_est.datasets.ranger_daq import import_daq, read_channel_table
from ranger_est.errors import LogError
from ranger_est.records import FRAME_FIELDS
from ranger_est.sensors.encoder import counts_to_rad, rate_counts_to_rad_s
from ranger_est.sensors.gyro import gyro_codes_to_rate_rad_s
from ranger_est.sensors.parameters import NominalConstants

# The lab's real table, read where it lives (shared/ beside the project), never copied in.
TABLE = Path(__file__).resolve().parents[2] / "shared" / "reference" / "ranger-can-table-2015-09-27.csv"


def test_channel_ids_are_positions_among_non_comment_lines():
    table = read_channel_table(TABLE)
    # The ids the hardware facts sheet quotes.
    expected = {0: "TIMESTAMP", 14: "MCH_ANGLE", 21: "MCH_ANG_RATE", 142: "UI_ROLL", 143: "UI_PITCH",
                145: "UI_ANG_RATE_X", 146: "UI_ANG_RATE_Y", 147: "UI_ANG_RATE_Z",
                49: "MCFO_LEFT_HEEL_SENSE", 50: "MCFO_RIGHT_HEEL_SENSE",
                77: "MCFI_LEFT_HEEL_SENSE", 78: "MCFI_RIGHT_HEEL_SENSE"}
    assert {i: table[i].name for i in expected} == expected
    assert table[175].name == "E_MCFO_RIGHT_ANKLE_RATE"  # trailing space in the file stripped
    assert max(table) == 282 and table[282].name == "LV_VERSION"


def _write_log(path, lines):
    path.write_text("".join(f"{c}\t{v}\t{t}\n" for c, v, t in lines))


def test_import_maps_converts_and_keeps_extra_channels(tmp_path):
    text = tmp_path / "walk.txt"
    _write_log(text, [
        (145, 0.25, 1000),    # UI_ANG_RATE_X, rad/s
        (14, 0.3, 1000),      # MCH_ANGLE, rad
        (21, -1.5, 1000),     # MCH_ANG_RATE, rad/s
        (49, 3000, 1000),     # outer left heel: waits for its partner
        (11, 1.2, 1000),      # MCH_MOTOR_CURRENT: no frame field -> extra
        (50, 3500, 1002),     # outer right heel: the pair sum is 6500
        (65, 0.1, 1002),      # MCFI_MID_ANKLE_ANGLE
        (177, 7000, 1002),    # EST_CONTACT_OUTER > 850
        (18, 2.0, 1002),      # MCH_COMMAND_CURRENT, A
        (145, 0, 1004),       # idle zero: not a reading
        (301, 5.5, 1004),     # an id missing from the table keeps its number
        (142, -0.01, 1006),   # UI_ROLL: extra
        (14, 0.31, 1006),
    ])
    out = tmp_path / "walk.mcap"
    report = import_daq(text, TABLE, out)
    assert report["ticks"] == 3 and report["readings"] == 13 and report["idle_zeros"] == 1
    assert report["extra_channels"] == {"MCH_MOTOR_CURRENT": 1, "UI_ROLL": 1, "301": 1}
    assert report["unknown_ids"] == [301]
    filled = {"t_ms", "gyro_outer_adc", "hip_counts", "hip_rate_counts_s", "contact_outer_raw",
              "ankle_inner_counts", "contact_outer", "hip_torque_cmd_nm"}
    assert report["empty_frame_fields"] == [f.name for f in FRAME_FIELDS if f.name not in filled]
    assert report["mapped_channels"]["UI_ANG_RATE_X"] == "gyro_outer_adc"

    data = read_dataset(out)
    f = data.frames
    np.testing.assert_array_equal(f["t_ms"], [1000, 1002, 1006])
    nominal = NominalConstants()
    # The sensor package's own conversions give back the logged physical values.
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

    reader = LogReader(out)
    assert sorted(reader.topics) == ["/ranger/extra/301", "/ranger/extra/MCH_MOTOR_CURRENT",
                                     "/ranger/extra/UI_ROLL", "/ranger/frames"]
    extra = reader.read_topic("/ranger/extra/301")
    assert extra["t_ms"].tolist() == [1004] and extra["value"].tolist() == [5.5]
    assert reader.metadata.source == "ranger-daq" and reader.metadata.nominal_sensors.nominal == nominal


def test_bad_telemetry_lines_are_named(tmp_path):
    text = tmp_path / "bad.txt"
    text.write_text("145\t0.1\t1000\n145 0.2 1002\n")
    with pytest.raises(LogError, match=r"bad.txt:2: expected 3 tab-separated fields"):
        import_daq(text, TABLE, tmp_path / "x.mcap")
    text.write_text("145\tabc\t1000\n")
    with pytest.raises(LogError, match=r"bad.txt:1: .* is not 'id<TAB>value<TAB>ms'"):
        import_daq(text, TABLE, tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()
