"""Writing a log: JSON messages with JSON Schema schemas in zstd chunks, atomically.

Layout (``docs/datasets.md``): the ``ranger_est`` metadata record first (so a crash mid-write
keeps it); message ``log_time`` = ``t_ms`` in nanoseconds (0 for a negative ``t_ms``; the
payload's ``t_ms`` is authoritative); ``sequence`` counts each channel's messages from 0;
chunks of :data:`CHUNK_SIZE` uncompressed bytes, so a crash loses at most one chunk.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from .. import __version__
from ..errors import ParameterError
from ..fusion.base import INNOVATION_FIELDS, Estimate
from .atomic import atomic_output
from .codec import MAX_T_MS, codec
from .metadata import METADATA_NAME, LogMetadata, record_text
from .schema import schema_file, schema_name
from .topics import FRAMES_TOPIC, TRUTH_TOPIC, error_topic, estimate_topic, extra_topic, topic_kind

#: Uncompressed bytes per chunk (about 40 ticks of frames and truth): a crash loses little.
CHUNK_SIZE = 64 * 1024

#: Most channels an MCAP file holds (channel ids are uint16, 0 is not used; specification).
MAX_CHANNELS = 65535


def _log_time_ns(t_ms: int) -> int:
    if not -MAX_T_MS <= t_ms <= MAX_T_MS:
        raise ParameterError(f"t_ms {t_ms} is outside +-{MAX_T_MS} (its log time in ns must fit 64 bits)")
    return t_ms * 1_000_000 if t_ms > 0 else 0


def estimate_values(estimate: Estimate) -> tuple:
    """Field values of an estimate message: the record, the covariance upper triangle, then the
    innovations (NaN where the estimator has none)."""
    cov = estimate.covariance
    upper = (np.nan,) * 10 if cov is None else tuple(np.asarray(cov)[np.triu_indices(4)].tolist())
    innovation = _NO_INNOVATIONS if estimate.innovation is None else estimate.innovation.item()
    return estimate.record.item() + upper + innovation


_NO_INNOVATIONS = (np.nan,) * len(INNOVATION_FIELDS)


class LogWriter:
    """Write a log atomically: the file appears at ``path`` only when :meth:`close` succeeds.

    Use as a context manager; an exception inside the ``with`` block removes the partial file.

    Parameters
    ----------
    path : path-like
        Output ``.mcap`` path.
    metadata : LogMetadata
        Stored as the ``ranger_est`` metadata record.
    frames, truth : bool
        Whether the log has the ``/ranger/frames`` and ``/ranger/truth`` topics.
    estimators : sequence of str
        Estimator names: one ``/ranger/estimate/NAME`` topic each.
    errors : sequence of str
        Estimator names with a ``/ranger/error/NAME`` topic.
    extra_channels : sequence of str
        Telemetry channel names with a ``/ranger/extra/NAME`` topic.
    force : bool
        Replace an existing file.
    chunk_size : int
        Uncompressed bytes per chunk.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: LogMetadata,
        *,
        frames: bool = True,
        truth: bool = False,
        estimators: tuple[str, ...] | list[str] = (),
        errors: tuple[str, ...] | list[str] = (),
        extra_channels: tuple[str, ...] | list[str] = (),
        force: bool = False,
        chunk_size: int = CHUNK_SIZE,
    ) -> None:
        topics = ([FRAMES_TOPIC] if frames else []) + ([TRUTH_TOPIC] if truth else [])
        topics += [estimate_topic(n) for n in estimators] + [error_topic(n) for n in errors]
        topics += [extra_topic(c) for c in extra_channels]
        if len(set(topics)) != len(topics):
            raise ValueError("a topic is named twice (duplicate estimator or channel name)")
        if len(topics) > MAX_CHANNELS:
            raise ParameterError(f"LogWriter: {len(topics)} topics; an MCAP file holds at most {MAX_CHANNELS}")
        if not isinstance(metadata, LogMetadata):
            raise ParameterError(f"LogWriter: metadata must be a LogMetadata, got {type(metadata).__name__}")
        self.path = Path(path)
        self._context = atomic_output(path, force=force)
        stream = self._context.__enter__()
        try:
            self._mcap = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            self._mcap.start(profile="", library=f"ranger_est {__version__}")
            schema_ids: dict[str, int] = {}
            self._channel_ids: dict[str, int] = {}
            for topic in topics:
                kind = topic_kind(topic)
                if kind not in schema_ids:
                    schema_ids[kind] = self._mcap.register_schema(
                        schema_name(kind), "jsonschema", schema_file(kind).read_bytes()
                    )
                self._channel_ids[topic] = self._mcap.register_channel(topic, "json", schema_ids[kind])
            channel_topics = {cid: t for t, cid in self._channel_ids.items()}
            self._mcap.add_metadata(METADATA_NAME, metadata.to_record(channel_topics))
        except BaseException:
            self._context.__exit__(*sys.exc_info())
            raise
        self._sequence = dict.fromkeys(self._channel_ids.values(), 0)
        self._closed = False

    def channel(self, topic: str) -> int:
        """Channel id of a topic registered at construction."""
        try:
            return self._channel_ids[topic]
        except KeyError:
            raise ValueError(f"topic {topic} was not declared when the writer was made") from None

    def add(self, channel_id: int, t_ms: int, payload: bytes) -> None:
        """Append one message (already encoded) to a channel, logged at ``t_ms``."""
        self.add_at(channel_id, _log_time_ns(t_ms), payload)

    def add_at(self, channel_id: int, log_time_ns: int, payload: bytes) -> None:
        """Append one message (already encoded) with an explicit MCAP log time, ns."""
        seq = self._sequence[channel_id]
        self._mcap.add_message(channel_id, log_time_ns, payload, log_time_ns, seq)
        self._sequence[channel_id] = seq + 1

    def write_ticks(self, frames: np.ndarray, truth: np.ndarray | None = None) -> None:
        """Append frames (and their truth records, interleaved tick by tick)."""
        frame_ch = self.channel(FRAMES_TOPIC)
        payloads = codec("frame").encode(frames)
        t_ms = frames["t_ms"].tolist()
        if t_ms and not -MAX_T_MS <= min(t_ms) <= max(t_ms) <= MAX_T_MS:
            _log_time_ns(max(t_ms, key=abs))  # raises, naming it
        if truth is None:
            for t, p in zip(t_ms, payloads, strict=True):
                self.add(frame_ch, t, p)
            return
        if len(truth) != len(frames):
            raise ValueError(f"{len(frames)} frames but {len(truth)} truth records")
        truth_ch = self.channel(TRUTH_TOPIC)
        truth_payloads = codec("truth").encode(truth)
        for t, p, q in zip(t_ms, payloads, truth_payloads, strict=True):
            self.add(frame_ch, t, p)
            self.add(truth_ch, t, q)

    def write_estimate(self, name: str, estimate: Estimate) -> None:
        """Append one estimate to ``/ranger/estimate/NAME``."""
        values = estimate_values(estimate)
        self.add(self.channel(estimate_topic(name)), values[0], codec("estimate").encode_values(values))

    def write_extra(self, channel: str, t_ms: int, value: float) -> None:
        """Append one reading of a telemetry channel."""
        self.add(self.channel(extra_topic(channel)), t_ms, codec("extra").encode_values((t_ms, value)))

    def add_record(self, name: str, document: dict) -> None:
        """Add a metadata record whose values are the JSON texts of ``document``'s entries."""
        self._mcap.add_metadata(name, {k: record_text(v) for k, v in document.items()})

    def close(self) -> None:
        """Finish the file (summary, indexes) and move it into place."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
        except BaseException:
            self._context.__exit__(*sys.exc_info())
            raise
        self._context.__exit__(None, None, None)

    def abort(self, exc_info: tuple | None = None) -> None:
        """Discard the partial file (``exc_info``: the exception that stopped the writing)."""
        if self._closed:
            return
        self._closed = True
        if exc_info is None or exc_info[1] is None:
            error = RuntimeError("log writing aborted")
            exc_info = (RuntimeError, error, None)
        self._context.__exit__(*exc_info)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort((exc_type, exc, tb))
