"""MCAP logs: JSON messages with JSON Schema schemas, written atomically and read streaming.

Layout of a log (see ``docs/datasets.md``):

* a ``ranger_est`` metadata record first (parameters, seed, library version, channel map), so a
  crash mid-write keeps it;
* topics ``/ranger/frames`` (raw frames), ``/ranger/truth``, ``/ranger/estimate/NAME``,
  ``/ranger/error/NAME`` and ``/ranger/extra/CHANNEL`` (telemetry channels with no frame field),
  each with the JSON Schema of its kind (:mod:`.schema`), message encoding ``json``;
* message ``log_time`` = ``t_ms`` in nanoseconds (0 for a negative ``t_ms``; the payload's
  ``t_ms`` is authoritative and may be out of order in bad logs); ``sequence`` counts the
  channel's messages from 0, so the k-th frame pairs with the k-th truth record and a gap in the
  count is a lost message;
* zstd-compressed chunks of :data:`CHUNK_SIZE` bytes, so a crash loses at most one chunk.

:class:`LogReader` walks the file record by record, holding one chunk at a time (memory is
constant in the log length). It checks every chunk's CRC; a truncated or corrupt file raises a
one-line :class:`~ranger_est.errors.LogError` saying what and at which byte, unless the reader is
opened with ``salvage=True``, in which case damaged regions are skipped, every intact chunk is
read and :attr:`LogReader.salvage_report` counts the messages lost.
"""

from __future__ import annotations

import io
import json
import os
import re
import struct
import sys
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema, Statistics
from mcap.stream_reader import CRCValidationError, get_chunk_data_stream
from mcap.writer import CompressionType, Writer

from .. import __version__
from ..errors import LogError
from ..fusion.base import Estimate
from .atomic import atomic_output
from .codec import codec
from .metadata import METADATA_NAME, LogMetadata, from_jsonable, to_jsonable
from .schema import READABLE_VERSIONS, parse_schema_name, schema_file, schema_name

FRAMES_TOPIC = "/ranger/frames"
TRUTH_TOPIC = "/ranger/truth"
ESTIMATE_PREFIX = "/ranger/estimate/"
ERROR_PREFIX = "/ranger/error/"
EXTRA_PREFIX = "/ranger/extra/"

#: Uncompressed bytes per chunk (about 40 ticks of frames and truth): a crash loses little.
CHUNK_SIZE = 64 * 1024

MAGIC = b"\x89MCAP0\r\n"
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_HEADER = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQI")
#: Opcodes the MCAP specification defines (0x01-0x0F); 0x80-0xFF are private records.
_KNOWN_OPCODES = set(range(0x01, 0x10))
_MIN_CHUNK_BODY = 8 + 8 + 8 + 4 + 4 + 8


def estimate_topic(name: str) -> str:
    """Topic of an estimator's output, ``/ranger/estimate/NAME``."""
    return ESTIMATE_PREFIX + _checked_name(name)


def error_topic(name: str) -> str:
    """Topic of an estimator's error against truth, ``/ranger/error/NAME``."""
    return ERROR_PREFIX + _checked_name(name)


def extra_topic(channel: str) -> str:
    """Topic of a telemetry channel kept by an import, ``/ranger/extra/CHANNEL``."""
    return EXTRA_PREFIX + _checked_name(channel)


def _checked_name(name: str) -> str:
    if not _NAME.match(name):
        raise ValueError(f"{name!r} cannot name a topic (letters, digits, _ . - only)")
    return name


def topic_kind(topic: str) -> str | None:
    """Message kind of a ranger_est topic (``frame``, ``truth``, ...), None for others."""
    if topic == FRAMES_TOPIC:
        return "frame"
    if topic == TRUTH_TOPIC:
        return "truth"
    for prefix, kind in ((ESTIMATE_PREFIX, "estimate"), (ERROR_PREFIX, "error"), (EXTRA_PREFIX, "extra")):
        if topic.startswith(prefix) and len(topic) > len(prefix):
            return kind
    return None


def _log_time_ns(t_ms: int) -> int:
    return t_ms * 1_000_000 if t_ms > 0 else 0


def estimate_values(estimate: Estimate) -> tuple:
    """Field values of an estimate message: the record, then the covariance upper triangle."""
    cov = estimate.covariance
    if cov is None:
        return estimate.record.item() + (np.nan,) * 10
    return estimate.record.item() + tuple(np.asarray(cov)[np.triu_indices(4)].tolist())


class LogWriter:
    """Write a log atomically: the file appears at ``path`` only when :meth:`close` succeeds.

    Use as a context manager; an exception inside the ``with`` block removes the partial file.

    Parameters
    ----------
    path : path-like
        Output ``.mcap`` path.
    metadata : LogMetadata
        Stored as the ``ranger_est`` metadata record.
    frames, truth : bool
        Whether the log has the ``/ranger/frames`` and ``/ranger/truth`` topics.
    estimators : sequence of str
        Estimator names: one ``/ranger/estimate/NAME`` topic each.
    errors : sequence of str
        Estimator names with a ``/ranger/error/NAME`` topic.
    extra_channels : sequence of str
        Telemetry channel names with a ``/ranger/extra/NAME`` topic.
    force : bool
        Replace an existing file.
    chunk_size : int
        Uncompressed bytes per chunk.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: LogMetadata,
        *,
        frames: bool = True,
        truth: bool = False,
        estimators: tuple[str, ...] | list[str] = (),
        errors: tuple[str, ...] | list[str] = (),
        extra_channels: tuple[str, ...] | list[str] = (),
        force: bool = False,
        chunk_size: int = CHUNK_SIZE,
    ) -> None:
        topics = ([FRAMES_TOPIC] if frames else []) + ([TRUTH_TOPIC] if truth else [])
        topics += [estimate_topic(n) for n in estimators] + [error_topic(n) for n in errors]
        topics += [extra_topic(c) for c in extra_channels]
        if len(set(topics)) != len(topics):
            raise ValueError("a topic is named twice (duplicate estimator or channel name)")
        self.path = Path(path)
        self._context = atomic_output(path, force=force)
        stream = self._context.__enter__()
        try:
            self._mcap = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            self._mcap.start(profile="", library=f"ranger_est {__version__}")
            schema_ids: dict[str, int] = {}
            self._channel_ids: dict[str, int] = {}
            for topic in topics:
                kind = topic_kind(topic)
                if kind not in schema_ids:
                    schema_ids[kind] = self._mcap.register_schema(
                        schema_name(kind), "jsonschema", schema_file(kind).read_bytes()
                    )
                self._channel_ids[topic] = self._mcap.register_channel(topic, "json", schema_ids[kind])
            channel_topics = {cid: t for t, cid in self._channel_ids.items()}
            self._mcap.add_metadata(METADATA_NAME, metadata.to_record(channel_topics))
        except BaseException:
            self._context.__exit__(*sys.exc_info())
            raise
        self._sequence = dict.fromkeys(self._channel_ids.values(), 0)
        self._closed = False

    def channel(self, topic: str) -> int:
        """Channel id of a topic registered at construction."""
        try:
            return self._channel_ids[topic]
        except KeyError:
            raise ValueError(f"topic {topic} was not declared when the writer was made") from None

    def add(self, channel_id: int, t_ms: int, payload: bytes) -> None:
        """Append one message (already encoded) to a channel, logged at ``t_ms``."""
        self.add_at(channel_id, _log_time_ns(t_ms), payload)

    def add_at(self, channel_id: int, log_time_ns: int, payload: bytes) -> None:
        """Append one message (already encoded) with an explicit MCAP log time, ns."""
        seq = self._sequence[channel_id]
        self._mcap.add_message(channel_id, log_time_ns, payload, log_time_ns, seq)
        self._sequence[channel_id] = seq + 1

    def write_ticks(self, frames: np.ndarray, truth: np.ndarray | None = None) -> None:
        """Append frames (and their truth records, interleaved tick by tick)."""
        frame_ch = self.channel(FRAMES_TOPIC)
        payloads = codec("frame").encode(frames)
        t_ms = frames["t_ms"].tolist()
        if truth is None:
            for t, p in zip(t_ms, payloads, strict=True):
                self.add(frame_ch, t, p)
            return
        if len(truth) != len(frames):
            raise ValueError(f"{len(frames)} frames but {len(truth)} truth records")
        truth_ch = self.channel(TRUTH_TOPIC)
        truth_payloads = codec("truth").encode(truth)
        for t, p, q in zip(t_ms, payloads, truth_payloads, strict=True):
            self.add(frame_ch, t, p)
            self.add(truth_ch, t, q)

    def write_estimate(self, name: str, estimate: Estimate) -> None:
        """Append one estimate to ``/ranger/estimate/NAME``."""
        values = estimate_values(estimate)
        self.add(self.channel(estimate_topic(name)), values[0], codec("estimate").encode_values(values))

    def write_extra(self, channel: str, t_ms: int, value: float) -> None:
        """Append one reading of a telemetry channel."""
        self.add(self.channel(extra_topic(channel)), t_ms, codec("extra").encode_values((t_ms, value)))

    def add_record(self, name: str, document: dict) -> None:
        """Add a metadata record whose values are the JSON texts of ``document``'s entries."""
        self._mcap.add_metadata(name, {k: json.dumps(to_jsonable(v), sort_keys=True) for k, v in document.items()})

    def close(self) -> None:
        """Finish the file (summary, indexes) and move it into place."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
        except BaseException:
            self._context.__exit__(*sys.exc_info())
            raise
        self._context.__exit__(None, None, None)

    def abort(self, exc_info: tuple | None = None) -> None:
        """Discard the partial file (``exc_info``: the exception that stopped the writing)."""
        if self._closed:
            return
        self._closed = True
        if exc_info is None or exc_info[1] is None:
            error = RuntimeError("log writing aborted")
            exc_info = (RuntimeError, error, None)
        self._context.__exit__(*exc_info)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort((exc_type, exc, tb))


# --------------------------------------------------------------------------------- reading


@dataclass
class Damage:
    """A region of a log that could not be read.

    Attributes
    ----------
    offset : int
        Byte where the damaged record starts.
    length : int
        Bytes skipped.
    reason : str
        What is wrong there.
    kind : str
        ``"chunk"`` (a chunk whose header is readable), ``"other"`` (a record that holds no
        messages: index, summary) or ``"data"`` (bytes of unknown content).
    uncompressed_size : int or None
        Declared uncompressed size of the chunk, when its header was readable.
    """

    offset: int
    length: int
    reason: str
    kind: str = "data"
    uncompressed_size: int | None = None


@dataclass
class SalvageReport:
    """What a salvaging read recovered and lost.

    Attributes
    ----------
    messages_recovered : int
        Messages read from intact chunks.
    messages_lost : int or None
        Messages in damaged regions: exact when ``lost_exact`` (from the file's statistics
        record, or from gaps in the channels' sequence counts), otherwise estimated from the
        damaged chunks' declared sizes; None when nothing intact is left to estimate from.
    lost_exact : bool
        Whether ``messages_lost`` is a count rather than an estimate.
    damaged : list of Damage
        The damaged regions, in file order.
    truncated : bool
        The file ends before its footer.
    lost_by_topic : dict
        Lost messages per topic (exact counts only).
    """

    messages_recovered: int = 0
    messages_lost: int | None = 0
    lost_exact: bool = True
    damaged: list[Damage] = field(default_factory=list)
    truncated: bool = False
    lost_by_topic: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "messages_recovered": self.messages_recovered,
            "messages_lost": self.messages_lost,
            "lost_exact": self.lost_exact,
            "truncated": self.truncated,
            "lost_by_topic": dict(self.lost_by_topic),
            "damaged": [
                {"offset": d.offset, "length": d.length, "reason": d.reason, "kind": d.kind}
                for d in self.damaged
            ],
        }


@dataclass
class ChannelInfo:
    """A channel of a log: topic, message kind and schema version (None: not a ranger_est one)."""

    topic: str
    kind: str | None
    schema: str
    version: int | None


@dataclass(frozen=True)
class TickBlock:
    """Consecutive ticks of a log.

    Attributes
    ----------
    frames : ndarray of FRAME_DTYPE, shape (n,)
    truth : ndarray of TRUTH_DTYPE, shape (n,), or None when the log has no truth
        Rows whose truth message is missing are NaN (and zero flags) with ``truth_ok`` False.
    truth_ok : ndarray of bool, shape (n,), or None
    """

    frames: np.ndarray
    truth: np.ndarray | None
    truth_ok: np.ndarray | None


class _Corrupt(Exception):
    """Internal: a record that cannot be read (converted to LogError or Damage)."""

    def __init__(self, offset: int, reason: str, skip_to: int | None = None):
        super().__init__(reason)
        self.offset = offset
        self.reason = reason
        self.skip_to = skip_to


class LogReader:
    """Stream a log written by :class:`LogWriter` (or any MCAP file with these topics).

    Parameters
    ----------
    path : path-like
        The ``.mcap`` file.
    salvage : bool
        Skip damaged regions instead of raising, and count what was lost
        (:attr:`salvage_report`, complete once the messages have been read to the end).

    Attributes
    ----------
    metadata : LogMetadata or None
        The ``ranger_est`` metadata record, if the log has one.
    records : dict
        Every metadata record met while reading messages, by name, values JSON-decoded
        (complete after a full pass, e.g. ``ranger_est.replay`` of a replay output).
    channels : dict[int, ChannelInfo]
        Channels known before reading the messages (from the metadata record's channel map, the
        summary, or the first chunk).
    """

    def __init__(self, path: str | os.PathLike, *, salvage: bool = False) -> None:
        self.path = Path(path)
        self.salvage = salvage
        try:
            self._size = self.path.stat().st_size
        except FileNotFoundError:
            raise LogError(f"{self.path}: no such file") from None
        self.salvage_report = SalvageReport()
        self._statistics: Statistics | None = None
        self._summary_damaged = False
        self._schemas: dict[int, str] = {}
        self.channels: dict[int, ChannelInfo] = {}
        self.metadata: LogMetadata | None = None
        self.records: dict[str, dict] = {}
        self._metadata_topics: dict[int, str] = {}
        with open(self.path, "rb") as f:
            head = f.read(len(MAGIC))
            if head != MAGIC and not salvage:
                raise LogError(f"{self.path}: not an MCAP file (the first 8 bytes are {head!r})")
            self._read_summary(f)
            self._read_leading_records(f)
        if not self.channels:
            self._channels_from_first_chunk()

    # ------------------------------------------------------------------ public properties
    @property
    def topics(self) -> dict[str, ChannelInfo]:
        """Known channels by topic."""
        return {c.topic: c for c in self.channels.values()}

    @property
    def has_truth(self) -> bool:
        """Whether the log has a ``/ranger/truth`` channel."""
        return TRUTH_TOPIC in self.topics

    def expected_messages(self, topic: str) -> int | None:
        """Messages of ``topic`` according to the file's statistics record (None without one)."""
        if self._statistics is None:
            return None
        ids = [cid for cid, c in self.channels.items() if c.topic == topic]
        return sum(self._statistics.channel_message_counts.get(cid, 0) for cid in ids)

    def require(self, *topics: str) -> None:
        """Raise :class:`LogError` naming the topics the log lacks."""
        missing = [t for t in topics if t not in self.topics]
        if missing:
            have = ", ".join(sorted(self.topics)) or "no channels"
            raise LogError(f"{self.path}: no {', '.join(missing)} channel (it has {have})")

    # ------------------------------------------------------------------ opening
    def _read_summary(self, f) -> None:
        """Channels, schemas and statistics from the summary section, if the footer is intact."""
        footer_len = 9 + 20
        if self._size < len(MAGIC) * 2 + footer_len:
            return
        f.seek(self._size - len(MAGIC) - footer_len)
        tail = f.read(footer_len + len(MAGIC))
        if tail[-len(MAGIC):] != MAGIC or tail[0] != Opcode.FOOTER:
            return
        summary_start, _, summary_crc = struct.unpack_from("<QQI", tail, 9)
        footer_pos = self._size - len(MAGIC) - footer_len
        if summary_start == 0 or not (len(MAGIC) <= summary_start <= footer_pos):
            return
        f.seek(summary_start)
        summary = f.read(footer_pos - summary_start)
        if summary_crc and zlib.crc32(tail[: 9 + 16], zlib.crc32(summary)) != summary_crc:
            if not self.salvage:
                raise LogError(
                    f"{self.path}: corrupt summary section at byte {summary_start} (CRC mismatch); "
                    "use --salvage to read the data anyway"
                )
            self._summary_damaged = True
            self.salvage_report.damaged.append(
                Damage(summary_start, len(summary), "summary section fails its CRC check", "other")
            )
            return
        pos = 0
        try:
            while pos + 9 <= len(summary):
                opcode, length = _HEADER.unpack_from(summary, pos)
                stream = ReadDataStream(io.BytesIO(summary[pos + 9 : pos + 9 + length]))
                if opcode == Opcode.SCHEMA:
                    self._add_schema(Schema.read(stream))
                elif opcode == Opcode.CHANNEL:
                    self._add_channel(Channel.read(stream))
                elif opcode == Opcode.STATISTICS:
                    self._statistics = Statistics.read(stream)
                pos += 9 + length
        except (McapError, struct.error, UnicodeDecodeError):
            if not self.salvage:
                raise LogError(
                    f"{self.path}: corrupt summary section: the record at byte {summary_start + pos} "
                    "is unreadable; use --salvage to read the data anyway"
                ) from None
            self._summary_damaged = True
            self._statistics = None

    def _read_leading_records(self, f) -> None:
        """The metadata record (and any schema/channel records) before the first chunk."""
        f.seek(len(MAGIC))
        pos = len(MAGIC)
        while pos + 9 <= self._size:
            opcode, length = _HEADER.unpack(f.read(9))
            if opcode == Opcode.CHUNK or opcode not in _KNOWN_OPCODES or pos + 9 + length > self._size:
                break
            body = f.read(length)
            if opcode == Opcode.METADATA:
                self._parse_metadata(body)
            pos += 9 + length
        if self._metadata_topics:
            for cid, topic in self._metadata_topics.items():
                if cid not in self.channels:
                    kind = topic_kind(topic)
                    name = schema_name(kind) if kind else ""
                    self.channels[cid] = ChannelInfo(topic, kind, name, 1 if kind else None)

    def _parse_metadata(self, body: bytes) -> None:
        try:
            record = Metadata.read(ReadDataStream(io.BytesIO(body)))
        except (McapError, struct.error, UnicodeDecodeError):
            if not self.salvage:
                raise LogError(f"{self.path}: the metadata record is corrupt") from None
            return
        if record.name == METADATA_NAME and self.metadata is None:
            try:
                self.metadata, self._metadata_topics = LogMetadata.from_record(record.metadata)
            except LogError as exc:
                if not self.salvage:
                    raise LogError(f"{self.path}: {exc}") from None

    def _channels_from_first_chunk(self) -> None:
        for _ in self._iter_messages(stop_after_first_chunk=True):
            pass

    def _add_schema(self, schema: Schema) -> None:
        self._schemas[schema.id] = schema.name

    def _add_channel(self, channel: Channel) -> None:
        name = self._schemas.get(channel.schema_id, "")
        kind, version = topic_kind(channel.topic), None
        if kind is not None:
            try:
                schema_kind, version = parse_schema_name(name)
            except ValueError:
                schema_kind, version = None, None
            if schema_kind != kind:
                kind = None
            elif version not in READABLE_VERSIONS:
                raise LogError(
                    f"{self.path}: {channel.topic} uses schema {name}; this library reads "
                    f"version(s) {', '.join(map(str, READABLE_VERSIONS))} only"
                )
        self.channels[channel.id] = ChannelInfo(channel.topic, kind, name, version)

    # ------------------------------------------------------------------ record walking
    def _walk(self, f) -> Iterator[tuple[int, int, object]]:
        """(offset, opcode, payload) of each readable record in file order, up to the footer.

        A chunk's payload is ``(inner records, uncompressed size)`` after its CRC check; any
        other record's payload is its body. Damage raises :class:`LogError`, or with
        ``salvage`` is recorded and skipped.
        """
        f.seek(0)
        pos: int | None = len(MAGIC)
        if f.read(len(MAGIC)) != MAGIC:
            pos = self._damaged(f, _Corrupt(0, "the file does not start with the MCAP magic"))
        while pos is not None:
            f.seek(pos)
            head = f.read(9)
            if len(head) < 9:
                self._truncated(pos, f"the file ends at byte {self._size} without a footer")
                return
            opcode, length = _HEADER.unpack(head)
            end = pos + 9 + length
            if opcode not in _KNOWN_OPCODES and opcode < 0x80:
                pos = self._damaged(f, _Corrupt(pos, f"unknown record opcode 0x{opcode:02x} at byte {pos}"))
                continue
            if end > self._size:
                later = self._resync(f, pos + 1)
                if later is None:
                    self._truncated(
                        pos,
                        f"the file ends at byte {self._size}, inside a {_opcode_name(opcode)} "
                        f"record that starts at byte {pos} and declares {length} bytes",
                    )
                    return
                pos = self._damaged(
                    f,
                    _Corrupt(pos, f"the {_opcode_name(opcode)} record at byte {pos} declares "
                             f"{length} bytes, past the end of the file", skip_to=later),
                )
                continue
            body = f.read(length)
            if opcode == Opcode.CHUNK:
                try:
                    payload = (self._chunk_records(pos, body), _CHUNK_HEAD.unpack_from(body, 0)[2], 9 + length)
                except _Corrupt as damage:
                    pos = self._damaged(f, damage, after=end)
                    continue
                yield pos, opcode, payload
            else:
                yield pos, opcode, body
            if opcode == Opcode.FOOTER:
                f.seek(end)
                if f.read(len(MAGIC)) != MAGIC:
                    self._truncated(end, "the footer is not followed by the closing MCAP magic")
                return
            pos = end

    def _truncated(self, pos: int, reason: str) -> None:
        if not self.salvage:
            raise LogError(f"{self.path}: truncated: {reason} (use --salvage to recover the intact chunks)")
        self.salvage_report.truncated = True
        self.salvage_report.damaged.append(Damage(pos, self._size - pos, reason, *self._classify(pos)))

    def _classify(self, pos: int) -> tuple[str, int | None]:
        """Damage kind of the record at ``pos`` and its chunk's uncompressed size, if readable."""
        with open(self.path, "rb") as f:
            f.seek(pos)
            head = f.read(9 + _CHUNK_HEAD.size)
        if not head or (head[0] not in _KNOWN_OPCODES and head[0] < 0x80):
            return "data", None
        if head[0] != Opcode.CHUNK:
            return ("other", None) if len(head) >= 9 else ("data", None)
        if len(head) < 9 + _CHUNK_HEAD.size:
            return "data", None
        return "chunk", _CHUNK_HEAD.unpack_from(head, 9)[2]

    def _damaged(self, f, damage: _Corrupt, after: int | None = None) -> int | None:
        """Record the damage (or raise) and return where reading resumes (None: nowhere).

        ``after`` is where the damaged record claims to end: reading resumes there when a
        plausible record starts there, otherwise at the next intact chunk.
        """
        if not self.salvage:
            raise LogError(f"{self.path}: corrupt: {damage.reason} (use --salvage to recover the intact chunks)")
        resume = damage.skip_to
        if resume is None and after is not None and self._plausible_record(f, after):
            resume = after
        if resume is None:
            resume = self._resync(f, damage.offset + 1)
        end = resume if resume is not None else self._size
        self.salvage_report.damaged.append(
            Damage(damage.offset, end - damage.offset, damage.reason, *self._classify(damage.offset))
        )
        return resume

    def _plausible_record(self, f, pos: int) -> bool:
        f.seek(pos)
        head = f.read(9)
        if len(head) < 9:
            return pos == self._size
        opcode, length = _HEADER.unpack(head)
        return opcode in _KNOWN_OPCODES and pos + 9 + length <= self._size

    def _resync(self, f, start: int) -> int | None:
        """Offset of the next intact chunk record at or after ``start`` (None if there is none)."""
        block = 1 << 20
        marker = bytes([Opcode.CHUNK])
        pos = start
        while pos < self._size:
            f.seek(pos)
            data = f.read(block)
            i = data.find(marker)
            while i != -1:
                if self._is_intact_chunk(f, pos + i):
                    return pos + i
                i = data.find(marker, i + 1)
            pos += block
        return None

    def _is_intact_chunk(self, f, pos: int) -> bool:
        f.seek(pos)
        head = f.read(9)
        if len(head) < 9:
            return False
        _, length = _HEADER.unpack(head)
        if length < _MIN_CHUNK_BODY or pos + 9 + length > self._size:
            return False
        try:
            self._chunk_records(pos, f.read(length))
        except _Corrupt:
            return False
        return True

    def _chunk_records(self, pos: int, body: bytes) -> list:
        """Decompress and CRC-check a chunk; its schema, channel and message records.

        The chunk header and its decompression go through the ``mcap`` library
        (``get_chunk_data_stream``); the records inside are split here with
        ``struct.unpack_from`` rather than ``mcap``'s per-field stream reads, which dominate
        the cost of reading small JSON messages.
        """
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        except Exception as exc:  # EndOfFile, struct.error, bad UTF-8 in the compression name
            raise _Corrupt(pos, f"chunk header at byte {pos} is unreadable ({type(exc).__name__})") from None
        if chunk.uncompressed_crc == 0:
            raise _Corrupt(pos, f"chunk at byte {pos} has no CRC, so its integrity is unknown")
        try:
            stream, _ = get_chunk_data_stream(chunk, validate_crc=True)
        except CRCValidationError as exc:
            raise _Corrupt(
                pos,
                f"chunk at byte {pos} fails its CRC check (stored 0x{exc.expected:08x}, "
                f"computed 0x{exc.actual:08x})",
            ) from None
        except Exception as exc:  # zstd/lz4 errors, unsupported compression
            raise _Corrupt(
                pos, f"chunk at byte {pos} cannot be decompressed ({type(exc).__name__}: {exc})"
            ) from None
        try:
            return _split_records(stream.read(chunk.uncompressed_size) if chunk.uncompressed_size else b"")
        except (ValueError, struct.error, McapError, UnicodeDecodeError) as exc:
            raise _Corrupt(pos, f"chunk at byte {pos} holds malformed records ({exc})") from None

    # ------------------------------------------------------------------ messages
    def _iter_messages(self, stop_after_first_chunk: bool = False) -> Iterator[tuple[ChannelInfo, Message, int]]:
        """(channel, message, offset of its chunk) for every readable message, in file order."""
        tally = _Tally()
        with open(self.path, "rb") as f:
            for pos, opcode, payload in self._walk(f):
                if opcode == Opcode.CHUNK:
                    inner, uncompressed, compressed = payload
                    n_messages = 0
                    for rec in inner:
                        if isinstance(rec, _Message):
                            n_messages += 1
                            channel = self._channel_of(rec, pos)
                            tally.add(rec)
                            if channel is not None:
                                yield channel, rec, pos
                        elif isinstance(rec, Schema):
                            self._add_schema(rec)
                        elif isinstance(rec, Channel):
                            self._add_channel(rec)
                    tally.intact_chunk(pos, uncompressed, compressed, n_messages)
                    if stop_after_first_chunk:
                        return
                    continue
                stream = ReadDataStream(io.BytesIO(payload))
                try:
                    if opcode == Opcode.MESSAGE:
                        rec = Message.read(stream, len(payload))
                        channel = self._channel_of(rec, pos)
                        tally.add(rec)
                        if channel is not None:
                            yield channel, rec, pos
                    elif opcode == Opcode.SCHEMA:
                        self._add_schema(Schema.read(stream))
                    elif opcode == Opcode.CHANNEL:
                        self._add_channel(Channel.read(stream))
                    elif opcode == Opcode.STATISTICS and self._statistics is None and not self._summary_damaged:
                        self._statistics = Statistics.read(stream)
                    elif opcode == Opcode.METADATA:
                        record = Metadata.read(stream)
                        self.records[record.name] = _decode_record(record.metadata)
                except (McapError, struct.error, UnicodeDecodeError) as exc:
                    if not self.salvage:
                        raise LogError(
                            f"{self.path}: corrupt: the {_opcode_name(opcode)} record at byte {pos} "
                            f"is unreadable ({type(exc).__name__})"
                        ) from None
                    self.salvage_report.damaged.append(
                        Damage(pos, 9 + len(payload), f"unreadable {_opcode_name(opcode)} record", "other")
                    )
        tally.finish(self)

    def _channel_of(self, message: Message, pos: int) -> ChannelInfo | None:
        channel = self.channels.get(message.channel_id)
        if channel is None and not self.salvage:
            raise LogError(
                f"{self.path}: corrupt: a message in the chunk at byte {pos} names channel "
                f"{message.channel_id}, which the file never defines"
            )
        return channel

    def messages(self) -> Iterator[tuple[ChannelInfo, Message, int]]:
        """Every message in file order as ``(channel, mcap Message, chunk offset)``."""
        return self._iter_messages()

    def ticks(self, block_size: int = 256) -> Iterator[TickBlock]:
        """Frames (with their truth, when the log has it) in blocks of up to ``block_size``.

        The k-th frame message pairs with the k-th truth message (their ``sequence``). A frame
        whose truth message is missing (lost to damage) gets ``truth_ok`` False.
        """
        self.require(FRAMES_TOPIC)
        with_truth = self.has_truth
        frames: list[bytes] = []
        frame_seq: list[int] = []
        truth: dict[int, bytes] = {}
        max_truth_seq = -1
        ready = 0
        where = ""
        for channel, message, pos in self._iter_messages():
            if channel.topic == FRAMES_TOPIC:
                frames.append(message.data)
                frame_seq.append(message.sequence)
                where = f"{self.path}: {FRAMES_TOPIC} in the chunk at byte {pos}"
            elif channel.topic == TRUTH_TOPIC:
                truth[message.sequence] = message.data
                max_truth_seq = max(max_truth_seq, message.sequence)
            else:
                continue
            if with_truth:
                # A frame is ready once its truth arrived, or a later truth did (its own is lost).
                while ready < len(frame_seq) and (
                    frame_seq[ready] in truth or frame_seq[ready] < max_truth_seq
                ):
                    ready += 1
            else:
                ready = len(frames)
            if ready >= block_size:
                yield self._block(frames[:ready], frame_seq[:ready], truth, with_truth, where)
                del frames[:ready], frame_seq[:ready]
                ready = 0
        for start in range(0, len(frames), block_size):
            stop = start + block_size
            yield self._block(frames[start:stop], frame_seq[start:stop], truth, with_truth, where)

    def _block(self, payloads, seqs, truth, with_truth, where) -> TickBlock:
        decoded = codec("frame").decode(payloads, where)
        if not with_truth:
            return TickBlock(decoded, None, None)
        ok = np.array([s in truth for s in seqs], dtype=bool)
        truth_codec = codec("truth")
        rows = np.zeros(len(seqs), dtype=truth_codec.dtype)
        for name in truth_codec.float_names:
            rows[name] = np.nan
        if ok.any():
            matched = [truth.pop(s) for s in seqs if s in truth]
            rows[ok] = truth_codec.decode(matched, where.replace(FRAMES_TOPIC, TRUTH_TOPIC))
        for orphan in [s for s in truth if s <= seqs[-1]]:  # truth whose frame was lost
            del truth[orphan]
        return TickBlock(decoded, rows, ok)

    def read_topic(self, topic: str) -> np.ndarray:
        """Every message of one topic decoded into a structured array (whole topic in memory)."""
        self.require(topic)
        kind = self.topics[topic].kind
        if kind is None:
            raise LogError(f"{self.path}: {topic} is not a ranger_est topic")
        payloads = [m.data for c, m, _ in self._iter_messages() if c.topic == topic]
        return codec(kind).decode(payloads, f"{self.path}: {topic}")


class _Tally:
    """Counts messages per channel while reading, to measure what a salvage lost."""

    def __init__(self) -> None:
        self.count: dict[int, int] = {}
        self.next_seq: dict[int, int] = {}
        self.gaps: dict[int, int] = {}
        self.intact_uncompressed = 0
        self.intact_compressed = 0
        self.intact_messages = 0
        self.last_intact = -1

    def add(self, message: Message) -> None:
        cid = message.channel_id
        self.count[cid] = self.count.get(cid, 0) + 1
        expected = self.next_seq.get(cid, 0)
        if message.sequence > expected:
            self.gaps[cid] = self.gaps.get(cid, 0) + message.sequence - expected
        self.next_seq[cid] = max(expected, message.sequence + 1)

    def intact_chunk(self, pos: int, uncompressed: int, compressed: int, n_messages: int) -> None:
        self.intact_uncompressed += uncompressed
        self.intact_compressed += compressed
        self.intact_messages += n_messages
        self.last_intact = pos

    def finish(self, reader: LogReader) -> None:
        """Fill the reader's salvage report.

        With the file's statistics record the loss is exact per channel. Without it, gaps in
        each channel's sequence count give the messages lost before the last intact chunk
        exactly; damaged chunks after it are estimated from their declared (or, when the
        header is gone, compressed) size at the intact chunks' bytes per message.
        """
        report = reader.salvage_report
        report.messages_recovered = sum(self.count.values())
        topic = {cid: c.topic for cid, c in reader.channels.items()}
        stats = reader._statistics
        if stats is not None:
            lost = {
                cid: n - self.count.get(cid, 0)
                for cid, n in stats.channel_message_counts.items()
                if n > self.count.get(cid, 0)
            }
            tail = []
        else:
            lost = {cid: n for cid, n in self.gaps.items() if n}
            tail = [d for d in report.damaged if d.offset > self.last_intact and d.kind != "other"]
        report.lost_by_topic = {topic.get(c, str(c)): n for c, n in lost.items()}
        report.lost_exact = not tail
        report.messages_lost = sum(lost.values())
        if tail:
            if self.intact_messages == 0:
                report.messages_lost = None
                return
            for d in tail:
                if d.kind == "chunk" and d.uncompressed_size:
                    per_byte = self.intact_messages / max(self.intact_uncompressed, 1)
                    report.messages_lost += round(d.uncompressed_size * per_byte)
                else:
                    per_byte = self.intact_messages / max(self.intact_compressed, 1)
                    report.messages_lost += round(d.length * per_byte)


class _Message(NamedTuple):
    """A message record split out of a chunk (the fields ``replay`` and ``info`` use)."""

    channel_id: int
    sequence: int
    log_time: int
    data: bytes


_MESSAGE_HEAD = struct.Struct("<HIQQ")


def _split_records(data: bytes) -> list:
    """Schema, channel and message records of a decompressed chunk, in order."""
    out = []
    pos, end = 0, len(data)
    unpack_header, unpack_message = _HEADER.unpack_from, _MESSAGE_HEAD.unpack_from
    while pos < end:
        opcode, length = unpack_header(data, pos)
        start, stop = pos + 9, pos + 9 + length
        if stop > end:
            raise ValueError(f"a record at offset {pos} of the chunk runs past its end")
        if opcode == Opcode.MESSAGE:
            channel_id, sequence, log_time, _ = unpack_message(data, start)
            out.append(_Message(channel_id, sequence, log_time, data[start + 22 : stop]))
        elif opcode == Opcode.SCHEMA:
            out.append(Schema.read(ReadDataStream(io.BytesIO(data[start:stop]))))
        elif opcode == Opcode.CHANNEL:
            out.append(Channel.read(ReadDataStream(io.BytesIO(data[start:stop]))))
        pos = stop
    return out


def _decode_record(values: dict[str, str]) -> dict:
    out = {}
    for key, text in values.items():
        try:
            out[key] = from_jsonable(json.loads(text))
        except (json.JSONDecodeError, LogError):
            out[key] = text
    return out


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"opcode-0x{opcode:02x}"
