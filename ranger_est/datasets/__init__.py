"""Scenario datasets, the log schema, MCAP/CSV/telemetry readers and writers, offline replay.

Submodules: :mod:`.schema` (JSON Schemas, version), :mod:`.codec` (flat JSON messages),
:mod:`.metadata` (the ``ranger_est`` record), :mod:`.mcap_log` (the MCAP log's public names,
implemented in :mod:`.topics`, :mod:`.log_writer`, :mod:`.log_reader`, :mod:`.record_scan`,
:mod:`.mcap_records`, :mod:`.pairing` and :mod:`.damage`), :mod:`.dataset` (frames + truth in
memory),
:mod:`.quality` (bad-input policy), :mod:`.info`, :mod:`.csv_log`, :mod:`.ranger_daq` (lab
telemetry text), :mod:`.salvage`, :mod:`.scenarios` (named generators) and :mod:`.replay`. Holds no estimator logic.
"""

from .dataset import Dataset, read_dataset, write_dataset
from .info import log_info
from .mcap_log import (
    CHUNK_SIZE,
    ERROR_PREFIX,
    ESTIMATE_PREFIX,
    EXTRA_PREFIX,
    FRAMES_TOPIC,
    TRUTH_TOPIC,
    LogReader,
    LogWriter,
    SalvageReport,
    TickBlock,
)
from .metadata import LogMetadata
from .quality import InputMonitor, InputPolicy
from .replay import ReplayResult, replay
from .salvage import salvage_log
from .schema import SCHEMA_VERSION

__all__ = [
    "CHUNK_SIZE",
    "ERROR_PREFIX",
    "ESTIMATE_PREFIX",
    "EXTRA_PREFIX",
    "FRAMES_TOPIC",
    "SCHEMA_VERSION",
    "TRUTH_TOPIC",
    "Dataset",
    "InputMonitor",
    "InputPolicy",
    "LogMetadata",
    "LogReader",
    "LogWriter",
    "ReplayResult",
    "SalvageReport",
    "TickBlock",
    "log_info",
    "read_dataset",
    "replay",
    "salvage_log",
    "write_dataset",
]
