"""Progress on stderr: a bar with an ETA on a terminal, stage lines in a pipe, the compile
notice when numba really compiles, ``--quiet``; library code prints nothing itself."""

import argparse
import io
import os
import subprocess
import sys
import textwrap
import time

import numba
import pytest

from ranger_est.cli import common
from ranger_est.cli.common import COMPILE_NOTICE, ProgressRenderer, compile_notices
from ranger_est.cli.main import build_parser, main


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_pipe_gets_a_line_per_stage_and_eta_lines():
    stream, clock = io.StringIO(), FakeClock()
    renderer = ProgressRenderer(stream, tty=False, line_every_s=10.0, clock=clock)
    for _ in renderer(range(5), 5, "trials"):
        clock.t += 4.0  # each item takes 4 s
    lines = stream.getvalue().splitlines()
    # Items end at 4, 8, 12, 16, 20 s: a line at 12 s (>= 10 s after the start), then the end.
    assert lines == ["trials: 5 to do", "trials: 3/5, 0:12 elapsed, ETA 0:08", "trials: 5/5 done in 0:20"]


def test_a_caller_taking_items_one_by_one_gets_its_end_line():
    stream, clock = io.StringIO(), FakeClock()
    items = iter(ProgressRenderer(stream, tty=False, clock=clock)(["a", "b"], 2, "bench"))
    for _ in range(2):  # as reports.bench takes its jobs: next() per job, never exhausting it
        next(items)
        clock.t += 5.0
    del items
    assert stream.getvalue().splitlines() == ["bench: 2 to do", "bench: 2/2 done in 0:10"]


def test_terminal_bar_redraws_in_place_with_an_eta():
    stream, clock = io.StringIO(), FakeClock()
    renderer = ProgressRenderer(stream, tty=True, clock=clock)
    for _ in renderer(range(4), 4, "bench"):
        clock.t += 30.0
    text = stream.getvalue()
    assert "\rbench [#######.......................] 1/4, 0:30, ETA 1:30" in text
    assert text.endswith("4/4, 2:00   \n") and text.count("\n") == 1


def test_warm_up_that_outlasts_a_cache_load_prints_the_compile_notice(monkeypatch):
    monkeypatch.setattr(common, "WARM_UP_COMPILE_HINT_S", 0.05)
    stream = io.StringIO()
    renderer = ProgressRenderer(stream, tty=False)

    def slow():
        time.sleep(0.3)
        yield 1

    list(renderer(slow(), 1, "warm-up"))
    list(renderer(iter([1]), 1, "warm-up"))  # fast: no second notice
    assert stream.getvalue().count(COMPILE_NOTICE) == 1
    stream = io.StringIO()
    list(ProgressRenderer(stream, tty=False)(iter([1, 2]), 2, "warm-up"))
    assert COMPILE_NOTICE not in stream.getvalue()


def test_compile_notice_fires_on_a_compile_in_this_process():
    stream = io.StringIO()
    renderer = ProgressRenderer(stream, tty=False)

    @numba.njit
    def twice(x):
        return 2 * x

    with compile_notices(renderer):
        assert twice(3) == 6  # compiled now
    assert stream.getvalue() == COMPILE_NOTICE + "\n"
    stream.truncate(0)
    stream.seek(0)
    renderer.compile_noticed = False
    with compile_notices(renderer):
        assert twice(4) == 8  # already compiled: no event
    assert stream.getvalue() == ""


def test_a_kernel_loaded_from_the_cache_is_not_a_compile(tmp_path):
    """numba fires its compile event on a cache miss only: the second process, which loads the
    kernel from the disk cache, prints no notice."""
    (tmp_path / "cached_kernel.py").write_text(textwrap.dedent("""
        import numba

        @numba.njit(cache=True)
        def add_one(x):
            return x + 1
    """))
    script = textwrap.dedent("""
        import sys
        from ranger_est.cli.common import ProgressRenderer, compile_notices
        import cached_kernel
        with compile_notices(ProgressRenderer(sys.stdout, tty=False)):
            assert cached_kernel.add_one(1) == 2
    """)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path), *sys.path]),
               NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    first = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    second = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True)
    assert first.stdout == COMPILE_NOTICE + "\n" and second.stdout == ""


def test_every_command_takes_quiet():
    parser = build_parser()

    def leaves(p, path=()):
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs:
            yield path, p
        for a in subs:
            for name, child in a.choices.items():
                yield from leaves(child, (*path, name))

    found = list(leaves(parser))
    assert len(found) >= 12
    for path, p in found:
        assert "--quiet" in p._option_string_actions, path


def test_balance_shows_its_stages_in_a_pipe_and_quiet_silences_them(capsys):
    argv = ["balance", "--estimator", "truth", "--controller", "standby", "--trials", "2",
            "--seconds", "0.5", "--workers", "1", "--json"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "balance: 2 to do" in err and "balance: 2/2 done in" in err
    assert main([*argv, "--quiet"]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("workers", [1, 2])
def test_the_library_prints_nothing_itself(capfd, workers):
    from ranger_est.loop.config import ClosedLoopConfig, HandlingProcedure
    from ranger_est.loop.monte_carlo import run_study

    config = ClosedLoopConfig(balance_s=0.3, procedure=HandlingProcedure(calibration_s=0.1))
    calls = []

    def record(items, total, label):
        calls.append((label, total))
        yield from items

    run_study(config, [("truth", "lqr")], seed=0, trials=2, workers=workers, progress=record)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert calls == ([("balance", 2)] if workers == 1 else [("warm-up", 1), ("balance", 2)])
