"""Replay: end-to-end throughput against the raw mcap floor, and peak memory against log length.

* Throughput: ``replay`` of a ``balance`` log through the ``truth`` estimator (read, decode,
  policy checks, estimate, encode, write estimates and errors), in ticks/s, against the ``mcap``
  library reading every message of the same log and writing it unchanged to a new file with
  the same chunk size and compression (the floor the library sets; the same number of messages
  in and out per tick). Target: ratio >= 0.5. Best of three interleaved runs each (two with
  ``--quick``, on a 5 s log instead of 60 s), in the same process.
* Memory: peak RSS of a fresh process while it replays a short and a ten times longer log (1
  and 10 minutes; 3 and 30 s with ``--quick``), measured from after the imports (Linux
  ``VmHWM``, reset before the replay). Reported as short/long (1.0 = flat in log length).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from ranger_est.datasets import scenarios
from ranger_est.datasets.dataset import write_dataset
from ranger_est.datasets.mcap_log import CHUNK_SIZE
from ranger_est.datasets.replay import replay

_SEED = 11


def _make_log(path: Path, seconds: float) -> int:
    dataset = scenarios.generate("balance", seed=_SEED, seconds=seconds)
    write_dataset(path, dataset, force=True)
    return len(dataset)


def _mcap_copy(src: Path, dst: Path) -> None:
    """The peer: read every message with the mcap library and write it to a new file."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        writer = Writer(g, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        writer.start()
        channels: dict[int, int] = {}
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.id not in channels:
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_id
                )
            writer.add_message(
                channels[channel.id], message.log_time, message.data, message.publish_time,
                message.sequence,
            )
        writer.finish()


def _best_seconds(functions, repeats: int) -> list[float]:
    """Best wall time of each function, runs interleaved so that load drift hits all alike."""
    best = [float("inf")] * len(functions)
    for _ in range(repeats):
        for i, fn in enumerate(functions):
            start = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - start)
    return best


def bench_replay_throughput(quick: bool) -> list[dict]:
    seconds = 5.0 if quick else 60.0
    with tempfile.TemporaryDirectory() as tmp:
        log, out, copy = Path(tmp) / "log.mcap", Path(tmp) / "out.mcap", Path(tmp) / "copy.mcap"
        ticks = _make_log(log, seconds)
        peer, ours = _best_seconds(
            [lambda: _mcap_copy(log, copy), lambda: replay(log, ["truth"], out, force=True)],
            2 if quick else 3,
        )
    return [
        {
            "name": f"replay truth estimator, {seconds:g} s balance log",
            "unit": "ticks/s",
            "ours": ticks / ours,
            "peer": ticks / peer,
            "peer_name": "mcap read + write of the same messages",
            "notes": "target ratio >= 0.5; 2 messages in and 2 out per tick",
        }
    ]


# The child imports everything and decodes the log's metadata (which imports the parameter
# classes, and may JIT-compile the sensor kernels), then resets its peak-RSS mark (Linux
# /proc/self/clear_refs, "5") so that the peak it reports is the replay's own.
_CHILD = (
    "import sys\n"
    "from ranger_est.datasets.mcap_log import LogReader\n"
    "from ranger_est.datasets.replay import replay\n"
    "LogReader(sys.argv[1])\n"
    "open('/proc/self/clear_refs', 'w').write('5')\n"
    "replay(sys.argv[1], ['truth'], sys.argv[2], force=True)\n"
    "status = dict(line.split(':', 1) for line in open('/proc/self/status'))\n"
    "print(int(status['VmHWM'].split()[0]))\n"
)


def _peak_rss_mb(log: Path, out: Path) -> float:
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(log), str(out)], check=True, capture_output=True, text=True
    )
    return int(done.stdout.strip().splitlines()[-1]) / 1024.0  # VmHWM is in kB


def bench_replay_memory(quick: bool) -> list[dict]:
    short_s, long_s = (3.0, 30.0) if quick else (60.0, 600.0)
    with tempfile.TemporaryDirectory() as tmp:
        rss = {}
        for seconds in (short_s, long_s):
            log = Path(tmp) / f"{seconds:g}.mcap"
            _make_log(log, seconds)
            rss[seconds] = _peak_rss_mb(log, Path(tmp) / "out.mcap")
    return [
        {
            "name": f"replay peak RSS, {short_s:g} s vs {long_s:g} s log",
            "unit": "short/long",
            "ours": rss[short_s] / rss[long_s],
            "peer": 1.0,
            "peer_name": "flat memory",
            "notes": f"peak RSS {rss[short_s]:.0f} MB ({short_s:g} s), {rss[long_s]:.0f} MB ({long_s:g} s)",
        }
    ]


BENCHMARKS = [bench_replay_throughput, bench_replay_memory]
