"""MCAP record layout: the magic, record headers, and the records inside a decompressed chunk.

A record is ``opcode (uint8) | length (uint64, little-endian) | body`` (MCAP specification,
"Records"). A chunk's body starts with ``message_start_time, message_end_time,
uncompressed_size (uint64), uncompressed_crc (uint32)``, then the compression name and the
compressed records.
"""

from __future__ import annotations

import io
import json
import struct
from typing import NamedTuple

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
    stream reads, which dominate the cost of reading small JSON messages.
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
            channel_id, sequence, log_time, _ = unpack_message(data, start)
            out.append(MessageRecord(channel_id, sequence, log_time, data[start + 22 : stop]))
        elif opcode == Opcode.SCHEMA:
            out.append(Schema.read(ReadDataStream(io.BytesIO(data[start:stop]))))
        elif opcode == Opcode.CHANNEL:
            out.append(Channel.read(ReadDataStream(io.BytesIO(data[start:stop]))))
        pos = stop
    return out


def decode_record(values: dict[str, str]) -> dict:
    """A metadata record's values JSON-decoded (a value that is not JSON stays text)."""
    out = {}
    for key, text in values.items():
        try:
            out[key] = from_jsonable(json.loads(text))
        except (json.JSONDecodeError, LogError):
            out[key] = text
    return out


def opcode_name(opcode: int) -> str:
    """``"chunk"``, ``"metadata index"``, ... or ``"opcode-0xNN"`` for an unknown opcode."""
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"opcode-0x{opcode:02x}"
