"""What the bad-input corpus is made of: the case record, the CLI runner, the base inputs
(a log from this library's writer and one from the ``mcap`` package alone, a CSV), and the
helpers that build the cases of the other modules."""

from __future__ import annotations

import contextlib
import io
import json
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cache
from pathlib import Path

import zstandard
from foreign_mcap import write_foreign
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from synthetic_logs import make_dataset

from ranger_est.cli.main import main
from ranger_est.datasets import csv_log
from ranger_est.datasets.dataset import read_dataset, write_dataset
from ranger_est.datasets.salvage import salvage_log
from ranger_est.datasets.schema import schema_file
from ranger_est.fusion import registry
from ranger_est.fusion.base import Estimate, Estimator, empty_estimates
from ranger_est.records import TRUTH_FIELDS

#: Ticks of the base log: 0 .. 4000 ms at 2 ms, with metadata ``seconds`` 4.0 (a scenario's
#: convention: ticks from 0 to ``seconds`` inclusive), frames and truth.
TICKS = 2001
MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class Case:
    """One bad input and its expected outcome (see the :mod:`bad_inputs` docs).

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
    with scratch() as path:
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
    with scratch() as path:
        write_foreign(path, base_dataset(), **options)
        return path.read_bytes()


#: Ticks of the CSV cases' log (a smaller one: CSV import parses every cell in Python).
CSV_TICKS = 401


@cache
def base_csv() -> str:
    """A log of :data:`CSV_TICKS` ticks exported as CSV (the comment lines, header, rows)."""
    data = make_dataset(CSV_TICKS, seed=4)
    data = replace(data, metadata=replace(data.metadata, seconds=0.8))
    with scratch(".mcap") as path:
        write_dataset(path, data)
        out = path.with_suffix(".csv")
        csv_log.export_csv(path, out)
        text = out.read_text()
        out.unlink()
        return text


@contextlib.contextmanager
def scratch(suffix=".mcap"):
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        yield Path(d) / f"scratch{suffix}"


def record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


HEAD = MAGIC + record(1, struct.pack("<II", 0, 0))


def chunk_record(records: bytes, *, compression: str = "zstd", crc: int | None = None,
           declared: int | None = None) -> bytes:
    data = zstandard.ZstdCompressor().compress(records) if compression == "zstd" else records
    size = len(records) if declared is None else declared
    body = struct.pack("<QQQI", 0, 0, size, zlib.crc32(records) if crc is None else crc)
    body += struct.pack("<I", len(compression)) + compression.encode() + struct.pack("<Q", len(data)) + data
    return record(6, body)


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


def frame_doc(t_ms=0, **fields) -> dict:
    return {"t_ms": t_ms, "gyro_outer_adc": 2048.0, **fields}


def truth_doc(t_s=0.0, **fields) -> dict:
    doc = {f.name: 0 for f in TRUTH_FIELDS if not f.dtype.startswith("f")}
    doc.update(t_s=t_s, theta_outer=0.01, **fields)
    return doc


def metadata_record(**changes) -> dict[str, str]:
    """The base log's metadata record (JSON texts), with some entries changed."""
    doc = base_dataset().metadata.to_document({1: "/ranger/frames"})
    doc.update(changes)
    return {k: json.dumps(v) for k, v in doc.items()}


# ----------------------------------------------------------------------------- case makers
def write_file(name: str, content) -> Callable[[Path], Path]:
    def write(d: Path) -> Path:
        path = d / name
        data = content() if callable(content) else content
        path.write_bytes(data if isinstance(data, bytes) else data.encode())
        return path

    return write


def read_case(name, kind, content, error=None, recovery=None, note="", salvage=False, file="in.mcap", **kw):
    """Read ``content`` (bytes or a function giving them) as a log with :func:`read_dataset`."""
    def build(d):
        path = write_file(file, content)(d)
        return lambda: read_dataset(path, salvage=salvage, **kw)

    return Case(name, kind, build, error, recovery, note)


def salvage_case(name, content, recovery, note, error=None):
    def build(d):
        path = write_file("in.mcap", content)(d)
        return lambda: salvage_log(path, d / "out.mcap")

    return Case(name, "mcap", build, error, recovery, note)


def cli_case(name, argv, error, files=(), kind="cli", code=2, recovery=None):
    """``argv`` with ``{d}`` replaced by the case's directory; ``files``: (name, content) inputs."""
    def build(d):
        for file_name, content in files:
            write_file(file_name, content)(d)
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
        path = write_file(file_name, content)(d)
        return lambda: call(path, d)

    return build


def call_case(name, kind, call, error=None, recovery=None, note=""):
    return Case(name, kind, lambda d: (lambda: call(d)), error, recovery, note)


def cut(fraction: float) -> bytes:
    data = base_log()
    return data[: int(len(data) * fraction)]


def flip(offset_of: Callable[[], int], mask: int = 0xFF) -> Callable[[], bytes]:
    def make() -> bytes:
        raw = bytearray(base_log())
        raw[offset_of()] ^= mask
        return bytes(raw)

    return make


def chunk_data_byte(i: int) -> int:
    start, length = base_chunks()[i]
    return start + length - 40


def frames_recovery(expected_recovered=None, lost=None, tolerance=0):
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


def all_ticks(data):
    assert len(data) == TICKS and data.frames.tobytes() == base_dataset().frames.tobytes()


def same_as_base(data):
    base = base_dataset()
    assert data.frames.tobytes() == base.frames.tobytes() and data.truth.tobytes() == base.truth.tobytes()
    assert data.metadata == base.metadata


def check(condition):
    assert condition


def csv_import(content):
    def build(d):
        path = write_file("in.csv", content)(d)
        return lambda: csv_log.import_csv(path, d / "out.mcap")

    return build

