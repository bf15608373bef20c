"""CSV files and lab telemetry text."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

from ranger_est.datasets import csv_log
from ranger_est.datasets.ranger_daq import import_daq

from .common import (
    CSV_TICKS,
    TICKS,
    Case,
    base_csv,
    check,
    csv_import,
    cut,
    on_file,
    write_file,
)


def csv_cases() -> list[Case]:
    def lines():
        return base_csv().split("\n")

    def edit_line(k: int, change: Callable[[list[str]], list[str]]) -> Callable[[], str]:
        def make():
            ls = lines()
            ls[k] = ",".join(change(ls[k].split(",")))
            return "\n".join(ls)

        return make

    def header():
        return lines()[2].split(",")

    def col(name):
        return header().index(name)

    def set_cell(name, value, row=3):
        return edit_line(row, lambda cells: cells[: col(name)] + [value] + cells[col(name) + 1:])

    c = []
    add = c.append

    def imp(name, content, error=None, recovery=None, note=""):
        add(Case(name, "csv", csv_import(content), error, recovery, note))

    imp("empty-file", "", r"in\.csv: no header row")
    imp("only-comments", "# a comment\n# another\n", r"in\.csv: no header row")
    imp("bom", lambda: "\ufeff" + base_csv(), recovery=lambda r: check(r["ticks"] == CSV_TICKS and r["truth"]),
        note="a UTF-8 byte-order mark is ignored")
    imp("crlf-line-ends", lambda: base_csv().replace("\n", "\r\n"),
        recovery=lambda r: check(r["ticks"] == CSV_TICKS), note="CRLF line ends read")
    imp("4MB-line", lambda: base_csv() + "1," + "9" * 4_000_000 + "\n", r"in\.csv:\d+: a cell is longer than 131072 characters")
    imp("4MB-quoted-cell", lambda: base_csv() + '"' + "x" * 4_000_000 + '"\n', r"in\.csv:\d+: a cell is longer than")
    imp("not-utf8", lambda: base_csv().encode() + b"\xff\xfe\x00bad\n", r"in\.csv:\d+: not UTF-8 text|in\.csv:\d+: not CSV")
    imp("nul-byte", lambda: base_csv() + "0,\x00,1\n", r"in\.csv:\d+: not CSV \(line contains NUL\)|cells, the header has")
    imp("unknown-column", edit_line(2, lambda h: h + ["hip_pmw"]), r"in\.csv: unknown column\(s\) hip_pmw")
    imp("duplicate-column", edit_line(2, lambda h: h[:1] + h[:1] + h[2:]), r"in\.csv: a column is named twice|missing frame")
    imp("missing-frame-column", lambda: _drop_column("gyro_outer_adc"), r"in\.csv: missing frame column\(s\) gyro_outer_adc")
    imp("partial-truth-columns", lambda: _drop_column("truth.theta_outer"), r"truth columns are partial; missing truth.theta_outer")
    imp("row-too-short", edit_line(3, lambda cells: cells[:-1]), r"in\.csv:4: \d+ cells, the header has \d+")
    imp("row-too-long", edit_line(3, lambda cells: cells + ["1"]), r"in\.csv:4: \d+ cells, the header has \d+")
    imp("t_ms-word", set_cell("t_ms", "abc"), r"in\.csv:4 t_ms: 'abc' is not an integer")
    imp("t_ms-fraction", set_cell("t_ms", "1.5"), r"in\.csv:4 t_ms: '1.5' is not an integer")
    imp("t_ms-2e13", set_cell("t_ms", "20000000000000"), r"in\.csv:4 t_ms: 20000000000000 is outside")
    imp("t_ms-1e20", set_cell("t_ms", "100000000000000000000"), r"in\.csv:4 t_ms: 100000000000000000000 is outside")
    imp("stance-257", set_cell("truth.stance", "257"), r"in\.csv:4 truth.stance: 257 is outside 0..255")
    imp("contact-minus-1", set_cell("truth.contact_outer", "-1"), r"in\.csv:4 truth.contact_outer: -1 is outside 0..255")
    imp("gyro-word", set_cell("gyro_outer_adc", "abc"), r"in\.csv:4 gyro_outer_adc: 'abc' is not a number")
    imp("gyro-inf-kept", set_cell("gyro_outer_adc", "inf"),
        recovery=lambda r: check(r["ticks"] == CSV_TICKS), note="inf is a value the log keeps (info counts it)")
    imp("truth-cells-empty", lambda: _empty_truth_cells(3), r"in\.csv:4: the truth cells are empty")
    imp("header-only", lambda: "\n".join(lines()[:3]) + "\n", recovery=lambda r: check(r["ticks"] == 0),
        note="a header without rows is an empty log")
    imp("quoted-newline-cell", set_cell("gyro_outer_adc", '"1\n2"'), r"in\.csv:\d+ gyro_outer_adc: '1\\n2' is not a number")
    add(Case("missing-file", "csv", lambda d: (lambda: csv_log.import_csv(d / "absent.csv", d / "o.mcap")),
             r"absent\.csv: no such file"))
    add(Case("export-of-a-truncated-log", "csv",
              on_file("in.mcap", lambda: cut(0.5), lambda p, d: csv_log.export_csv(p, d / "o.csv")),
              r"truncated"))
    add(Case("export-of-a-truncated-log-salvaged", "csv",
              on_file("in.mcap", lambda: cut(0.5), lambda p, d: csv_log.export_csv(p, d / "o.csv", salvage=True)),
              recovery=lambda r: check(0 < r["ticks"] < TICKS), note="the intact ticks exported"))
    return c


def _drop_column(name: str) -> str:
    ls = base_csv().split("\n")
    k = ls[2].split(",").index(name)
    return "\n".join(
        ",".join(cells[:k] + cells[k + 1:]) if i >= 2 and line else line
        for i, line in enumerate(ls)
        for cells in [line.split(",")]
    )


def _empty_truth_cells(row: int) -> str:
    ls = base_csv().split("\n")
    head = ls[2].split(",")
    cells = ls[row].split(",")
    ls[row] = ",".join("" if h.startswith("truth.") else v for h, v in zip(head, cells, strict=True))
    return "\n".join(ls)


def daq_cases() -> list[Case]:
    good = "145\t0.25\t1000\n14\t0.1\t1000\n142\t0.3\t1001\n145\t0.5\t1002\n"

    def imp(name, text, error=None, recovery=None, note="", table=None):
        def build(d):
            path = write_file("in.txt", text)(d)
            table_path = write_file("table.csv", table)(d) if table is not None else None
            return lambda: import_daq(path, d / "out.mcap", channel_table=table_path)

        return Case(name, "daq", build, error, recovery, note)

    c = [
        imp("valid-small", good, recovery=lambda r: check(r["ticks"] == 2 and r["readings"] == 4),
            note="two frames (1000, 1002 ms), UI_ROLL kept as an extra channel"),
        imp("ms-inf", "145\t0.25\tinf\n", r"in\.txt:1: .*(timestamp|ms)"),
        imp("ms-1e30", "145\t0.25\t1e30\n", r"in\.txt:1: .*(timestamp|ms)"),
        imp("ms-fraction", "145\t0.25\t200.7\n", r"in\.txt:1: .*(timestamp|ms)"),
        imp("ms-nan", "145\t0.25\tnan\n", r"in\.txt:1: .*(timestamp|ms)"),
        imp("ms-word", "145\t0.25\tnoon\n", r"in\.txt:1:"),
        imp("value-word", "145\tabc\t1000\n", r"in\.txt:1:"),
        imp("value-inf-on-angle", "14\tinf\t1000\n145\t0.1\t1000\n",
            recovery=lambda r: check(r["ticks"] == 1), note="an infinite angle is kept (replay treats it as absent)"),
        imp("value-nan", "14\tnan\t1000\n145\t0.1\t1000\n",
            recovery=lambda r: check(r["ticks"] == 1), note="a NaN value is no reading"),
        imp("two-fields", "145\t0.25\n", r"in\.txt:1: expected 3 tab-separated fields"),
        imp("four-fields", "145\t0.25\t1000\t9\n", r"in\.txt:1: expected 3 tab-separated fields"),
        imp("negative-id", "-5\t0.25\t1000\n", r"in\.txt:1: negative channel id"),
        imp("id-word", "gyro\t0.25\t1000\n", r"in\.txt:1:"),
        imp("id-5000-digits", "9" * 5000 + "\t0.25\t1000\n", r"in\.txt:1:"),
        imp("not-utf8", b"145\t0.25\t1000\n\xff\xfe\n", r"in\.txt:?\d*: not (a )?UTF-8"),
        imp("empty-file", "", recovery=lambda r: check(r["ticks"] == 0), note="no readings: an empty log"),
        imp("66000-distinct-ids", lambda: "".join(f"{1000 + k}\t1.0\t{k}\n" for k in range(66000)),
            r"in\.txt: 66000 channels without a frame field"),
        imp("table-duplicate-name", good, r"table\.csv: channel name UI_ROLL is used by ids 142 and \d+",
            table=lambda: _table_text() + "UI_ROLL,0,x,y,z\n"),
        imp("table-empty", good, r"table\.csv: the channel table defines no channel", table=""),
        imp("table-bad-name", good, r"table\.csv:1: 'bad name!' is not a channel name", table="bad name!,0\n"),
        imp("table-lacks-mapped-channel", good, r"table\.csv", table=lambda: _table_text().replace("MCH_ANGLE", "MCH_ANGEL")),
        imp("table-with-bom", good, recovery=lambda r: check(r["ticks"] == 2),
            table=lambda: "\ufeff" + _table_text(), note="a byte-order mark is ignored"),
        Case("missing-file", "daq", lambda d: (lambda: import_daq(d / "absent.txt", d / "o.mcap")), r"absent\.txt: no such"),
        Case("missing-table", "daq", on_file("in.txt", good, lambda p, d: import_daq(p, d / "o.mcap", channel_table=d / "absent.csv")),
             r"absent\.csv: no such"),
    ]
    return c


@cache
def _table_text() -> str:
    """A channel table in the lab's format: line k (not counting comments) defines id k."""
    from ranger_est.datasets.daq_tables import builtin_channel_table

    table = builtin_channel_table()
    names = [table[k].name if k in table else f"SPARE_{k}" for k in range(max(table) + 1)]
    return "# name,default,source,destination,comment\n" + "".join(f"{n},0,src,dst,\n" for n in names)


