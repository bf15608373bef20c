"""Logs in the ranger_est format written by another writer: the ``mcap`` package alone.

Used to check that the reader follows the MCAP specification rather than the habits of the
project's own writer (metadata first, counted sequence numbers, CRCs, exact schema names).
Payloads are made with the standard ``json`` module from the record arrays (NaN omitted,
infinities named in ``nonfinite``), independently of ``ranger_est.datasets.codec``.
"""

import json
import math

from mcap.writer import CompressionType, IndexType, Writer

from ranger_est.datasets.schema import schema_file


def payload(names, row) -> bytes:
    """One message from a record's values, as the format says (NaN omitted, inf named)."""
    doc, bad = {}, []
    for name, value in zip(names, row, strict=True):
        if isinstance(value, float) and math.isnan(value):
            continue
        if isinstance(value, float) and math.isinf(value):
            bad.append(f"{name}={'+' if value > 0 else '-'}inf")
            continue
        doc[name] = value
    if bad:
        doc["nonfinite"] = ";".join(bad)
    return json.dumps(doc, allow_nan=False).encode()


def write_foreign(
    path,
    dataset,
    *,
    metadata: str = "first",
    sequences: bool = True,
    crcs: bool = True,
    compression: CompressionType = CompressionType.ZSTD,
    chunk_size: int = 64 * 1024,
    frame_schema: str = "ranger_est.frame.v1",
    truth_schema: str = "ranger_est.truth.v1",
    schema_encoding: str = "jsonschema",
    message_encoding: str = "json",
    truth_lag: int = 0,
    index_types: IndexType = IndexType.ALL,
    summary: bool = True,
) -> None:
    """Write ``dataset`` (frames and truth) with ``mcap.writer.Writer``.

    Parameters
    ----------
    metadata : ``"first"``, ``"after"`` (after the last message) or ``"none"``
        Where the ``ranger_est`` metadata record goes.
    sequences : bool
        Count sequence numbers per channel (False: all 0).
    crcs : bool
        Compute chunk and summary CRCs (False: stored as 0, "not computed").
    truth_lag : int
        Write each truth message this many ticks after its frame (0: right after it).
    index_types, summary
        Summary indexes to write; ``summary=False`` writes no summary section at all.
    """
    meta = dataset.metadata
    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=chunk_size, compression=compression, enable_crcs=crcs,
                        index_types=index_types, use_statistics=summary, use_summary_offsets=summary,
                        repeat_channels=summary, repeat_schemas=summary)
        writer.start(profile="", library="another writer")
        frame_schema_id = writer.register_schema(frame_schema, schema_encoding,
                                                 schema_file("frame").read_bytes())
        truth_schema_id = writer.register_schema(truth_schema, schema_encoding,
                                                 schema_file("truth").read_bytes())
        frames_id = writer.register_channel("/ranger/frames", message_encoding, frame_schema_id)
        truth_id = writer.register_channel("/ranger/truth", message_encoding, truth_schema_id)
        record = meta.to_record({frames_id: "/ranger/frames", truth_id: "/ranger/truth"})
        if metadata == "first":
            writer.add_metadata("ranger_est", record)
        frame_names, truth_names = dataset.frames.dtype.names, dataset.truth.dtype.names
        frames, truth = dataset.frames.tolist(), dataset.truth.tolist()
        times = [max(row[0], 0) * 1_000_000 for row in frames]
        n = len(frames)
        for k in range(n + truth_lag):
            if k < n:
                writer.add_message(frames_id, times[k], payload(frame_names, frames[k]), times[k],
                                   k if sequences else 0)
            j = k - truth_lag
            if 0 <= j < n:
                writer.add_message(truth_id, times[j], payload(truth_names, truth[j]), times[j],
                                   j if sequences else 0)
        if metadata == "after":
            writer.add_metadata("ranger_est", record)
        writer.finish()
