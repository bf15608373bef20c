"""Helpers shared by the subcommands: JSON output, float lists, progress on a terminal."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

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


def progress(items: Iterable[T], total: int, label: str) -> Iterator[T]:
    """Yield ``items``, drawing a progress bar on stderr only when stderr is a terminal."""
    if not sys.stderr.isatty():
        yield from items
        return
    width = 30
    for i, item in enumerate(items):
        done = int(width * i / max(total, 1))
        sys.stderr.write(f"\r{label} [{'#' * done}{'.' * (width - done)}] {i}/{total}")
        sys.stderr.flush()
        yield item
    sys.stderr.write(f"\r{label} [{'#' * width}] {total}/{total}\n")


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
