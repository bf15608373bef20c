"""The bad-input corpus (tests/bad_inputs): every case gives its expected one-line error
or its documented recovery, never a traceback, within 2 s and 300 MB.

Time is the CPU time of the call (this process), which the load of a shared machine does not
inflate; the wall time is bounded by an alarm after 30 s that fails a case that hangs. Memory is
the peak of Python's allocations during the call (``tracemalloc``: numpy's arrays and the
decompressed chunks are Python allocations), and, as a second measure, the growth of the
process's peak RSS. tracemalloc slows allocation-heavy code (3-4x for a 66,000-line telemetry
file), so a case over the time limit with it on is timed again without it.
"""

import re
import resource
import signal
import time
import tracemalloc

import pytest
from bad_inputs import all_cases
from bad_inputs.common import base_csv, base_log, foreign_log, run_cli

from ranger_est.datasets import scenarios

CASES = all_cases()
TIME_LIMIT_S = 2.0
MEMORY_LIMIT_BYTES = 300 * 2**20
HANG_S = 30


class Hang(Exception):
    pass


@pytest.fixture(scope="module", autouse=True)
def warm_up(tmp_path_factory):
    """Imports, the base inputs and a first read, so that no case pays for them."""
    base_log(), base_csv(), foreign_log()
    scenarios.generate("rest", seed=1, seconds=0.01)  # compiles the sensor kernels, if not cached
    d = tmp_path_factory.mktemp("warm")
    (d / "in.mcap").write_bytes(base_log())
    assert run_cli(["dataset", "info", str(d / "in.mcap")]).code == 0
    assert run_cli(["replay", str(d / "in.mcap"), "--estimators", "corpus_hold", "--out", str(d / "o.mcap")]).code == 0


def test_the_corpus_is_large_and_covers_every_kind():
    kinds = {c.kind for c in CASES}
    assert len(CASES) >= 150 and kinds == {"mcap", "csv", "daq", "metadata", "cli", "library"}
    assert all(c.error is not None or c.recovery is not None for c in CASES)


def _alarm(signum, frame):
    raise Hang()


def _untraced_cpu_time(case, folder) -> float:
    """CPU time of the case's call built afresh in ``folder``, without tracemalloc."""
    folder.mkdir()
    call = case.build(folder)
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(HANG_S)
    start = time.process_time()
    try:
        call()
    except (ValueError, OSError):
        pass  # the outcome is checked on the first call
    finally:
        elapsed = time.process_time() - start
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    return elapsed


@pytest.mark.parametrize("case", CASES, ids=[f"{c.kind}-{c.name}" for c in CASES])
def test_case(case, tmp_path):
    call = case.build(tmp_path)
    for path in tmp_path.rglob("*"):
        assert path.stat().st_size < 5 * 10**6, f"input {path.name} is not under 5 MB"
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(HANG_S)
    tracemalloc.start()
    start = time.process_time()
    error = result = None
    try:
        result = call()
    except Hang:
        pytest.fail(f"{case.name}: still running after {HANG_S} s")
    except (ValueError, OSError) as exc:  # LogError, ParameterError and the like: one line
        error = exc
    finally:
        elapsed = time.process_time() - start
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    rss_growth = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - rss_before
    if elapsed >= TIME_LIMIT_S:  # tracemalloc's bookkeeping slows allocation-heavy calls 3-4x
        elapsed = _untraced_cpu_time(case, tmp_path / "untraced")
    assert elapsed < TIME_LIMIT_S, f"{case.name} took {elapsed:.2f} s of CPU"
    assert peak < MEMORY_LIMIT_BYTES, f"{case.name} allocated {peak / 2**20:.0f} MB"
    assert rss_growth < MEMORY_LIMIT_BYTES, f"{case.name} grew the RSS by {rss_growth / 2**20:.0f} MB"
    if case.error is not None:
        assert error is not None, f"{case.name}: expected an error, got {result!r:.200}"
        message = str(error)
        assert "\n" not in message, message
        assert re.search(case.error, message), message
    else:
        assert error is None, f"{case.name}: expected a recovery ({case.note}), got {error}"
        case.recovery(result)
