"""Damaged and foreign MCAP files: truncations, flipped bytes, crafted records, wrong schemas and
message fields."""

from __future__ import annotations

import io
import json
import struct
from functools import cache

import numpy as np
import zstandard
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from ranger_est.datasets.info import log_info
from ranger_est.datasets.log_reader import LogReader
from ranger_est.datasets.salvage import salvage_log
from ranger_est.datasets.schema import schema_file

from .common import (
    HEAD,
    MAGIC,
    TICKS,
    Case,
    all_ticks,
    base_chunks,
    base_dataset,
    base_log,
    check,
    chunk_data_byte,
    chunk_record,
    custom_log,
    cut,
    flip,
    foreign_log,
    frame_doc,
    frames_recovery,
    metadata_record,
    on_file,
    read_case,
    record,
    salvage_case,
    same_as_base,
    truth_doc,
)


def mcap_cases() -> list[Case]:
    c: list[Case] = []
    c.append(read_case("empty-file", "mcap", b"", r"not an MCAP file"))
    c.append(read_case("magic-only", "mcap", MAGIC, r"truncated: the file ends at byte 8 without a footer"))
    c.append(read_case("random-bytes", "mcap", lambda: np.random.default_rng(1).bytes(1 << 20), r"not an MCAP file"))
    c.append(read_case("text-file", "mcap", b"t_ms,gyro\n1,2\n", r"not an MCAP file"))
    c.append(read_case("magic-then-garbage", "mcap", MAGIC + b"\xff" * 100, r"unknown record opcode 0xff|truncated"))
    c.append(read_case("header-only", "mcap", HEAD, r"truncated: the file ends at byte 25 without a footer"))
    c.append(salvage_case("truncated-99pct-salvaged", lambda: cut(0.01), None, "",
                          error=r"nothing to salvage: no intact chunk holds a message \(byte \d+: the file ends"))
    for pct in (1, 5, 10, 25, 50, 75, 90, 99):
        frac = pct / 100
        c.append(read_case(f"truncated-{pct}pct", "mcap", lambda f=1 - frac: cut(f),
                           r"truncated: the file ends at byte \d+.*use --salvage"))
        if pct == 99:
            continue  # nothing left to salvage: above
        c.append(salvage_case(
            f"truncated-{pct}pct-salvaged", lambda f=1 - frac: cut(f),
            frames_recovery(tolerance=0),
            "intact chunks recovered; lost ticks from the last frame's t_ms to the metadata's 4 s"))
    for i in (0, 3, 8):
        c.append(read_case(f"crc-flip-chunk-{i}", "mcap", flip(lambda i=i: chunk_data_byte(i)),
                           r"corrupt: chunk at byte \d+ (fails its CRC check|cannot be decompressed|decompresses to)"))
        c.append(salvage_case(f"crc-flip-chunk-{i}-salvaged", flip(lambda i=i: chunk_data_byte(i)),
                              _exact_loss_of_chunk(i), "exact loss from the statistics record"))
    c.append(read_case("chunk-length-past-end", "mcap", flip(lambda: base_chunks()[2][0] + 6, 0x40),
                       r"corrupt: the chunk record at byte \d+ declares \d+ bytes, past the end of the file"))
    c.append(salvage_case("chunk-length-past-end-salvaged", flip(lambda: base_chunks()[2][0] + 6, 0x40),
                          _exact_loss_of_chunk(2), "re-synchronized at the next chunk; exact loss"))
    c.append(read_case("chunk-opcode-flipped", "mcap", flip(lambda: base_chunks()[4][0], 0x70),
                       r"corrupt: unknown record opcode 0x76 at byte \d+"))
    c.append(salvage_case("chunk-opcode-flipped-salvaged", flip(lambda: base_chunks()[4][0], 0x70),
                          _exact_loss_of_chunk(4), "skipped to the next intact chunk"))
    c.append(read_case("summary-crc-bad", "mcap", flip(lambda: len(base_log()) - 8 - 20 - 30, 0x01),
                       r"corrupt summary section"))
    c.append(read_case("summary-crc-bad-salvaged", "mcap", flip(lambda: len(base_log()) - 8 - 20 - 30, 0x01),
                       recovery=lambda d: all_ticks(d), salvage=True, note="data read without the summary"))
    c.append(read_case("footer-summary-start-out-of-file", "mcap", _footer_pointing_past_end,
                       recovery=lambda d: all_ticks(d), note="a summary start past the footer is ignored"))
    c.append(read_case("chunk-declares-1GiB", "mcap", _gib_chunk, r"declares an uncompressed size of 1073741824 "
                       r"bytes, more than the limit of 16777216 \(raise it with --max-record-bytes"))
    c.append(Case("chunk-declares-1GiB-salvaged", "mcap",
                  on_file("in.mcap", _gib_chunk, lambda p, d: _reader_report(p)),
                  recovery=lambda r: check(r.messages_recovered == 0 and len(r.damaged) == 1),
                  note="skipped as damage, nothing allocated"))
    c.append(read_case("chunk-declares-64MiB-limit-raised", "mcap", lambda: _zero_chunk(1 << 26),
                       r"chunk at byte 25 fails its CRC check", max_record_bytes=1 << 27))
    c.append(read_case("record-length-1TB-then-4MB-of-chunk-opcodes", "mcap", _quadratic_scan_bait,
                       r"truncated: the file ends at byte 4000030"))
    c.append(Case("record-length-1TB-then-4MB-of-chunk-opcodes-salvaged", "mcap",
                  on_file("in.mcap", _quadratic_scan_bait, lambda p, d: _reader_report(p)),
                  recovery=lambda r: check(r.truncated and len(r.damaged) == 1),
                  note="linear re-sync scan; the rest is damage"))
    c.append(Case("4MB-of-plausible-chunk-candidates-salvaged", "mcap",
                  on_file("in.mcap", _candidate_flood, lambda p, d: _reader_report(p)),
                  recovery=lambda r: check(r.messages_recovered == 0 and r.damaged),
                  note="candidates pass the header checks but fail their CRC: the budget ends the scan"))
    c.append(read_case("zstd-inflates-past-declared", "mcap",
                       lambda: HEAD + chunk_record(b"\x05" + b"\0" * 5000, declared=100) + MAGIC,
                       r"chunk at byte 25 decompresses to more bytes, not the 100 it declares"))
    c.append(read_case("zstd-stream-garbage", "mcap",
                       lambda: HEAD + record(6, struct.pack("<QQQII", 0, 0, 10, 1, 4) + b"zstd"
                                              + struct.pack("<Q", 8) + b"\x28\xb5\x2f\xfdjunk") + MAGIC,
                       r"chunk at byte 25 (cannot be decompressed \(zstd|decompresses to 0 bytes, not the 10)"))
    c.append(read_case("chunk-compression-brotli", "mcap",
                       lambda: HEAD + record(6, struct.pack("<QQQII", 0, 0, 1, 0, 6) + b"brotli"
                                              + struct.pack("<Q", 1) + b"x") + MAGIC,
                       r"chunk header at byte 25 is unreadable \(its compression 'brotli' is not supported"))
    c.append(read_case("chunk-records-length-inconsistent", "mcap",
                       lambda: HEAD + record(6, struct.pack("<QQQII", 0, 0, 1, 0, 0)
                                              + struct.pack("<Q", 999) + b"x") + MAGIC,
                       r"chunk header at byte 25 is unreadable \(its records declare 999 bytes"))
    c.append(read_case("chunk-holds-a-footer-record", "mcap",
                       lambda: HEAD + chunk_record(record(2, b"\0" * 20), compression="") + MAGIC,
                       r"holds malformed records \(a chunk may not hold the footer record"))
    c.append(read_case("message-shorter-than-its-header", "mcap",
                       lambda: HEAD + chunk_record(record(5, b"\0" * 5), compression="") + MAGIC,
                       r"holds malformed records \(the message record at offset 0 of the chunk is too short"))
    c.append(read_case("message-names-undefined-channel", "mcap", _undefined_channel,
                       r"corrupt: a message in the chunk at byte \d+ names channel 9, which the file never defines"))
    c.append(read_case("lz4-chunks", "mcap", lambda: foreign_log(compression=CompressionType.LZ4),
                       recovery=lambda d: same_as_base(d), note="lz4 chunks read"))
    c.append(read_case("uncompressed-chunks", "mcap", lambda: foreign_log(compression=CompressionType.NONE),
                       recovery=lambda d: same_as_base(d), note="uncompressed chunks read"))
    c.append(read_case("crc-zero-chunks", "mcap", lambda: foreign_log(crcs=False),
                       recovery=lambda d: same_as_base(d), note="CRC 0 = not computed: read unchecked"))
    c.append(salvage_case("crc-zero-chunks-truncated-salvaged", lambda: foreign_log(crcs=False)[:150_000],
                          frames_recovery(tolerance=0), "intact chunks of a file without CRCs recovered"))
    c.append(read_case("metadata-after-data", "mcap", lambda: foreign_log(metadata="after"),
                       recovery=lambda d: check(d.metadata == base_dataset().metadata),
                       note="found through the summary's metadata index"))
    c.append(read_case("metadata-after-data-no-index", "mcap",
                       lambda: foreign_log(metadata="after", index_types=IndexType.CHUNK),
                       recovery=lambda d: check(d.metadata == base_dataset().metadata),
                       note="found by skimming the record headers"))
    c.append(read_case("sequence-zero-truth-lagging", "mcap", lambda: foreign_log(sequences=False, truth_lag=500),
                       recovery=lambda d: same_as_base(d), note="frames and truth paired by log time"))
    for label, opts, pattern in (
        ("truth-schema-on-frames", {"frame_schema": "ranger_est.truth.v1"}, r"/ranger/frames has schema 'ranger_est.truth.v1'"),
        ("frame-schema-other-name", {"frame_schema": "Frame"}, r"/ranger/frames has schema 'Frame'"),
        ("truth-schema-v9", {"truth_schema": "ranger_est.truth.v9"}, r"/ranger/truth uses schema ranger_est.truth.v9"),
        ("schema-encoding-protobuf", {"schema_encoding": "protobuf"}, r"schema encoding 'protobuf'"),
        ("message-encoding-cbor", {"message_encoding": "cbor"}, r"message encoding 'cbor'"),
    ):
        c.append(read_case(label, "mcap", lambda o=opts: foreign_log(**o), pattern))
    bad_messages = (
        ("frame-not-json", None, [b"{not json"], r"message 0 of the block is not valid JSON"),
        ("frame-json-array", None, [b"[1, 2]"], r"a frame message is not a JSON object"),
        ("frame-lacks-t_ms", [{"gyro_outer_adc": 1.0}], None, r"lack the required field\(s\) t_ms"),
        ("t_ms-2e13", [frame_doc(2e13)], None, r"field t_ms holds 2e\+13|field t_ms holds 20000000000000"),
        ("t_ms-1e20", [frame_doc(10**20)], None, r"field t_ms holds (100000000000000000000|1e\+20)"),
        ("t_ms-minus-1e20", [frame_doc(-10**20)], None, r"field t_ms holds (-100000000000000000000|-1e\+20)"),
        ("t_ms-string", [frame_doc("123")], None, r"field t_ms holds '123'"),
        ("t_ms-true", [frame_doc(True)], None, r"field t_ms holds True"),
        ("t_ms-fraction", [frame_doc(5.5)], None, r"field t_ms holds 5.5"),
        ("gyro-string-inf", [frame_doc(0, gyro_outer_adc="inf")], None, r"field gyro_outer_adc holds 'inf'"),
        ("gyro-true", [frame_doc(0, gyro_outer_adc=True)], None, r"field gyro_outer_adc holds True"),
        ("gyro-object", [frame_doc(0, gyro_outer_adc={"a": 1})], None, r"field gyro_outer_adc holds \{'a': 1\}"),
        ("gyro-list", [frame_doc(0, gyro_outer_adc=[1])], None, r"field gyro_outer_adc holds \[1\]"),
        ("gyro-1e400-integer", None, [b'{"t_ms": 0, "gyro_outer_adc": 1' + b"0" * 400 + b"}"], r"field gyro_outer_adc holds 1000000"),
        ("nonfinite-not-a-string", [frame_doc(0, nonfinite=7)], None, r"nonfinite of a frame message holds 7"),
        ("nonfinite-bad-entry", [frame_doc(0, nonfinite="gyro_outer_adc=huge")], None, r"bad nonfinite entry"),
        ("nonfinite-names-t_ms", [frame_doc(0, nonfinite="t_ms=+inf")], None, r"bad nonfinite entry 't_ms=\+inf'"),
    )
    for label, frames, raw, pattern in bad_messages:
        c.append(read_case(label, "mcap", lambda f=frames, r=raw: custom_log(f or [], raw_frames=r), pattern))
    for label, field, value, pattern in (
        ("truth-stance-257", "stance", 257, r"field stance holds 257"),
        ("truth-contact-minus-1", "contact_outer", -1, r"field contact_outer holds -1"),
        ("truth-stance-string", "stance", "1", r"field stance holds '1'"),
        ("truth-t_s-missing", "t_s", None, r"lack the required field\(s\) t_s"),
    ):
        def make(field=field, value=value):
            t = truth_doc()
            if value is None:
                del t[field]
            else:
                t[field] = value
            return custom_log([frame_doc(0)], [t])

        c.append(read_case(label, "mcap", make, pattern))
    c.append(read_case("only-truth-topic", "mcap", lambda: custom_log([frame_doc(0)], topic="/ranger/truthy"),
                       r"no /ranger/frames channel \(it has /ranger/truthy\)"))
    c.append(read_case("no-messages-at-all", "mcap", lambda: _empty_mcap(), r"no /ranger/frames channel \(it has no channels\)"))
    c.append(read_case("frames-only-no-truth", "mcap", lambda: custom_log([frame_doc(k) for k in range(5)]),
                       recovery=lambda d: check(len(d) == 5 and d.truth is None), note="a log without truth"))
    c.append(read_case("private-and-attachment-records-skipped", "mcap", _with_private_and_attachment,
                       recovery=lambda d: same_as_base(d), note="records the reader does not use are skipped"))
    c.append(read_case("metadata-record-corrupt", "mcap", _corrupt_metadata_record,
                       r"the metadata record at byte \d+ is corrupt"))
    c.append(read_case("metadata-value-not-json", "mcap",
                       lambda: custom_log([frame_doc(0)], metadata={**metadata_record(), "seed": "{"}),
                       r"metadata field seed is not valid JSON"))
    c.append(read_case("metadata-nested-too-deeply", "mcap",
                       lambda: custom_log([frame_doc(0)], metadata={**metadata_record(), "notes": "[" * 100000 + "]" * 100000}),
                       r"metadata field notes is not valid JSON \(nested too deeply\)"))
    c.append(Case("salvage-of-random-bytes", "mcap",
                  on_file("in.bin", lambda: np.random.default_rng(2).bytes(1 << 20), lambda p, d: salvage_log(p, d / "out.mcap")),
                  r"nothing to salvage: no intact chunk holds a message \(byte 0: the file does not start with "
                  r"the MCAP magic\)"))
    c.append(Case("salvage-of-an-empty-file", "mcap",
                  on_file("in.mcap", b"", lambda p, d: salvage_log(p, d / "out.mcap")),
                  r"nothing to salvage"))
    c.append(Case("salvage-damage-listed-once", "mcap",
                  on_file("in.mcap", _first_chunk_bad_no_metadata, lambda p, d: salvage_log(p, d / "o.mcap")),
                  recovery=lambda r: check(len({x["offset"] for x in r["damaged"]}) == len(r["damaged"]) == 2),
                  note="each damaged region once"))
    c.append(Case("info-of-a-truncated-log-salvaged", "mcap",
                  on_file("in.mcap", lambda: cut(0.9), lambda p, d: log_info(p, salvage=True)),
                  recovery=lambda doc: check(doc["salvage"]["frames_recovered"] + doc["salvage"]["frames_lost"] == TICKS),
                  note="info --salvage counts the ticks"))
    return c


def _exact_loss_of_chunk(i: int):
    def check(report):
        start, length = base_chunks()[i]
        raw = base_log()[start : start + length]
        from mcap.records import Message
        from mcap.stream_reader import StreamReader, breakup_chunk

        chunk = next(iter(StreamReader(io.BytesIO(raw), skip_magic=True, emit_chunks=True).records))
        lost = sum(isinstance(r, Message) for r in breakup_chunk(chunk))
        assert report["lost_exact"] and report["messages_lost"] == lost, (report, lost)
        assert report["frames_recovered"] + report["frames_lost"] == TICKS

    return check


def _reader_report(path):
    reader = LogReader(path, salvage=True)
    list(reader.messages())
    return reader.salvage_report


@cache
def _zero_chunk(size: int) -> bytes:
    """A log whose one chunk holds ``size`` zero bytes (about 32 KB per GiB), with a wrong CRC."""
    zeros = zstandard.ZstdCompressor().compress(b"\0" * size)
    body = struct.pack("<QQQII", 0, 0, size, 1, 4) + b"zstd" + struct.pack("<Q", len(zeros)) + zeros
    return HEAD + record(6, body) + MAGIC


def _gib_chunk() -> bytes:
    return _zero_chunk(1 << 30)


def _undefined_channel() -> bytes:
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start()
    schema = writer.register_schema("ranger_est.frame.v1", "jsonschema", schema_file("frame").read_bytes())
    writer.register_channel("/ranger/frames", "json", schema)
    writer.add_message(9, 0, json.dumps(frame_doc(0)).encode(), 0)
    writer.finish()
    return buf.getvalue()


def _quadratic_scan_bait() -> bytes:
    unit = b"\x06" + struct.pack("<Q", 2_000_000)
    return HEAD + struct.pack("<BQ", 6, 10**12) + unit * (4_000_000 // len(unit))


def _candidate_flood() -> bytes:
    """4 MB of chunk headers that pass every check before decompression, each a 64 KiB chunk
    whose CRC is wrong: the re-sync budget, not the file, bounds the work."""
    records = record(5, struct.pack("<HIQQ", 1, 0, 0, 0) + b"{}") * 2000
    data = zstandard.ZstdCompressor().compress(records)
    body = struct.pack("<QQQII", 0, 0, len(records), 1, 4) + b"zstd" + struct.pack("<Q", len(data)) + data
    unit = record(6, body)
    return HEAD + struct.pack("<BQ", 0x06, 10**12) + unit * (4_000_000 // len(unit))


def _footer_pointing_past_end() -> bytes:
    raw = bytearray(base_log())
    footer = len(raw) - 8 - 29  # opcode, length, three fields (summary start, offsets start, CRC)
    struct.pack_into("<Q", raw, footer + 9, len(raw) + 1000)
    struct.pack_into("<I", raw, footer + 9 + 16, 0)
    return bytes(raw)


def _empty_mcap() -> bytes:
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start()
    writer.finish()
    return buf.getvalue()


def _with_private_and_attachment() -> bytes:
    """Records inserted before the first chunk; the footer's summary start moved with them and
    its CRC cleared (0: not computed)."""
    raw = base_log()
    first = base_chunks()[0][0]
    private = record(0x80, b"private" * 100)
    attachment = record(9, b"\0" * (3 << 20))  # 3 MB, never read
    out = bytearray(raw[:first] + private + attachment + raw[first:])
    footer = len(out) - 8 - 29
    (start,) = struct.unpack_from("<Q", out, footer + 9)
    struct.pack_into("<QQI", out, footer + 9, start + len(private) + len(attachment), 0, 0)
    return bytes(out)


def _corrupt_metadata_record() -> bytes:
    """The metadata record (right after the header record) with its name declaring 1 GB."""
    raw = bytearray(base_log())
    (header_length,) = struct.unpack_from("<Q", raw, 9)
    pos = 8 + 9 + header_length
    assert raw[pos] == 0x0C
    struct.pack_into("<I", raw, pos + 9, 10**9)
    return bytes(raw)


def _first_chunk_bad_no_metadata() -> bytes:
    raw = bytearray(foreign_log(metadata="none"))
    chunks = make_reader(io.BytesIO(bytes(raw))).get_summary().chunk_indexes
    raw = raw[: chunks[6].chunk_start_offset + 100]
    raw[chunks[0].chunk_start_offset + chunks[0].chunk_length - 10] ^= 0x01
    return bytes(raw)


