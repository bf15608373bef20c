"""Rendering and writing a report: Markdown, self-contained HTML, ``results.json``, PNGs.

Every file is written atomically (:func:`ranger_est.datasets.atomic.atomic_output`) and an
existing one is replaced only with ``force``; the same report gives the same bytes.
"""

from __future__ import annotations

import base64
import html
import os
from collections.abc import Iterable
from pathlib import Path

from .. import strict_json
from ..datasets.atomic import atomic_output, check_output
from .report import Report


def render_markdown(blocks: list) -> str:
    """The document as GitHub-flavoured Markdown (images by relative file name)."""
    out = []
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + _md_text(block[1]).replace("\n", " "))
        elif kind == "p":
            out.append(_md_text(block[1]))
        elif kind == "table":
            header, rows = block[1], block[2]
            lines = ["| " + " | ".join(_md_cell(h) for h in header) + " |", "|" + "---|" * len(header)]
            lines += ["| " + " | ".join(_md_cell(c) for c in r) + " |" for r in rows]
            out.append("\n".join(lines))
        elif kind == "img":
            out.append(f"![{block[2]}]({block[1]})")
    return "\n\n".join(out) + "\n"


def _md_cell(value) -> str:
    return _md_text(str(value)).replace("|", "\\|").replace("\n", " ")


def _md_text(text: str) -> str:
    """Text with ``code`` spans as Markdown: outside the spans ``&``, ``<`` and ``>`` become
    entities, so a file name (a log's path) cannot inject HTML, backticks in it or not."""
    parts = text.split("`")
    return "`".join(p if i % 2 else html.escape(p, quote=False) for i, p in enumerate(parts))


def _inline_code(text: str) -> str:
    parts = html.escape(text, quote=False).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def render_html(blocks: list, pngs: dict[str, bytes]) -> str:
    """The document as one self-contained HTML page (figures embedded as base64 PNG)."""
    body = []
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2", "h3"):
            body.append(f"<{kind}>{_inline_code(block[1])}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline_code(block[1])}</p>")
        elif kind == "table":
            head = "".join(f"<th>{_inline_code(h)}</th>" for h in block[1])
            rows = "".join("<tr>" + "".join(f"<td>{_inline_code(str(c))}</td>" for c in r) + "</tr>" for r in block[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "img" and block[1] in pngs:
            data = base64.b64encode(pngs[block[1]]).decode("ascii")
            caption = html.escape(block[2])
            body.append(f'<figure><img alt="{caption}" src="data:image/png;base64,{data}">'
                        f"<figcaption>{caption}</figcaption></figure>")
    style = ("body{font-family:sans-serif;max-width:72em;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.2em .5em;"
             "text-align:right}td:first-child,th:first-child{text-align:left}img{max-width:100%}"
             "figcaption{font-size:90%;color:#444}")
    title = html.escape(next((b[1] for b in blocks if b[0] == "h1"), "report"))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{title}</title><style>{style}</style></head><body>\n"
            + "\n".join(body) + "\n</body></html>\n")


def _json_text(results: dict) -> str:
    """``results.json``'s text: strict JSON (NaN and infinities as null), non-ASCII kept."""
    return strict_json.dumps(results, ensure_ascii=False) + "\n"


def output_paths(out_dir: str | os.PathLike, png_names: Iterable[str] = ()) -> list[Path]:
    """The files a report writes into ``out_dir``."""
    out = Path(out_dir)
    return [out / "report.md", out / "report.html", out / "results.json"] + [out / n for n in png_names]


def check_outputs(out_dir: str | os.PathLike, *, force: bool) -> None:
    """Refuse an output directory that already holds a report, unless ``force`` (checked early)."""
    for path in output_paths(out_dir):
        check_output(path, force)


def write_report(report: Report, out_dir: str | os.PathLike, *, force: bool = False) -> list[Path]:
    """Write the report's files into ``out_dir`` (created if missing), each atomically.

    Returns
    -------
    list of Path
        The files written: report.md, report.html, results.json, then the PNGs by name.
    """
    paths = output_paths(out_dir, report.pngs)
    for path in paths:
        check_output(path, force)
    contents = [
        render_markdown(report.blocks).encode("utf-8"),
        render_html(report.blocks, report.pngs).encode("utf-8"),
        _json_text(report.results).encode("utf-8"),
    ] + list(report.pngs.values())
    for path, data in zip(paths, contents, strict=True):
        with atomic_output(path, force=force) as f:
            f.write(data)
    return paths
