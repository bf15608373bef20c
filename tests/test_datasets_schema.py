"""Log schema: committed JSON Schema files, validation of real messages, codec round trips."""

import json

import jsonschema
import numpy as np
import pytest

from ranger_est.datasets import schema as S
from ranger_est.datasets.codec import codec
from ranger_est.datasets.metadata import LogMetadata, from_jsonable, to_jsonable
from ranger_est.errors import LogError
from ranger_est.fusion.base import ESTIMATE_FIELDS, INNOVATION_FIELDS
from ranger_est.model import RobotParameters
from ranger_est.records import (
    ALL_FRESH,
    FRAME_FIELDS,
    FRESH_BITS,
    FRESH_FIELDS,
    TRUTH_FIELDS,
    empty_frames,
    empty_truth,
)


def _validator(kind):
    schema = S.load_schema(kind)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_committed_schema_files_equal_the_generated_ones():
    generated = S.build_schemas()
    assert set(generated) == set(S.KINDS)
    for kind, schema in generated.items():
        path = S.schema_file(kind)
        assert path.read_text() == S.schema_text(schema), f"{path} is stale: run python -m ranger_est.datasets.schema"


@pytest.mark.parametrize("kind", S.KINDS)
def test_schemas_are_valid_draft_2020_12(kind):
    _validator(kind)


def test_field_tables_are_the_source_of_the_schemas():
    assert list(S.load_schema("frame")["properties"])[:-1] == [f.name for f in FRAME_FIELDS]
    assert list(S.load_schema("truth")["properties"])[:-1] == [f.name for f in TRUTH_FIELDS]
    v1_names = [n for n, _, _ in ESTIMATE_FIELDS if n != "no_ground_reference"] + [f.name for f in S.COVARIANCE_FIELDS]
    names = [S.ESTIMATE_UNIT_NAMES.get(n, n) for n, _, _ in ESTIMATE_FIELDS] + [f.name for f in S.COVARIANCE_FIELDS]
    innovations = [n for n, _, _ in INNOVATION_FIELDS]
    assert list(S.load_schema("estimate")["properties"])[:-1] == names + innovations
    # Version 1 estimates have no innovations; a v1 estimate reads with them NaN.
    assert list(S.load_schema("estimate", 1)["properties"])[:-1] == v1_names
    back = codec("estimate").decode([b'{"t_ms": 3, "stance": 0, "gated": 0, "input_missing": 0, '
                                     b'"reset_applied": 0, "theta": 0.1}'], "test")
    assert back["theta_rad"][0] == 0.1 and np.isnan(back["nis"][0])
    assert "nis" not in S.load_schema("estimate")["required"]
    # Version 3 added no_ground_reference, optional with default 0: a v1 or v2 estimate reads 0.
    assert back["no_ground_reference"][0] == 0
    assert "no_ground_reference" not in S.load_schema("estimate", 2)["properties"]
    assert S.load_schema("estimate")["properties"]["no_ground_reference"]["default"] == 0
    assert S.load_schema("frame")["required"] == ["t_ms"]


def test_version_1_files_stay_and_their_frames_read_with_every_reading_new():
    """A v1 frame (no ``fresh``) validates against the frozen v1 file and decodes as all new."""
    v1 = S.load_schema("frame", 1)
    assert "fresh" not in v1["properties"] and S.schema_file("frame", 1).exists()
    doc = {"t_ms": 5, "gyro_outer_adc": 2048.5}
    jsonschema.validate(doc, v1)
    jsonschema.validate(doc, S.load_schema("frame"))  # v2 lets a writer omit fresh too
    back = codec("frame").decode([json.dumps(doc).encode()], "test")
    assert back["fresh"][0] == ALL_FRESH and back["gyro_outer_adc"][0] == 2048.5
    assert S.load_schema("frame")["properties"]["fresh"]["default"] == ALL_FRESH
    with pytest.raises(LogError, match="fresh holds -1"):
        codec("frame").decode([b'{"t_ms": 1, "fresh": -1}'], "test")
    with pytest.raises(LogError, match="fresh holds True"):
        codec("frame").decode([b'{"t_ms": 1, "fresh": true}'], "test")


def test_fresh_bits_follow_the_frame_table():
    assert FRESH_FIELDS == tuple(f.name for f in FRAME_FIELDS if f.name not in ("t_ms", "fresh"))
    assert [FRESH_BITS[n] for n in FRESH_FIELDS] == [1 << i for i in range(len(FRESH_FIELDS))]
    assert ALL_FRESH == sum(FRESH_BITS.values()) and ALL_FRESH < 2**32


@pytest.mark.parametrize("kind", ["frame", "truth", "estimate", "error", "extra"])
def test_every_field_has_one_plain_type_for_foxglove(kind):
    # Foxglove's JSON Schema parser accepts a single string "type" per field (no unions).
    for name, prop in S.load_schema(kind)["properties"].items():
        assert prop["type"] in ("number", "integer", "string"), name


def _frames(n, rng):
    frames = empty_frames(n)
    frames["t_ms"] = np.arange(n) * 2
    for name in FRESH_FIELDS:
        frames[name] = rng.normal(size=n) * 1e3
    frames["fresh"] = rng.integers(0, ALL_FRESH + 1, size=n)
    frames["accel_x_adc"] = np.nan
    frames["gyro_inner_adc"][3] = np.inf
    frames["hip_counts"][3] = -np.inf
    return frames


def test_frame_messages_validate_and_round_trip_bit_for_bit():
    rng = np.random.default_rng(1)
    frames = _frames(50, rng)
    payloads = codec("frame").encode(frames)
    validator = _validator("frame")
    for p in payloads:
        validator.validate(json.loads(p))
    doc = json.loads(payloads[3])
    assert "accel_x_adc" not in doc and "gyro_inner_adc" not in doc
    assert doc["nonfinite"] == "gyro_inner_adc=+inf;hip_counts=-inf"
    back = codec("frame").decode(payloads, "test")
    assert back.tobytes() == frames.tobytes()


def test_truth_and_estimate_messages_validate():
    rng = np.random.default_rng(2)
    truth = empty_truth(10)
    for f in TRUTH_FIELDS:
        if f.dtype == "f8":
            truth[f.name] = rng.normal(size=10)
    truth["contact_outer"] = 1
    validator = _validator("truth")
    for p in codec("truth").encode(truth):
        validator.validate(json.loads(p))
    assert codec("truth").decode(codec("truth").encode(truth), "t").tobytes() == truth.tobytes()
    est = np.zeros(3, dtype=codec("estimate").dtype)
    est["theta_rad"] = [0.1, np.nan, 0.3]
    validator = _validator("estimate")
    for p in codec("estimate").encode(est):
        validator.validate(json.loads(p))


def test_truth_time_must_be_finite():
    truth = empty_truth(2)
    truth["t_s"][1] = np.nan
    with pytest.raises(ValueError, match="record 1: t_s is not finite"):
        codec("truth").encode(truth)


def test_decode_names_missing_required_fields_and_non_numbers():
    with pytest.raises(LogError, match="lack the required field.*t_ms"):
        codec("frame").decode([b'{"gyro_outer_adc": 1.0}'], "LOG /ranger/frames")
    with pytest.raises(LogError, match=r"frame message 0 of the block \(t_ms 1\): field gyro_outer_adc holds 'abc' "
                                       r"\(str\); the schema wants a number"):
        codec("frame").decode([b'{"t_ms": 1, "gyro_outer_adc": "abc"}'], "LOG")
    with pytest.raises(LogError, match="message 1 of the block is not valid JSON"):
        codec("frame").decode([b'{"t_ms": 1}', b'{"t_ms": '], "LOG")


def test_metadata_document_validates_and_round_trips_parameters():
    robot = RobotParameters().with_foot_mass(0.2)
    meta = LogMetadata(
        source="scenario",
        scenario="balance",
        seed=7,
        seconds=10.0,
        tick_period_ms=2.0,
        robot=robot,
        nominal_robot=RobotParameters(),
        notes={"shape": (1, 2), "bad": float("inf"), "arr": np.arange(3.0)},
    )
    doc = meta.to_document({1: "/ranger/frames"})
    _validator("metadata").validate(doc)
    back, topics = LogMetadata.from_record(meta.to_record({1: "/ranger/frames"}))
    assert topics == {1: "/ranger/frames"}
    assert back.robot == robot and back.seed == 7 and back.notes["shape"] == (1, 2)
    assert back.notes["bad"] == float("inf")
    np.testing.assert_array_equal(back.notes["arr"], np.arange(3.0))


def test_metadata_rejects_foreign_classes_and_unknown_versions():
    with pytest.raises(LogError, match="not part of ranger_est"):
        from_jsonable({"__dataclass__": "os.path.Thing", "fields": {}})
    record = LogMetadata(source="csv").to_record({})
    record["schema_version"] = "4"
    with pytest.raises(LogError, match="version 4 is not readable"):
        LogMetadata.from_record(record)
    assert from_jsonable(to_jsonable((1.5, [2, None]))) == (1.5, [2, None])


def test_metadata_written_before_the_closed_loop_moved_to_loop_still_reads():
    """Logs name parameter records by module path; records that moved keep reading (MOVED_CLASSES)."""
    from ranger_est.datasets.metadata import MOVED_CLASSES
    from ranger_est.loop import ActuatorParameters, ClosedLoopConfig, HandlingProcedure

    config = ClosedLoopConfig(balance_s=3.0, procedure=HandlingProcedure(calibration_s=0.5),
                              actuator=ActuatorParameters(saturation_nm=4.0))
    doc = json.loads(json.dumps(to_jsonable(config)))
    assert doc["__dataclass__"] == "ranger_est.loop.ClosedLoopConfig"  # the public path
    old = json.dumps(doc)
    for before, after in MOVED_CLASSES.items():
        old = old.replace(f'"{after}"', f'"{before}"')
    assert '"ranger_est.sim.closed_loop.ClosedLoopConfig"' in old
    assert '"ranger_est.sim.actuator.ActuatorParameters"' in old
    assert from_jsonable(json.loads(old), (ClosedLoopConfig,)) == config
    assert "ranger_est.sim.closed_loop.ClosedLoopConfig" in MOVED_CLASSES
    for after in MOVED_CLASSES.values():  # every target exists and reads back
        record = from_jsonable(to_jsonable(_public(after)()), (_public(after),))
        assert record == _public(after)()


def _public(path):
    """The class named by a public path ``ranger_est.loop.Name``."""
    import importlib

    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


def test_estimate_fields_carry_units_and_version_1_names_still_read():
    names = [f.name for f in S.ESTIMATE_LOG_FIELDS]
    assert names[:7] == ["t_ms", "theta_rad", "theta_dot_rad_s", "phi_rad", "phi_dot_rad_s",
                         "stance_leg_angle_rad", "swing_leg_angle_rad"]
    assert "theta" not in S.load_schema("estimate")["properties"]
    assert "theta" in S.load_schema("estimate", 1)["properties"]  # the frozen v1 file
    v1 = {"t_ms": 7, "theta": 0.25, "phi_dot": -1.5, "stance": 1, "gated": 0, "input_missing": 0,
          "reset_applied": 0, "nonfinite": "theta_dot=-inf"}
    jsonschema.validate(v1, S.load_schema("estimate", 1))
    back = codec("estimate").decode([json.dumps(v1).encode()], "test")
    assert back["theta_rad"][0] == 0.25 and back["phi_dot_rad_s"][0] == -1.5
    assert back["theta_dot_rad_s"][0] == -np.inf and np.isnan(back["phi_rad"][0])
    v2 = codec("estimate").encode(back)[0]
    assert json.loads(v2)["theta_rad"] == 0.25 and "theta" not in json.loads(v2)
