"""What a salvaging read found damaged, and how many messages it lost."""

from __future__ import annotations

from dataclasses import dataclass, field

from mcap.records import Statistics

from .mcap_records import MessageRecord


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


class LossTally:
    """Counts messages per channel while reading, to measure what a salvage lost."""

    def __init__(self) -> None:
        self.count: dict[int, int] = {}
        self.next_seq: dict[int, int] = {}
        self.gaps: dict[int, int] = {}
        self.intact_uncompressed = 0
        self.intact_compressed = 0
        self.intact_messages = 0
        self.last_intact = -1

    def add(self, message: MessageRecord) -> None:
        """Count one message read."""
        cid = message.channel_id
        self.count[cid] = self.count.get(cid, 0) + 1
        expected = self.next_seq.get(cid, 0)
        if message.sequence > expected:
            self.gaps[cid] = self.gaps.get(cid, 0) + message.sequence - expected
        self.next_seq[cid] = max(expected, message.sequence + 1)

    def intact_chunk(self, pos: int, uncompressed: int, compressed: int, n_messages: int) -> None:
        """Count one chunk read whole (its offset, sizes and messages)."""
        self.intact_uncompressed += uncompressed
        self.intact_compressed += compressed
        self.intact_messages += n_messages
        self.last_intact = pos

    def finish(self, report: SalvageReport, topics: dict[int, str], statistics: Statistics | None) -> None:
        """Fill the salvage report.

        With the file's statistics record the loss is exact per channel. Without it, gaps in
        each channel's sequence count give the messages lost before the last intact chunk
        exactly; damaged chunks after it are estimated from their declared (or, when the
        header is gone, compressed) size at the intact chunks' bytes per message.
        """
        report.messages_recovered = sum(self.count.values())
        if statistics is not None:
            lost = {
                cid: n - self.count.get(cid, 0)
                for cid, n in statistics.channel_message_counts.items()
                if n > self.count.get(cid, 0)
            }
            tail = []
        else:
            lost = {cid: n for cid, n in self.gaps.items() if n}
            tail = [d for d in report.damaged if d.offset > self.last_intact and d.kind != "other"]
        report.lost_by_topic = {topics.get(c, str(c)): n for c, n in lost.items()}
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
