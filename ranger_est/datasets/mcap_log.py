"""MCAP logs: JSON messages with JSON Schema schemas, written atomically and read streaming.

The public face of the log format; the work is done in

* :mod:`.topics` — topic names and the message kind of each;
* :mod:`.log_writer` — :class:`LogWriter` (metadata record first, zstd chunks, atomic);
* :mod:`.log_reader` — :class:`LogReader` (streaming, one chunk in memory, damage or salvage);
* :mod:`.record_scan` and :mod:`.mcap_records` — the record walker and the MCAP record layout;
* :mod:`.pairing` — frames paired with their truth by log time;
* :mod:`.damage` — what a salvaging read lost;
* :mod:`.salvage` — rewriting a damaged log as a clean one.

Layout of a log (see ``docs/datasets.md``):

* a ``ranger_est`` metadata record first (parameters, seed, library version, channel map), so a
  crash mid-write keeps it;
* topics ``/ranger/frames`` (raw frames), ``/ranger/truth``, ``/ranger/estimate/NAME``,
  ``/ranger/error/NAME`` and ``/ranger/extra/CHANNEL`` (telemetry channels with no frame field),
  each with the JSON Schema of its kind (:mod:`.schema`), message encoding ``json``;
* message ``log_time`` = ``t_ms`` in nanoseconds, a tick's truth record included (0 for a
  negative ``t_ms``; the payload's ``t_ms`` is authoritative and may be out of order in bad
  logs), so frames and truth pair by log time; ``sequence`` counts the channel's messages from
  0, and a gap in the count is a lost message;
* zstd-compressed chunks of :data:`CHUNK_SIZE` bytes, so a crash loses at most one chunk.
"""

from .damage import Damage, SalvageReport
from .log_reader import LogReader, TickBlock
from .log_writer import CHUNK_SIZE, LogWriter, estimate_values
from .mcap_records import MAGIC
from .topics import (
    ERROR_PREFIX,
    ESTIMATE_PREFIX,
    EXTRA_PREFIX,
    FRAMES_TOPIC,
    TRUTH_TOPIC,
    ChannelInfo,
    error_topic,
    estimate_topic,
    extra_topic,
    topic_kind,
)

__all__ = [
    "CHUNK_SIZE",
    "ERROR_PREFIX",
    "ESTIMATE_PREFIX",
    "EXTRA_PREFIX",
    "FRAMES_TOPIC",
    "MAGIC",
    "TRUTH_TOPIC",
    "ChannelInfo",
    "Damage",
    "LogReader",
    "LogWriter",
    "SalvageReport",
    "TickBlock",
    "error_topic",
    "estimate_topic",
    "estimate_values",
    "extra_topic",
    "topic_kind",
]
