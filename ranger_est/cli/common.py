"""Helpers shared by the subcommands: JSON output, readable numbers, float lists, progress."""

from __future__ import annotations

import argparse
import contextlib
import sys
import threading
import time
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

from numba.core import event as numba_event

from .. import strict_json

T = TypeVar("T")


def print_json(obj: Any) -> None:
    """Print one strict JSON document on stdout (:func:`ranger_est.strict_json.dumps`: numpy
    values converted, NaN and infinities as null)."""
    sys.stdout.write(strict_json.dumps(obj) + "\n")


def human_number(value: Any, significant: int = 12) -> str:
    """A number for people to read: floats to ``significant`` digits, which drops binary
    round-off (``22.115000000000002`` -> ``22.115``) and keeps every digit that means something;
    integers as they are; ``-`` for None or NaN."""
    if value is None or isinstance(value, bool):
        return "-" if value is None else str(value)
    if isinstance(value, int):
        return str(value)
    x = float(value)
    if x != x:
        return "-"
    return f"{x:.{significant}g}"


def add_plugin_option(parser: argparse.ArgumentParser, dest: str = "plugins") -> None:
    """``--plugin MODULE`` (repeatable): import MODULE, which registers estimators, first."""
    parser.add_argument(
        "--plugin", action="append", default=[], dest=dest, metavar="MODULE",
        help="import MODULE first: a plugin that registers estimators (repeatable; docs/extending.md)",
    )


def float_list(text: str) -> list[float]:
    """Parse ``"0.01,0.03,0.1"`` into floats, naming the entry that is not a number."""
    out = []
    for item in text.split(","):
        item = item.strip()
        try:
            out.append(float(item))
        except ValueError:
            raise ValueError(f"{item!r} is not a number (expected a list like 0.01,0.03)") from None
    if not out:
        raise ValueError("empty list of numbers")
    return out


def add_max_record_bytes(parser) -> None:
    """Add ``--max-record-bytes`` (the log reader's limit on a record's declared size)."""
    from ..datasets.record_scan import DEFAULT_MAX_RECORD_BYTES

    def positive_int(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{text!r} is not a positive number of bytes")
        return value

    parser.add_argument(
        "--max-record-bytes", type=positive_int, default=DEFAULT_MAX_RECORD_BYTES, metavar="N",
        help=f"largest MCAP record or chunk (uncompressed) to load, bytes (default "
             f"{DEFAULT_MAX_RECORD_BYTES}); a larger one is refused as damage",
    )


#: The Monte Carlo's warm-up (the compile tasks of ``ranger_est.loop.schedule`` on freshly started
#: worker processes) still without a finished task after this long, s, is numba compiling: with a
#: warm cache its first task ends once a worker has started and loaded a loop (a few seconds), a
#: cold one takes about 20 CPU s. Compiles in this process are reported by numba's events.
WARM_UP_COMPILE_HINT_S = 20.0

#: What the compile notice says (once per command).
COMPILE_NOTICE = ("compiling kernels (first run): numba compiles them once and caches them on disk; "
                  "this takes minutes on 2 cores, later runs load them in seconds")


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 60}:{seconds % 60:02d}"


class ProgressRenderer:
    """Renders the library's ``progress(items, total, label)`` callbacks on stderr.

    On a terminal: a bar redrawn in place with the count, the elapsed time and the ETA (elapsed
    / done x remaining). Elsewhere (a pipe, a log file, CI): a line when a stage starts, a line
    at most every ``line_every_s`` seconds with the count and the ETA, and a line when it ends.
    The stage ``warm-up`` (the Monte Carlo's compile-once step on its worker processes) prints the
    compile notice when its first item takes longer than :data:`WARM_UP_COMPILE_HINT_S`; in this
    process, :func:`compile_notices` reports numba's own compile events.
    """

    def __init__(self, stream=None, *, tty: bool | None = None, line_every_s: float = 10.0,
                 clock=time.monotonic) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.tty = self.stream.isatty() if tty is None else tty
        self.line_every_s = line_every_s
        self.clock = clock
        self.compile_noticed = False

    def notice(self, text: str) -> None:
        """One line on the stream (ending a bar in progress first)."""
        self.stream.write(("\n" if self.tty else "") + text + "\n")
        self.stream.flush()

    def compile_notice(self) -> None:
        if not self.compile_noticed:
            self.compile_noticed = True
            self.notice(COMPILE_NOTICE)

    def _draw(self, label: str, done: int, total: int, start: float, final: bool = False) -> None:
        elapsed = self.clock() - start
        eta = f", ETA {_clock(elapsed / done * (total - done))}" if 0 < done < total else ""
        if self.tty:
            width = 30
            filled = int(width * done / max(total, 1))
            self.stream.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}, "
                              f"{_clock(elapsed)}{eta}   " + ("\n" if final else ""))
        elif final:
            self.stream.write(f"{label}: {done}/{total} done in {_clock(elapsed)}\n")
        else:
            self.stream.write(f"{label}: {done}/{total}, {_clock(elapsed)} elapsed{eta}\n")
        self.stream.flush()

    def __call__(self, items: Iterable[T], total: int, label: str) -> Iterator[T]:
        start = last = self.clock()
        timer = None
        if label == "warm-up":
            timer = threading.Timer(WARM_UP_COMPILE_HINT_S, self.compile_notice)
            timer.daemon = True
            timer.start()
        if not self.tty:
            self.stream.write(f"{label}: {total} to do\n")
            self.stream.flush()
        done = handed = 0
        try:
            for item in items:
                if timer is not None:
                    timer.cancel()
                    timer = None
                handed += 1
                yield item
                done = handed  # the caller asks for the next one: this one is done
                now = self.clock()
                if done < total and now - last >= (0.1 if self.tty else self.line_every_s):
                    last = now
                    self._draw(label, done, total, start)
        except GeneratorExit:
            # The caller stopped asking (it takes its items one by one and knows their number):
            # every item it took is done.
            if handed == total:
                self._draw(label, handed, total, start, final=True)
            raise
        finally:
            if timer is not None:
                timer.cancel()
        self._draw(label, done, total, start, final=True)


class _CompileListener(numba_event.Listener):
    """Calls ``on_first`` when numba starts compiling in this process (a cache miss)."""

    def __init__(self, on_first) -> None:
        self.on_first = on_first

    def on_start(self, event) -> None:
        self.on_first()

    def on_end(self, event) -> None:
        pass


@contextlib.contextmanager
def compile_notices(renderer: ProgressRenderer | None) -> Iterator[None]:
    """While the block runs, print the compile notice once when numba compiles in this process.

    numba fires ``numba:compile`` only when it compiles a function (a cache miss: first run, or a
    changed source), never when it loads one from its cache.
    """
    if renderer is None:
        yield
        return
    listener = _CompileListener(renderer.compile_notice)
    numba_event.register("numba:compile", listener)
    try:
        yield
    finally:
        numba_event.unregister("numba:compile", listener)


def add_quiet(parser) -> None:
    """Add ``--quiet`` (no progress or notices on stderr) to a subcommand's parser."""
    parser.add_argument("--quiet", action="store_true",
                        help="print no progress or notices on stderr (errors still are)")


def progress_for(args) -> ProgressRenderer | None:
    """The renderer of a command's progress, or None with ``--quiet``."""
    return None if getattr(args, "quiet", False) else ProgressRenderer()


def print_log_shows(shows: dict) -> None:
    """What a log too sparse for an estimator still shows (``datasets.sparse``), a few lines."""
    c = shows["contacts"]
    legs = []
    for leg in ("outer", "inner"):
        fraction = c[leg]["loaded_fraction"]
        loaded = "-" if fraction is None else f"{100 * fraction:.0f} % loaded"
        legs.append(f"{leg} {c[leg]['readings']} readings, {loaded}, {c[leg]['heel_strikes']} heel-strikes")
    print(f"the log shows: {c['steps']} steps counted from the contact channels ({'; '.join(legs)})")
    def g(x, spec=".4g"):
        return "-" if x is None else format(x, spec)

    for name, e in shows["robot_estimates"].items():
        print(f"  robot's own {name:<22} {e['readings']:>6} readings every {g(e['median_interval_ms'], '.0f')} ms: "
              f"last {g(e['last'])}, range {g(e['min'])} .. {g(e['max'])}, mean {g(e['mean'])}")


def add_calibration_option(parser) -> None:
    """``--calibration FILE``: start the estimators from a ``ranger-est calibrate`` file."""
    parser.add_argument("--calibration", default=None, metavar="FILE",
                        help="start the estimators from this calibration file (ranger-est calibrate; "
                             "docs/datasets.md); the JSON output records it")


def read_calibration_option(args):
    """The calibration file named by ``--calibration`` (None without one)."""
    from ..datasets.calibration_file import read_calibration

    return None if args.calibration is None else read_calibration(args.calibration)
