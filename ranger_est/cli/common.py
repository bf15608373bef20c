"""Helpers shared by the subcommands: JSON output, float lists, progress on a terminal."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

T = TypeVar("T")


def _jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays and non-finite floats into JSON-compatible values."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def print_json(obj: Any) -> None:
    """Print one JSON document on stdout (numpy values converted, NaN/inf as null)."""
    json.dump(_jsonable(obj), sys.stdout, indent=2, sort_keys=False)
    sys.stdout.write("\n")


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
