"""Reading a log: streaming, one chunk in memory at a time, damage named or salvaged.

:class:`LogReader` finds the channels (summary section, the ``ranger_est`` metadata record's
channel map, or the first chunk), then walks the file with a
:class:`~ranger_est.datasets.record_scan.RecordScanner`, so memory is constant in the log
length. Every chunk's CRC is checked; a truncated or corrupt file raises a one-line
:class:`~ranger_est.errors.LogError` saying what and at which byte, unless the reader is opened
with ``salvage=True``, in which case damaged regions are skipped, every intact chunk is read and
:attr:`LogReader.salvage_report` counts the messages lost.
"""

from __future__ import annotations

import io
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
from mcap.records import Channel, Message, Metadata, Schema, Statistics

from ..errors import LogError
from .codec import codec
from .damage import Damage, LossTally, SalvageReport
from .mcap_records import HEADER, KNOWN_OPCODES, MAGIC, MessageRecord, decode_record, opcode_name
from .metadata import METADATA_NAME, LogMetadata
from .record_scan import RecordScanner
from .schema import READABLE_VERSIONS, parse_schema_name, schema_name
from .topics import FRAMES_TOPIC, TRUTH_TOPIC, ChannelInfo, topic_kind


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
        self._scanner = RecordScanner(self.path, self._size, salvage, self.salvage_report)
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
                opcode, length = HEADER.unpack_from(summary, pos)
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
            opcode, length = HEADER.unpack(f.read(9))
            if opcode == Opcode.CHUNK or opcode not in KNOWN_OPCODES or pos + 9 + length > self._size:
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

    # ------------------------------------------------------------------ messages
    def _iter_messages(self, stop_after_first_chunk: bool = False) -> Iterator[tuple[ChannelInfo, Message, int]]:
        """(channel, message, offset of its chunk) for every readable message, in file order."""
        tally = LossTally()
        with open(self.path, "rb") as f:
            for pos, opcode, payload in self._scanner.walk(f):
                if opcode == Opcode.CHUNK:
                    inner, uncompressed, compressed = payload
                    n_messages = 0
                    for rec in inner:
                        if isinstance(rec, MessageRecord):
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
                        self.records[record.name] = decode_record(record.metadata)
                except (McapError, struct.error, UnicodeDecodeError) as exc:
                    if not self.salvage:
                        raise LogError(
                            f"{self.path}: corrupt: the {opcode_name(opcode)} record at byte {pos} "
                            f"is unreadable ({type(exc).__name__})"
                        ) from None
                    self.salvage_report.damaged.append(
                        Damage(pos, 9 + len(payload), f"unreadable {opcode_name(opcode)} record", "other")
                    )
        tally.finish(
            self.salvage_report, {cid: c.topic for cid, c in self.channels.items()}, self._statistics
        )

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
