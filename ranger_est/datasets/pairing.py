"""Pairing frames with their truth records by log time, streaming.

Both topics carry one message per tick logged at the tick's robot clock (``t_ms`` in ns), so
the k-th frame logged at a time pairs with the k-th truth record logged at that time. Sequence
numbers are not used: other writers may leave them 0 (the MCAP specification lets a publisher
leave them unset). Duplicate timestamps pair in file order.
"""

from __future__ import annotations

from collections import deque


class TruthPairing:
    """Frames waiting for their truth, and truth waiting for its frame, keyed by log time.

    ``ready`` frames at the front of the queue can be emitted: each is paired, or a later
    frame is. A truth message still unpaired when a later-arriving one pairs has lost its
    frame and is dropped, so memory stays bounded when both topics are logged tick by tick.
    """

    def __init__(self) -> None:
        self.frames: list[bytes] = []  # queued frames, oldest first
        self.frame_times: list[int] = []
        self.frame_truth: list[bytes | None] = []
        self.base = 0  # index of frames[0] among all frames
        # The newest frame while unpaired (index, log time): kept out of ``waiting_frames`` so
        # that a log written tick by tick (frame, then its truth) pairs without dict traffic.
        self.pending: tuple[int, int] | None = None
        self.waiting_frames: dict[int, deque[int]] = {}  # log time -> older unpaired frame indices
        self.waiting_truth: dict[int, deque[tuple[int, bytes]]] = {}  # log time -> (arrival, data)
        self.truth_order: deque[tuple[int, int]] = deque()  # (arrival, log time) of waiting truth
        self.truth_messages = 0
        self.paired = 0
        self.last_paired = -1  # index of the latest frame that got its truth

    @property
    def ready(self) -> int:
        """Frames at the front of the queue that can be emitted."""
        return self.last_paired + 1 - self.base

    def frame(self, log_time: int, data: bytes) -> None:
        """A frame message arrives (in file order)."""
        if self.pending is not None:
            index, t = self.pending
            self.waiting_frames.setdefault(t, deque()).append(index)
            self.pending = None
        index = self.base + len(self.frames)
        self.frames.append(data)
        self.frame_times.append(log_time)
        waiting = self.waiting_truth.get(log_time) if self.waiting_truth else None
        if waiting:
            arrival, truth = waiting.popleft()
            if not waiting:
                del self.waiting_truth[log_time]
            self.frame_truth.append(truth)
            self._paired(index, arrival)
        else:
            self.frame_truth.append(None)
            self.pending = (index, log_time)

    def truth(self, log_time: int, data: bytes) -> None:
        """A truth message arrives (in file order)."""
        arrival = self.truth_messages
        self.truth_messages += 1
        waiting = self.waiting_frames.get(log_time) if self.waiting_frames else None
        if waiting:  # the oldest unpaired frame at this time (older than the pending one)
            index = waiting.popleft()
            if not waiting:
                del self.waiting_frames[log_time]
        elif self.pending is not None and self.pending[1] == log_time:
            index = self.pending[0]
            self.pending = None
        else:
            self.waiting_truth.setdefault(log_time, deque()).append((arrival, data))
            self.truth_order.append((arrival, log_time))
            return
        self.frame_truth[index - self.base] = data
        self._paired(index, arrival)

    def _paired(self, index: int, arrival: int) -> None:
        self.paired += 1
        if index > self.last_paired:
            self.last_paired = index
        while self.truth_order and self.truth_order[0][0] < arrival:
            old_arrival, log_time = self.truth_order.popleft()
            waiting = self.waiting_truth.get(log_time)
            if waiting and waiting[0][0] == old_arrival:  # still unpaired: its frame was lost
                waiting.popleft()
                if not waiting:
                    del self.waiting_truth[log_time]

    def take(self, n: int) -> tuple[list[bytes], list[bytes | None]]:
        """The first ``n`` queued frames and their truth (None where lost), dequeued."""
        frames, times, truth = self.frames[:n], self.frame_times[:n], self.frame_truth[:n]
        del self.frames[:n], self.frame_times[:n], self.frame_truth[:n]
        stop = self.base + len(frames)
        if self.pending is not None and self.pending[0] < stop:
            self.pending = None
            truth_of_pending = len(frames) - 1  # the pending frame is the newest taken
        else:
            truth_of_pending = -1
        for offset, (log_time, t) in enumerate(zip(times, truth, strict=True)):
            if t is None and offset != truth_of_pending:  # the oldest waiting at its log time
                waiting = self.waiting_frames[log_time]
                waiting.popleft()
                if not waiting:
                    del self.waiting_frames[log_time]
        self.base = stop
        return frames, truth
