"""A log written from docs/datasets.md ("Writing a log without ranger_est") with only `mcap`.

The writer below uses the mcap package and the standard library; it does not import ranger_est.
The log must read and replay exactly as the same frames written by ranger_est's own writer.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer
from synthetic_logs import make_dataset

from ranger_est.datasets.dataset import Dataset, read_dataset, write_dataset
from ranger_est.datasets.mcap_log import LogReader
from ranger_est.datasets.metadata import LogMetadata
from ranger_est.datasets.replay import replay
from ranger_est.errors import LogError

SCHEMAS = Path(__file__).resolve().parents[1] / "ranger_est" / "datasets" / "schemas"


def write_third_party_log(path: Path, ticks: list[dict], hardware: str) -> None:
    """Follow the docs: schema, channel, the ranger_est metadata record, one JSON message a tick."""
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="a third-party tool")
        metadata = {
            "schema_version": 1, "library_version": "external", "source": "bench-rig",
            "mode": "balance", "topics": {}, "notes": {"hardware": hardware},
        }
        writer.add_metadata("ranger_est", {k: json.dumps(v) for k, v in metadata.items()})
        schema_id = writer.register_schema(
            name="ranger_est.frame.v1", encoding="jsonschema",
            data=(SCHEMAS / "frame.v1.json").read_bytes(),
        )
        channel_id = writer.register_channel(topic="/ranger/frames", message_encoding="json", schema_id=schema_id)
        for seq, tick in enumerate(ticks):
            t_ns = int(tick["t_ms"] * 1_000_000)
            writer.add_message(channel_id, log_time=t_ns, data=json.dumps(tick).encode(),
                               publish_time=t_ns, sequence=seq)
        writer.finish()


def test_a_log_written_from_the_docs_replays_like_our_own(tmp_path):
    data = make_dataset(300, dt_ms=2, seed=11, truth=False)
    frames = data.frames
    frames["robot_mode"] = 4.0  # balance
    ticks = []
    for record in frames:
        tick = {"t_ms": int(record["t_ms"])}
        for name in frames.dtype.names[1:]:
            value = float(record[name])
            if not math.isnan(value):  # absent readings are left out
                tick[name] = value
        ticks.append(tick)
    theirs = tmp_path / "theirs.mcap"
    write_third_party_log(theirs, ticks, "ranger-2015")
    ours = tmp_path / "ours.mcap"
    write_dataset(ours, Dataset(None, frames, LogMetadata(source="bench-rig", notes={"hardware": "ranger-2015"})))

    read = read_dataset(theirs)
    assert read.frames.tobytes() == frames.tobytes()
    assert LogReader(theirs).metadata.notes["hardware"] == "ranger-2015"
    a = replay(theirs, ["legacy", "complementary"], tmp_path / "a.mcap")
    b = replay(ours, ["legacy", "complementary"], tmp_path / "b.mcap")
    assert a.ticks == b.ticks == len(frames) and a.input == b.input
    for name in ("legacy", "complementary"):
        ea = LogReader(tmp_path / "a.mcap").read_topic(f"/ranger/estimate/{name}")
        eb = LogReader(tmp_path / "b.mcap").read_topic(f"/ranger/estimate/{name}")
        assert ea.tobytes() == eb.tobytes()
        assert np.isfinite(ea["theta_rad"]).any()


@pytest.mark.parametrize("bad, message", [
    ({"t_ms": 4.5}, r"frame message 2 of the block: field t_ms holds 4.5 \(float\); the schema wants an integer"),
    ({"t_ms": True}, r"frame message 2 of the block: field t_ms holds True \(bool\); the schema wants an integer"),
    ({"t_ms": 4, "contact_outer": True},
     r"frame message 2 of the block \(t_ms 4\): field contact_outer holds True \(bool\); the schema wants a number"),
    ({"t_ms": 4, "hip_counts": "12"},
     r"frame message 2 of the block \(t_ms 4\): field hip_counts holds '12' \(str\); the schema wants a number"),
])
def test_values_the_schema_does_not_allow_are_named(tmp_path, bad, message):
    path = tmp_path / "bad.mcap"
    write_third_party_log(path, [{"t_ms": 0}, {"t_ms": 2}, bad, {"t_ms": 6}], "ranger-2008")
    with pytest.raises(LogError, match=message):
        read_dataset(path)
    with pytest.raises(LogError, match=message):
        replay(path, ["legacy"], tmp_path / "r.mcap")


@pytest.mark.parametrize("version", [1, 2])
def test_an_estimate_topic_of_an_earlier_version_reads_with_no_ground_reference_0(tmp_path, version):
    """Schema version 3 added ``no_ground_reference`` (optional, default 0); a version-1 or -2
    estimate topic, written by an older library, still reads, with the flag 0."""
    path = tmp_path / "old.mcap"
    names = ("theta", "theta_dot") if version == 1 else ("theta_rad", "theta_dot_rad_s")
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="an older ranger_est")
        metadata = {"schema_version": version, "library_version": "old", "source": "replay", "topics": {}}
        writer.add_metadata("ranger_est", {k: json.dumps(v) for k, v in metadata.items()})
        schema_id = writer.register_schema(name=f"ranger_est.estimate.v{version}", encoding="jsonschema",
                                           data=(SCHEMAS / f"estimate.v{version}.json").read_bytes())
        channel = writer.register_channel(topic="/ranger/estimate/complementary", message_encoding="json",
                                          schema_id=schema_id)
        for k in range(3):
            doc = {"t_ms": 2 * k, names[0]: 0.01 * k, names[1]: -0.5, "stance": 0, "gated": 0,
                   "input_missing": 0, "reset_applied": 0}
            writer.add_message(channel, log_time=2_000_000 * k, data=json.dumps(doc).encode(),
                               publish_time=2_000_000 * k, sequence=k)
        writer.finish()
    est = LogReader(path).read_topic("/ranger/estimate/complementary")
    assert est["theta_rad"].tolist() == [0.0, 0.01, 0.02] and est["theta_dot_rad_s"].tolist() == [-0.5] * 3
    assert est["no_ground_reference"].tolist() == [0, 0, 0]
