"""Walking an MCAP file record by record: checked chunks, damage found, re-synchronization.

:class:`RecordScanner` yields each record the reader uses (chunks, unchunked schema, channel and
message records, statistics, metadata, the footer) in file order and seeks over the others
(attachments, indexes). Damage — a truncated file, a chunk that fails its CRC or does not
decompress to its declared size, an unknown opcode, a length past the end — raises a one-line
:class:`~ranger_est.errors.LogError` saying what and at which byte, or with ``salvage`` is
appended to a :class:`~ranger_est.datasets.damage.SalvageReport` and skipped: reading resumes
behind a damaged chunk whose length is intact, otherwise at the next intact chunk.

Limits that keep a small file from exhausting memory or time:

* a record the reader loads may declare at most ``max_record_bytes`` (default
  :data:`DEFAULT_MAX_RECORD_BYTES`), and so may a chunk's uncompressed size; decompression never
  allocates more than the declared size. A larger record is an error naming the limit (with
  ``salvage``, damage that is skipped).
* Re-synchronization (``salvage`` only) finds candidate chunk starts with one linear regular
  expression scan of the file (the opcode, a length under 4 GiB, a known compression name and
  the start of its compressed stream), checks their header arithmetic and the record that
  follows them in memory, and decompresses only the candidates that pass, within a budget of
  :data:`RESYNC_BUDGET_FACTOR` times the file size in total; a file that exhausts it (only a
  crafted one does) has the rest reported as damage.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterator
from pathlib import Path

from mcap.exceptions import McapError
from mcap.opcode import Opcode

from ..errors import LogError
from .damage import Damage, SalvageReport
from .mcap_records import (
    CHUNK_HEAD,
    HEADER,
    KNOWN_OPCODES,
    MAGIC,
    MIN_CHUNK_BODY,
    chunk_data,
    opcode_name,
    parse_chunk_header,
    split_records,
)

#: Largest record a reader loads, and largest chunk uncompressed size, bytes (16 MiB): 256 of
#: this library's 64 KiB chunks, 16 of the ``mcap`` writer's default 1 MiB chunks, room for a
#: large camera frame in another tool's log. Raise it with ``max_record_bytes`` /
#: ``--max-record-bytes``.
DEFAULT_MAX_RECORD_BYTES = 16 * 1024 * 1024

#: Re-synchronization decompresses candidate chunks worth at most this many times the file size.
RESYNC_BUDGET_FACTOR = 4

#: Records whose bodies the reader loads (all others are skipped by their length).
LOADED_OPCODES = frozenset(
    (Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.STATISTICS,
     Opcode.METADATA, Opcode.FOOTER)
)

# A chunk start: opcode, length < 4 GiB, the 28 bytes of times/size/CRC, then a compression name
# with the first bytes of its stream: none (a schema, channel or message record), lz4 (frame
# magic 0x184D2204) or zstd (frame magic 0xFD2FB528).
_CANDIDATE = re.compile(
    rb"\x06(?=.{4}\x00{4}.{28}(?:\x00{4}.{8}[\x03\x04\x05]|\x03\x00{3}lz4.{8}\x04\x22\x4d\x18"
    rb"|\x04\x00{3}zstd.{8}\x28\xb5\x2f\xfd))",
    re.DOTALL,
)
_SCAN_BLOCK = 1 << 20
_LOOKAHEAD = 9 + CHUNK_HEAD.size + 4 + 4 + 8


class Corrupt(Exception):
    """A record that cannot be read (converted to LogError or Damage).

    ``over_limit`` marks a record refused for its size rather than found damaged.
    """

    def __init__(self, offset: int, reason: str, skip_to: int | None = None, over_limit: bool = False):
        super().__init__(reason)
        self.offset = offset
        self.reason = reason
        self.skip_to = skip_to
        self.over_limit = over_limit


class RecordScanner:
    """Record walker of one file, for one pass.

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
    max_record_bytes : int
        Largest record body, and largest chunk uncompressed size, to load.
    """

    def __init__(
        self, path: Path, size: int, *, salvage: bool, report: SalvageReport, max_record_bytes: int
    ) -> None:
        self.path = path
        self.size = size
        self.salvage = salvage
        self.report = report
        self.max_record_bytes = max_record_bytes
        self._budget = RESYNC_BUDGET_FACTOR * size
        self._budget_spent = False

    def walk(self, f) -> Iterator[tuple[int, int, object]]:
        """(offset, opcode, payload) of each loaded record in file order, up to the footer.

        A chunk's payload is ``(inner records, header, record length)`` after its checks; any
        other record's payload is its body.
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
                pos = self._past_end(f, pos, opcode, length)
                if pos is None:
                    return
                continue
            if opcode not in LOADED_OPCODES:
                pos = end
                continue
            if length > self.max_record_bytes:
                pos = self._damaged(f, self._over_limit(pos, opcode, "declares", length), after=end)
                continue
            body = f.read(length)
            if opcode == Opcode.CHUNK:
                try:
                    payload = self.chunk_records(pos, body)
                except Corrupt as damage:
                    pos = self._damaged(f, damage, after=end)
                    continue
                yield pos, opcode, payload + (9 + length,)
            else:
                yield pos, opcode, body
            if opcode == Opcode.FOOTER:
                f.seek(end)
                if f.read(len(MAGIC)) != MAGIC:
                    self._truncated(end, "the footer is not followed by the closing MCAP magic")
                return
            pos = end

    def chunk_records(self, pos: int, body: bytes) -> tuple[list, object]:
        """Check and decompress a chunk; its schema, channel and message records, and its header."""
        try:
            header = parse_chunk_header(body)
        except ValueError as exc:
            raise Corrupt(pos, f"chunk header at byte {pos} is unreadable ({exc})") from None
        if header.uncompressed_size > self.max_record_bytes:
            raise self._over_limit(pos, Opcode.CHUNK, "declares an uncompressed size of",
                                   header.uncompressed_size)
        try:
            data = chunk_data(body, header)
        except ValueError as exc:
            raise Corrupt(pos, f"chunk at byte {pos} {exc}") from None
        try:
            return split_records(data), header
        except (ValueError, struct.error, McapError, UnicodeDecodeError) as exc:
            raise Corrupt(pos, f"chunk at byte {pos} holds malformed records ({exc})") from None

    def _over_limit(self, pos: int, opcode: int, what: str, size: int) -> Corrupt:
        return Corrupt(
            pos,
            f"the {opcode_name(opcode)} record at byte {pos} {what} {size} bytes, more than the "
            f"limit of {self.max_record_bytes} (raise it with --max-record-bytes, max_record_bytes=)",
            over_limit=True,
        )

    # ------------------------------------------------------------------ damage
    def _past_end(self, f, pos: int, opcode: int, length: int) -> int | None:
        """A record declaring more bytes than the file holds: truncation, or a corrupt length.

        Without ``salvage`` a file that still ends with the MCAP magic has a corrupt length,
        any other is truncated (decided without a scan). With ``salvage`` reading resumes at
        the next intact chunk, if any.
        """
        inside = (f"inside a {opcode_name(opcode)} record that starts at byte {pos} and declares "
                  f"{length} bytes")
        if self.salvage:
            later = self._resync(f, pos + 1)
        else:
            f.seek(self.size - len(MAGIC))
            later = 0 if self.size >= 2 * len(MAGIC) and f.read(len(MAGIC)) == MAGIC else None
        if later is None:
            self._truncated(pos, f"the file ends at byte {self.size}, {inside}")
            return None
        return self._damaged(
            f,
            Corrupt(pos, f"the {opcode_name(opcode)} record at byte {pos} declares {length} bytes, "
                    f"past the end of the file ({self.size} bytes)", skip_to=later),
        )

    def _truncated(self, pos: int, reason: str) -> None:
        if not self.salvage:
            raise LogError(f"{self.path}: truncated: {reason} (use --salvage to recover the intact chunks)")
        self.report.truncated = True
        self._record(pos, self.size - pos, reason)

    def _record(self, pos: int, length: int, reason: str) -> None:
        if self._budget_spent:
            reason += (f" (re-synchronization stopped after checking candidate chunks worth "
                       f"{RESYNC_BUDGET_FACTOR} times the file size)")
        self.report.damaged.append(Damage(pos, length, reason, *self._classify(pos)))

    def _classify(self, pos: int) -> tuple[str, int | None, int | None]:
        """Damage kind of the record at ``pos``; its chunk's uncompressed size and end time, if readable."""
        with open(self.path, "rb") as f:
            f.seek(pos)
            head = f.read(9 + CHUNK_HEAD.size)
        if not head or (head[0] not in KNOWN_OPCODES and head[0] < 0x80):
            return "data", None, None
        if head[0] != Opcode.CHUNK:
            return ("other", None, None) if len(head) >= 9 else ("data", None, None)
        if len(head) < 9 + CHUNK_HEAD.size:
            return "data", None, None
        _, end_time, size, _ = CHUNK_HEAD.unpack_from(head, 9)
        return "chunk", size, end_time

    def _damaged(self, f, damage: Corrupt, after: int | None = None) -> int | None:
        """Record the damage (or raise) and return where reading resumes (None: nowhere).

        ``after`` is where the damaged record claims to end: reading resumes there when a
        plausible record starts there, otherwise at the next intact chunk.
        """
        if not self.salvage:
            if damage.over_limit:
                raise LogError(f"{self.path}: {damage.reason}")
            raise LogError(f"{self.path}: corrupt: {damage.reason} (use --salvage to recover the intact chunks)")
        resume = damage.skip_to
        if resume is None and after is not None and self._plausible_record(f, after):
            resume = after
        if resume is None:
            resume = self._resync(f, damage.offset + 1)
        end = resume if resume is not None else self.size
        self._record(damage.offset, end - damage.offset, damage.reason)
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
        pos = start
        while pos < self.size and not self._budget_spent:
            f.seek(pos)
            data = f.read(_SCAN_BLOCK + _LOOKAHEAD)
            for match in _CANDIDATE.finditer(data):
                i = match.start()
                if i >= _SCAN_BLOCK:
                    break
                if self._is_intact_chunk(f, pos + i, data, i):
                    return pos + i
                if self._budget_spent:
                    return None
            pos += _SCAN_BLOCK
        return None

    def _is_intact_chunk(self, f, pos: int, data: bytes, i: int) -> bool:
        """Whether a candidate found by the scan is an intact chunk: header arithmetic and the
        next record's header first (in memory, one seek), then the full check within budget."""
        (length,) = struct.unpack_from("<Q", data, i + 1)
        _, _, size, _ = CHUNK_HEAD.unpack_from(data, i + 9)
        (name_length,) = struct.unpack_from("<I", data, i + 9 + CHUNK_HEAD.size)
        (records_length,) = struct.unpack_from("<Q", data, i + 9 + CHUNK_HEAD.size + 4 + name_length)
        end = pos + 9 + length
        if (
            length < MIN_CHUNK_BODY
            or end > self.size
            or max(length, size) > self.max_record_bytes
            or CHUNK_HEAD.size + 4 + name_length + 8 + records_length != length
            or (name_length == 0 and records_length != size)
        ):
            return False
        f.seek(end)
        following = f.read(9)
        if len(following) == 9 and following[0] not in KNOWN_OPCODES:
            return False
        cost = length + size
        if cost > self._budget:
            self._budget_spent = True
            return False
        self._budget -= cost
        f.seek(pos + 9)
        try:
            self.chunk_records(pos, f.read(length))
        except Corrupt:
            return False
        return True
