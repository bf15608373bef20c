"""``ranger-est bench --out DIR``: the drift and noise report of every estimator on every dataset."""

from __future__ import annotations

import argparse

from ..reports.bench import bench
from ..reports.log_report import bench_log
from ..reports.render import check_outputs, write_report
from ..reports.report import BenchSettings
from .common import (
    add_calibration_option,
    add_plugin_option,
    print_json,
    print_log_shows,
    read_calibration_option,
)


def _names(text: str | None) -> tuple[str, ...]:
    if text is None:
        return ()
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise ValueError("empty list of names; give a comma-separated list such as rest,balance")
    return names


def register(subparsers) -> None:
    """Add the ``bench`` command."""
    p = subparsers.add_parser(
        "bench",
        help="report drift (Table 3), rate noise (Table 4), RMSE, NEES and figures per estimator",
        description=(
            "Run every registered estimator (or --estimators) on seeded trials of every standard "
            "dataset (or --datasets), or on one log (--log), and write DIR/report.md, "
            "DIR/report.html, DIR/results.json and the figures. The same command writes the same "
            "bytes; --timing adds the (machine-dependent) estimator throughput."
        ),
    )
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    p.add_argument("--datasets", default=None, help="comma-separated datasets: registered scenarios and rest-standby (default: all)")
    p.add_argument("--estimators", default=None, help="comma-separated estimator names (default: all)")
    p.add_argument("--log", default=None, help="report on this .mcap log instead of the datasets")
    p.add_argument("--quick", action="store_true", help="3 trials of 12 s, closed loop 2 trials of 5 s (about 1 min with a warm "
                        "numba cache, minutes on a first run: docs/reports.md)")
    p.add_argument("--trials", type=int, default=None, help="trials per dataset (default 10; quick 3)")
    p.add_argument("--controllers", default=None,
                   help="closed-loop controllers, comma-separated, or 'none' (default lqr,robust; quick lqr)")
    p.add_argument("--workers", type=int, default=1, help="processes for the closed-loop trials (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first trial (default 0)")
    p.add_argument("--timing", action="store_true", help="measure estimator throughput (not reproducible)")
    p.add_argument("--force", action="store_true", help="overwrite an existing report in DIR")
    p.add_argument("--json", action="store_true", help="print results.json's document on stdout")
    add_calibration_option(p)
    add_plugin_option(p)
    p.set_defaults(handler=_bench)


def _bench(args: argparse.Namespace) -> int:
    changes = {"estimators": _names(args.estimators), "datasets": _names(args.datasets),
               "seed": args.seed, "timing": args.timing, "workers": args.workers}
    if args.trials is not None:
        changes["trials"] = args.trials
    if args.controllers is not None:
        changes["closed_loop_controllers"] = () if args.controllers == "none" else _names(args.controllers)
    settings = BenchSettings.quick(**changes) if args.quick else BenchSettings(**changes)
    if args.log is not None and args.datasets is not None:
        raise ValueError("--log and --datasets exclude each other: a log report uses the log only")
    if args.calibration is not None and args.log is None:
        raise ValueError("--calibration needs --log: a calibration belongs to the log it was made from")
    check_outputs(args.out, force=args.force)
    if args.log is not None:
        report = bench_log(args.log, settings.estimators, settings, calibration=read_calibration_option(args))
    else:
        report = bench(settings, progress=args.progress)
    paths = write_report(report, args.out, force=args.force)
    too_sparse = (report.results.get("log") or {}).get("too_sparse") or {}
    if args.json:
        print_json(report.results)
        return 0
    for reason in too_sparse.values():
        print(reason)
    shows = report.results["log"]["log_shows"] if too_sparse else None
    if shows:
        print_log_shows(shows)
    for name, c in ((report.results.get("log") or {}).get("consistency") or {}).items():
        if c["flags"]:
            fractions = {k: "-" if c[k] is None else f"{c[k]:.3g}"
                         for k in ("nis_in_band_fraction", "nees_in_band_fraction")}
            print(f"flagged: {name}: {', '.join(c['flags'])} (NIS in band {fractions['nis_in_band_fraction']}, "
                  f"NEES in band {fractions['nees_in_band_fraction']})")
    for path in paths:
        print(path)
    return 0
