"""Walking an MCAP file record by record: CRC-checked chunks, damage found, re-synchronization.

:class:`RecordScanner` yields each readable record in file order. Damage (a truncated file, a
chunk that fails its CRC, an unknown opcode, a length past the end) raises a one-line
:class:`~ranger_est.errors.LogError` saying what and at which byte, or with ``salvage`` is
appended to a :class:`~ranger_est.datasets.damage.SalvageReport` and skipped: reading resumes
behind a damaged chunk whose length is intact, otherwise at the next intact chunk.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Chunk
from mcap.stream_reader import CRCValidationError, get_chunk_data_stream

from ..errors import LogError
from .damage import Damage, SalvageReport
from .mcap_records import (
    CHUNK_HEAD,
    HEADER,
    KNOWN_OPCODES,
    MAGIC,
    MIN_CHUNK_BODY,
    opcode_name,
    split_records,
)


class Corrupt(Exception):
    """A record that cannot be read (converted to LogError or Damage)."""

    def __init__(self, offset: int, reason: str, skip_to: int | None = None):
        super().__init__(reason)
        self.offset = offset
        self.reason = reason
        self.skip_to = skip_to


class RecordScanner:
    """Record walker of one file.

    Parameters
    ----------
    path : Path
        The file (named in error messages).
    size : int
        Its size, bytes.
    salvage : bool
        Record damage in ``report`` and skip it instead of raising.
    report : SalvageReport
        Where damage is recorded.
    """

    def __init__(self, path: Path, size: int, salvage: bool, report: SalvageReport) -> None:
        self.path = path
        self.size = size
        self.salvage = salvage
        self.report = report

    def walk(self, f) -> Iterator[tuple[int, int, object]]:
        """(offset, opcode, payload) of each readable record in file order, up to the footer.

        A chunk's payload is ``(inner records, uncompressed size, record length)`` after its
        CRC check; any other record's payload is its body.
        """
        f.seek(0)
        pos: int | None = len(MAGIC)
        if f.read(len(MAGIC)) != MAGIC:
            pos = self._damaged(f, Corrupt(0, "the file does not start with the MCAP magic"))
        while pos is not None:
            f.seek(pos)
            head = f.read(9)
            if len(head) < 9:
                self._truncated(pos, f"the file ends at byte {self.size} without a footer")
                return
            opcode, length = HEADER.unpack(head)
            end = pos + 9 + length
            if opcode not in KNOWN_OPCODES and opcode < 0x80:
                pos = self._damaged(f, Corrupt(pos, f"unknown record opcode 0x{opcode:02x} at byte {pos}"))
                continue
            if end > self.size:
                later = self._resync(f, pos + 1)
                if later is None:
                    self._truncated(
                        pos,
                        f"the file ends at byte {self.size}, inside a {opcode_name(opcode)} "
                        f"record that starts at byte {pos} and declares {length} bytes",
                    )
                    return
                pos = self._damaged(
                    f,
                    Corrupt(pos, f"the {opcode_name(opcode)} record at byte {pos} declares "
                            f"{length} bytes, past the end of the file", skip_to=later),
                )
                continue
            body = f.read(length)
            if opcode == Opcode.CHUNK:
                try:
                    payload = (self.chunk_records(pos, body), CHUNK_HEAD.unpack_from(body, 0)[2], 9 + length)
                except Corrupt as damage:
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

    def chunk_records(self, pos: int, body: bytes) -> list:
        """Decompress and CRC-check a chunk; its schema, channel and message records.

        The chunk header and its decompression go through the ``mcap`` library
        (``get_chunk_data_stream``); the records inside are split by
        :func:`~ranger_est.datasets.mcap_records.split_records`.
        """
        try:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        except Exception as exc:  # EndOfFile, struct.error, bad UTF-8 in the compression name
            raise Corrupt(pos, f"chunk header at byte {pos} is unreadable ({type(exc).__name__})") from None
        if chunk.uncompressed_crc == 0:
            raise Corrupt(pos, f"chunk at byte {pos} has no CRC, so its integrity is unknown")
        try:
            stream, _ = get_chunk_data_stream(chunk, validate_crc=True)
        except CRCValidationError as exc:
            raise Corrupt(
                pos,
                f"chunk at byte {pos} fails its CRC check (stored 0x{exc.expected:08x}, "
                f"computed 0x{exc.actual:08x})",
            ) from None
        except Exception as exc:  # zstd/lz4 errors, unsupported compression
            raise Corrupt(
                pos, f"chunk at byte {pos} cannot be decompressed ({type(exc).__name__}: {exc})"
            ) from None
        try:
            return split_records(stream.read(chunk.uncompressed_size) if chunk.uncompressed_size else b"")
        except (ValueError, struct.error, McapError, UnicodeDecodeError) as exc:
            raise Corrupt(pos, f"chunk at byte {pos} holds malformed records ({exc})") from None

    # ------------------------------------------------------------------ damage
    def _truncated(self, pos: int, reason: str) -> None:
        if not self.salvage:
            raise LogError(f"{self.path}: truncated: {reason} (use --salvage to recover the intact chunks)")
        self.report.truncated = True
        self.report.damaged.append(Damage(pos, self.size - pos, reason, *self._classify(pos)))

    def _classify(self, pos: int) -> tuple[str, int | None]:
        """Damage kind of the record at ``pos`` and its chunk's uncompressed size, if readable."""
        with open(self.path, "rb") as f:
            f.seek(pos)
            head = f.read(9 + CHUNK_HEAD.size)
        if not head or (head[0] not in KNOWN_OPCODES and head[0] < 0x80):
            return "data", None
        if head[0] != Opcode.CHUNK:
            return ("other", None) if len(head) >= 9 else ("data", None)
        if len(head) < 9 + CHUNK_HEAD.size:
            return "data", None
        return "chunk", CHUNK_HEAD.unpack_from(head, 9)[2]

    def _damaged(self, f, damage: Corrupt, after: int | None = None) -> int | None:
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
        end = resume if resume is not None else self.size
        self.report.damaged.append(
            Damage(damage.offset, end - damage.offset, damage.reason, *self._classify(damage.offset))
        )
        return resume

    def _plausible_record(self, f, pos: int) -> bool:
        f.seek(pos)
        head = f.read(9)
        if len(head) < 9:
            return pos == self.size
        opcode, length = HEADER.unpack(head)
        return opcode in KNOWN_OPCODES and pos + 9 + length <= self.size

    def _resync(self, f, start: int) -> int | None:
        """Offset of the next intact chunk record at or after ``start`` (None if there is none)."""
        block = 1 << 20
        marker = bytes([Opcode.CHUNK])
        pos = start
        while pos < self.size:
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
        _, length = HEADER.unpack(head)
        if length < MIN_CHUNK_BODY or pos + 9 + length > self.size:
            return False
        try:
            self.chunk_records(pos, f.read(length))
        except Corrupt:
            return False
        return True
