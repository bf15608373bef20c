"""Rendering and writing a report: Markdown, self-contained HTML, ``results.json``, PNGs.

Besides headings, paragraphs, tables and images (:mod:`.document`), a document may hold
``("list", items)`` (a bulleted list) and ``("toc",)``: the table of contents, a linked list of
the document's ``h2`` headings. Each heading's anchor is :func:`heading_anchors`' slug, the one
GitHub gives a Markdown heading, and the ``id`` of the HTML heading, so the links work in both.

Every file is written atomically (:func:`ranger_est.datasets.atomic.atomic_output`) and an
existing one is replaced only with ``force``; the same report gives the same bytes.
"""

from __future__ import annotations

import base64
import html
import os
import re
from collections.abc import Iterable
from pathlib import Path

from .. import strict_json
from ..datasets.atomic import atomic_output, check_output
from .report import Report


def heading_anchors(blocks: list) -> list[str]:
    """The anchor of each heading block, in order: GitHub's slug of the heading's text (code
    spans unwrapped; lower case; every character but letters, digits, ``_``, ``-`` and spaces
    dropped; spaces as ``-``), with ``-1``, ``-2``, ... on repeats, as GitHub numbers them."""
    anchors, seen = [], {}
    for block in blocks:
        if block[0] in ("h1", "h2", "h3"):
            slug = re.sub(r"[^\w\- ]", "", block[1].replace("`", "").replace("\n", " ").lower()).replace(" ", "-")
            count = seen.get(slug, 0)
            seen[slug] = count + 1
            anchors.append(slug if count == 0 else f"{slug}-{count}")
    return anchors


def _contents(blocks: list) -> list[tuple[str, str]]:
    """(text, anchor) of the document's h2 headings."""
    headings = [b for b in blocks if b[0] in ("h1", "h2", "h3")]
    return [(b[1], a) for b, a in zip(headings, heading_anchors(blocks), strict=True) if b[0] == "h2"]


def render_markdown(blocks: list) -> str:
    """The document as GitHub-flavoured Markdown (images by relative file name)."""
    out = []
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + _md_text(block[1]).replace("\n", " "))
        elif kind == "p":
            out.append(_md_text(block[1]))
        elif kind == "list":
            out.append("\n".join("- " + _md_text(item).replace("\n", " ") for item in block[1]))
        elif kind == "toc":
            out.append("**Contents**\n\n" + "\n".join(
                f"- [{_md_text(text).replace('[', '&#91;').replace(']', '&#93;')}](#{anchor})"
                for text, anchor in _contents(blocks)))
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
    anchors = iter(heading_anchors(blocks))
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2", "h3"):
            body.append(f'<{kind} id="{html.escape(next(anchors))}">{_inline_code(block[1])}</{kind}>')
        elif kind == "p":
            body.append(f"<p>{_inline_code(block[1])}</p>")
        elif kind == "list":
            body.append("<ul>" + "".join(f"<li>{_inline_code(item)}</li>" for item in block[1]) + "</ul>")
        elif kind == "toc":
            links = "".join(f'<li><a href="#{html.escape(anchor)}">{_inline_code(text)}</a></li>'
                            for text, anchor in _contents(blocks))
            body.append(f"<nav><strong>Contents</strong><ul>{links}</ul></nav>")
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
