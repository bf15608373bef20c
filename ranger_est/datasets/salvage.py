"""Rewrite a damaged log as a clean one: every intact chunk kept, the losses counted."""

from __future__ import annotations

import os
from dataclasses import replace

from .. import __version__
from ..errors import LogError
from .log_reader import LogReader
from .log_writer import LogWriter
from .metadata import LogMetadata
from .record_scan import DEFAULT_MAX_RECORD_BYTES
from .topics import ERROR_PREFIX, ESTIMATE_PREFIX, EXTRA_PREFIX, FRAMES_TOPIC, TRUTH_TOPIC


def salvage_log(
    src: str | os.PathLike,
    out: str | os.PathLike,
    *,
    force: bool = False,
    max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES,
) -> dict:
    """Copy what can be read of ``src`` to a new log ``out`` (atomically).

    Frames and truth are copied tick by tick, keeping the pairing: a tick whose frame or (in
    a log with truth) truth message was lost is dropped whole. Estimate, error and extra
    channels are copied message by message. Returns the salvage report of the read (messages
    recovered and lost, damaged regions) plus the ticks written and the unpaired ticks dropped.
    A damaged file from which no message can be recovered (for instance one that is not an MCAP
    file at all) is a :class:`~ranger_est.errors.LogError`, and nothing is written.
    """
    reader = LogReader(src, salvage=True, max_record_bytes=max_record_bytes)
    topics = reader.topics

    def names(prefix: str) -> list[str]:
        return sorted(t[len(prefix) :] for t in topics if t.startswith(prefix))

    estimators, errors, extra = names(ESTIMATE_PREFIX), names(ERROR_PREFIX), names(EXTRA_PREFIX)
    base = reader.metadata or LogMetadata(source="unknown")
    metadata = replace(
        base,
        source="salvage",
        library_version=__version__,
        notes={**base.notes, "salvaged_from": os.fspath(src), "original_source": base.source},
    )
    has_frames = FRAMES_TOPIC in topics
    ticks = unpaired = 0
    with LogWriter(
        out,
        metadata,
        frames=has_frames,
        truth=reader.has_truth,
        estimators=estimators,
        errors=errors,
        extra_channels=extra,
        force=force,
    ) as writer:
        if has_frames:
            for block in reader.ticks(block_size=1024):
                if block.truth is None:
                    writer.write_ticks(block.frames)
                    ticks += len(block.frames)
                    continue
                ok = block.truth_ok
                writer.write_ticks(block.frames[ok], block.truth[ok])
                ticks += int(ok.sum())
                unpaired += int((~ok).sum())
        copied = LogReader(src, salvage=True, max_record_bytes=max_record_bytes)
        for channel, message, _ in copied.messages():
            if channel.topic in (FRAMES_TOPIC, TRUTH_TOPIC) or channel.kind is None:
                continue
            writer.add_at(writer.channel(channel.topic), message.log_time, message.data)
        report = (reader.salvage_report if has_frames else copied.salvage_report).as_dict()
        if report["damaged"] and not report["messages_recovered"]:
            first = report["damaged"][0]
            raise LogError(
                f"{src}: nothing to salvage: no intact chunk holds a message "
                f"(byte {first['offset']}: {first['reason']})"
            )
        writer.add_record("ranger_est.salvage", report)
    report["ticks_written"] = ticks
    report["unpaired_ticks_dropped"] = unpaired
    return report
