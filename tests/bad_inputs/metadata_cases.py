"""Malformed ``ranger_est`` metadata, in an MCAP record and in a CSV comment."""

from __future__ import annotations

import json

from ranger_est.datasets.metadata import to_jsonable
from ranger_est.sensors import SensorSuiteParameters

from .common import (
    Case,
    base_csv,
    base_dataset,
    csv_import,
    custom_log,
    frame_doc,
    metadata_record,
    read_case,
)


def metadata_cases() -> list[Case]:
    """Malformed ``ranger_est`` metadata, in an MCAP record and in a CSV comment."""
    from ranger_est.model import RobotParameters

    robot = "ranger_est.model.RobotParameters"
    bad = (
        ("nominal-robot-is-sensor-suite", {"nominal_robot": to_jsonable(SensorSuiteParameters())},
         r"field nominal_robot: holds a ranger_est.sensors.parameters.SensorSuiteParameters; this field takes RobotParameters"),
        ("robot-is-log-metadata", {"robot": {"__dataclass__": "ranger_est.datasets.metadata.LogMetadata", "fields": {}}},
         r"field robot: holds a ranger_est.datasets.metadata.LogMetadata"),
        ("robot-is-os-class", {"robot": {"__dataclass__": "os.path.Thing", "fields": {}}}, r"not part of ranger_est"),
        ("robot-class-missing", {"robot": {"__dataclass__": "ranger_est.nothing.Here", "fields": {}}}, r"this library lacks"),
        ("robot-dataclass-tag-number", {"robot": {"__dataclass__": 5, "fields": {}}}, r"__dataclass__ holds a number"),
        ("robot-fields-list", {"robot": {"__dataclass__": robot, "fields": []}}, r"fields of RobotParameters are a list"),
        ("robot-unknown-field", {"robot": {"__dataclass__": robot, "fields": {"wings": 2}}}, r"has no field\(s\) wings"),
        ("robot-mass-string", {"robot": {"__dataclass__": robot, "fields": {"m_b": "heavy"}}}, r"robot.m_b: holds the str 'heavy'"),
        ("robot-mass-bool", {"robot": {"__dataclass__": robot, "fields": {"m_b": True}}}, r"robot.m_b: holds the bool True"),
        ("robot-mass-list", {"robot": {"__dataclass__": robot, "fields": {"m_b": [1]}}}, r"robot.m_b: holds the list \[1\]"),
        ("sensors-nominal-is-robot", {"sensors": {"__dataclass__": "ranger_est.sensors.SensorSuiteParameters",
                                                  "fields": {"nominal": to_jsonable(RobotParameters())}}},
         r"sensors.nominal: holds a ranger_est.model.parameters.RobotParameters; this field takes NominalConstants"),
        ("tuple-tag-number", {"notes": {"x": {"__tuple__": 5}}}, r"__tuple__ holds a number, not a list"),
        ("tuple-tag-extra-key", {"notes": {"x": {"__tuple__": [], "y": 1}}}, r"unknown key\(s\) y"),
        ("ndarray-dtype-object", {"notes": {"x": {"__ndarray__": [1], "dtype": "object"}}}, r"dtype 'object' is not a numeric"),
        ("ndarray-dtype-unicode", {"notes": {"x": {"__ndarray__": ["a"], "dtype": "<U5"}}}, r"dtype '<U5' is not a numeric"),
        ("ndarray-dtype-subarray-8GB", {"notes": {"x": {"__ndarray__": [1], "dtype": "(1000000000,)f8"}}}, r"is not a numeric scalar"),
        ("ndarray-dtype-nonsense", {"notes": {"x": {"__ndarray__": [1], "dtype": "xyz"}}}, r"dtype 'xyz' is not a numeric"),
        ("ndarray-dtype-missing", {"notes": {"x": {"__ndarray__": [1]}}}, r"dtype None is not a numeric"),
        ("ndarray-data-strings", {"notes": {"x": {"__ndarray__": ["a"], "dtype": "<f8"}}}, r"data do not fit dtype <f8"),
        ("ndarray-data-ragged", {"notes": {"x": {"__ndarray__": [[1], [1, 2]], "dtype": "<f8"}}}, r"data do not fit dtype"),
        ("float-tag-other-text", {"notes": {"x": {"__float__": "1e5"}}}, r"__float__ holds '1e5'"),
        ("record-in-notes", {"notes": {"r": to_jsonable(RobotParameters())}}, r"notes.r: holds .*this field takes no parameter record"),
        ("notes-list", {"notes": [1, 2]}, r"metadata field notes: holds the list"),
        ("topics-list", {"topics": ["/ranger/frames"]}, r"metadata field topics: holds a JSON list"),
        ("topics-key-word", {"topics": {"abc": "/ranger/frames"}}, r"'abc': '/ranger/frames' is not a channel id"),
        ("topics-key-70000", {"topics": {"70000": "/ranger/frames"}}, r"'70000'.*is not a channel id"),
        ("topics-value-number", {"topics": {"1": 5}}, r"'1': 5 is not a channel id"),
        ("seed-string", {"seed": "3"}, r"metadata field seed: holds the str '3'"),
        ("seed-negative", {"seed": -1}, r"metadata field seed: holds the int -1"),
        ("seed-bool", {"seed": True}, r"metadata field seed: holds the bool True"),
        ("seconds-negative", {"seconds": -5.0}, r"metadata field seconds: holds the float -5.0"),
        ("seconds-infinite", {"seconds": {"__float__": "inf"}}, r"metadata field seconds: holds the float inf"),
        ("tick-period-zero", {"tick_period_ms": 0}, r"metadata field tick_period_ms: holds the int 0"),
        ("mode-running", {"mode": "running"}, r"mode must be 'balance' or 'walking'"),
        ("source-number", {"source": 5}, r"metadata field source: holds the int 5"),
        ("schema-version-4", {"schema_version": 4}, r"log schema version 4 is not readable"),
        ("schema-version-bool", {"schema_version": True}, r"log schema version True is not readable"),
        ("unknown-key", {"colour": "red"}, r"unknown key\(s\) colour"),
        ("scenario-parameters-list", {"scenario_parameters": [1]}, r"scenario_parameters: holds the list \[1\]"),
    )
    cases = []
    for label, changes, pattern in bad:
        cases.append(read_case(f"mcap-{label}", "metadata",
                               lambda ch=changes: custom_log([frame_doc(0)], metadata=metadata_record(**ch)),
                               r"in\.mcap: .*" + pattern))
    for label, changes, pattern in bad[:24]:
        cases.append(Case(f"csv-{label}", "metadata", csv_import(lambda ch=changes: _csv_with_metadata(ch)),
                          r"in\.csv:2: .*" + pattern))
    cases.append(Case("csv-metadata-is-a-list", "metadata", csv_import(lambda: _csv_with_document([1, 2])),
                      r"in\.csv:2: the ranger_est metadata is a JSON list, not an object"))
    cases.append(Case("csv-metadata-is-a-string", "metadata", csv_import(lambda: _csv_with_document("x")),
                      r"in\.csv:2: the ranger_est metadata is a JSON string"))
    cases.append(Case("csv-metadata-not-json", "metadata",
                      csv_import(lambda: base_csv().replace("# metadata: {", "# metadata: {{", 1)),
                      r"in\.csv:2: the metadata comment is not valid JSON"))
    cases.append(Case("csv-metadata-nested-too-deeply", "metadata",
                      csv_import(lambda: _csv_with_raw_metadata("[" * 100000 + "]" * 100000)),
                      r"in\.csv:2: the metadata comment is not valid JSON \(nested too deeply\)"))
    return cases


def _csv_with_document(doc) -> str:
    return _csv_with_raw_metadata(json.dumps(doc))


def _csv_with_raw_metadata(text: str) -> str:
    lines = base_csv().split("\n")
    assert lines[1].startswith("# metadata: ")
    lines[1] = "# metadata: " + text
    return "\n".join(lines)


def _csv_with_metadata(changes) -> str:
    doc = base_dataset().metadata.to_document({})
    doc.pop("topics")
    doc.update(changes)
    return _csv_with_document(doc)


