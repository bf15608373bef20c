"""Any topic of a log as CSV: the estimates and errors of a replay, an extra telemetry channel.

One file per topic, written atomically. Layout:

* ``# ranger_est topic TOPIC, schema ranger_est.KIND.vN`` (the first line);
* a header row of the topic's field names (``schema.FIELD_TABLES``: the estimate fields carry
  their units, ``theta_rad`` ...);
* one row per message in log order; integers as integers, floats in their shortest round-trip
  form, NaN (an omitted field) as an empty cell, infinities as ``inf`` / ``-inf``.

The frames and truth of a log have their own CSV (:mod:`.csv_log`, which ``dataset import`` reads
back); this module writes the other topics, which are outputs, not inputs.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

from ..errors import LogError
from .atomic import atomic_output, check_output
from .csv_log import cell_text
from .log_reader import DEFAULT_MAX_RECORD_BYTES, LogReader
from .schema import SCHEMA_VERSION, schema_name
from .topics import ERROR_PREFIX, ESTIMATE_PREFIX


def output_topics(reader: LogReader) -> list[str]:
    """The estimate and error topics of a log, sorted (what ``dataset export`` writes by default)."""
    return sorted(t for t in reader.topics if t.startswith((ESTIMATE_PREFIX, ERROR_PREFIX)))


def topic_path(out_prefix: str | os.PathLike, topic: str) -> Path:
    """The CSV of ``topic`` next to ``out_prefix``: ``/ranger/estimate/ekf`` -> ``PREFIX.estimate.ekf.csv``."""
    prefix = Path(out_prefix)
    stem = prefix.name[:-4] if prefix.name.endswith(".csv") else prefix.name
    parts = [p for p in topic.split("/") if p and p != "ranger"]
    return prefix.with_name(".".join([stem, *parts]) + ".csv")


def export_topic(reader: LogReader, topic: str, out: str | os.PathLike, *, force: bool = False) -> int:
    """Write one topic of an open log as CSV (module docstring); returns the rows written."""
    if topic not in reader.topics:
        known = ", ".join(sorted(reader.topics)) or "none"
        raise LogError(f"{reader.path}: no topic {topic!r}; its topics: {known}")
    kind = reader.topics[topic].kind
    if kind is None:
        raise LogError(f"{reader.path}: {topic} is not a ranger_est topic")
    values = reader.read_topic(topic)
    with atomic_output(out, force=force, text=True) as f:
        f.write(f"# ranger_est topic {topic}, schema {schema_name(kind, SCHEMA_VERSION)}\n")
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(values.dtype.names)
        for row in values.tolist():
            writer.writerow([cell_text(v) for v in row])
    return len(values)


def export_topics(log: str | os.PathLike, out_prefix: str | os.PathLike, topics: list[str] | None = None,
                  *, force: bool = False, salvage: bool = False,
                  max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES) -> dict[str, dict]:
    """Write topics of a log as CSV files next to ``out_prefix`` (:func:`topic_path`).

    ``topics`` None: the estimate and error topics (:func:`output_topics`). Every output is
    checked before any is written, so an existing file (without ``force``) or an unknown topic
    leaves nothing behind. Returns topic -> ``{"out": path, "rows": n}``.
    """
    reader = LogReader(log, salvage=salvage, max_record_bytes=max_record_bytes)
    topics = output_topics(reader) if topics is None else list(topics)
    for topic in topics:
        if topic not in reader.topics:
            known = ", ".join(sorted(reader.topics)) or "none"
            raise LogError(f"{reader.path}: no topic {topic!r}; its topics: {known}")
        check_output(topic_path(out_prefix, topic), force)
    return {topic: {"out": str(topic_path(out_prefix, topic)),
                    "rows": export_topic(reader, topic, topic_path(out_prefix, topic), force=force)}
            for topic in topics}
