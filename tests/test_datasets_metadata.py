"""Log metadata is type-checked, and only the parameter records a field allows are built."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from synthetic_logs import make_dataset

from ranger_est.datasets.atomic import STALE_PART_AGE_S, atomic_output, remove_stale_parts
from ranger_est.datasets.metadata import LogMetadata, field_classes, from_jsonable, to_jsonable
from ranger_est.errors import LogError
from ranger_est.model import RobotParameters
from ranger_est.sensors import SensorSuiteParameters


def _document(**changes):
    doc = make_dataset(10).metadata.to_document({1: "/ranger/frames"})
    doc.update(changes)
    return doc


def test_a_valid_document_round_trips_with_its_records():
    meta = make_dataset(10).metadata
    back, topics = LogMetadata.from_document(json.loads(json.dumps(meta.to_document({1: "/ranger/frames"}))))
    assert back == meta and topics == {1: "/ranger/frames"}
    assert isinstance(back.robot, RobotParameters)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"nominal_robot": to_jsonable(SensorSuiteParameters())},
         r"metadata field nominal_robot: holds a ranger_est\.sensors\.parameters\.SensorSuiteParameters; "
         r"this field takes RobotParameters"),
        ({"robot": {"__dataclass__": "ranger_est.datasets.metadata.LogMetadata", "fields": {"source": "x"}}},
         r"field robot: holds a ranger_est.datasets.metadata.LogMetadata; this field takes RobotParameters"),
        ({"robot": {"__dataclass__": "os.path.Thing", "fields": {}}}, r"not part of ranger_est"),
        ({"robot": {"__dataclass__": "ranger_est.model.Nothing", "fields": {}}}, r"which this library lacks"),
        ({"robot": {"__dataclass__": "ranger_est.model.RobotParameters", "fields": {"m_x": 1.0}}},
         r"field robot: RobotParameters has no field\(s\) m_x"),
        ({"robot": {"__dataclass__": "ranger_est.model.RobotParameters", "fields": {"m_b": "heavy"}}},
         r"field robot\.m_b: holds the str 'heavy'; the field takes a float"),
        ({"robot": {"__dataclass__": "ranger_est.model.RobotParameters", "fields": {"m_b": True}}},
         r"field robot\.m_b: holds the bool True"),
        ({"robot": {"__dataclass__": "ranger_est.model.RobotParameters", "fields": []}},
         r"the fields of RobotParameters are a list"),
        ({"notes": {"x": {"__tuple__": 5}}}, r"metadata field notes\.x: __tuple__ holds a number, not a list"),
        ({"notes": {"x": {"__ndarray__": [1], "dtype": "object"}}}, r"__ndarray__ dtype 'object' is not a numeric"),
        ({"notes": {"x": {"__ndarray__": [1], "dtype": "(1000000000,)f8"}}}, r"is not a numeric scalar type"),
        ({"notes": {"x": {"__ndarray__": [1], "dtype": "xyz"}}}, r"dtype 'xyz' is not a numeric"),
        ({"notes": {"x": {"__ndarray__": ["a"], "dtype": "<f8"}}}, r"data do not fit dtype <f8"),
        ({"notes": {"x": {"__float__": "1e5"}}}, r"__float__ holds '1e5'"),
        ({"notes": {"x": {"__tuple__": [], "extra": 1}}}, r"a __tuple__ value has the unknown key\(s\) extra"),
        ({"notes": {"r": to_jsonable(RobotParameters())}}, r"notes\.r: holds a .*; this field takes no parameter record"),
        ({"notes": [1, 2]}, r"metadata field notes: holds the list \[1, 2\]"),
        ({"topics": ["/ranger/frames"]}, r"metadata field topics: holds a JSON list"),
        ({"topics": {"abc": "/ranger/frames"}}, r"'abc': '/ranger/frames' is not a channel id"),
        ({"topics": {"70000": "/ranger/frames"}}, r"'70000'"),
        ({"seed": "3"}, r"metadata field seed: holds the str '3'"),
        ({"seed": -1}, r"metadata field seed: holds the int -1"),
        ({"seed": True}, r"metadata field seed: holds the bool True"),
        ({"seconds": -5.0}, r"metadata field seconds: holds the float -5\.0"),
        ({"seconds": {"__float__": "inf"}}, r"metadata field seconds: holds the float inf"),
        ({"tick_period_ms": 0}, r"metadata field tick_period_ms"),
        ({"mode": "running"}, r"mode must be 'balance' or 'walking'"),
        ({"source": 5}, r"metadata field source: holds the int 5"),
        ({"schema_version": True}, r"log schema version True is not readable"),
        ({"schema_version": 4}, r"log schema version 4 is not readable"),
        ({"colour": "red"}, r"unknown key\(s\) colour"),
        ({"scenario_parameters": [1]}, r"scenario_parameters: holds the list \[1\]"),
    ],
)
def test_malformed_metadata_is_one_line_naming_the_field(changes, match):
    with pytest.raises(LogError, match=match) as err:
        LogMetadata.from_document(_document(**changes))
    assert "\n" not in str(err.value)


def test_a_document_that_is_not_an_object_or_nested_too_deeply_is_named():
    with pytest.raises(LogError, match="the ranger_est metadata is a JSON list, not an object"):
        LogMetadata.from_document([1, 2])
    deep = {"source": "x", "library_version": "1", "schema_version": 1}
    record = {k: json.dumps(v) for k, v in deep.items()}
    record["notes"] = '{"a":' * 5000 + "1" + "}" * 5000
    with pytest.raises(LogError, match="nested too deeply"):
        LogMetadata.from_record(record)


def test_only_the_classes_a_field_takes_are_built():
    classes = field_classes()
    assert classes["robot"] == (RobotParameters,) and classes["nominal_sensors"] == (SensorSuiteParameters,)
    sensors = to_jsonable(SensorSuiteParameters())
    assert from_jsonable(sensors, classes["sensors"]) == SensorSuiteParameters()
    # Nested records must be of their field's default's class: a robot where the sensors' nominal
    # constants belong is refused.
    sensors["fields"]["nominal"] = to_jsonable(RobotParameters())
    with pytest.raises(LogError, match=r"sensors\.nominal: holds a ranger_est\.model\.parameters\.RobotParameters; "
                                        r"this field takes NominalConstants"):
        from_jsonable(sensors, classes["sensors"], "sensors")
    # Numeric arrays and tuples keep their types.
    back = from_jsonable(to_jsonable({"a": np.arange(3, dtype="<i4"), "t": (1, 2.5)}))
    assert back["a"].dtype == np.dtype("<i4") and back["t"] == (1, 2.5)


def _kill_a_writer(tmp_path, name):
    """A writer process killed (SIGKILL) while its output is still a hidden part file."""
    code = (
        "import sys, time\n"
        "from ranger_est.datasets.atomic import atomic_output\n"
        f"with atomic_output({str(tmp_path / name)!r}, force=False) as f:\n"
        "    f.write(b'half a log'); f.flush(); print('ready', flush=True); time.sleep(60)\n"
    )
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, env=env)
    assert proc.stdout.readline().strip() == b"ready"
    parts = [p for p in os.listdir(tmp_path) if p.endswith(".part")]
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    return parts


def test_a_killed_writers_part_file_is_removed_by_the_next_write_a_live_ones_is_not(tmp_path):
    parts = _kill_a_writer(tmp_path, "x.mcap")
    assert len(parts) == 1 and parts[0].startswith(".x.mcap.")  # left behind by the kill
    with atomic_output(tmp_path / "x.mcap.csv", force=False) as f:  # another name: not touched
        f.write(b"other")
    assert parts[0] in os.listdir(tmp_path)
    time.sleep(STALE_PART_AGE_S)
    with atomic_output(tmp_path / "x.mcap", force=False) as f:
        assert remove_stale_parts(tmp_path / "x.mcap") == []  # this writer's own file is locked
        f.write(b"whole")
    assert sorted(os.listdir(tmp_path)) == ["x.mcap", "x.mcap.csv"]
    assert (tmp_path / "x.mcap").read_bytes() == b"whole"


def _raw_metadata(path) -> dict[str, dict[str, str]]:
    """Every MCAP metadata record of ``path`` as written: name -> {key: JSON text}."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def test_metadata_records_are_strict_json_and_non_finite_floats_read_back(tmp_path):
    from dataclasses import replace

    from ranger_est import strict_json
    from ranger_est.datasets import read_dataset, write_dataset
    from ranger_est.datasets.log_writer import LogWriter

    dataset = make_dataset(10)
    notes = {"gain": float("nan"), "limits": (float("inf"), -float("inf")), "trace": np.array([1.5, np.nan])}
    dataset = replace(dataset, metadata=replace(dataset.metadata, notes=notes))
    path = tmp_path / "nonfinite.mcap"
    write_dataset(path, dataset)
    raw = _raw_metadata(path)["ranger_est"]
    for text in raw.values():
        strict_json.loads(text)  # raises on a NaN or Infinity token
    assert json.loads(raw["notes"])["gain"] == {"__float__": "nan"}
    back = read_dataset(path).metadata.notes
    assert np.isnan(back["gain"]) and back["limits"] == (np.inf, -np.inf)
    assert back["trace"].dtype == np.float64 and back["trace"][0] == 1.5 and np.isnan(back["trace"][1])
    # Other metadata records (replay, salvage reports) take the same encoding.
    with LogWriter(tmp_path / "r.mcap", dataset.metadata) as log:
        log.add_record("ranger_est.test", {"rms": float("nan"), "peak": [1.0, float("inf")]})
    record = _raw_metadata(tmp_path / "r.mcap")["ranger_est.test"]
    assert strict_json.loads(record["rms"]) == {"__float__": "nan"}
    assert strict_json.loads(record["peak"]) == [1.0, {"__float__": "inf"}]


def test_older_metadata_with_nan_tokens_still_reads():
    # A log written before the strict encoding (or by hand) may hold bare NaN/Infinity tokens.
    from ranger_est.datasets.mcap_records import decode_record

    record = make_dataset(10).metadata.to_record({1: "/ranger/frames"})
    record["notes"] = '{"gain": NaN, "limits": [Infinity, -Infinity]}'
    meta, topics = LogMetadata.from_record(record)
    assert np.isnan(meta.notes["gain"]) and meta.notes["limits"] == [np.inf, -np.inf]
    assert topics == {1: "/ranger/frames"}
    decoded = decode_record({"rms": "NaN", "peak": "[1.0, Infinity]"})
    assert np.isnan(decoded["rms"]) and decoded["peak"] == [1.0, np.inf]

