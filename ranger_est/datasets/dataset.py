"""A dataset in memory: raw frames, the truth beside them, and how they were made."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..records import FRAME_DTYPE, TRUTH_DTYPE
from .log_reader import LogReader
from .log_writer import LogWriter
from .metadata import LogMetadata
from .record_scan import DEFAULT_MAX_RECORD_BYTES
from .topics import FRAMES_TOPIC, TRUTH_TOPIC


@dataclass(frozen=True)
class Dataset:
    """Frames and (optionally) truth of one run, time-major.

    Attributes
    ----------
    truth : ndarray of TRUTH_DTYPE, shape (n,), or None
        The physical state per tick (None for a recorded log without truth).
    frames : ndarray of FRAME_DTYPE, shape (n,)
        What the robot's computer read per tick.
    metadata : LogMetadata
        How the data were made.
    """

    truth: np.ndarray | None
    frames: np.ndarray
    metadata: LogMetadata

    def __post_init__(self) -> None:
        if self.frames.dtype != FRAME_DTYPE:
            raise ValueError("Dataset.frames must have ranger_est.records.FRAME_DTYPE")
        if self.truth is not None:
            if self.truth.dtype != TRUTH_DTYPE:
                raise ValueError("Dataset.truth must have ranger_est.records.TRUTH_DTYPE")
            if len(self.truth) != len(self.frames):
                raise ValueError(f"{len(self.frames)} frames but {len(self.truth)} truth records")

    def __len__(self) -> int:
        return len(self.frames)


def write_dataset(path: str | os.PathLike, dataset: Dataset, *, force: bool = False) -> None:
    """Write a dataset as an MCAP log (atomically; refuses an existing file without ``force``)."""
    with LogWriter(path, dataset.metadata, truth=dataset.truth is not None, force=force) as log:
        block = 4096
        for start in range(0, len(dataset.frames), block):
            stop = start + block
            truth = None if dataset.truth is None else dataset.truth[start:stop]
            log.write_ticks(dataset.frames[start:stop], truth)


def read_dataset(
    path: str | os.PathLike, *, salvage: bool = False, max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES
) -> Dataset:
    """Read a whole log into memory (frames, truth, metadata).

    Ticks whose truth message is missing (salvaged logs) keep NaN truth. A log without the
    ``ranger_est`` metadata record gets ``LogMetadata(source="unknown")``. ``max_record_bytes``:
    see :class:`~ranger_est.datasets.log_reader.LogReader`.
    """
    reader = LogReader(path, salvage=salvage, max_record_bytes=max_record_bytes)
    reader.require(FRAMES_TOPIC)
    frames, truth = [], []
    for block in reader.ticks(block_size=4096):
        frames.append(block.frames)
        if block.truth is not None:
            truth.append(block.truth)
    frames_all = np.concatenate(frames) if frames else np.zeros(0, FRAME_DTYPE)
    truth_all = None
    if TRUTH_TOPIC in reader.topics:
        truth_all = np.concatenate(truth) if truth else np.zeros(0, TRUTH_DTYPE)
    metadata = reader.metadata or LogMetadata(source="unknown")
    return Dataset(truth_all, frames_all, metadata)
