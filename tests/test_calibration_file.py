"""The calibration file (datasets.calibration_file): round trip, atomic refusal, bad files, CLI."""

import json
import math

import pytest

from ranger_est.cli.main import main
from ranger_est.datasets.calibration_file import (
    CalibrationFile,
    CalibrationFileError,
    calibration_document,
    read_calibration,
    write_calibration,
)
from ranger_est.errors import OutputExistsError
from ranger_est.fusion.calibration_record import PARAMETERS, CalibratedValue, Calibration

SHA = "ab" * 32


def _calibration() -> CalibrationFile:
    values = {n: CalibratedValue(0.001 * i, 1e-4, "test method") for i, n in enumerate(PARAMETERS)}
    values["com_offset_outer_m"] = CalibratedValue.not_identified("momentum", "needs a balance log")
    return CalibrationFile(Calibration(values, "ranger-2008", 2000), "walk.mcap", SHA)


def test_round_trip_keeps_every_value_and_records_the_files(tmp_path):
    path = tmp_path / "cal.json"
    write_calibration(path, _calibration())
    back = read_calibration(path)
    assert back.calibration == _calibration().calibration
    assert (back.source_log, back.source_sha256) == ("walk.mcap", SHA)
    assert back.path == str(path) and len(back.sha256) == 64
    with pytest.raises(OutputExistsError):
        write_calibration(path, _calibration())
    write_calibration(path, _calibration(), force=True)
    assert not [p for p in tmp_path.iterdir() if p.name != "cal.json"]  # no temporary left


def _bad(tmp_path, edit):
    doc = calibration_document(_calibration())
    text = edit(doc)
    path = tmp_path / "bad.json"
    path.write_text(text if isinstance(text, str) else json.dumps(doc))
    return path


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.update(version=2), "version"),
    (lambda d: d.update(format="other"), "format"),
    (lambda d: d.__delitem__("hardware"), "hardware"),
    (lambda d: d.update(hardware="ranger-1999"), "hardware"),
    (lambda d: d["source"].update(sha256="xyz"), "source.sha256"),
    (lambda d: d["parameters"].__delitem__("hip_backlash_rad"), "parameters.hip_backlash_rad"),
    (lambda d: d["parameters"]["hip_backlash_rad"].update(value="0.01"), "parameters.hip_backlash_rad.value"),
    (lambda d: d["parameters"]["hip_backlash_rad"].update(value=True), "parameters.hip_backlash_rad.value"),
    (lambda d: d["parameters"]["hip_backlash_rad"].update(sigma=-1.0), "parameters.hip_backlash_rad.sigma"),
    (lambda d: d["parameters"]["hip_backlash_rad"].update(sigma=None), "parameters.hip_backlash_rad"),
    (lambda d: d["parameters"]["hip_backlash_rad"].update(unit="deg"), "parameters.hip_backlash_rad.unit"),
    (lambda d: d["parameters"]["com_offset_outer_m"].update(reason=None),
     "parameters.com_offset_outer_m.reason"),
    (lambda d: d["parameters"].update(extra={}), "parameters.extra"),
    (lambda d: json.dumps(d).replace('"value": 0.004', '"value": NaN'), "not strict JSON"),
    (lambda d: json.dumps(d).replace('"value": 0.004', '"value": 1e999'), "must be finite"),
    (lambda d: "[1, 2]", "document"),
])
def test_a_bad_file_is_one_line_naming_the_file_and_the_field(tmp_path, edit, field):
    path = _bad(tmp_path, edit)
    with pytest.raises(CalibrationFileError) as info:
        read_calibration(path)
    message = str(info.value)
    assert "\n" not in message and str(path) in message and field in message


def test_calibrate_command_writes_a_file_that_reads_back(tmp_path, capsys):
    from ranger_est.datasets.dataset import write_dataset
    from ranger_est.datasets.scenarios import generate

    log = tmp_path / "walk.mcap"
    write_dataset(log, generate("walking", 1, 12.0))
    out = tmp_path / "cal.json"
    assert main(["calibrate", str(log), "--out", str(out), "--json", "--quiet"]) == 0
    printed = json.loads(capsys.readouterr().out)
    cal = read_calibration(out)
    backlash = cal.calibration.values["hip_backlash_rad"]
    assert printed["parameters"]["hip_backlash_rad"]["value"] == backlash.value
    assert backlash.value == pytest.approx(math.radians(1.0), abs=4 * backlash.sigma)
    assert main(["calibrate", str(log), "--out", str(out), "--quiet"]) == 2
    assert "exists" in capsys.readouterr().err
