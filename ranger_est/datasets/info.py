"""What a log holds: channels, counts, time range, schema version, truth, and bad input found."""

from __future__ import annotations

import os
from dataclasses import fields

from .codec import codec
from .log_reader import LogReader
from .metadata import to_jsonable
from .plausibility import PlausibilityCounter, log_profile
from .quality import InputMonitor, InputPolicy
from .record_scan import DEFAULT_MAX_RECORD_BYTES
from .topics import FRAMES_TOPIC, TRUTH_TOPIC


def log_info(
    path: str | os.PathLike,
    *,
    salvage: bool = False,
    policy: InputPolicy | None = None,
    max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES,
) -> dict:
    """Summarize a log in one streaming pass (JSON-ready).

    Parameters
    ----------
    path : path-like
        The ``.mcap`` log.
    salvage : bool
        Read past damaged chunks and report what was lost (``"salvage"`` entry).
    policy : InputPolicy
        Gap threshold used to count gaps (default :class:`InputPolicy`).
    max_record_bytes : int
        Largest record the reader loads (:class:`~ranger_est.datasets.log_reader.LogReader`).

    Returns
    -------
    dict
        ``schema_version``, ``library_version``, ``truth`` (bool), ``channels`` (topic, schema,
        messages, first/last log time in ms), ``frames`` (count, time range, median tick
        period, and the bad-input counts of :meth:`InputMonitor.summary`: duplicate and
        out-of-order timestamps, gaps, NaN/inf readings per field, empty fields), ``hardware``
        (the profile the log declares, or the default, and ``declared``), per frame field the
        ``implausible_readings`` for that profile (:mod:`.plausibility`), the generator's
        ``metadata``, other metadata ``records`` (e.g. a replay's scores) and,
        with ``salvage``, the salvage report.
    """
    reader = LogReader(path, salvage=salvage, max_record_bytes=max_record_bytes)
    monitor = InputMonitor(policy)
    profile, declared = log_profile(reader.metadata)
    plausibility = PlausibilityCounter(profile)
    counts: dict[str, int] = {}
    first_ms: dict[str, float] = {}
    last_ms: dict[str, float] = {}
    pending: list[bytes] = []
    where = f"{reader.path}: {FRAMES_TOPIC}"
    frame_codec = codec("frame")
    for channel, message, _ in reader.messages():
        topic = channel.topic
        counts[topic] = counts.get(topic, 0) + 1
        ms = message.log_time / 1e6
        first_ms.setdefault(topic, ms)
        last_ms[topic] = ms
        if topic == FRAMES_TOPIC:
            pending.append(message.data)
            if len(pending) >= 1024:
                _check_block(frame_codec.decode(pending, where), monitor, plausibility)
                pending.clear()
    if pending:
        _check_block(frame_codec.decode(pending, where), monitor, plausibility)
    versions = sorted({c.version for c in reader.channels.values() if c.version is not None})
    meta = reader.metadata
    channels = [
        {
            "topic": c.topic,
            "schema": c.schema,
            "messages": counts.get(c.topic, 0),
            "first_log_time_ms": first_ms.get(c.topic),
            "last_log_time_ms": last_ms.get(c.topic),
        }
        for c in sorted(reader.channels.values(), key=lambda c: c.topic)
    ]
    frames = None
    if FRAMES_TOPIC in reader.topics:
        span = None if monitor.min_ms is None else [monitor.min_ms, monitor.max_ms]
        frames = {
            "count": monitor.frames,
            "time_range_ms": span,
            "first_ms": monitor.first_ms,
            "last_ms": monitor.last_ms,
            "duration_s": None if span is None else (span[1] - span[0]) / 1000.0,
            "tick_period_ms": monitor.tick_period_ms(),
            **monitor.summary(),
            "implausible_readings": plausibility.summary(),
        }
    return {
        "path": os.fspath(path),
        "schema_version": versions[0] if len(versions) == 1 else versions,
        "library_version": meta.library_version if meta else None,
        "truth": TRUTH_TOPIC in reader.topics,
        "truth_messages": counts.get(TRUTH_TOPIC, 0),
        "channels": channels,
        "frames": frames,
        "hardware": {"profile": profile.name, "declared": declared},
        "metadata": _metadata_summary(meta),
        "records": {k: to_jsonable(v) for k, v in reader.records.items() if k != "ranger_est"},
        "salvage": reader.salvage_report.as_dict() if salvage else None,
    }


def _check_block(frames, monitor: InputMonitor, plausibility: PlausibilityCounter) -> None:
    verdict = monitor.check(frames)
    plausibility.add(verdict.frames)


def _metadata_summary(meta) -> dict | None:
    if meta is None:
        return None
    keys = ("source", "scenario", "seed", "seconds", "mode", "tick_period_ms")
    out = {k: getattr(meta, k) for k in keys}
    for f in fields(meta):
        value = getattr(meta, f.name)
        if f.name in ("robot", "sensors", "nominal_robot", "nominal_sensors", "scenario_parameters"):
            out[f.name] = None if value is None else type(value).__name__
    out["notes"] = to_jsonable(meta.notes)
    return out
