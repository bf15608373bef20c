"""First-run time of the README's first command, cold (empty numba cache) and warm.

``ranger-est balance --compare --out DIR`` (README, Quickstart) is run as a fresh process twice
with ``NUMBA_CACHE_DIR`` pointing at a new empty folder: the first run compiles every kernel it
uses (a fresh install), the second loads them from that folder. Rows: wall-clock seconds as a rate
(ours = 1 / cold wall time, peer = 1 / warm wall time of the same command in the same run, so the
ratio is warm / cold). The notes give, per run, the wall and CPU seconds (user + system of the
whole process tree), the CPU of the parent process and of the busiest worker, the load average
before and after, and the job's size (trials, trial length). Target (issue 15): cold <= 60 s wall
on 2 idle cores.

On a shared machine wall time measures the share of the cores a run got, so the CPU figures are
the ones to compare, and the wall time on 2 idle cores is estimated from them:

* lower bound ``max(CPU / 2, busiest worker)``: two cores do at most 2 CPU-s per second, and the
  busiest worker's tasks run one after another;
* estimate ``max(CPU / 2, parent + busiest worker)``: the parent's own work (imports, tables,
  figures, the MCAP log) runs mostly before and after the pool's, so it adds to the critical path.

Per-process CPU is sampled from ``/proc/PID/stat`` every 0.1 s (Linux; a process's last 0.1 s
before it exits may be missed; elsewhere only the total is given). ``--quick`` runs ``--trials 2``
instead of the default 16 (the compile work is the same, the trials fewer); the full benchmark
runs the command exactly as the README gives it.

    python benchmarks/run.py --only first_run
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from timing import load_average

_REPO = Path(__file__).resolve().parent.parent
_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _process_tree_cpu(root: int) -> dict[int, tuple[int, float]]:
    """pid -> (parent pid, user + system CPU s) of ``root`` and its descendants, from /proc."""
    found: dict[int, tuple[int, float]] = {}
    try:
        names = os.listdir("/proc")
    except OSError:
        return found
    stats = {}
    for name in names:
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            stats[int(name)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / _TICKS)
    tree = {root}
    grew = True
    while grew:
        grew = False
        for pid, (ppid, _) in stats.items():
            if ppid in tree and pid not in tree:
                tree.add(pid)
                grew = True
    for pid in tree:
        if pid in stats:
            found[pid] = stats[pid]
    return found


def _timed_run(args: list[str], cache_dir: str, out_dir: str) -> dict:
    """Wall, CPU (children, user + system), per-process CPU and the study size of one run."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=str(_REPO))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_before = load_average()
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "ranger_est.cli.main", "balance", "--compare", "--out",
                             out_dir, "--quiet", *args], env=env, stdout=subprocess.DEVNULL)
    seen: dict[int, tuple[int, float]] = {}
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            for pid, value in _process_tree_cpu(proc.pid).items():
                seen[pid] = value
            stop.wait(0.1)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    code = proc.wait()
    wall = time.perf_counter() - start
    stop.set()
    sampler.join()
    if code != 0:
        raise RuntimeError(f"ranger-est balance --compare exited with {code}")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    parent = seen.get(proc.pid, (0, 0.0))[1]
    workers = [c for pid, (ppid, c) in seen.items() if ppid == proc.pid]
    busiest = max(workers, default=0.0)
    with open(os.path.join(out_dir, "compare.json")) as f:
        study = json.load(f)["study"]
    return {"wall": wall, "cpu": cpu, "parent": parent, "busiest": busiest, "workers": len(workers),
            "lower": max(cpu / 2, busiest), "estimate": max(cpu / 2, parent + busiest),
            "load": (load_before, load_average()), "study": study}


def _describe(name: str, r: dict) -> str:
    return (f"{name} {r['wall']:.1f} s wall, {r['cpu']:.1f} s CPU (parent {r['parent']:.1f}, busiest of "
            f"{r['workers']} workers {r['busiest']:.1f}), load {r['load'][0]:.1f} -> {r['load'][1]:.1f}; "
            f"on 2 idle cores >= {r['lower']:.1f} s, about {r['estimate']:.1f} s")


def bench_first_run(quick: bool) -> list[dict]:
    args = ["--trials", "2"] if quick else []
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.path.join(tmp, "numba-cache")
        os.mkdir(cache)
        cold = _timed_run(args, cache, os.path.join(tmp, "cold"))
        warm = _timed_run(args, cache, os.path.join(tmp, "warm"))
    command = "ranger-est balance --compare" + (" --trials 2" if quick else "")
    size = cold["study"]
    return [{
        "name": "first run of the README's command (cold cache)",
        "unit": "1/s",
        "ours": 1.0 / cold["wall"],
        "peer": 1.0 / warm["wall"],
        "peer_name": "the same command with the cache the cold run wrote",
        "notes": (f"{command} ({size['trials']} trials of {size['seconds_per_trial']:g} s in "
                  f"{size['tables']} tables): {_describe('cold', cold)}; {_describe('warm', warm)}; "
                  f"{os.cpu_count()} cores; target cold <= 60 s wall on 2 idle cores"),
    }]


BENCHMARKS = [bench_first_run]
