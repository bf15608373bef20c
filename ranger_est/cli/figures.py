"""``ranger-est figures --out DIR``: write the paper's Section 4 figures as PNG files."""

from __future__ import annotations

import argparse

from ..reports.paper_figures import (
    DEFAULT_SETTINGS,
    QUICK_SETTINGS,
    figure_builders,
    write_paper_figures,
)
from .common import print_json


def register(subparsers) -> None:
    """Add the ``figures`` command."""
    p = subparsers.add_parser(
        "figures",
        help="write PNGs reproducing Figures 3, 4, 5 and B-1 ... B-8 of the paper",
        description="Simulate and sweep, then write DIR/<figure>.png for: "
        + ", ".join(figure_builders(QUICK_SETTINGS)),
    )
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    p.add_argument("--only", default="", help="comma-separated subset of figure names")
    p.add_argument("--quick", action="store_true", help="coarse sweep grids (a few seconds)")
    p.add_argument("--force", action="store_true", help="overwrite existing PNGs")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=_figures)


def _figures(args: argparse.Namespace) -> int:
    only = [name.strip() for name in args.only.split(",") if name.strip()] or None
    settings = QUICK_SETTINGS if args.quick else DEFAULT_SETTINGS
    paths = write_paper_figures(args.out, settings=settings, force=args.force, only=only, progress=args.progress)
    if args.json:
        print_json({"out": args.out, "quick": args.quick, "files": [str(p) for p in paths]})
        return 0
    for path in paths:
        print(path)
    return 0
