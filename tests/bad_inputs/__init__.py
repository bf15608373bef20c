"""A corpus of bad inputs: damaged and foreign MCAP, CSV, telemetry text, metadata, CLI
arguments and library calls, each with its expected outcome.

Every case is a :class:`~.common.Case`: ``build(dir)`` writes its input files (all under 5 MB)
into ``dir`` and returns the call to make; the outcome is either a one-line error matching
``error`` (a ``ValueError``/``OSError`` subclass from a library call; exit code 2 and that line
on stderr from the CLI, run in-process through ``main(argv)``) or a documented recovery whose
numbers ``recovery`` checks. ``tests/test_bad_input_corpus.py`` runs every case and checks that
none raises anything else (a traceback), hangs, or takes over 2 s or 300 MB;
``tests/bad_input_corpus.py`` writes the corpus out.

Modules: :mod:`.common` (the case record, the CLI runner, the base inputs, builders),
:mod:`.mcap_cases`, :mod:`.metadata_cases`, :mod:`.text_cases` (CSV, telemetry) and
:mod:`.call_cases` (CLI, library).
"""

from __future__ import annotations

import json
from pathlib import Path

from .call_cases import cli_cases, library_cases
from .common import Case
from .mcap_cases import mcap_cases
from .metadata_cases import metadata_cases
from .text_cases import csv_cases, daq_cases


def all_cases() -> list[Case]:
    """Every case of the corpus (``kind-name`` unique)."""
    cases = mcap_cases() + metadata_cases() + csv_cases() + daq_cases() + cli_cases() + library_cases()
    names = [f"{c.kind}-{c.name}" for c in cases]
    duplicates = {n for n in names if names.count(n) > 1}
    assert not duplicates, duplicates
    return cases


def write_corpus(out: Path) -> int:
    """Write every case's inputs under ``out/KIND-NAME/`` and ``out/cases.json``; returns the count."""
    out.mkdir(parents=True, exist_ok=True)
    listing = []
    for case in all_cases():
        d = out / f"{case.kind}-{case.name}"
        d.mkdir(exist_ok=True)
        case.build(d)
        listing.append({"name": case.name, "kind": case.kind, "error": case.error,
                        "recovery": case.note if case.error is None else None})
    (out / "cases.json").write_text(json.dumps(listing, indent=1) + "\n")
    return len(listing)
