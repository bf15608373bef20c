"""CSV export and import: lossless for frame and truth fields; bad files named precisely."""

import json

import numpy as np
import pytest
from synthetic_logs import make_dataset

from ranger_est.cli.main import main
from ranger_est.datasets.csv_log import export_csv, import_csv
from ranger_est.datasets.dataset import read_dataset, write_dataset
from ranger_est.datasets.schema import SCHEMA_VERSION
from ranger_est.errors import LogError
from ranger_est.records import ALL_FRESH, FRAME_FIELDS, FRESH_BITS


@pytest.fixture()
def log(tmp_path):
    data = make_dataset(700, seed=9)
    data.frames["gyro_outer_adc"][3] = np.inf
    data.frames["hip_counts"][4] = -np.inf
    data.frames["ankle_inner_counts"][5] = 0.1 + 0.2  # not a short decimal
    data.truth["theta_outer"][6] = 1e-300
    path = tmp_path / "log.mcap"
    write_dataset(path, data)
    return path, data


def test_csv_round_trip_is_bit_exact(log, tmp_path):
    path, data = log
    csv_path = tmp_path / "log.csv"
    assert export_csv(path, csv_path) == {"ticks": 700, "truth": True, "extra_channels_not_exported": 0}
    text = csv_path.read_text().splitlines()
    assert text[0] == f"# ranger_est log, schema v{SCHEMA_VERSION}" and text[1].startswith("# metadata: ")
    assert text[2].split(",")[:2] == ["t_ms", "gyro_outer_adc"] and "truth.t_s" in text[2]
    back_path = tmp_path / "back.mcap"
    assert import_csv(csv_path, back_path) == {"ticks": 700, "truth": True}
    back = read_dataset(back_path)
    assert back.frames.tobytes() == data.frames.tobytes()
    assert back.truth.tobytes() == data.truth.tobytes()
    assert back.metadata.seed == 9 and back.metadata.robot == data.metadata.robot
    assert back.metadata.source == "csv" and back.metadata.notes["original_source"] == "scenario"


def test_frames_only_csv_without_metadata(tmp_path):
    data = make_dataset(20, truth=False)
    names = [f.name for f in FRAME_FIELDS]
    rows = [",".join(names)]
    for rec in data.frames.tolist():
        rows.append(",".join("" if isinstance(v, float) and v != v else repr(v) for v in rec))
    path = tmp_path / "mine.csv"
    path.write_text("\n".join(rows) + "\n")
    import_csv(path, tmp_path / "mine.mcap")
    back = read_dataset(tmp_path / "mine.mcap")
    assert back.truth is None and back.frames.tobytes() == data.frames.tobytes()
    assert back.metadata.source == "csv"


def test_csv_fresh_column_is_kept_and_may_be_left_out(tmp_path):
    data = make_dataset(20, truth=False)
    data.frames["fresh"][::2] = FRESH_BITS["gyro_outer_adc"] | FRESH_BITS["hip_counts"]
    names = [f.name for f in FRAME_FIELDS]
    rows = [",".join(names)]
    for rec in data.frames.tolist():
        rows.append(",".join("" if isinstance(v, float) and v != v else repr(v) for v in rec))
    with_column = tmp_path / "fresh.csv"
    with_column.write_text("\n".join(rows) + "\n")
    import_csv(with_column, tmp_path / "fresh.mcap")
    assert read_dataset(tmp_path / "fresh.mcap").frames.tobytes() == data.frames.tobytes()
    # Without the column (a CSV of the first schema or a third party's): every reading new.
    k = names.index("fresh")
    cut = [",".join(r.split(",")[:k] + r.split(",")[k + 1:]) for r in rows]
    without = tmp_path / "plain.csv"
    without.write_text("\n".join(cut) + "\n")
    import_csv(without, tmp_path / "plain.mcap")
    back = read_dataset(tmp_path / "plain.mcap").frames
    assert (back["fresh"] == ALL_FRESH).all()
    assert all(np.array_equal(back[n], data.frames[n], equal_nan=True) for n in names if n != "fresh")


@pytest.mark.parametrize(
    ("header_edit", "message"),
    [
        (lambda h: h.replace("gyro_outer_adc,", ""), "missing frame column.*gyro_outer_adc"),
        (lambda h: h.replace("hip_pwm", "hip_pmw"), "unknown column.*hip_pmw"),
        (lambda h: h.replace(",truth.psi_outer", ",truth.bogus"), "unknown column.*truth.bogus"),
    ],
)
def test_bad_headers_are_named(log, tmp_path, header_edit, message):
    path, _ = log
    csv_path = tmp_path / "x.csv"
    export_csv(path, csv_path)
    lines = csv_path.read_text().splitlines()
    lines[2] = header_edit(lines[2])
    csv_path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=message):
        import_csv(csv_path, tmp_path / "y.mcap")
    assert not (tmp_path / "y.mcap").exists()


def test_bad_cell_names_line_and_column(log, tmp_path):
    path, _ = log
    csv_path = tmp_path / "x.csv"
    export_csv(path, csv_path)
    lines = csv_path.read_text().splitlines()
    cells = lines[10].split(",")
    cells[1] = "twelve"
    lines[10] = ",".join(cells)
    csv_path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=r"x.csv:11 gyro_outer_adc: 'twelve' is not a number"):
        import_csv(csv_path, tmp_path / "y.mcap")


def test_export_refuses_to_overwrite(log, tmp_path):
    path, _ = log
    out = tmp_path / "out.csv"
    out.write_text("keep")
    with pytest.raises(ValueError, match="already exists"):
        export_csv(path, out)
    assert out.read_text() == "keep"


def test_cli_export_import_and_salvage(log, tmp_path, capsys):
    path, data = log
    csv_path = tmp_path / "cli.csv"
    assert main(["dataset", "export", str(path), "--format", "csv", "--out", str(csv_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ticks"] == 700
    back = tmp_path / "cli.mcap"
    assert main(["dataset", "import", str(csv_path), "--format", "csv", "--out", str(back)]) == 0
    assert "700 ticks with truth" in capsys.readouterr().out
    assert read_dataset(back).frames.tobytes() == data.frames.tobytes()
    assert main(["dataset", "import", str(csv_path), "--format", "ranger-daq", "--out", str(back), "--force"]) == 2
    # A CSV read as telemetry text (built-in channel table): its first data line is named.
    assert f"{csv_path}:3: expected 3 tab-separated fields" in capsys.readouterr().err
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert main(["dataset", "export", str(cut), "--format", "csv", "--out", str(tmp_path / "c.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "truncated" in err
    fixed = tmp_path / "fixed.mcap"
    assert main(["dataset", "import", str(cut), "--format", "mcap", "--salvage", "--out", str(fixed), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["truncated"] and report["messages_recovered"] > 0 and not report["lost_exact"]
    assert len(read_dataset(fixed)) == report["ticks_written"]


def test_export_writes_estimate_and_error_topics(tmp_path, capsys):
    """A replay's estimate and error topics as CSV beside the frames' (the units in the header);
    the cells read back equal the log's values; an unknown topic or an existing output is a
    one-line error and writes nothing."""
    import csv

    from ranger_est.datasets.log_reader import LogReader
    from ranger_est.datasets.replay import replay

    log = tmp_path / "log.mcap"
    write_dataset(log, make_dataset(300, seed=4))
    out = tmp_path / "replayed.mcap"
    replay(log, ["truth"], out)
    assert main(["dataset", "export", str(out), "--format", "csv", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert sorted(doc["topics"]) == ["/ranger/error/truth", "/ranger/estimate/truth"]
    path = tmp_path / "replayed.estimate.truth.csv"
    assert doc["topics"]["/ranger/estimate/truth"] == {"out": str(path), "rows": 300}
    lines = path.read_text().splitlines()
    assert lines[0] == f"# ranger_est topic /ranger/estimate/truth, schema ranger_est.estimate.v{SCHEMA_VERSION}"
    rows = list(csv.reader(lines[1:]))
    assert rows[0][:3] == ["t_ms", "theta_rad", "theta_dot_rad_s"] and len(rows) == 301
    est = LogReader(out).read_topic("/ranger/estimate/truth")
    k = rows[0].index("theta_rad")
    np.testing.assert_array_equal([float(r[k]) for r in rows[1:]], est["theta_rad"])
    assert [int(r[0]) for r in rows[1:]] == est["t_ms"].tolist()
    assert (tmp_path / "replayed.error.truth.csv").read_text().splitlines()[1].startswith("t_ms,theta_rad,")
    # An existing output: refused before anything is written; --force replaces.
    assert main(["dataset", "export", str(out), "--format", "csv"]) != 0
    assert "already exists" in capsys.readouterr().err
    assert main(["dataset", "export", str(out), "--format", "csv", "--force",
                 "--topics", "/ranger/estimate/truth"]) == 0
    assert "300 rows of /ranger/estimate/truth" in capsys.readouterr().out
    assert main(["dataset", "export", str(log), "--format", "csv", "--topics", "/ranger/estimate/nope",
                 "--out", str(tmp_path / "x.csv")]) != 0
    err = capsys.readouterr().err
    assert "no topic '/ranger/estimate/nope'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.estimate.nope.csv").exists()
