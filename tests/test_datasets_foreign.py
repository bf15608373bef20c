"""Valid MCAP files from another writer (the ``mcap`` package alone) read right.

The MCAP specification allows what the project's own writer never does: metadata after the
data, sequence numbers left 0, chunks without a CRC (0 = "not computed"), truth written in
other chunks than its frames. A ranger_est topic with another schema is named, not misread.
"""

import io

import numpy as np
import pytest
from foreign_mcap import write_foreign
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType
from synthetic_logs import make_dataset

from ranger_est.datasets.dataset import read_dataset
from ranger_est.datasets.mcap_log import LogReader
from ranger_est.datasets.replay import estimator_context
from ranger_est.datasets.salvage import salvage_log
from ranger_est.errors import LogError


@pytest.fixture(scope="module")
def data():
    return make_dataset(2000, seed=8)


def _same(back, data):
    assert back.frames.tobytes() == data.frames.tobytes()
    assert back.truth.tobytes() == data.truth.tobytes()


@pytest.mark.parametrize(
    "options",
    [
        {"metadata": "after"},  # found through the summary's metadata index
        {"metadata": "after", "index_types": IndexType.CHUNK | IndexType.MESSAGE},  # by a skim
        {"metadata": "after", "index_types": IndexType.NONE, "summary": False},
    ],
    ids=["metadata-index", "skim", "no-summary"],
)
def test_metadata_after_the_data_is_found(tmp_path, data, options):
    path = tmp_path / "late.mcap"
    write_foreign(path, data, **options)
    with open(path, "rb") as f:  # the record follows all chunks but the last (still open then)
        records = list(StreamReader(f, emit_chunks=True).records)
    kinds = [type(r).__name__ for r in records]
    chunks = [i for i, k in enumerate(kinds) if k == "Chunk"]
    assert chunks[-2] < kinds.index("Metadata") < chunks[-1] and len(chunks) > 20
    reader = LogReader(path)
    assert reader.metadata == data.metadata
    assert estimator_context(reader.metadata).robot == data.metadata.robot
    _same(read_dataset(path), data)


def test_sequence_numbers_left_zero_pair_by_log_time(tmp_path, data):
    path = tmp_path / "seq0.mcap"
    # Truth written 300 ticks behind its frames, in other chunks, every sequence number 0.
    write_foreign(path, data, sequences=False, truth_lag=300)
    with open(path, "rb") as f:
        assert {m.sequence for _, _, m in make_reader(f).iter_messages()} == {0}
    back = read_dataset(path)
    _same(back, data)
    # Each frame's truth is the record of its own tick: t_ms = 1000 t_s.
    np.testing.assert_array_equal(back.frames["t_ms"], np.round(back.truth["t_s"] * 1000))


def test_duplicate_timestamps_pair_in_file_order(tmp_path, data):
    dup = data.__class__(data.truth.copy(), data.frames.copy(), data.metadata)
    dup.frames["t_ms"][100:110] = dup.frames["t_ms"][100]  # ten ticks logged at one time
    path = tmp_path / "dup.mcap"
    write_foreign(path, dup, sequences=False, truth_lag=3)
    back = read_dataset(path)
    _same(back, dup)


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE])
def test_chunks_without_crc_are_read_and_salvaged(tmp_path, data, compression):
    path = tmp_path / "nocrc.mcap"
    write_foreign(path, data, crcs=False, compression=compression)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    with open(path, "rb") as f:
        crcs = {r.uncompressed_crc for r in StreamReader(f, emit_chunks=True).records if type(r).__name__ == "Chunk"}
    assert crcs == {0}
    _same(read_dataset(path), data)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: chunks[-3].chunk_start_offset + 50])
    out = tmp_path / "fixed.mcap"
    report = salvage_log(cut, out)
    intact = sum(_messages(path, c) for c in chunks[:-3])
    assert report["messages_recovered"] == intact > 0
    assert report["frames_lost"] == 2000 - report["frames_recovered"] + 1  # 1: see make_dataset's seconds
    assert len(read_dataset(out)) == report["ticks_written"]


def _messages(path, chunk_index) -> int:
    with open(path, "rb") as f:
        f.seek(chunk_index.chunk_start_offset)
        raw = io.BytesIO(f.read(chunk_index.chunk_length))
    chunk = next(iter(StreamReader(raw, skip_magic=True, emit_chunks=True).records))
    from mcap.stream_reader import breakup_chunk

    return sum(type(r).__name__ == "Message" for r in breakup_chunk(chunk))


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"frame_schema": "ranger_est.truth.v1"},
         r"/ranger/frames has schema 'ranger_est.truth.v1'; a ranger_est log needs ranger_est\.frame\.vN"),
        ({"frame_schema": "Frame"}, r"/ranger/frames has schema 'Frame'"),
        ({"truth_schema": "ranger_est.truth.v7"}, r"/ranger/truth uses schema ranger_est.truth.v7; .* reads version\(s\) 1"),
        ({"schema_encoding": "protobuf"}, r"/ranger/frames has schema encoding 'protobuf'"),
        ({"message_encoding": "cbor"}, r"message encoding 'cbor'"),
    ],
    ids=["truth-schema-on-frames", "other-name", "unreadable-version", "schema-encoding", "message-encoding"],
)
def test_a_wrong_schema_is_named(tmp_path, data, options, match):
    path = tmp_path / "schema.mcap"
    write_foreign(path, data, **options)
    with pytest.raises(LogError, match=match) as err:
        read_dataset(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(LogError, match=match):  # a salvage does not read past it either
        read_dataset(path, salvage=True)


def _stream(times, lag, lost_frames, lost_truth):
    """Messages in file order: frame k, then truth k - lag; lost ones left out."""
    out = []
    for k in range(len(times) + lag):
        if k < len(times) and k not in lost_frames:
            out.append(("frame", k))
        j = k - lag
        if 0 <= j < len(times) and j not in lost_truth:
            out.append(("truth", j))
    return out


def _pair(times, stream, block):
    from ranger_est.datasets.pairing import TruthPairing

    pairing, frames, truth = TruthPairing(), [], []
    for kind, k in stream:
        data = str(k).encode()
        (pairing.frame if kind == "frame" else pairing.truth)(times[k], data)
        while pairing.ready >= block:
            f, t = pairing.take(block)
            frames += f
            truth += t
    while pairing.frames:
        f, t = pairing.take(block)
        frames += f
        truth += t
    return [int(f) for f in frames], [None if t is None else int(t) for t in truth], pairing


@pytest.mark.parametrize("seed", range(6))
def test_pairing_by_log_time_keeps_each_frame_with_its_own_truth(seed):
    rng = np.random.default_rng(seed)
    n = 3000
    times = np.cumsum(rng.integers(0, 3, n)).tolist()  # steps of 0 (duplicates), 1 or 2
    lag = int(rng.integers(0, 40))
    # No loss: every frame gets the truth of its own tick, duplicates included.
    frames, truth, _ = _pair(times, _stream(times, lag, set(), set()), int(rng.integers(1, 300)))
    assert frames == list(range(n)) and truth == frames
    # Losses at unique times: a frame pairs exactly when its truth survived, and with it.
    unique = np.cumsum(rng.integers(1, 3, n)).tolist()
    lost_f = set(rng.choice(n, 200, replace=False).tolist())
    lost_t = set(rng.choice(n, 200, replace=False).tolist())
    frames, truth, pairing = _pair(unique, _stream(unique, lag, lost_f, lost_t), 256)
    assert frames == [k for k in range(n) if k not in lost_f]
    assert truth == [None if k in lost_t else k for k in frames]
    # A truth whose frame was lost is dropped once a later truth pairs: few are left waiting.
    assert sum(len(q) for q in pairing.waiting_truth.values()) <= lag + 1
