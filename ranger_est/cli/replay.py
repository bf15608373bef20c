"""``ranger-est replay LOG --estimators NAME,... --out OUT.mcap``: run estimators over a log."""

from __future__ import annotations

import argparse

from ..datasets.error_score import SCORE_NAMES
from ..datasets.quality import InputPolicy
from ..datasets.replay import replay
from ..fusion.registry import available, parse_names
from .common import (
    add_calibration_option,
    add_max_record_bytes,
    add_plugin_option,
    print_json,
    print_log_shows,
    read_calibration_option,
)

_LABELS = ("rms theta", "rms phi", "rms theta'", "rms phi'", "max |theta|", "|theta| 10s",
           "|theta| 60s", "|theta| end")


def register(subparsers) -> None:
    """Add the ``replay`` command."""
    p = subparsers.add_parser(
        "replay",
        help="run registered estimators over a log, write estimates and errors, score them",
        description=(
            "Stream LOG through each estimator, write /ranger/estimate/NAME (and, when LOG has "
            "truth, /ranger/error/NAME) to OUT, and print RMS and max errors. Registered: "
            + ", ".join(available())
        ),
    )
    p.add_argument("log", help="input .mcap log")
    p.add_argument("--estimators", required=True, help="comma-separated estimator names")
    p.add_argument("--out", required=True, help="output .mcap")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument("--salvage", action="store_true", help="read past damaged chunks of LOG")
    add_max_record_bytes(p)
    p.add_argument("--gap-ms", type=float, default=None, help="gap threshold, ms (default 20)")
    p.add_argument("--smooth", action="store_true",
                   help="also write /ranger/estimate/NAME-smoothed: fixed-interval RTS over the whole log")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    add_calibration_option(p)
    add_plugin_option(p)
    p.set_defaults(handler=_replay)


def _replay(args: argparse.Namespace) -> int:
    names = parse_names(args.estimators)
    policy = InputPolicy() if args.gap_ms is None else InputPolicy(gap_ms=args.gap_ms)
    result = replay(
        args.log,
        names,
        args.out,
        force=args.force,
        salvage=args.salvage,
        max_record_bytes=args.max_record_bytes,
        policy=policy,
        progress=args.progress,
        smooth=args.smooth,
        calibration=read_calibration_option(args),
    )
    if args.json:
        print_json(result.as_json())
        return 0
    bad = result.input
    print(f"replayed {result.ticks} ticks of {args.log} into {args.out}"
          + (f" from the calibration {args.calibration}" if args.calibration else ""))
    print(
        f"input: {bad['duplicate_timestamps']} duplicate and {bad['out_of_order_timestamps']} "
        f"out-of-order timestamps dropped, {bad['gaps']} gaps, "
        f"{bad['ticks_flagged_input_missing']} ticks flagged input_missing"
    )
    if bad["empty_fields"]:
        print(f"frame fields never present in the log: {', '.join(bad['empty_fields'])}")
    for reason in result.too_sparse.values():
        print(reason)
    if result.log_shows is not None:
        print_log_shows(result.log_shows)
    print(f"{'estimator':<14}" + "".join(f"{label:>13}" for label in _LABELS))
    for name, scores in result.scores.items():
        cells = "".join(f"{'-' if scores[k] is None else f'{scores[k]:.3g}':>13}" for k in SCORE_NAMES)
        print(f"{name:<14}{cells}")
    print("(errors in rad and rad/s; '-' where the log is too short or has no truth)")
    return 0
