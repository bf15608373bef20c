"""MCAP logs: lossless round trip, library compatibility, atomic writes, damage and salvage."""

import io
import json
import os
import struct
import time
import tracemalloc

import jsonschema
import numpy as np
import pytest
import zstandard
from foreign_mcap import write_foreign
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader, breakup_chunk
from synthetic_logs import make_dataset

from ranger_est.datasets import schema as S
from ranger_est.datasets.dataset import read_dataset, write_dataset
from ranger_est.datasets.mcap_log import (
    CHUNK_SIZE,
    FRAMES_TOPIC,
    MAGIC,
    TRUTH_TOPIC,
    LogReader,
    LogWriter,
)
from ranger_est.datasets.metadata import LogMetadata
from ranger_est.datasets.salvage import salvage_log
from ranger_est.errors import LogError
from ranger_est.fusion.base import Estimate, empty_estimates


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    data = make_dataset(3000, seed=4)
    data.frames["gyro_inner_adc"][7] = np.inf
    data.frames["hip_counts"][8] = -np.inf
    data.frames["gyro_outer_adc"][9] = np.nan
    path = tmp_path_factory.mktemp("mcap") / "log.mcap"
    write_dataset(path, data)
    return path, data


def test_round_trip_is_bit_exact(log):
    path, data = log
    back = read_dataset(path)
    assert back.frames.tobytes() == data.frames.tobytes()
    assert back.truth.tobytes() == data.truth.tobytes()
    assert back.metadata == data.metadata


def test_mcap_library_reads_it_with_json_schemas_foxglove_can_parse(log):
    path, data = log
    validators = {k: jsonschema.Draft202012Validator(S.load_schema(k)) for k in ("frame", "truth")}
    counts = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            kind = S.parse_schema_name(schema.name)[0]
            assert schema.data == S.schema_file(kind).read_bytes()
            validators[kind].validate(json.loads(message.data))
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert counts == {FRAMES_TOPIC: 3000, TRUTH_TOPIC: 3000}
    doc = {k: json.loads(v) for k, v in meta["ranger_est"].items()}
    jsonschema.validate(doc, S.load_schema("metadata"))
    assert doc["seed"] == 4 and doc["library_version"]
    # Small chunks: a crash loses at most one chunk of about CHUNK_SIZE bytes.
    sizes = [c.uncompressed_size for c in summary.chunk_indexes]
    assert len(sizes) > 10 and max(sizes) < CHUNK_SIZE + 2000


def test_same_data_gives_the_same_bytes(tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_dataset(a, make_dataset(500, seed=1))
    write_dataset(b, make_dataset(500, seed=1))
    assert a.read_bytes() == b.read_bytes()


def test_never_overwrites_without_force(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(ValueError, match="already exists; pass force=True to overwrite"):
        write_dataset(path, make_dataset(10))
    assert path.read_bytes() == b"precious"
    write_dataset(path, make_dataset(10), force=True)
    assert len(read_dataset(path)) == 10


def test_interrupted_write_leaves_no_half_file(tmp_path):
    path = tmp_path / "x.mcap"
    data = make_dataset(2000)
    with pytest.raises(RuntimeError, match="power cut"):
        with LogWriter(path, data.metadata, truth=True) as w:
            w.write_ticks(data.frames[:1000], data.truth[:1000])
            raise RuntimeError("power cut")
    assert os.listdir(tmp_path) == []
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with LogWriter(path, data.metadata, force=True) as w:
            w.write_ticks(data.frames[:10])
            raise RuntimeError("power cut")
    assert os.listdir(tmp_path) == ["x.mcap"] and path.read_bytes() == b"old"


def _chunks(path):
    with open(path, "rb") as f:
        return make_reader(f).get_summary().chunk_indexes


def _messages_in(path, chunk_index) -> int:
    """Messages of one chunk, counted with the mcap library alone."""
    with open(path, "rb") as f:
        f.seek(chunk_index.chunk_start_offset)
        raw = io.BytesIO(f.read(chunk_index.chunk_length))
    chunk = next(iter(StreamReader(raw, skip_magic=True, emit_chunks=True).records))
    return sum(isinstance(r, Message) for r in breakup_chunk(chunk, validate_crc=True))


def test_truncated_file_gives_one_line_error_and_salvage_recovers_intact_chunks(log, tmp_path):
    path, data = log
    chunks = _chunks(path)
    cut = chunks[5].chunk_start_offset + chunks[5].chunk_length // 2
    bad = tmp_path / "cut.mcap"
    bad.write_bytes(path.read_bytes()[:cut])
    with pytest.raises(LogError) as err:
        read_dataset(bad)
    msg = str(err.value)
    assert "\n" not in msg and "truncated" in msg and f"byte {chunks[5].chunk_start_offset}" in msg
    assert "--salvage" in msg
    reader = LogReader(bad, salvage=True)
    n_ticks = sum(len(b.frames) for b in reader.ticks())
    report = reader.salvage_report
    # Every message of the five intact chunks comes back; everything from the cut chunk on is
    # lost, and with no summary left the lost ticks are counted from the last recovered frame's
    # t_ms to the metadata's duration (6 s at 2 ms: the synthetic log's last tick is at 5998 ms,
    # so one tick too many) and the messages at the recovered messages per tick.
    assert report.truncated and not report.lost_exact
    assert report.messages_recovered == sum(_messages_in(path, c) for c in chunks[:5])
    assert n_ticks == (report.messages_recovered + 1) // 2 == report.frames_recovered
    assert report.frames_lost == 3000 - n_ticks + 1
    true_lost = 6000 - report.messages_recovered
    assert abs(report.messages_lost - true_lost) <= 0.01 * true_lost
    salvaged = read_dataset(bad, salvage=True)
    np.testing.assert_array_equal(salvaged.frames.tobytes(), data.frames[: len(salvaged)].tobytes())


def test_corrupt_chunk_gives_one_line_error_and_exact_loss_with_salvage(log, tmp_path):
    path, data = log
    chunks = _chunks(path)
    raw = bytearray(path.read_bytes())
    target = chunks[3]
    raw[target.chunk_start_offset + target.chunk_length - 40] ^= 0xFF  # inside the compressed data
    bad = tmp_path / "flip.mcap"
    bad.write_bytes(bytes(raw))
    with pytest.raises(LogError) as err:
        read_dataset(bad)
    msg = str(err.value)
    assert "\n" not in msg and "corrupt" in msg and f"chunk at byte {target.chunk_start_offset}" in msg
    out = tmp_path / "fixed.mcap"
    report = salvage_log(bad, out)
    # The statistics record survives, so the loss is exact: the damaged chunk's messages.
    assert report["lost_exact"] and report["messages_lost"] == _messages_in(path, target)
    assert report["damaged"][0]["offset"] == target.chunk_start_offset
    fixed = read_dataset(out)
    assert len(fixed) == report["ticks_written"]
    assert 3000 - len(fixed) - report["messages_lost"] / 2 in (0, 0.5, 1)
    keep = np.isin(data.frames["t_ms"], fixed.frames["t_ms"])
    assert fixed.frames.tobytes() == data.frames[keep].tobytes()
    assert fixed.truth.tobytes() == data.truth[keep].tobytes()


def test_not_an_mcap_file_and_missing_channels_are_named(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"hello world, not a log at all")
    with pytest.raises(LogError, match="not an MCAP file"):
        LogReader(junk)
    with pytest.raises(LogError, match="no such file"):
        LogReader(tmp_path / "absent.mcap")
    only_estimates = tmp_path / "est.mcap"
    with LogWriter(only_estimates, LogMetadata(source="replay"), frames=False, estimators=["x"]):
        pass
    with pytest.raises(LogError, match=r"no /ranger/frames channel \(it has /ranger/estimate/x\)"):
        read_dataset(only_estimates)


def test_reading_streams_in_constant_memory(tmp_path):
    peaks = []
    for n in (4000, 16000):
        path = tmp_path / f"{n}.mcap"
        write_dataset(path, make_dataset(n))
        tracemalloc.start()
        largest = 0
        for block in LogReader(path).ticks(block_size=256):
            largest = max(largest, len(block.frames))
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        assert largest == 256
    assert peaks[1] < 1.3 * peaks[0]


def test_salvage_names_channels_from_the_metadata_when_the_first_chunk_is_lost(log, tmp_path):
    path, data = log
    chunks = _chunks(path)
    raw = bytearray(path.read_bytes()[: chunks[4].chunk_start_offset + 100])  # and truncated
    raw[chunks[0].chunk_start_offset + 9 + 4] ^= 0x01  # chunk 0's header (its time range)
    raw[chunks[0].chunk_start_offset + chunks[0].chunk_length - 10] ^= 0x01  # and its data
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(raw))
    reader = LogReader(bad, salvage=True)
    assert set(reader.topics) == {FRAMES_TOPIC, TRUTH_TOPIC}  # from the ranger_est record
    frames = np.concatenate([b.frames for b in reader.ticks()])
    expected = sum(_messages_in(path, c) for c in chunks[1:4])
    assert reader.salvage_report.messages_recovered == expected
    assert len(reader.salvage_report.damaged) == 2 and reader.salvage_report.truncated
    first = np.searchsorted(data.frames["t_ms"], frames["t_ms"][0])
    assert frames.tobytes() == data.frames[first : first + len(frames)].tobytes()


def test_estimates_and_extra_readings_round_trip(tmp_path):
    path = tmp_path / "est.mcap"
    rec = empty_estimates(2)
    rec["t_ms"] = [10, 12]
    rec["theta"] = [0.1, -0.2]
    rec["gated"] = [0, 3]
    cov = np.arange(16.0).reshape(4, 4)
    cov = cov + cov.T
    with LogWriter(path, LogMetadata(source="replay"), frames=False, estimators=["ekf"],
                   extra_channels=["UI_ROLL"]) as w:
        w.write_estimate("ekf", Estimate(rec[0], cov))
        w.write_estimate("ekf", Estimate(rec[1]))
        w.write_extra("UI_ROLL", 11, -0.5)
    reader = LogReader(path)
    est = reader.read_topic("/ranger/estimate/ekf")
    assert est["t_ms"].tolist() == [10, 12] and est["theta_rad"].tolist() == [0.1, -0.2]
    assert est["gated"].tolist() == [0, 3] and np.isnan(est["gyro_bias_outer_rad_s"]).all()
    assert est["cov_theta_phi"][0] == cov[0, 2] and est["cov_phi_dot_phi_dot"][0] == cov[3, 3]
    assert np.isnan(est["cov_theta_theta"][1])
    extra = reader.read_topic("/ranger/extra/UI_ROLL")
    assert extra.tolist() == [(11, -0.5)]


def test_a_corrupt_record_length_is_resynchronized_at_the_next_intact_chunk(log, tmp_path):
    path, _ = log
    chunks = _chunks(path)
    raw = bytearray(path.read_bytes())
    raw[chunks[2].chunk_start_offset + 1 + 5] ^= 0x40  # a high byte of chunk 2's length
    bad = tmp_path / "len.mcap"
    bad.write_bytes(bytes(raw))
    with pytest.raises(LogError, match=f"corrupt: the chunk record at byte {chunks[2].chunk_start_offset} declares"):
        read_dataset(bad)
    reader = LogReader(bad, salvage=True)
    n = sum(len(b.frames) for b in reader.ticks())
    report = reader.salvage_report
    assert report.damaged[0].offset == chunks[2].chunk_start_offset
    assert report.damaged[0].length == chunks[3].chunk_start_offset - chunks[2].chunk_start_offset
    assert report.lost_exact and report.messages_lost == _messages_in(path, chunks[2])
    assert report.messages_recovered == 6000 - report.messages_lost and n > 2900


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


_HEAD = MAGIC + _record(1, struct.pack("<II", 0, 0))  # magic and an empty header record


def test_a_small_chunk_declaring_a_gibibyte_is_refused_in_bounded_memory(tmp_path):
    zeros = zstandard.ZstdCompressor().compress(b"\0" * (1 << 30))  # 1 GiB in about 32 KB
    body = struct.pack("<QQQII", 0, 0, 1 << 30, 1, 4) + b"zstd" + struct.pack("<Q", len(zeros)) + zeros
    path = tmp_path / "gib.mcap"
    path.write_bytes(_HEAD + _record(6, body) + MAGIC)
    assert path.stat().st_size < 40_000
    tracemalloc.start()
    with pytest.raises(LogError, match=r"declares an uncompressed size of 1073741824 bytes, more than "
                       r"the limit of 16777216 \(raise it with --max-record-bytes"):
        read_dataset(path)
    reader = LogReader(path, salvage=True)
    list(reader.messages())
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 5 * 2**20
    assert [d.offset for d in reader.salvage_report.damaged] == [len(_HEAD)]
    # Raised above the declared size, the limit lets the chunk be checked: its CRC is wrong.
    with pytest.raises(LogError, match="fails its CRC check"):
        read_dataset(path, max_record_bytes=2**31)


def test_the_resynchronization_scan_is_linear_in_the_file_size(tmp_path):
    # A record declaring more than the file, then 4 MB of chunk opcodes each declaring 2 MB:
    # the old scan read 2 MB at each of them (hundreds of seconds).
    unit = b"\x06" + struct.pack("<Q", 2_000_000)
    path = tmp_path / "scan.mcap"
    path.write_bytes(_HEAD + struct.pack("<BQ", 6, 10**12) + unit * (4_000_000 // len(unit)))
    start = time.perf_counter()
    with pytest.raises(LogError, match="truncated: the file ends at byte 4000030"):
        LogReader(path)
    reader = LogReader(path, salvage=True)
    list(reader.messages())
    assert time.perf_counter() - start < 2.0
    assert len(reader.salvage_report.damaged) == 1 and reader.salvage_report.truncated


def test_damage_is_listed_once_and_a_file_with_nothing_intact_is_not_salvaged(log, tmp_path):
    # Another writer's log without metadata, its first chunk damaged and its tail cut: the
    # channels come from the first intact chunk, found by a pass of its own.
    _, data = log
    path = tmp_path / "plain.mcap"
    write_foreign(path, data, metadata="none")
    chunks = _chunks(path)
    raw = bytearray(path.read_bytes()[: chunks[6].chunk_start_offset + 100])
    raw[chunks[0].chunk_start_offset + chunks[0].chunk_length - 10] ^= 0x01
    bad = tmp_path / "first.mcap"
    bad.write_bytes(bytes(raw))
    report = salvage_log(bad, tmp_path / "fixed.mcap")
    offsets = [d["offset"] for d in report["damaged"]]
    assert offsets == [chunks[0].chunk_start_offset, chunks[6].chunk_start_offset]
    junk = tmp_path / "junk.bin"
    junk.write_bytes(bytes(range(256)) * 100)
    with pytest.raises(LogError, match=r"junk.bin: nothing to salvage: no intact chunk holds a message "
                       r"\(byte 0: the file does not start with the MCAP magic\)"):
        salvage_log(junk, tmp_path / "empty.mcap")
    assert not (tmp_path / "empty.mcap").exists()
