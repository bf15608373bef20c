"""What a salvaging read found damaged, and how many messages and ticks it lost.

Counting the loss (:meth:`LossTally.finish`), best source first:

1. the file's statistics record, when the summary survived: per channel, written minus
   recovered (exact);
2. gaps in a channel's sequence count, for damage before the last intact chunk (exact; only for
   channels whose writer counts sequences — all zero means not counted);
3. the frames' timestamps: a step of ``d`` between consecutive recovered frames, more than 1.5
   tick periods, stands for ``round(d / period) - 1`` lost ticks (the period from the metadata's
   ``tick_period_ms``, else the most common step);
4. for a damaged tail (a truncated file has lost its summary): the ticks from the last recovered
   frame to the log's end — ``seconds`` after its first tick according to the ``ranger_est``
   metadata, else the end time of the last damaged chunk whose header is readable (a lower
   bound) — and for the other channels, the recovered messages per tick times those ticks.

Counts from 3 and 4 are flagged ``lost_exact: false``: a log that really paused, or ended early
(a fall in ``balance-closed-loop``), is counted as if those ticks were lost.
"""

from __future__ import annotations

from collections import Counter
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
    message_end_time : int or None
        Declared log time of the chunk's last message, ns, when its header was readable.
    """

    offset: int
    length: int
    reason: str
    kind: str = "data"
    uncompressed_size: int | None = None
    message_end_time: int | None = None


@dataclass
class SalvageReport:
    """What a salvaging read recovered and lost.

    Attributes
    ----------
    messages_recovered : int
        Messages read from intact chunks.
    messages_lost : int or None
        Messages in damaged regions (module docs for how they are counted); None when nothing
        intact is left to estimate from.
    lost_exact : bool
        Whether ``messages_lost`` and ``frames_lost`` are counts rather than estimates.
    damaged : list of Damage
        The damaged regions, in file order, each once.
    truncated : bool
        The file ends before its footer.
    lost_by_topic : dict
        Lost messages per topic (exact counts only).
    frames_recovered : int
        ``/ranger/frames`` messages (ticks) read.
    frames_lost : int or None
        Ticks lost (module docs); None when the log has no frames or nothing to count from.
    """

    messages_recovered: int = 0
    messages_lost: int | None = 0
    lost_exact: bool = True
    damaged: list[Damage] = field(default_factory=list)
    truncated: bool = False
    lost_by_topic: dict[str, int] = field(default_factory=dict)
    frames_recovered: int = 0
    frames_lost: int | None = None

    def as_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "messages_recovered": self.messages_recovered,
            "messages_lost": self.messages_lost,
            "lost_exact": self.lost_exact,
            "frames_recovered": self.frames_recovered,
            "frames_lost": self.frames_lost,
            "truncated": self.truncated,
            "lost_by_topic": dict(self.lost_by_topic),
            "damaged": [
                {"offset": d.offset, "length": d.length, "reason": d.reason, "kind": d.kind}
                for d in self.damaged
            ],
        }


class LossTally:
    """Counts messages per channel while reading, to measure what a salvage lost.

    Parameters
    ----------
    frame_channels : set of int
        Channel ids of ``/ranger/frames`` (whose log times are the ticks' ``t_ms``).
    """

    def __init__(self, frame_channels: set[int]) -> None:
        self.frame_channels = frame_channels
        self.count: dict[int, int] = {}
        self.next_seq: dict[int, int] = {}
        self.gaps: dict[int, int] = {}
        self.counted: set[int] = set()  # channels with a nonzero sequence number
        self.intact_uncompressed = 0
        self.intact_compressed = 0
        self.intact_messages = 0
        self.last_intact = -1
        self.first_frame_ns: int | None = None
        self.last_frame_ns: int | None = None
        self.steps: Counter[int] = Counter()  # positive steps between consecutive frames, ns

    def add(self, message: MessageRecord) -> None:
        """Count one message read."""
        cid = message.channel_id
        self.count[cid] = self.count.get(cid, 0) + 1
        if message.sequence:
            self.counted.add(cid)
        expected = self.next_seq.get(cid, 0)
        if message.sequence > expected:
            self.gaps[cid] = self.gaps.get(cid, 0) + message.sequence - expected
        self.next_seq[cid] = max(expected, message.sequence + 1)
        if cid in self.frame_channels:
            t = message.log_time
            if self.last_frame_ns is None:
                self.first_frame_ns = t
            elif t > self.last_frame_ns:
                self.steps[t - self.last_frame_ns] += 1
            self.last_frame_ns = t

    def intact_chunk(self, pos: int, uncompressed: int, compressed: int, n_messages: int) -> None:
        """Count one chunk read whole (its offset, sizes and messages)."""
        self.intact_uncompressed += uncompressed
        self.intact_compressed += compressed
        self.intact_messages += n_messages
        self.last_intact = pos

    def finish(
        self,
        report: SalvageReport,
        topics: dict[int, str],
        statistics: Statistics | None,
        *,
        tick_period_ms: float | None = None,
        seconds: float | None = None,
    ) -> None:
        """Fill the salvage report (module docs).

        Parameters
        ----------
        report : SalvageReport
            Filled in place.
        topics : dict
            Channel id -> topic.
        statistics : Statistics or None
            The file's statistics record, if it survived.
        tick_period_ms, seconds : float or None
            The ``ranger_est`` metadata's tick period and log duration, if recorded.
        """
        frames = self.frame_channels
        report.messages_recovered = sum(self.count.values())
        report.frames_recovered = sum(self.count.get(c, 0) for c in frames)
        if statistics is not None:
            lost = {
                cid: n - self.count.get(cid, 0)
                for cid, n in statistics.channel_message_counts.items()
                if n > self.count.get(cid, 0)
            }
            report.lost_by_topic = {topics.get(c, str(c)): n for c, n in lost.items()}
            report.messages_lost = sum(lost.values())
            report.frames_lost = sum(lost.get(c, 0) for c in frames) if frames else None
            report.lost_exact = True
            return
        lost = {cid: n for cid, n in self.gaps.items() if n}
        # Damage after the last intact chunk hides lost messages if it may hold chunks: a chunk,
        # unknown bytes, or anything at all when the file is cut short (its tail is gone).
        tail = [d for d in report.damaged
                if d.offset > self.last_intact and (d.kind != "other" or report.truncated)]
        exact = not tail
        period_ns = self._period_ns(tick_period_ms)
        frames_lost = None
        if frames:
            if frames & self.counted:
                frames_lost = sum(lost.get(c, 0) for c in frames)
            else:
                frames_lost = self._timestamp_gaps(period_ns)
                exact = exact and frames_lost == 0
        report.messages_lost = sum(lost.values())
        if tail:
            tail_ticks = self._tail_ticks(tail, period_ns, seconds)
            if frames and tail_ticks is not None and report.frames_recovered:
                frames_lost = (frames_lost or 0) + tail_ticks
                report.messages_lost += round(tail_ticks * report.messages_recovered / report.frames_recovered)
            elif self.intact_messages:
                report.messages_lost += self._tail_by_size(tail)
            else:
                report.messages_lost = None
        report.lost_by_topic = {topics.get(c, str(c)): n for c, n in lost.items()} if exact else {}
        report.frames_lost = frames_lost
        report.lost_exact = exact

    def _period_ns(self, tick_period_ms: float | None) -> float | None:
        if tick_period_ms is not None and tick_period_ms > 0:
            return tick_period_ms * 1e6
        if self.steps:
            return float(self.steps.most_common(1)[0][0])
        return None

    def _timestamp_gaps(self, period_ns: float | None) -> int:
        if period_ns is None:
            return 0
        return sum(
            (round(step / period_ns) - 1) * n for step, n in self.steps.items() if step > 1.5 * period_ns
        )

    def _tail_ticks(self, tail: list, period_ns: float | None, seconds: float | None) -> int | None:
        """Ticks after the last recovered frame, to the log's end (module docs)."""
        if period_ns is None or self.last_frame_ns is None:
            return None
        if seconds is not None:
            end = self.first_frame_ns + round(seconds * 1e9)
        else:
            ends = [d.message_end_time for d in tail if d.message_end_time is not None]
            if not ends:
                return None
            end = max(ends)
        return max(0, round((end - self.last_frame_ns) / period_ns))

    def _tail_by_size(self, tail: list) -> int:
        """Messages in damaged chunks after the last intact one, at the intact chunks' density."""
        total = 0
        for d in tail:
            if d.kind == "other":
                continue  # an index or summary record: no messages
            if d.kind == "chunk" and d.uncompressed_size:
                total += round(d.uncompressed_size * self.intact_messages / max(self.intact_uncompressed, 1))
            else:
                total += round(d.length * self.intact_messages / max(self.intact_compressed, 1))
        return total
