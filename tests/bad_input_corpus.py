"""A corpus of bad inputs: damaged and foreign MCAP, CSV, telemetry text, metadata, CLI
arguments and library calls, each with its expected outcome.

Every case is :class:`Case`: ``build(dir)`` writes its input files (all under 5 MB) into ``dir``
and returns the call to make; the outcome is either a one-line error matching ``error`` (a
``ValueError``/``OSError`` subclass from a library call; exit code 2 and that line on stderr
from the CLI, run in-process through ``main(argv)``) or a documented recovery whose numbers
``recovery`` checks. ``tests/test_bad_input_corpus.py`` runs every case and checks that none
raises anything else (a traceback), hangs, or takes over 2 s or 300 MB.

Run as a script to write every case's input files and ``cases.json`` (name, kind, expected
outcome) for a look or another tool: ``python tests/bad_input_corpus.py OUTDIR``.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import struct
import sys
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import numpy as np
import zstandard
from foreign_mcap import write_foreign
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer
from synthetic_logs import make_dataset

from ranger_est.cli.main import main
from ranger_est.datasets import csv_log, scenarios
from ranger_est.datasets.atomic import atomic_output
from ranger_est.datasets.dataset import read_dataset, write_dataset
from ranger_est.datasets.info import log_info
from ranger_est.datasets.log_reader import LogReader
from ranger_est.datasets.log_writer import LogWriter
from ranger_est.datasets.metadata import LogMetadata, to_jsonable
from ranger_est.datasets.ranger_daq import import_daq
from ranger_est.datasets.replay import replay
from ranger_est.datasets.salvage import salvage_log
from ranger_est.datasets.schema import schema_file
from ranger_est.fusion import registry
from ranger_est.fusion.base import Estimate, Estimator, empty_estimates
from ranger_est.records import TRUTH_FIELDS
from ranger_est.reports.report import BenchSettings
from ranger_est.reports.standard_datasets import generate_dataset
from ranger_est.sensors import SensorSuite, SensorSuiteParameters

#: Ticks of the base log: 0 .. 4000 ms at 2 ms, with metadata ``seconds`` 4.0 (a scenario's
#: convention: ticks from 0 to ``seconds`` inclusive), frames and truth.
TICKS = 2001
MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class Case:
    """One bad input and its expected outcome (module docs).

    Attributes
    ----------
    name, kind : str
        Unique id; ``mcap``, ``csv``, ``daq``, ``metadata``, ``cli`` or ``library``.
    build : callable
        ``build(dir) -> call``: writes the inputs into ``dir``, returns the zero-argument call.
    error : str or None
        Regular expression the one-line error must match (searched). None: a recovery.
    recovery : callable or None
        ``recovery(result)`` asserts the documented numbers of a call that succeeds.
    note : str
        The documented recovery, for ``cases.json``.
    """

    name: str
    kind: str
    build: Callable[[Path], Callable[[], object]]
    error: str | None = None
    recovery: Callable[[object], None] | None = None
    note: str = ""


@dataclass(frozen=True)
class CliResult:
    """What ``main(argv)`` did: its exit code, its stderr, and whether argparse refused the
    arguments (its message follows a usage line)."""

    code: int
    stderr: str
    argparse: bool = False


def run_cli(argv: list[str]) -> CliResult:
    """``ranger-est ARGV`` in this process (argparse's own errors exit 2 as well)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            return CliResult(main([str(a) for a in argv]), err.getvalue())
        except SystemExit as exc:
            return CliResult(exc.code if isinstance(exc.code, int) else 2, err.getvalue(), True)


# ----------------------------------------------------------------------------- an estimator
class _Hold(Estimator):
    """Corpus estimator: holds zero, in plain Python (no compilation inside a timed case)."""

    name = "corpus_hold"

    def reset(self) -> None:
        pass

    def step(self, frame):
        out = empty_estimates(1)[0]
        out["t_ms"] = frame["t_ms"]
        out["theta"] = out["theta_dot"] = out["phi"] = out["phi_dot"] = 0.0
        return Estimate(out)


if _Hold.name not in registry.available():
    registry.register(_Hold.name, lambda context: _Hold(), "bad-input corpus only")


# ----------------------------------------------------------------------------- base inputs
@cache
def base_dataset():
    data = make_dataset(TICKS, seed=3)
    return replace(data, metadata=replace(data.metadata, seconds=4.0))


@cache
def base_log() -> bytes:
    """The base log written by this library's writer."""
    with _scratch() as path:
        write_dataset(path, base_dataset())
        return path.read_bytes()


@cache
def base_chunks() -> tuple:
    """(offset, length) of the base log's chunks (from the mcap library's summary)."""
    reader = make_reader(io.BytesIO(base_log()))
    return tuple((c.chunk_start_offset, c.chunk_length) for c in reader.get_summary().chunk_indexes)


@cache
def foreign_log(**options) -> bytes:
    """The base dataset written by the ``mcap`` package alone (:mod:`foreign_mcap`)."""
    with _scratch() as path:
        write_foreign(path, base_dataset(), **options)
        return path.read_bytes()


#: Ticks of the CSV cases' log (a smaller one: CSV import parses every cell in Python).
CSV_TICKS = 401


@cache
def base_csv() -> str:
    """A log of :data:`CSV_TICKS` ticks exported as CSV (the comment lines, header, rows)."""
    data = make_dataset(CSV_TICKS, seed=4)
    data = replace(data, metadata=replace(data.metadata, seconds=0.8))
    with _scratch(".mcap") as path:
        write_dataset(path, data)
        out = path.with_suffix(".csv")
        csv_log.export_csv(path, out)
        text = out.read_text()
        out.unlink()
        return text


@contextlib.contextmanager
def _scratch(suffix=".mcap"):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        yield Path(d) / f"scratch{suffix}"


def _record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


HEAD = MAGIC + _record(1, struct.pack("<II", 0, 0))


def _chunk(records: bytes, *, compression: str = "zstd", crc: int | None = None,
           declared: int | None = None) -> bytes:
    data = zstandard.ZstdCompressor().compress(records) if compression == "zstd" else records
    size = len(records) if declared is None else declared
    body = struct.pack("<QQQI", 0, 0, size, zlib.crc32(records) if crc is None else crc)
    body += struct.pack("<I", len(compression)) + compression.encode() + struct.pack("<Q", len(data)) + data
    return _record(6, body)


def custom_log(frames: list[dict], truth: list[dict] | None = None, *, metadata=None,
               raw_frames: list[bytes] | None = None, topic: str = "/ranger/frames") -> bytes:
    """A log of hand-made frame (and truth) messages, written with the ``mcap`` package."""
    buf = io.BytesIO()
    writer = Writer(buf, compression=CompressionType.ZSTD)
    writer.start()
    frame_schema = writer.register_schema("ranger_est.frame.v1", "jsonschema", schema_file("frame").read_bytes())
    fid = writer.register_channel(topic, "json", frame_schema)
    tid = None
    if truth is not None:
        truth_schema = writer.register_schema("ranger_est.truth.v1", "jsonschema", schema_file("truth").read_bytes())
        tid = writer.register_channel("/ranger/truth", "json", truth_schema)
    if metadata is not None:
        writer.add_metadata("ranger_est", metadata)
    messages = raw_frames if raw_frames is not None else [json.dumps(f).encode() for f in frames]
    for k, data in enumerate(messages):
        writer.add_message(fid, 1_000_000 * k, data, 1_000_000 * k, k)
        if truth is not None and k < len(truth):
            writer.add_message(tid, 1_000_000 * k, json.dumps(truth[k]).encode(), 1_000_000 * k, k)
    writer.finish()
    return buf.getvalue()


def _frame(t_ms=0, **fields) -> dict:
    return {"t_ms": t_ms, "gyro_outer_adc": 2048.0, **fields}


def _truth(t_s=0.0, **fields) -> dict:
    doc = {f.name: 0 for f in TRUTH_FIELDS if not f.dtype.startswith("f")}
    doc.update(t_s=t_s, theta_outer=0.01, **fields)
    return doc


def _metadata_record(**changes) -> dict[str, str]:
    """The base log's metadata record (JSON texts), with some entries changed."""
    doc = base_dataset().metadata.to_document({1: "/ranger/frames"})
    doc.update(changes)
    return {k: json.dumps(v) for k, v in doc.items()}


# ----------------------------------------------------------------------------- case makers
def _file(name: str, content) -> Callable[[Path], Path]:
    def write(d: Path) -> Path:
        path = d / name
        data = content() if callable(content) else content
        path.write_bytes(data if isinstance(data, bytes) else data.encode())
        return path

    return write


def read_case(name, kind, content, error=None, recovery=None, note="", salvage=False, file="in.mcap", **kw):
    """Read ``content`` (bytes or a function giving them) as a log with :func:`read_dataset`."""
    def build(d):
        path = _file(file, content)(d)
        return lambda: read_dataset(path, salvage=salvage, **kw)

    return Case(name, kind, build, error, recovery, note)


def salvage_case(name, content, recovery, note, error=None):
    def build(d):
        path = _file("in.mcap", content)(d)
        return lambda: salvage_log(path, d / "out.mcap")

    return Case(name, "mcap", build, error, recovery, note)


def cli_case(name, argv, error, files=(), kind="cli", code=2, recovery=None):
    """``argv`` with ``{d}`` replaced by the case's directory; ``files``: (name, content) inputs."""
    def build(d):
        for file_name, content in files:
            _file(file_name, content)(d)
        args = [a.format(d=d) if isinstance(a, str) else a for a in argv]
        return lambda: run_cli(args)

    def check(result: CliResult):
        assert result.code == code, (result.code, result.stderr)
        if error is not None:
            lines = result.stderr.strip().splitlines()
            assert lines, "no message on stderr"
            import re

            assert re.search(error, lines[-1]), lines[-1]
            assert "Traceback" not in result.stderr
            if not result.argparse:  # one error line (progress stage lines may come before it)
                assert [line for line in lines if ": error: " in line] == lines[-1:], result.stderr
        if recovery is not None:
            recovery(result)

    return Case(name, kind, build, None, check, f"exit {code}" + (f", stderr ~ {error!r}" if error else ""))


def on_file(file_name, content, call):
    """A build that writes ``content`` to ``file_name`` and then makes ``call(path, dir)``."""
    def build(d):
        path = _file(file_name, content)(d)
        return lambda: call(path, d)

    return build


def call_case(name, kind, call, error=None, recovery=None, note=""):
    return Case(name, kind, lambda d: (lambda: call(d)), error, recovery, note)


def _cut(fraction: float) -> bytes:
    data = base_log()
    return data[: int(len(data) * fraction)]


def _flip(offset_of: Callable[[], int], mask: int = 0xFF) -> Callable[[], bytes]:
    def make() -> bytes:
        raw = bytearray(base_log())
        raw[offset_of()] ^= mask
        return bytes(raw)

    return make


def _chunk_data_byte(i: int) -> int:
    start, length = base_chunks()[i]
    return start + length - 40


def _frames_recovery(expected_recovered=None, lost=None, tolerance=0):
    def check(result):
        report = result if isinstance(result, dict) else result
        total = report["frames_recovered"] + report["frames_lost"]
        assert abs(total - TICKS) <= tolerance, report
        if expected_recovered is not None:
            assert report["frames_recovered"] == expected_recovered, report
        if lost is not None:
            assert report["frames_lost"] == lost, report
        assert report["ticks_written"] > 0

    return check


# ----------------------------------------------------------------------------- the cases
def mcap_cases() -> list[Case]:
    c: list[Case] = []
    c.append(read_case("empty-file", "mcap", b"", r"not an MCAP file"))
    c.append(read_case("magic-only", "mcap", MAGIC, r"truncated: the file ends at byte 8 without a footer"))
    c.append(read_case("random-bytes", "mcap", lambda: np.random.default_rng(1).bytes(1 << 20), r"not an MCAP file"))
    c.append(read_case("text-file", "mcap", b"t_ms,gyro\n1,2\n", r"not an MCAP file"))
    c.append(read_case("magic-then-garbage", "mcap", MAGIC + b"\xff" * 100, r"unknown record opcode 0xff|truncated"))
    c.append(read_case("header-only", "mcap", HEAD, r"truncated: the file ends at byte 25 without a footer"))
    c.append(salvage_case("truncated-99pct-salvaged", lambda: _cut(0.01), None, "",
                          error=r"nothing to salvage: no intact chunk holds a message \(byte \d+: the file ends"))
    for pct in (1, 5, 10, 25, 50, 75, 90, 99):
        frac = pct / 100
        c.append(read_case(f"truncated-{pct}pct", "mcap", lambda f=1 - frac: _cut(f),
                           r"truncated: the file ends at byte \d+.*use --salvage"))
        if pct == 99:
            continue  # nothing left to salvage: above
        c.append(salvage_case(
            f"truncated-{pct}pct-salvaged", lambda f=1 - frac: _cut(f),
            _frames_recovery(tolerance=0),
            "intact chunks recovered; lost ticks from the last frame's t_ms to the metadata's 4 s"))
    for i in (0, 3, 8):
        c.append(read_case(f"crc-flip-chunk-{i}", "mcap", _flip(lambda i=i: _chunk_data_byte(i)),
                           r"corrupt: chunk at byte \d+ (fails its CRC check|cannot be decompressed|decompresses to)"))
        c.append(salvage_case(f"crc-flip-chunk-{i}-salvaged", _flip(lambda i=i: _chunk_data_byte(i)),
                              _exact_loss_of_chunk(i), "exact loss from the statistics record"))
    c.append(read_case("chunk-length-past-end", "mcap", _flip(lambda: base_chunks()[2][0] + 6, 0x40),
                       r"corrupt: the chunk record at byte \d+ declares \d+ bytes, past the end of the file"))
    c.append(salvage_case("chunk-length-past-end-salvaged", _flip(lambda: base_chunks()[2][0] + 6, 0x40),
                          _exact_loss_of_chunk(2), "re-synchronized at the next chunk; exact loss"))
    c.append(read_case("chunk-opcode-flipped", "mcap", _flip(lambda: base_chunks()[4][0], 0x70),
                       r"corrupt: unknown record opcode 0x76 at byte \d+"))
    c.append(salvage_case("chunk-opcode-flipped-salvaged", _flip(lambda: base_chunks()[4][0], 0x70),
                          _exact_loss_of_chunk(4), "skipped to the next intact chunk"))
    c.append(read_case("summary-crc-bad", "mcap", _flip(lambda: len(base_log()) - 8 - 20 - 30, 0x01),
                       r"corrupt summary section"))
    c.append(read_case("summary-crc-bad-salvaged", "mcap", _flip(lambda: len(base_log()) - 8 - 20 - 30, 0x01),
                       recovery=lambda d: _all_ticks(d), salvage=True, note="data read without the summary"))
    c.append(read_case("footer-summary-start-out-of-file", "mcap", _footer_pointing_past_end,
                       recovery=lambda d: _all_ticks(d), note="a summary start past the footer is ignored"))
    c.append(read_case("chunk-declares-1GiB", "mcap", _gib_chunk, r"declares an uncompressed size of 1073741824 "
                       r"bytes, more than the limit of 16777216 \(raise it with --max-record-bytes"))
    c.append(Case("chunk-declares-1GiB-salvaged", "mcap",
                  on_file("in.mcap", _gib_chunk, lambda p, d: _reader_report(p)),
                  recovery=lambda r: _assert(r.messages_recovered == 0 and len(r.damaged) == 1),
                  note="skipped as damage, nothing allocated"))
    c.append(read_case("chunk-declares-64MiB-limit-raised", "mcap", lambda: _zero_chunk(1 << 26),
                       r"chunk at byte 25 fails its CRC check", max_record_bytes=1 << 27))
    c.append(read_case("record-length-1TB-then-4MB-of-chunk-opcodes", "mcap", _quadratic_scan_bait,
                       r"truncated: the file ends at byte 4000030"))
    c.append(Case("record-length-1TB-then-4MB-of-chunk-opcodes-salvaged", "mcap",
                  on_file("in.mcap", _quadratic_scan_bait, lambda p, d: _reader_report(p)),
                  recovery=lambda r: _assert(r.truncated and len(r.damaged) == 1),
                  note="linear re-sync scan; the rest is damage"))
    c.append(Case("4MB-of-plausible-chunk-candidates-salvaged", "mcap",
                  on_file("in.mcap", _candidate_flood, lambda p, d: _reader_report(p)),
                  recovery=lambda r: _assert(r.messages_recovered == 0 and r.damaged),
                  note="candidates pass the header checks but fail their CRC: the budget ends the scan"))
    c.append(read_case("zstd-inflates-past-declared", "mcap",
                       lambda: HEAD + _chunk(b"\x05" + b"\0" * 5000, declared=100) + MAGIC,
                       r"chunk at byte 25 decompresses to more bytes, not the 100 it declares"))
    c.append(read_case("zstd-stream-garbage", "mcap",
                       lambda: HEAD + _record(6, struct.pack("<QQQII", 0, 0, 10, 1, 4) + b"zstd"
                                              + struct.pack("<Q", 8) + b"\x28\xb5\x2f\xfdjunk") + MAGIC,
                       r"chunk at byte 25 (cannot be decompressed \(zstd|decompresses to 0 bytes, not the 10)"))
    c.append(read_case("chunk-compression-brotli", "mcap",
                       lambda: HEAD + _record(6, struct.pack("<QQQII", 0, 0, 1, 0, 6) + b"brotli"
                                              + struct.pack("<Q", 1) + b"x") + MAGIC,
                       r"chunk header at byte 25 is unreadable \(its compression 'brotli' is not supported"))
    c.append(read_case("chunk-records-length-inconsistent", "mcap",
                       lambda: HEAD + _record(6, struct.pack("<QQQII", 0, 0, 1, 0, 0)
                                              + struct.pack("<Q", 999) + b"x") + MAGIC,
                       r"chunk header at byte 25 is unreadable \(its records declare 999 bytes"))
    c.append(read_case("chunk-holds-a-footer-record", "mcap",
                       lambda: HEAD + _chunk(_record(2, b"\0" * 20), compression="") + MAGIC,
                       r"holds malformed records \(a chunk may not hold the footer record"))
    c.append(read_case("message-shorter-than-its-header", "mcap",
                       lambda: HEAD + _chunk(_record(5, b"\0" * 5), compression="") + MAGIC,
                       r"holds malformed records \(the message record at offset 0 of the chunk is too short"))
    c.append(read_case("message-names-undefined-channel", "mcap", _undefined_channel,
                       r"corrupt: a message in the chunk at byte \d+ names channel 9, which the file never defines"))
    c.append(read_case("lz4-chunks", "mcap", lambda: foreign_log(compression=CompressionType.LZ4),
                       recovery=lambda d: _same_as_base(d), note="lz4 chunks read"))
    c.append(read_case("uncompressed-chunks", "mcap", lambda: foreign_log(compression=CompressionType.NONE),
                       recovery=lambda d: _same_as_base(d), note="uncompressed chunks read"))
    c.append(read_case("crc-zero-chunks", "mcap", lambda: foreign_log(crcs=False),
                       recovery=lambda d: _same_as_base(d), note="CRC 0 = not computed: read unchecked"))
    c.append(salvage_case("crc-zero-chunks-truncated-salvaged", lambda: foreign_log(crcs=False)[:150_000],
                          _frames_recovery(tolerance=0), "intact chunks of a file without CRCs recovered"))
    c.append(read_case("metadata-after-data", "mcap", lambda: foreign_log(metadata="after"),
                       recovery=lambda d: _assert(d.metadata == base_dataset().metadata),
                       note="found through the summary's metadata index"))
    c.append(read_case("metadata-after-data-no-index", "mcap",
                       lambda: foreign_log(metadata="after", index_types=IndexType.CHUNK),
                       recovery=lambda d: _assert(d.metadata == base_dataset().metadata),
                       note="found by skimming the record headers"))
    c.append(read_case("sequence-zero-truth-lagging", "mcap", lambda: foreign_log(sequences=False, truth_lag=500),
                       recovery=lambda d: _same_as_base(d), note="frames and truth paired by log time"))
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
        ("t_ms-2e13", [_frame(2e13)], None, r"field t_ms holds 2e\+13|field t_ms holds 20000000000000"),
        ("t_ms-1e20", [_frame(10**20)], None, r"field t_ms holds (100000000000000000000|1e\+20)"),
        ("t_ms-minus-1e20", [_frame(-10**20)], None, r"field t_ms holds (-100000000000000000000|-1e\+20)"),
        ("t_ms-string", [_frame("123")], None, r"field t_ms holds '123'"),
        ("t_ms-true", [_frame(True)], None, r"field t_ms holds True"),
        ("t_ms-fraction", [_frame(5.5)], None, r"field t_ms holds 5.5"),
        ("gyro-string-inf", [_frame(0, gyro_outer_adc="inf")], None, r"field gyro_outer_adc holds 'inf'"),
        ("gyro-true", [_frame(0, gyro_outer_adc=True)], None, r"field gyro_outer_adc holds True"),
        ("gyro-object", [_frame(0, gyro_outer_adc={"a": 1})], None, r"field gyro_outer_adc holds \{'a': 1\}"),
        ("gyro-list", [_frame(0, gyro_outer_adc=[1])], None, r"field gyro_outer_adc holds \[1\]"),
        ("gyro-1e400-integer", None, [b'{"t_ms": 0, "gyro_outer_adc": 1' + b"0" * 400 + b"}"], r"field gyro_outer_adc holds 1000000"),
        ("nonfinite-not-a-string", [_frame(0, nonfinite=7)], None, r"nonfinite of a frame message holds 7"),
        ("nonfinite-bad-entry", [_frame(0, nonfinite="gyro_outer_adc=huge")], None, r"bad nonfinite entry"),
        ("nonfinite-names-t_ms", [_frame(0, nonfinite="t_ms=+inf")], None, r"bad nonfinite entry 't_ms=\+inf'"),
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
            t = _truth()
            if value is None:
                del t[field]
            else:
                t[field] = value
            return custom_log([_frame(0)], [t])

        c.append(read_case(label, "mcap", make, pattern))
    c.append(read_case("only-truth-topic", "mcap", lambda: custom_log([_frame(0)], topic="/ranger/truthy"),
                       r"no /ranger/frames channel \(it has /ranger/truthy\)"))
    c.append(read_case("no-messages-at-all", "mcap", lambda: _empty_mcap(), r"no /ranger/frames channel \(it has no channels\)"))
    c.append(read_case("frames-only-no-truth", "mcap", lambda: custom_log([_frame(k) for k in range(5)]),
                       recovery=lambda d: _assert(len(d) == 5 and d.truth is None), note="a log without truth"))
    c.append(read_case("private-and-attachment-records-skipped", "mcap", _with_private_and_attachment,
                       recovery=lambda d: _same_as_base(d), note="records the reader does not use are skipped"))
    c.append(read_case("metadata-record-corrupt", "mcap", _corrupt_metadata_record,
                       r"the metadata record at byte \d+ is corrupt"))
    c.append(read_case("metadata-value-not-json", "mcap",
                       lambda: custom_log([_frame(0)], metadata={**_metadata_record(), "seed": "{"}),
                       r"metadata field seed is not valid JSON"))
    c.append(read_case("metadata-nested-too-deeply", "mcap",
                       lambda: custom_log([_frame(0)], metadata={**_metadata_record(), "notes": "[" * 100000 + "]" * 100000}),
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
                  recovery=lambda r: _assert(len({x["offset"] for x in r["damaged"]}) == len(r["damaged"]) == 2),
                  note="each damaged region once"))
    c.append(Case("info-of-a-truncated-log-salvaged", "mcap",
                  on_file("in.mcap", lambda: _cut(0.9), lambda p, d: log_info(p, salvage=True)),
                  recovery=lambda doc: _assert(doc["salvage"]["frames_recovered"] + doc["salvage"]["frames_lost"] == TICKS),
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


def _all_ticks(data):
    assert len(data) == TICKS and data.frames.tobytes() == base_dataset().frames.tobytes()


def _same_as_base(data):
    base = base_dataset()
    assert data.frames.tobytes() == base.frames.tobytes() and data.truth.tobytes() == base.truth.tobytes()
    assert data.metadata == base.metadata


def _assert(condition):
    assert condition


def _reader_report(path):
    reader = LogReader(path, salvage=True)
    list(reader.messages())
    return reader.salvage_report


@cache
def _zero_chunk(size: int) -> bytes:
    """A log whose one chunk holds ``size`` zero bytes (about 32 KB per GiB), with a wrong CRC."""
    zeros = zstandard.ZstdCompressor().compress(b"\0" * size)
    body = struct.pack("<QQQII", 0, 0, size, 1, 4) + b"zstd" + struct.pack("<Q", len(zeros)) + zeros
    return HEAD + _record(6, body) + MAGIC


def _gib_chunk() -> bytes:
    return _zero_chunk(1 << 30)


def _undefined_channel() -> bytes:
    buf = io.BytesIO()
    writer = Writer(buf)
    writer.start()
    schema = writer.register_schema("ranger_est.frame.v1", "jsonschema", schema_file("frame").read_bytes())
    writer.register_channel("/ranger/frames", "json", schema)
    writer.add_message(9, 0, json.dumps(_frame(0)).encode(), 0)
    writer.finish()
    return buf.getvalue()


def _quadratic_scan_bait() -> bytes:
    unit = b"\x06" + struct.pack("<Q", 2_000_000)
    return HEAD + struct.pack("<BQ", 6, 10**12) + unit * (4_000_000 // len(unit))


def _candidate_flood() -> bytes:
    """4 MB of chunk headers that pass every check before decompression, each a 64 KiB chunk
    whose CRC is wrong: the re-sync budget, not the file, bounds the work."""
    records = _record(5, struct.pack("<HIQQ", 1, 0, 0, 0) + b"{}") * 2000
    data = zstandard.ZstdCompressor().compress(records)
    body = struct.pack("<QQQII", 0, 0, len(records), 1, 4) + b"zstd" + struct.pack("<Q", len(data)) + data
    unit = _record(6, body)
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
    private = _record(0x80, b"private" * 100)
    attachment = _record(9, b"\0" * (3 << 20))  # 3 MB, never read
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
        ("schema-version-2", {"schema_version": 2}, r"log schema version 2 is not readable"),
        ("schema-version-bool", {"schema_version": True}, r"log schema version True is not readable"),
        ("unknown-key", {"colour": "red"}, r"unknown key\(s\) colour"),
        ("scenario-parameters-list", {"scenario_parameters": [1]}, r"scenario_parameters: holds the list \[1\]"),
    )
    cases = []
    for label, changes, pattern in bad:
        cases.append(read_case(f"mcap-{label}", "metadata",
                               lambda ch=changes: custom_log([_frame(0)], metadata=_metadata_record(**ch)),
                               r"in\.mcap: .*" + pattern))
    for label, changes, pattern in bad[:24]:
        cases.append(Case(f"csv-{label}", "metadata", _csv_import_build(lambda ch=changes: _csv_with_metadata(ch)),
                          r"in\.csv:2: .*" + pattern))
    cases.append(Case("csv-metadata-is-a-list", "metadata", _csv_import_build(lambda: _csv_with_document([1, 2])),
                      r"in\.csv:2: the ranger_est metadata is a JSON list, not an object"))
    cases.append(Case("csv-metadata-is-a-string", "metadata", _csv_import_build(lambda: _csv_with_document("x")),
                      r"in\.csv:2: the ranger_est metadata is a JSON string"))
    cases.append(Case("csv-metadata-not-json", "metadata",
                      _csv_import_build(lambda: base_csv().replace("# metadata: {", "# metadata: {{", 1)),
                      r"in\.csv:2: the metadata comment is not valid JSON"))
    cases.append(Case("csv-metadata-nested-too-deeply", "metadata",
                      _csv_import_build(lambda: _csv_with_raw_metadata("[" * 100000 + "]" * 100000)),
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


def _csv_import_build(content):
    def build(d):
        path = _file("in.csv", content)(d)
        return lambda: csv_log.import_csv(path, d / "out.mcap")

    return build


def csv_cases() -> list[Case]:
    def lines():
        return base_csv().split("\n")

    def edit_line(k: int, change: Callable[[list[str]], list[str]]) -> Callable[[], str]:
        def make():
            ls = lines()
            ls[k] = ",".join(change(ls[k].split(",")))
            return "\n".join(ls)

        return make

    def header():
        return lines()[2].split(",")

    def col(name):
        return header().index(name)

    def set_cell(name, value, row=3):
        return edit_line(row, lambda cells: cells[: col(name)] + [value] + cells[col(name) + 1:])

    c = []
    add = c.append

    def imp(name, content, error=None, recovery=None, note=""):
        add(Case(name, "csv", _csv_import_build(content), error, recovery, note))

    imp("empty-file", "", r"in\.csv: no header row")
    imp("only-comments", "# a comment\n# another\n", r"in\.csv: no header row")
    imp("bom", lambda: "\ufeff" + base_csv(), recovery=lambda r: _assert(r["ticks"] == CSV_TICKS and r["truth"]),
        note="a UTF-8 byte-order mark is ignored")
    imp("crlf-line-ends", lambda: base_csv().replace("\n", "\r\n"),
        recovery=lambda r: _assert(r["ticks"] == CSV_TICKS), note="CRLF line ends read")
    imp("4MB-line", lambda: base_csv() + "1," + "9" * 4_000_000 + "\n", r"in\.csv:\d+: a cell is longer than 131072 characters")
    imp("4MB-quoted-cell", lambda: base_csv() + '"' + "x" * 4_000_000 + '"\n', r"in\.csv:\d+: a cell is longer than")
    imp("not-utf8", lambda: base_csv().encode() + b"\xff\xfe\x00bad\n", r"in\.csv:\d+: not UTF-8 text|in\.csv:\d+: not CSV")
    imp("nul-byte", lambda: base_csv() + "0,\x00,1\n", r"in\.csv:\d+: not CSV \(line contains NUL\)|cells, the header has")
    imp("unknown-column", edit_line(2, lambda h: h + ["hip_pmw"]), r"in\.csv: unknown column\(s\) hip_pmw")
    imp("duplicate-column", edit_line(2, lambda h: h[:1] + h[:1] + h[2:]), r"in\.csv: a column is named twice|missing frame")
    imp("missing-frame-column", lambda: _drop_column("gyro_outer_adc"), r"in\.csv: missing frame column\(s\) gyro_outer_adc")
    imp("partial-truth-columns", lambda: _drop_column("truth.theta_outer"), r"truth columns are partial; missing truth.theta_outer")
    imp("row-too-short", edit_line(3, lambda cells: cells[:-1]), r"in\.csv:4: \d+ cells, the header has \d+")
    imp("row-too-long", edit_line(3, lambda cells: cells + ["1"]), r"in\.csv:4: \d+ cells, the header has \d+")
    imp("t_ms-word", set_cell("t_ms", "abc"), r"in\.csv:4 t_ms: 'abc' is not an integer")
    imp("t_ms-fraction", set_cell("t_ms", "1.5"), r"in\.csv:4 t_ms: '1.5' is not an integer")
    imp("t_ms-2e13", set_cell("t_ms", "20000000000000"), r"in\.csv:4 t_ms: 20000000000000 is outside")
    imp("t_ms-1e20", set_cell("t_ms", "100000000000000000000"), r"in\.csv:4 t_ms: 100000000000000000000 is outside")
    imp("stance-257", set_cell("truth.stance", "257"), r"in\.csv:4 truth.stance: 257 is outside 0..255")
    imp("contact-minus-1", set_cell("truth.contact_outer", "-1"), r"in\.csv:4 truth.contact_outer: -1 is outside 0..255")
    imp("gyro-word", set_cell("gyro_outer_adc", "abc"), r"in\.csv:4 gyro_outer_adc: 'abc' is not a number")
    imp("gyro-inf-kept", set_cell("gyro_outer_adc", "inf"),
        recovery=lambda r: _assert(r["ticks"] == CSV_TICKS), note="inf is a value the log keeps (info counts it)")
    imp("truth-cells-empty", lambda: _empty_truth_cells(3), r"in\.csv:4: the truth cells are empty")
    imp("header-only", lambda: "\n".join(lines()[:3]) + "\n", recovery=lambda r: _assert(r["ticks"] == 0),
        note="a header without rows is an empty log")
    imp("quoted-newline-cell", set_cell("gyro_outer_adc", '"1\n2"'), r"in\.csv:\d+ gyro_outer_adc: '1\\n2' is not a number")
    add(Case("missing-file", "csv", lambda d: (lambda: csv_log.import_csv(d / "absent.csv", d / "o.mcap")),
             r"absent\.csv: no such file"))
    add(Case("export-of-a-truncated-log", "csv",
              on_file("in.mcap", lambda: _cut(0.5), lambda p, d: csv_log.export_csv(p, d / "o.csv")),
              r"truncated"))
    add(Case("export-of-a-truncated-log-salvaged", "csv",
              on_file("in.mcap", lambda: _cut(0.5), lambda p, d: csv_log.export_csv(p, d / "o.csv", salvage=True)),
              recovery=lambda r: _assert(0 < r["ticks"] < TICKS), note="the intact ticks exported"))
    return c


def _drop_column(name: str) -> str:
    ls = base_csv().split("\n")
    k = ls[2].split(",").index(name)
    return "\n".join(
        ",".join(cells[:k] + cells[k + 1:]) if i >= 2 and line else line
        for i, line in enumerate(ls)
        for cells in [line.split(",")]
    )


def _empty_truth_cells(row: int) -> str:
    ls = base_csv().split("\n")
    head = ls[2].split(",")
    cells = ls[row].split(",")
    ls[row] = ",".join("" if h.startswith("truth.") else v for h, v in zip(head, cells, strict=True))
    return "\n".join(ls)


def daq_cases() -> list[Case]:
    good = "145\t0.25\t1000\n14\t0.1\t1000\n142\t0.3\t1001\n145\t0.5\t1002\n"

    def imp(name, text, error=None, recovery=None, note="", table=None):
        def build(d):
            path = _file("in.txt", text)(d)
            table_path = _file("table.csv", table)(d) if table is not None else None
            return lambda: import_daq(path, d / "out.mcap", channel_table=table_path)

        return Case(name, "daq", build, error, recovery, note)

    c = [
        imp("valid-small", good, recovery=lambda r: _assert(r["ticks"] == 2 and r["readings"] == 4),
            note="two frames (1000, 1002 ms), UI_ROLL kept as an extra channel"),
        imp("ms-inf", "145\t0.25\tinf\n", r"in\.txt:1: .*(timestamp|ms)"),
        imp("ms-1e30", "145\t0.25\t1e30\n", r"in\.txt:1: .*(timestamp|ms)"),
        imp("ms-fraction", "145\t0.25\t200.7\n", r"in\.txt:1: .*(timestamp|ms)"),
        imp("ms-nan", "145\t0.25\tnan\n", r"in\.txt:1: .*(timestamp|ms)"),
        imp("ms-word", "145\t0.25\tnoon\n", r"in\.txt:1:"),
        imp("value-word", "145\tabc\t1000\n", r"in\.txt:1:"),
        imp("value-inf-on-angle", "14\tinf\t1000\n145\t0.1\t1000\n",
            recovery=lambda r: _assert(r["ticks"] == 1), note="an infinite angle is kept (replay treats it as absent)"),
        imp("value-nan", "14\tnan\t1000\n145\t0.1\t1000\n",
            recovery=lambda r: _assert(r["ticks"] == 1), note="a NaN value is no reading"),
        imp("two-fields", "145\t0.25\n", r"in\.txt:1: expected 3 tab-separated fields"),
        imp("four-fields", "145\t0.25\t1000\t9\n", r"in\.txt:1: expected 3 tab-separated fields"),
        imp("negative-id", "-5\t0.25\t1000\n", r"in\.txt:1: negative channel id"),
        imp("id-word", "gyro\t0.25\t1000\n", r"in\.txt:1:"),
        imp("id-5000-digits", "9" * 5000 + "\t0.25\t1000\n", r"in\.txt:1:"),
        imp("not-utf8", b"145\t0.25\t1000\n\xff\xfe\n", r"in\.txt:?\d*: not (a )?UTF-8"),
        imp("empty-file", "", recovery=lambda r: _assert(r["ticks"] == 0), note="no readings: an empty log"),
        imp("66000-distinct-ids", lambda: "".join(f"{1000 + k}\t1.0\t{k}\n" for k in range(66000)),
            r"in\.txt: 66000 channels without a frame field"),
        imp("table-duplicate-name", good, r"table\.csv: channel name UI_ROLL is used by ids 142 and \d+",
            table=lambda: _table_text() + "UI_ROLL,0,x,y,z\n"),
        imp("table-empty", good, r"table\.csv: the channel table defines no channel", table=""),
        imp("table-bad-name", good, r"table\.csv:1: 'bad name!' is not a channel name", table="bad name!,0\n"),
        imp("table-lacks-mapped-channel", good, r"table\.csv", table=lambda: _table_text().replace("MCH_ANGLE", "MCH_ANGEL")),
        imp("table-with-bom", good, recovery=lambda r: _assert(r["ticks"] == 2),
            table=lambda: "\ufeff" + _table_text(), note="a byte-order mark is ignored"),
        Case("missing-file", "daq", lambda d: (lambda: import_daq(d / "absent.txt", d / "o.mcap")), r"absent\.txt: no such"),
        Case("missing-table", "daq", on_file("in.txt", good, lambda p, d: import_daq(p, d / "o.mcap", channel_table=d / "absent.csv")),
             r"absent\.csv: no such"),
    ]
    return c


@cache
def _table_text() -> str:
    """A channel table in the lab's format: line k (not counting comments) defines id k."""
    from ranger_est.datasets.daq_tables import builtin_channel_table

    table = builtin_channel_table()
    names = [table[k].name if k in table else f"SPARE_{k}" for k in range(max(table) + 1)]
    return "# name,default,source,destination,comment\n" + "".join(f"{n},0,src,dst,\n" for n in names)


def cli_cases() -> list[Case]:
    log = ("in.mcap", base_log)
    cut = ("cut.mcap", lambda: _cut(0.9))
    c = [
        cli_case("generate-seconds-1e9", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "1e9", "--out", "{d}/o.mcap"],
                 r"seconds must be a positive duration of at most 3600 s"),
        cli_case("generate-seconds-negative", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "-1", "--out", "{d}/o.mcap"],
                 r"seconds must be a positive duration"),
        cli_case("generate-seconds-nan", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "nan", "--out", "{d}/o.mcap"],
                 r"seconds must be a positive duration"),
        cli_case("generate-seconds-inf", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "inf", "--out", "{d}/o.mcap"],
                 r"seconds must be a positive duration"),
        cli_case("generate-seconds-word", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "ten", "--out", "{d}/o.mcap"],
                 r"argument --seconds: invalid float value: 'ten'"),
        cli_case("generate-seed-negative", ["dataset", "generate", "rest", "--seed", "-1", "--seconds", "1", "--out", "{d}/o.mcap"],
                 r"seed must be a non-negative integer"),
        cli_case("generate-seed-word", ["dataset", "generate", "rest", "--seed", "x", "--seconds", "1", "--out", "{d}/o.mcap"],
                 r"argument --seed: invalid int value"),
        cli_case("generate-unknown-scenario", ["dataset", "generate", "wobble", "--seed", "1", "--seconds", "1", "--out", "{d}/o.mcap"],
                 r"unknown scenario 'wobble'"),
        cli_case("generate-out-exists", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "0.01", "--out", "{d}/in.mcap"],
                 r"in\.mcap already exists; use --force", files=[log]),
        cli_case("generate-out-is-directory", ["dataset", "generate", "rest", "--seed", "1", "--seconds", "0.01", "--out", "{d}"],
                 r"is a directory"),
        cli_case("info-missing-file", ["dataset", "info", "{d}/absent.mcap"], r"absent\.mcap: no such file"),
        cli_case("info-directory", ["dataset", "info", "{d}"], r"is a directory, not a log"),
        cli_case("info-truncated", ["dataset", "info", "{d}/cut.mcap"], r"truncated: .*use --salvage", files=[cut]),
        cli_case("info-truncated-salvage", ["dataset", "info", "{d}/cut.mcap", "--salvage", "--json"], None, files=[cut],
                 code=0),
        cli_case("info-max-record-bytes-0", ["dataset", "info", "{d}/in.mcap", "--max-record-bytes", "0"],
                 r"argument --max-record-bytes: '0' is not a positive number of bytes", files=[log]),
        cli_case("info-max-record-bytes-word", ["dataset", "info", "{d}/in.mcap", "--max-record-bytes", "lots"],
                 r"argument --max-record-bytes: 'lots' is not an integer", files=[log]),
        cli_case("info-max-record-bytes-too-small", ["dataset", "info", "{d}/in.mcap", "--max-record-bytes", "100"],
                 r"more than the limit of 100 \(raise it with --max-record-bytes", files=[log]),
        cli_case("info-gap-negative", ["dataset", "info", "{d}/in.mcap", "--gap-ms", "-5"], r"gap_ms", files=[log]),
        cli_case("replay-unknown-estimator", ["replay", "{d}/in.mcap", "--estimators", "kalman9", "--out", "{d}/o.mcap"],
                 r"unknown estimator\(s\) kalman9", files=[log]),
        cli_case("replay-no-estimator", ["replay", "{d}/in.mcap", "--estimators", ",", "--out", "{d}/o.mcap"],
                 r"no estimator named", files=[log]),
        cli_case("replay-gap-nan", ["replay", "{d}/in.mcap", "--estimators", "corpus_hold", "--out", "{d}/o.mcap", "--gap-ms", "nan"],
                 r"gap_ms must be a positive finite number", files=[log]),
        cli_case("replay-out-exists", ["replay", "{d}/in.mcap", "--estimators", "corpus_hold", "--out", "{d}/in.mcap"],
                 r"already exists; use --force", files=[log]),
        cli_case("replay-truth-without-truth", ["replay", "{d}/in.mcap", "--estimators", "truth", "--out", "{d}/o.mcap"],
                 r"needs truth records", files=[("in.mcap", lambda: custom_log([_frame(k) for k in range(3)]))]),
        cli_case("replay-truncated", ["replay", "{d}/cut.mcap", "--estimators", "corpus_hold", "--out", "{d}/o.mcap"],
                 r"truncated", files=[cut]),
        cli_case("replay-truncated-salvage", ["replay", "{d}/cut.mcap", "--estimators", "corpus_hold", "--out", "{d}/o.mcap",
                                               "--salvage", "--json"], None, files=[cut], code=0),
        cli_case("replay-not-mcap", ["replay", "{d}/in.mcap", "--estimators", "corpus_hold", "--out", "{d}/o.mcap"],
                 r"not an MCAP file", files=[("in.mcap", b"hello")]),
        cli_case("import-mcap-without-salvage", ["dataset", "import", "{d}/cut.mcap", "--format", "mcap", "--out", "{d}/o.mcap"],
                 r"needs --salvage", files=[cut]),
        cli_case("import-mcap-salvage-junk", ["dataset", "import", "{d}/j.mcap", "--format", "mcap", "--salvage", "--out",
                                              "{d}/o.mcap"], r"nothing to salvage", files=[("j.mcap", b"junk" * 100)]),
        cli_case("import-format-unknown", ["dataset", "import", "{d}/x", "--format", "parquet", "--out", "{d}/o.mcap"],
                 r"argument --format: invalid choice"),
        cli_case("import-csv-missing", ["dataset", "import", "{d}/absent.csv", "--format", "csv", "--out", "{d}/o.mcap"],
                 r"absent\.csv: no such file"),
        cli_case("import-daq-bad-line", ["dataset", "import", "{d}/t.txt", "--format", "ranger-daq", "--out", "{d}/o.mcap"],
                 r"t\.txt:1: expected 3 tab-separated fields", files=[("t.txt", "oops\n")]),
        cli_case("export-out-exists", ["dataset", "export", "{d}/in.mcap", "--format", "csv", "--out", "{d}/in.mcap"],
                 r"already exists; use --force", files=[log]),
        cli_case("export-truncated", ["dataset", "export", "{d}/cut.mcap", "--format", "csv", "--out", "{d}/o.csv"],
                 r"truncated", files=[cut]),
        cli_case("simulate-seconds-1e9", ["simulate", "--seconds", "1e9"], r"error: "),
        cli_case("simulate-theta0-nan", ["simulate", "--theta0", "nan"], r"x0 must be 4 finite numbers"),
        cli_case("sensors-noise-seconds-1e9", ["sensors", "noise", "--seconds", "1e9", "--trials", "1"], r"error: "),
        cli_case("analyze-r-word", ["analyze", "damping", "--R", "abc"], r"'abc' is not a number"),
        cli_case("unknown-command", ["fly"], r"invalid choice: 'fly'"),
        cli_case("bench-log-missing", ["bench", "--log", "{d}/absent.mcap", "--out", "{d}/b"], r"absent\.mcap: no such file"),
    ]
    return c


def library_cases() -> list[Case]:
    def log_path(d):
        path = d / "in.mcap"
        path.write_bytes(base_log())
        return path

    c = [
        call_case("replay-block-size-0", "library",
                  lambda d: replay(log_path(d), ["corpus_hold"], d / "o.mcap", block_size=0),
                  r"block_size must be a positive integer, got 0"),
        call_case("replay-block-size-fraction", "library",
                  lambda d: replay(log_path(d), ["corpus_hold"], d / "o.mcap", block_size=1.5),
                  r"block_size must be a positive integer, got 1.5"),
        call_case("replay-estimators-string", "library",
                  lambda d: replay(log_path(d), "corpus_hold", d / "o.mcap"),
                  r"estimators must be a non-empty list of names"),
        call_case("replay-estimators-empty", "library",
                  lambda d: replay(log_path(d), [], d / "o.mcap"), r"estimators must be a non-empty list"),
        call_case("replay-block-size-numpy", "library",
                  lambda d: replay(log_path(d), ["corpus_hold"], d / "o.mcap", block_size=np.int64(64)),
                  recovery=lambda r: _assert(r.ticks == TICKS), note="a numpy integer block size is fine"),
        call_case("generate-seed-numpy-int", "library", lambda d: scenarios.generate("rest", seed=np.int64(3), seconds=0.01),
                  recovery=lambda data: _assert(data.metadata.seed == 3 and type(data.metadata.seed) is int),
                  note="numpy integers are seeds"),
        call_case("generate-seed-bool", "library", lambda d: scenarios.generate("rest", seed=True, seconds=0.01),
                  r"seed must be a non-negative integer, got True"),
        call_case("generate-seed-fraction", "library", lambda d: scenarios.generate("rest", seed=1.5, seconds=0.01),
                  r"seed must be a non-negative integer, got 1.5"),
        call_case("generate-seed-negative", "library", lambda d: scenarios.generate("rest", seed=-2, seconds=0.01),
                  r"seed must be a non-negative integer, got -2"),
        call_case("generate-seconds-negative", "library", lambda d: scenarios.generate("rest", seed=1, seconds=-1),
                  r"seconds must be a positive duration"),
        call_case("generate-seconds-nan", "library", lambda d: scenarios.generate("rest", seed=1, seconds=math.nan),
                  r"seconds must be a positive duration"),
        call_case("generate-seconds-1e9", "library", lambda d: scenarios.generate("rest", seed=1, seconds=1e9),
                  r"at most 3600 s"),
        call_case("generate-seconds-string", "library", lambda d: scenarios.generate("rest", seed=1, seconds="5"),
                  r"seconds must be a positive duration.*'5'"),
        call_case("generate-name-number", "library", lambda d: scenarios.generate(5, seed=1, seconds=1.0),
                  r"unknown scenario 5"),
        call_case("generate-dataset-rest-standby-seconds-negative", "library",
                  lambda d: generate_dataset("rest-standby", seed=1, seconds=-1), r"seconds must be a positive duration"),
        call_case("bench-settings-trials-fraction", "library", lambda d: BenchSettings(trials=1.5),
                  r"BenchSettings.trials must be an integer, got 1.5"),
        call_case("bench-settings-trials-zero", "library", lambda d: BenchSettings(trials=0), r"trials must be at least 1"),
        call_case("bench-settings-drift-mark-nan", "library", lambda d: BenchSettings(drift_marks_s=(math.nan,)),
                  r"drift_marks_s must be finite numbers"),
        call_case("bench-settings-seed-negative", "library", lambda d: BenchSettings(seed=-1), r"seed must be non-negative"),
        call_case("bench-settings-workers-string", "library", lambda d: BenchSettings(workers="2"),
                  r"BenchSettings.workers must be an integer"),
        call_case("sensor-suite-string", "library", lambda d: SensorSuite("x"),
                  r"SensorSuite: params must be a SensorSuiteParameters, got 'x'"),
        call_case("log-writer-metadata-none", "library", lambda d: LogWriter(d / "o.mcap", None),
                  r"LogWriter: metadata must be a LogMetadata, got NoneType"),
        call_case("log-writer-70000-channels", "library",
                  lambda d: LogWriter(d / "o.mcap", LogMetadata(source="x"), extra_channels=[f"c{k}" for k in range(70000)]),
                  r"LogWriter: 70001 topics; an MCAP file holds at most 65535"),
        call_case("log-writer-t_ms-2e13", "library", _write_t_ms(20_000_000_000_000),
                  r"t_ms 20000000000000 is outside \+-18446744073709"),
        call_case("log-writer-t_ms-negative-2e13", "library", _write_t_ms(-20_000_000_000_000), r"t_ms -20000000000000 is outside"),
        call_case("log-reader-max-record-bytes-0", "library", lambda d: LogReader(log_path(d), max_record_bytes=0),
                  r"max_record_bytes must be a positive integer, got 0"),
        call_case("log-reader-max-record-bytes-string", "library", lambda d: LogReader(log_path(d), max_record_bytes="1"),
                  r"max_record_bytes must be a positive integer, got '1'"),
        call_case("log-reader-ticks-block-size-0", "library", lambda d: next(LogReader(log_path(d)).ticks(0)),
                  r"block_size must be a positive integer, got 0"),
        call_case("log-metadata-mode", "library", lambda d: LogMetadata(source="x", mode="run"), r"mode must be 'balance' or 'walking'"),
        call_case("read-dataset-directory", "library", lambda d: read_dataset(d), r"is a directory, not a log"),
        call_case("log-info-missing", "library", lambda d: log_info(d / "absent.mcap"), r"absent\.mcap: no such file"),
        call_case("stale-part-file-cleaned", "library", _stale_part_then_write,
                  recovery=lambda names: _assert(names == ["x.mcap"]), note="a dead writer's .part removed by the next write"),
        call_case("live-part-file-kept", "library", _live_part_kept,
                  recovery=lambda kept: _assert(kept), note="a part file a writer holds is not touched"),
        call_case("report-md-escapes-a-log-name", "library", _report_with_hostile_name,
                  recovery=lambda md: _assert("<img" not in md and "&lt;img" in md), note="HTML in a file name is escaped"),
    ]
    return c


def _write_t_ms(t_ms: int):
    def call(d):
        frames = base_dataset().frames[:3].copy()
        frames["t_ms"][1] = t_ms
        with LogWriter(d / "o.mcap", LogMetadata(source="x")) as w:
            w.write_ticks(frames)

    return call


def _stale_part_then_write(d: Path):
    import os

    part = d / ".x.mcap.abcdefgh.part"
    part.write_bytes(b"a killed writer's half log")
    os.utime(part, (1e9, 1e9))  # last written long ago, and nobody holds its lock
    with atomic_output(d / "x.mcap", force=False) as f:
        f.write(b"log")
    return sorted(os.listdir(d))


def _live_part_kept(d: Path):
    import os

    from ranger_est.datasets.atomic import remove_stale_parts

    with atomic_output(d / "x.mcap", force=False) as f:
        f.write(b"log")
        (part,) = [p for p in os.listdir(d) if p.endswith(".part")]
        os.utime(d / part, (1e9, 1e9))
        remove_stale_parts(d / "x.mcap")
        return part in os.listdir(d)


def _report_with_hostile_name(d: Path) -> str:
    from ranger_est.reports.render import render_markdown

    name = "a`<img src=x onerror=alert(1)>`b.mcap"
    return render_markdown([("h1", f"ranger_est: report on the log `{name}`")])


def all_cases() -> list[Case]:
    """Every case of the corpus."""
    cases = mcap_cases() + metadata_cases() + csv_cases() + daq_cases() + cli_cases() + library_cases()
    names = [f"{c.kind}-{c.name}" for c in cases]
    duplicates = {n for n in names if names.count(n) > 1}
    assert not duplicates, duplicates
    return cases


def write_corpus(out: Path) -> int:
    """Write every case's inputs under ``out/NAME/`` and ``out/cases.json``; returns the count."""
    out.mkdir(parents=True, exist_ok=True)
    listing = []
    for case in all_cases():
        d = out / f"{case.kind}-{case.name}"
        d.mkdir(exist_ok=True)
        case.build(d)
        listing.append({"name": case.name, "kind": case.kind, "error": case.error,
                        "recovery": case.note if case.error is None else None})
    (out / "cases.json").write_text(json.dumps(listing, indent=1) + "\n")
    return len(listing)


if __name__ == "__main__":
    target = Path(sys.argv[1] if len(sys.argv) > 1 else "bad-input-corpus")
    print(f"wrote {write_corpus(target)} cases to {target}")
