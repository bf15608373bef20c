"""MCAP record layout: the magic, record headers, chunks and the records inside them.

A record is ``opcode (uint8) | length (uint64, little-endian) | body`` (MCAP specification,
"Records"). A chunk's body is ``message_start_time, message_end_time, uncompressed_size
(uint64), uncompressed_crc (uint32), compression (uint32-prefixed string), records length
(uint64), records``; an ``uncompressed_crc`` of 0 means no CRC was computed (specification,
"Chunk"), so the chunk is read without a check. A chunk holds only schema, channel and message
records.

Decompression is bounded by the chunk's declared ``uncompressed_size`` (itself bounded by the
reader's ``max_record_bytes``): a compressed stream that inflates past it is corrupt, and never
allocates more than the declared size. (``zstandard.decompress`` would trust the size in the
zstd frame header instead, and ``lz4.frame.decompress`` has no bound at all.)
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from typing import NamedTuple

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Schema

from ..errors import LogError
from .metadata import from_jsonable

MAGIC = b"\x89MCAP0\r\n"
HEADER = struct.Struct("<BQ")
CHUNK_HEAD = struct.Struct("<QQQI")
#: Opcodes the MCAP specification defines (0x01-0x0F); 0x80-0xFF are private records.
KNOWN_OPCODES = set(range(0x01, 0x10))
MIN_CHUNK_BODY = 8 + 8 + 8 + 4 + 4 + 8
#: Compressions a chunk may use (specification, "Well-known compression formats"); "" is none.
COMPRESSIONS = ("", "zstd", "lz4")
#: Records a chunk may hold.
CHUNK_OPCODES = (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE)


class ChunkHeader(NamedTuple):
    """The fixed fields of a chunk record's body, and where its records start in the body."""

    message_start_time: int
    message_end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    records_start: int
    records_length: int


def parse_chunk_header(body: bytes) -> ChunkHeader:
    """The header of a chunk record's ``body``; ``ValueError`` saying what is inconsistent."""
    if len(body) < MIN_CHUNK_BODY:
        raise ValueError(f"its body of {len(body)} bytes is shorter than a chunk header")
    start, end, size, crc = CHUNK_HEAD.unpack_from(body, 0)
    (name_length,) = struct.unpack_from("<I", body, CHUNK_HEAD.size)
    name_start = CHUNK_HEAD.size + 4
    if name_length > 64 or name_start + name_length + 8 > len(body):
        raise ValueError(f"its compression name declares {name_length} bytes")
    try:
        compression = body[name_start : name_start + name_length].decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError("its compression name is not UTF-8") from None
    if compression not in COMPRESSIONS:
        raise ValueError(f"its compression {compression!r} is not supported (none, zstd, lz4)")
    (records_length,) = struct.unpack_from("<Q", body, name_start + name_length)
    records_start = name_start + name_length + 8
    if records_start + records_length != len(body):
        raise ValueError(
            f"its records declare {records_length} bytes but the record holds "
            f"{len(body) - records_start}"
        )
    return ChunkHeader(start, end, size, crc, compression, records_start, records_length)


def chunk_data(body: bytes, header: ChunkHeader) -> bytes:
    """The decompressed records of a chunk, CRC-checked when it has a CRC.

    Raises ``ValueError`` when the data does not decompress to exactly the declared size or
    fails its CRC; the message is a predicate ("fails its CRC check (stored 0x..., computed
    0x...)") to follow "chunk at byte N".
    """
    size = header.uncompressed_size
    records = memoryview(body)[header.records_start :]
    if header.compression == "":
        data = bytes(records)
    elif header.compression == "zstd":
        try:
            reader = zstandard.ZstdDecompressor().stream_reader(records, read_across_frames=True)
            parts, have = [], 0
            while have <= size:  # one byte more than declared tells a stream that inflates past it
                part = reader.read(size + 1 - have)
                if not part:
                    break
                parts.append(part)
                have += len(part)
            data = parts[0] if len(parts) == 1 else b"".join(parts)
        except zstandard.ZstdError as exc:
            raise ValueError(f"cannot be decompressed (zstd: {exc})") from None
    else:
        try:
            data = lz4.frame.LZ4FrameDecompressor().decompress(bytes(records), max_length=size + 1)
        except RuntimeError as exc:
            raise ValueError(f"cannot be decompressed (lz4: {exc})") from None
    if len(data) != size:
        more = "more" if len(data) > size else f"{len(data)}"
        raise ValueError(f"decompresses to {more} bytes, not the {size} it declares")
    if header.uncompressed_crc:
        crc = zlib.crc32(data)
        if crc != header.uncompressed_crc:
            raise ValueError(
                f"fails its CRC check (stored 0x{header.uncompressed_crc:08x}, computed 0x{crc:08x})"
            )
    return data


class MessageRecord(NamedTuple):
    """A message record split out of a chunk (the fields ``replay`` and ``info`` use)."""

    channel_id: int
    sequence: int
    log_time: int
    data: bytes


_MESSAGE_HEAD = struct.Struct("<HIQQ")


def split_records(data: bytes) -> list:
    """Schema, channel and message records of a decompressed chunk, in order.

    Message records are split with ``struct.unpack_from`` rather than ``mcap``'s per-field
    stream reads, which dominate the cost of reading small JSON messages. Raises
    ``ValueError``, ``struct.error``, ``McapError`` or ``UnicodeDecodeError`` on a malformed
    record, or a record a chunk may not hold.
    """
    out = []
    pos, end = 0, len(data)
    unpack_header, unpack_message = HEADER.unpack_from, _MESSAGE_HEAD.unpack_from
    while pos < end:
        opcode, length = unpack_header(data, pos)
        start, stop = pos + 9, pos + 9 + length
        if stop > end:
            raise ValueError(f"a record at offset {pos} of the chunk runs past its end")
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE_HEAD.size:
                raise ValueError(f"the message record at offset {pos} of the chunk is too short")
            channel_id, sequence, log_time, _ = unpack_message(data, start)
            out.append(MessageRecord(channel_id, sequence, log_time, data[start + 22 : stop]))
        elif opcode == Opcode.SCHEMA:
            out.append(Schema.read(ReadDataStream(io.BytesIO(data[start:stop]))))
        elif opcode == Opcode.CHANNEL:
            out.append(Channel.read(ReadDataStream(io.BytesIO(data[start:stop]))))
        else:
            raise ValueError(f"a chunk may not hold the {opcode_name(opcode)} record at offset {pos}")
        pos = stop
    return out


def decode_record(values: dict[str, str]) -> dict:
    """A metadata record's values JSON-decoded (a value that is not JSON stays text)."""
    out = {}
    for key, text in values.items():
        try:
            out[key] = from_jsonable(json.loads(text))
        except (json.JSONDecodeError, RecursionError, LogError):
            out[key] = text
    return out


def opcode_name(opcode: int) -> str:
    """``"chunk"``, ``"metadata index"``, ... or ``"opcode-0xNN"`` for an unknown opcode."""
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"opcode-0x{opcode:02x}"
