"""CSV import and export of frames and truth, lossless for every frame and truth field.

Layout of the file:

* comment lines starting with ``#``: ``# ranger_est log, schema v1`` and
  ``# metadata: {...}`` (the metadata document as JSON, so an import keeps the parameters);
* a header row: the frame fields by name, then — when the log has truth — the truth fields
  prefixed ``truth.`` (``truth.t_s``, ``truth.theta_outer``, ...);
* one row per tick. Integers are written as integers; floats in their shortest round-trip
  form (``repr``); NaN as an empty cell; infinities as ``inf`` / ``-inf``.

On import the ``fresh`` column (the bit mask of the readings new at a tick,
:data:`ranger_est.records.FRESH_BITS`) may be left out, or a cell of it empty: every finite
reading of such a row is new (:data:`ranger_est.records.ALL_FRESH`).

Telemetry channels without a frame field (``/ranger/extra/...``) are not part of the CSV.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from .. import __version__
from ..errors import LogError
from ..records import ALL_FRESH, FRAME_DTYPE, FRAME_FIELDS, TRUTH_DTYPE, TRUTH_FIELDS, Field
from .atomic import atomic_output
from .codec import integer_range
from .log_reader import LogReader
from .log_writer import LogWriter
from .metadata import LogMetadata
from .record_scan import DEFAULT_MAX_RECORD_BYTES
from .schema import SCHEMA_VERSION
from .topics import EXTRA_PREFIX

TRUTH_PREFIX = "truth."
_METADATA_PREFIX = "# metadata: "


def cell_text(value) -> str:
    """A CSV cell: floats in shortest round-trip form, NaN empty, infinities ``inf`` / ``-inf``."""
    if isinstance(value, float):
        if value != value:
            return ""
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    return str(value)


def export_csv(
    log: str | os.PathLike,
    out: str | os.PathLike,
    *,
    force: bool = False,
    salvage: bool = False,
    max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES,
) -> dict:
    """Write a log's frames (and truth) as CSV; returns counts (ticks, truth, extra messages skipped).

    Streaming: one block of ticks in memory at a time. Ticks whose truth message was lost
    (salvaged logs) get empty truth cells. ``max_record_bytes``: see
    :class:`~ranger_est.datasets.log_reader.LogReader`.
    """
    reader = LogReader(log, salvage=salvage, max_record_bytes=max_record_bytes)
    with_truth = reader.has_truth
    frame_names = [f.name for f in FRAME_FIELDS]
    truth_names = [f.name for f in TRUTH_FIELDS] if with_truth else []
    ticks = 0
    with atomic_output(out, force=force, text=True) as f:
        f.write(f"# ranger_est log, schema v{SCHEMA_VERSION}\n")
        if reader.metadata is not None:
            doc = reader.metadata.to_document({})
            doc.pop("topics")
            f.write(_METADATA_PREFIX + json.dumps(doc, sort_keys=True, allow_nan=False) + "\n")
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(frame_names + [TRUTH_PREFIX + n for n in truth_names])
        for block in reader.ticks(block_size=1024):
            frames = block.frames.tolist()
            if with_truth:
                truth = block.truth.tolist()
                ok = block.truth_ok.tolist()
                empty = [""] * len(truth_names)
                for fr, tr, good in zip(frames, truth, ok, strict=True):
                    writer.writerow([cell_text(v) for v in fr] + ([cell_text(v) for v in tr] if good else empty))
            else:
                for fr in frames:
                    writer.writerow([cell_text(v) for v in fr])
            ticks += len(frames)
    extra = sum(1 for t in reader.topics if t.startswith(EXTRA_PREFIX))
    return {"ticks": ticks, "truth": with_truth, "extra_channels_not_exported": extra}


def _parse(value: str, field: Field, where: str):
    if field.name == "fresh" and value == "":
        return ALL_FRESH
    if field.dtype.startswith("f"):
        if value == "":
            return math.nan
        try:
            return float(value)
        except ValueError:
            raise LogError(f"{where}: {value!r} is not a number") from None
    try:
        number = int(value)
    except ValueError:
        raise LogError(f"{where}: {value!r} is not an integer") from None
    low, high = integer_range(field.dtype, field.name)
    if not low <= number <= high:
        raise LogError(f"{where}: {number} is outside {low}..{high}")
    return number


def _read_rows(path: str | os.PathLike) -> tuple[dict | None, int, list[str], Iterator[tuple[int, list[str]]]]:
    """Metadata document and its line, header and (line number, cells) of the rows.

    A UTF-8 byte-order mark at the start is ignored (spreadsheets write one).
    """
    try:
        f = open(path, newline="", encoding="utf-8-sig")  # closed by the rows generator
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    metadata, metadata_line = None, 0
    line_no = 0
    header = None
    try:
        for line in f:
            line_no += 1
            if line.startswith(_METADATA_PREFIX):
                metadata_line = line_no
                try:
                    metadata = json.loads(line[len(_METADATA_PREFIX) :])
                except (json.JSONDecodeError, RecursionError) as exc:
                    detail = exc if isinstance(exc, json.JSONDecodeError) else "nested too deeply"
                    raise LogError(f"{path}:{line_no}: the metadata comment is not valid JSON ({detail})") from None
            elif line.startswith("#") or not line.strip():
                continue
            else:
                header = next(csv.reader([line]))
                break
    except (UnicodeDecodeError, csv.Error) as exc:
        f.close()
        raise LogError(f"{path}:{line_no + 1}: {_csv_problem(exc)}") from None
    except LogError:
        f.close()
        raise
    if header is None:
        f.close()
        raise LogError(f"{path}: no header row (expected the frame field names, e.g. t_ms)")

    def rows():
        with f:
            reader = csv.reader(f)
            try:
                for cells in reader:
                    if cells:
                        yield line_no + reader.line_num, cells
            except (UnicodeDecodeError, csv.Error) as exc:
                raise LogError(f"{path}:{line_no + reader.line_num + 1}: {_csv_problem(exc)}") from None

    return metadata, metadata_line, header, rows()


def _csv_problem(exc: Exception) -> str:
    if isinstance(exc, UnicodeDecodeError):
        return f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x})"
    if "field larger than field limit" in str(exc):
        return f"a cell is longer than {csv.field_size_limit()} characters"
    return f"not CSV ({exc})"


def import_csv(csv_path: str | os.PathLike, out: str | os.PathLike, *, force: bool = False) -> dict:
    """Convert a CSV of frames (and optional ``truth.*`` columns) to an MCAP log.

    Every frame field must have a column (empty cells are NaN), but ``fresh`` (absent or empty:
    every finite reading new); truth columns are all present or all absent; unknown columns are
    an error, so a misspelt name is never ignored.
    Returns counts: ticks, truth.
    """
    metadata_doc, metadata_line, header, rows = _read_rows(csv_path)
    frame_names = [f.name for f in FRAME_FIELDS]
    truth_names = [f.name for f in TRUTH_FIELDS]
    known = set(frame_names) | {TRUTH_PREFIX + n for n in truth_names}
    unknown = [h for h in header if h not in known]
    if unknown:
        raise LogError(f"{csv_path}: unknown column(s) {', '.join(unknown)}")
    if len(set(header)) != len(header):
        raise LogError(f"{csv_path}: a column is named twice")
    missing = [n for n in frame_names if n not in header and n != "fresh"]
    if missing:
        raise LogError(f"{csv_path}: missing frame column(s) {', '.join(missing)}")
    truth_present = [n for n in truth_names if TRUTH_PREFIX + n in header]
    if truth_present and len(truth_present) != len(truth_names):
        absent = [TRUTH_PREFIX + n for n in truth_names if n not in truth_present]
        raise LogError(f"{csv_path}: truth columns are partial; missing {', '.join(absent)}")
    with_truth = bool(truth_present)
    frame_cols = [(header.index(f.name) if f.name in header else None, f) for f in FRAME_FIELDS]
    truth_cols = [(header.index(TRUTH_PREFIX + f.name), f) for f in TRUTH_FIELDS] if with_truth else []
    metadata = _metadata_from(metadata_doc, metadata_line, csv_path)
    ticks = 0
    with LogWriter(out, metadata, truth=with_truth, force=force) as log:
        block_frames, block_truth = [], []
        for line_no, cells in rows:
            if len(cells) != len(header):
                raise LogError(f"{csv_path}:{line_no}: {len(cells)} cells, the header has {len(header)}")
            where = f"{csv_path}:{line_no}"
            block_frames.append(tuple(_parse(cells[i] if i is not None else "", f, f"{where} {f.name}")
                                      for i, f in frame_cols))
            if with_truth:
                if not any(cells[i] for i, _ in truth_cols):
                    raise LogError(f"{where}: the truth cells are empty (a tick whose truth was lost)")
                block_truth.append(tuple(_parse(cells[i], f, f"{where} truth.{f.name}") for i, f in truth_cols))
            if len(block_frames) == 4096:
                _flush(log, block_frames, block_truth, with_truth)
                ticks += 4096
        ticks += len(block_frames)
        _flush(log, block_frames, block_truth, with_truth)
    return {"ticks": ticks, "truth": with_truth}


def _flush(log: LogWriter, frames: list, truth: list, with_truth: bool) -> None:
    if not frames:
        return
    log.write_ticks(
        np.array(frames, dtype=FRAME_DTYPE), np.array(truth, dtype=TRUTH_DTYPE) if with_truth else None
    )
    frames.clear()
    truth.clear()


def _metadata_from(doc, line_no: int, csv_path) -> LogMetadata:
    notes = {"imported_from": os.fspath(csv_path)}
    if doc is None:
        return LogMetadata(source="csv", notes=notes)
    try:
        original, _ = LogMetadata.from_document(doc)
    except LogError as exc:
        raise LogError(f"{csv_path}:{line_no}: {exc}") from None
    merged = {**original.notes, **notes, "original_source": original.source}
    return replace(original, source="csv", notes=merged, library_version=__version__)
