"""First-run time of the README's first command, cold (empty numba cache) and warm.

``ranger-est balance --compare --out DIR`` (README, Quickstart) is run as a fresh process twice
with ``NUMBA_CACHE_DIR`` pointing at a new empty folder: the first run compiles every kernel it
uses (a fresh install), the second loads them from that folder. Rows: wall-clock seconds as a rate
(ours = 1 / cold wall time, peer = 1 / warm wall time of the same command in the same run, so the
ratio is warm / cold), with the CPU seconds of the process tree and the load average in the
notes. Target (issue 15): cold <= 60 s wall on 2 cores.

``--quick`` runs ``--trials 2`` instead of the default 16 (the compile work is the same, the
trials shorter); the full benchmark runs the command exactly as the README gives it. Wall-clock
figures depend on the machine's load: on a shared machine compare the CPU seconds.

    python benchmarks/run.py --only first_run
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from timing import load_average

_REPO = Path(__file__).resolve().parent.parent


def _timed_run(args: list[str], cache_dir: str, out_dir: str) -> tuple[float, float]:
    """Wall and CPU (children, user + system) seconds of one run of the command."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=str(_REPO))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ranger_est.cli.main", "balance", "--compare", "--out", out_dir,
                    "--quiet", *args], env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def bench_first_run(quick: bool) -> list[dict]:
    args = ["--trials", "2"] if quick else []
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.path.join(tmp, "numba-cache")
        os.mkdir(cache)
        load = load_average()
        cold, cold_cpu = _timed_run(args, cache, os.path.join(tmp, "cold"))
        warm, warm_cpu = _timed_run(args, cache, os.path.join(tmp, "warm"))
    command = "ranger-est balance --compare" + (" --trials 2" if quick else "")
    return [{
        "name": "first run of the README's command (cold cache)",
        "unit": "1/s",
        "ours": 1.0 / cold,
        "peer": 1.0 / warm,
        "peer_name": "the same command with the cache the cold run wrote",
        "notes": (f"{command}: cold {cold:.1f} s wall ({cold_cpu:.1f} s CPU), warm {warm:.1f} s wall "
                  f"({warm_cpu:.1f} s CPU); {os.cpu_count()} cores, load average {load:.1f} at the start; "
                  "target cold <= 60 s wall on 2 cores"),
    }]


BENCHMARKS = [bench_first_run]
