"""Reading a log: streaming, one chunk in memory at a time, damage named or salvaged.

Opening a :class:`LogReader` finds, without reading the messages:

* the channels and the statistics record from the summary section (its CRC checked when it
  has one), else from the ``ranger_est`` metadata record's channel map, else from the first
  chunk. A ranger_est topic with another schema (name, version, encodings) is an error naming
  it (:func:`~ranger_est.datasets.topics.channel_kind`);
* the ``ranger_est`` metadata record wherever it is: before the first chunk (this library's
  writer), through the summary's metadata index, or by seeking over the records' headers
  (another writer may put it after the data).

Reading walks the file with a :class:`~ranger_est.datasets.record_scan.RecordScanner`, so
memory is constant in the log length. A truncated or corrupt file raises a one-line
:class:`~ranger_est.errors.LogError` saying what and at which byte, unless the reader is opened
with ``salvage=True``, in which case damaged regions are skipped, every intact chunk is read and
:attr:`LogReader.salvage_report` counts what was lost (:mod:`.damage`).

Frames and truth are paired by log time (the robot clock ``t_ms``, in ns), not by sequence
number, which other writers may leave 0: the k-th frame logged at a time pairs with the k-th
truth record logged at that time.
"""

from __future__ import annotations

import io
import operator
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Message, Metadata, MetadataIndex, Schema, Statistics

from ..errors import LogError, ParameterError
from .codec import codec
from .damage import Damage, LossTally, SalvageReport
from .mcap_records import HEADER, KNOWN_OPCODES, MAGIC, MessageRecord, decode_record, opcode_name
from .metadata import METADATA_NAME, LogMetadata
from .pairing import TruthPairing
from .record_scan import DEFAULT_MAX_RECORD_BYTES, RecordScanner
from .schema import schema_name
from .topics import FRAMES_TOPIC, TRUTH_TOPIC, ChannelInfo, channel_kind, topic_kind

_FOOTER_LENGTH = 9 + 20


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


def checked_max_record_bytes(value) -> int:
    """``max_record_bytes`` as a positive int (numpy integers accepted), or ParameterError."""
    try:
        number = operator.index(value)
    except TypeError:
        raise ParameterError(f"max_record_bytes must be a positive integer, got {value!r}") from None
    if number < 1:
        raise ParameterError(f"max_record_bytes must be a positive integer, got {value!r}")
    return number


class LogReader:
    """Stream a log written by :class:`LogWriter` (or any MCAP file with these topics).

    Parameters
    ----------
    path : path-like
        The ``.mcap`` file.
    salvage : bool
        Skip damaged regions instead of raising, and count what was lost
        (:attr:`salvage_report`, complete once the messages have been read to the end).
    max_record_bytes : int
        Largest record, and largest chunk uncompressed size, the reader loads (default
        :data:`~ranger_est.datasets.record_scan.DEFAULT_MAX_RECORD_BYTES`, 16 MiB).

    Attributes
    ----------
    metadata : LogMetadata or None
        The ``ranger_est`` metadata record, if the log has one.
    records : dict
        Every metadata record met while reading messages, by name, values JSON-decoded
        (complete after a full pass, e.g. ``ranger_est.replay`` of a replay output).
    channels : dict[int, ChannelInfo]
        Channels known before reading the messages (from the summary, the metadata record's
        channel map, or the first chunk).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        salvage: bool = False,
        max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES,
    ) -> None:
        self.path = Path(path)
        self.salvage = salvage
        self.max_record_bytes = checked_max_record_bytes(max_record_bytes)
        try:
            self._size = self.path.stat().st_size
        except FileNotFoundError:
            raise LogError(f"{self.path}: no such file") from None
        if self.path.is_dir():
            raise LogError(f"{self.path}: is a directory, not a log")
        self._opening_damage: list[Damage] = []
        self._report = SalvageReport()
        self._statistics: Statistics | None = None
        self._summary_damaged = False
        self._metadata_index: list[MetadataIndex] = []
        self._schemas: dict[int, tuple[str, str]] = {}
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
            if self.metadata is None:
                self._find_metadata(f)
        version = self.metadata.schema_version if self.metadata is not None else 1
        for cid, topic in self._metadata_topics.items():
            if cid not in self.channels:
                kind = topic_kind(topic)
                name = schema_name(kind, version) if kind else ""
                self.channels[cid] = ChannelInfo(topic, kind, name, version if kind else None)
        self._report = SalvageReport(damaged=list(self._opening_damage))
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

    @property
    def salvage_report(self) -> SalvageReport:
        """What the last complete pass over the messages recovered and lost (each damage once)."""
        return self._report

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
        """Channels, schemas, statistics and the metadata index from the summary section."""
        footer_pos = self._size - len(MAGIC) - _FOOTER_LENGTH
        if footer_pos < len(MAGIC):
            return
        f.seek(footer_pos)
        tail = f.read(_FOOTER_LENGTH + len(MAGIC))
        if tail[-len(MAGIC):] != MAGIC or tail[0] != Opcode.FOOTER:
            return
        summary_start, _, summary_crc = struct.unpack_from("<QQI", tail, 9)
        if summary_start == 0 or not (len(MAGIC) <= summary_start <= footer_pos):
            return
        if summary_crc and self._summary_crc(f, summary_start, footer_pos, tail) != summary_crc:
            self._summary_failed(summary_start, footer_pos - summary_start,
                                 "summary section fails its CRC check", "(CRC mismatch)")
            return
        pos = summary_start
        try:
            while pos + 9 <= footer_pos:
                f.seek(pos)
                opcode, length = HEADER.unpack(f.read(9))
                if pos + 9 + length > footer_pos:
                    raise ValueError("a record runs past the summary section")
                if length > self.max_record_bytes:
                    if not self.salvage:
                        raise LogError(
                            f"{self.path}: the {opcode_name(opcode)} record at byte {pos} declares {length} "
                            f"bytes, more than the limit of {self.max_record_bytes} (raise it with "
                            "--max-record-bytes, max_record_bytes=)"
                        )
                    raise ValueError("a summary record over the size limit")
                if opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.STATISTICS, Opcode.METADATA_INDEX):
                    stream = ReadDataStream(io.BytesIO(f.read(length)))
                    if opcode == Opcode.SCHEMA:
                        self._add_schema(Schema.read(stream))
                    elif opcode == Opcode.CHANNEL:
                        self._add_channel(Channel.read(stream))
                    elif opcode == Opcode.STATISTICS:
                        self._statistics = Statistics.read(stream)
                    else:
                        self._metadata_index.append(MetadataIndex.read(stream))
                pos += 9 + length
        except (ValueError, McapError, struct.error, UnicodeDecodeError) as exc:
            if isinstance(exc, LogError):
                raise
            self._summary_failed(pos, footer_pos - pos, "unreadable summary section record",
                                 f": the record at byte {pos} is unreadable")
            self._statistics = None

    def _summary_crc(self, f, start: int, footer_pos: int, tail: bytes) -> int:
        """CRC of the summary section and the footer's fields before the CRC, read in blocks."""
        crc, pos = 0, start
        f.seek(start)
        while pos < footer_pos:
            block = f.read(min(1 << 20, footer_pos - pos))
            crc = zlib.crc32(block, crc)
            pos += len(block)
        return zlib.crc32(tail[: 9 + 16], crc)

    def _summary_failed(self, pos: int, length: int, reason: str, detail: str) -> None:
        if not self.salvage:
            raise LogError(
                f"{self.path}: corrupt summary section {detail.lstrip(': ')} at byte {pos}; "
                "use --salvage to read the data anyway"
            )
        self._summary_damaged = True
        self._opening_damage.append(Damage(pos, length, reason, "other"))

    def _read_leading_records(self, f) -> None:
        """The metadata record before the first chunk (where this library writes it)."""
        pos = len(MAGIC)
        while pos + 9 <= self._size:
            f.seek(pos)
            opcode, length = HEADER.unpack(f.read(9))
            if opcode == Opcode.CHUNK or opcode not in KNOWN_OPCODES or pos + 9 + length > self._size:
                break
            if opcode == Opcode.METADATA:
                self._parse_metadata(f, pos, length)
            pos += 9 + length

    def _find_metadata(self, f) -> None:
        """The ``ranger_est`` metadata record elsewhere: the summary's index, else a skim.

        The skim seeks from record header to record header (chunks are not read) and stops at
        the footer or at the first header that cannot be a record.
        """
        for entry in self._metadata_index:
            if entry.name == METADATA_NAME and len(MAGIC) <= entry.offset <= self._size - 9:
                f.seek(entry.offset)
                opcode, length = HEADER.unpack(f.read(9))
                if opcode == Opcode.METADATA and entry.offset + 9 + length <= self._size:
                    self._parse_metadata(f, entry.offset, length)
                    return
        pos = len(MAGIC)
        while self.metadata is None and pos + 9 <= self._size:
            f.seek(pos)
            opcode, length = HEADER.unpack(f.read(9))
            if opcode not in KNOWN_OPCODES or opcode == Opcode.FOOTER or pos + 9 + length > self._size:
                return
            if opcode == Opcode.METADATA:
                self._parse_metadata(f, pos, length)
            pos += 9 + length

    def _parse_metadata(self, f, pos: int, length: int) -> None:
        if length > self.max_record_bytes:
            if not self.salvage:
                raise LogError(
                    f"{self.path}: the metadata record at byte {pos} declares {length} bytes, more "
                    f"than the limit of {self.max_record_bytes} (raise it with --max-record-bytes, max_record_bytes=)"
                )
            return
        f.seek(pos + 9)
        try:
            record = Metadata.read(ReadDataStream(io.BytesIO(f.read(length))))
        except (McapError, struct.error, UnicodeDecodeError):
            if not self.salvage:
                raise LogError(f"{self.path}: the metadata record at byte {pos} is corrupt") from None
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
        self._schemas[schema.id] = (schema.name, schema.encoding)

    def _add_channel(self, channel: Channel) -> None:
        name, encoding = self._schemas.get(channel.schema_id, ("", ""))
        try:
            kind, version = channel_kind(channel.topic, name, encoding, channel.message_encoding)
        except ValueError as exc:
            raise LogError(f"{self.path}: {exc}") from None
        self.channels[channel.id] = ChannelInfo(channel.topic, kind, name, version)

    # ------------------------------------------------------------------ messages
    def _iter_messages(self, stop_after_first_chunk: bool = False) -> Iterator[tuple[ChannelInfo, Message, int]]:
        """(channel, message, offset of its chunk) for every readable message, in file order.

        A pass to the end replaces :attr:`salvage_report` with its own.
        """
        report = SalvageReport(damaged=list(self._opening_damage))
        scanner = RecordScanner(self.path, self._size, salvage=self.salvage, report=report,
                                max_record_bytes=self.max_record_bytes)
        tally = LossTally({cid for cid, c in self.channels.items() if c.topic == FRAMES_TOPIC})
        count = tally.add if self.salvage else None  # the loss only matters to a salvage
        channels = self.channels
        with open(self.path, "rb") as f:
            for pos, opcode, payload in scanner.walk(f):
                if opcode == Opcode.CHUNK:
                    inner, header, compressed = payload
                    n_messages = 0
                    for rec in inner:
                        if type(rec) is MessageRecord:
                            n_messages += 1
                            channel = channels.get(rec.channel_id) or self._channel_of(rec, pos)
                            if count is not None:
                                count(rec)
                            if channel is not None:
                                yield channel, rec, pos
                        elif isinstance(rec, Schema):
                            self._add_schema(rec)
                        elif isinstance(rec, Channel):
                            self._add_channel(rec)
                            if rec.topic == FRAMES_TOPIC:
                                tally.frame_channels.add(rec.id)
                    tally.intact_chunk(pos, header.uncompressed_size, compressed, n_messages)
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
                        channel_record = Channel.read(stream)
                        self._add_channel(channel_record)
                        if channel_record.topic == FRAMES_TOPIC:
                            tally.frame_channels.add(channel_record.id)
                    elif opcode == Opcode.STATISTICS and self._statistics is None and not self._summary_damaged:
                        self._statistics = Statistics.read(stream)
                    elif opcode == Opcode.METADATA:
                        record = Metadata.read(stream)
                        self.records[record.name] = decode_record(record.metadata)
                except (McapError, struct.error, UnicodeDecodeError) as exc:
                    if not self.salvage:
                        raise LogError(
                            f"{self.path}: corrupt: the {opcode_name(opcode)} record at byte {pos} "
                            f"is unreadable ({type(exc).__name__})"
                        ) from None
                    report.damaged.append(
                        Damage(pos, 9 + len(payload), f"unreadable {opcode_name(opcode)} record", "other")
                    )
        meta = self.metadata
        tally.finish(
            report,
            {cid: c.topic for cid, c in self.channels.items()},
            self._statistics,
            tick_period_ms=meta.tick_period_ms if meta else None,
            seconds=meta.seconds if meta else None,
        )
        self._report = report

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

        A frame pairs with the first unpaired truth message logged at the same log time (see
        the module docs). A frame is emitted once it is paired or a later frame is (its truth
        is then lost to damage: ``truth_ok`` False); a truth message whose frame was lost is
        dropped once a later one pairs.
        """
        try:
            block_size = operator.index(block_size)
        except TypeError:
            raise ParameterError(f"block_size must be a positive integer, got {block_size!r}") from None
        if block_size < 1:
            raise ParameterError(f"block_size must be a positive integer, got {block_size!r}")
        self.require(FRAMES_TOPIC)
        if not self.has_truth:
            yield from self._frame_blocks(block_size)
            return
        pairing = TruthPairing()
        last_pos = 0
        for channel, message, pos in self._iter_messages():
            topic = channel.topic
            if topic == FRAMES_TOPIC:
                pairing.frame(message.log_time, message.data)
                last_pos = pos
            elif topic == TRUTH_TOPIC:
                pairing.truth(message.log_time, message.data)
            else:
                continue
            while pairing.ready >= block_size:
                yield self._block(*pairing.take(block_size), self._where(last_pos))
        if not self.salvage and pairing.frames and pairing.truth_messages and not pairing.paired:
            raise LogError(
                f"{self.path}: no {TRUTH_TOPIC} message is logged at the log time of a frame "
                "(frames and truth pair by log time, t_ms in ns)"
            )
        while pairing.frames:
            yield self._block(*pairing.take(block_size), self._where(last_pos))

    def _where(self, pos: int) -> str:
        """Where a block comes from, for error messages: the chunk of its last frame."""
        return f"{self.path}: {FRAMES_TOPIC} in the chunk at byte {pos}"

    def _frame_blocks(self, block_size: int) -> Iterator[TickBlock]:
        frames: list[bytes] = []
        last_pos = 0
        for channel, message, pos in self._iter_messages():
            if channel.topic == FRAMES_TOPIC:
                frames.append(message.data)
                last_pos = pos
                if len(frames) == block_size:
                    yield TickBlock(codec("frame").decode(frames, self._where(last_pos)), None, None)
                    frames = []
        if frames:
            yield TickBlock(codec("frame").decode(frames, self._where(last_pos)), None, None)

    def _block(self, payloads: list[bytes], truth: list[bytes | None], where: str) -> TickBlock:
        decoded = codec("frame").decode(payloads, where)
        ok = np.array([t is not None for t in truth], dtype=bool)
        truth_codec = codec("truth")
        rows = np.zeros(len(truth), dtype=truth_codec.dtype)
        for name in truth_codec.float_names:
            rows[name] = np.nan
        if ok.any():
            matched = [t for t in truth if t is not None]
            rows[ok] = truth_codec.decode(matched, where.replace(FRAMES_TOPIC, TRUTH_TOPIC))
        return TickBlock(decoded, rows, ok)

    def read_topic(self, topic: str) -> np.ndarray:
        """Every message of one topic decoded into a structured array (whole topic in memory)."""
        self.require(topic)
        kind = self.topics[topic].kind
        if kind is None:
            raise LogError(f"{self.path}: {topic} is not a ranger_est topic")
        payloads = [m.data for c, m, _ in self._iter_messages() if c.topic == topic]
        return codec(kind).decode(payloads, f"{self.path}: {topic}")
