"""``ranger-est calibrate LOG [--out CAL.json] [--json]``: sensor and balance constants from a log."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..datasets.atomic import check_output
from ..datasets.calibration_file import (
    CalibrationFile,
    calibration_document,
    file_sha256,
    write_calibration,
)
from ..datasets.dataset import read_dataset
from ..datasets.replay import estimator_context
from ..fusion.calibration import calibrate
from ..fusion.calibration_record import PARAMETERS
from .common import human_number, print_json


def register(subparsers) -> None:
    """Add the ``calibrate`` command."""
    p = subparsers.add_parser(
        "calibrate",
        help="estimate gyro offsets and scales, backlash, accelerometer offsets, ankle compliance "
             "and the balance point, with 1-sigma uncertainties, from a log",
        description=(
            "Smooth the EKF over LOG and fit what it does not carry (docs/fusion.md, 'Calibration "
            "from a log'); each parameter the log does not reveal is reported with the reason. "
            "--out writes the calibration file that replay, bench --log and balance take with "
            "--calibration (docs/datasets.md)."
        ),
    )
    p.add_argument("log", help="input .mcap log")
    p.add_argument("--out", default=None, help="write the calibration file here (JSON)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out")
    p.add_argument("--json", action="store_true", help="print the calibration document on stdout")
    p.set_defaults(handler=_calibrate)


def _calibrate(args: argparse.Namespace) -> int:
    if args.out is not None:
        check_output(args.out, args.force)  # refuse before the minutes of smoothing
    dataset = read_dataset(args.log)
    started = time.perf_counter()
    calibration = calibrate(dataset.frames, estimator_context(dataset.metadata))
    seconds = time.perf_counter() - started
    result = CalibrationFile(calibration, Path(args.log).name, file_sha256(args.log))
    if args.out is not None:
        write_calibration(args.out, result, force=args.force)
    if args.json:
        print_json({**calibration_document(result), "out": args.out, "ticks": len(dataset.frames),
                    "seconds": seconds})
        return 0
    print(f"calibrated {len(dataset.frames)} ticks of {args.log} in {seconds:.1f} s"
          + (f" (release at tick {calibration.release_tick})" if calibration.release_tick is not None else ""))
    for name, (unit, _) in PARAMETERS.items():
        v = calibration.values[name]
        if v.identified:
            print(f"  {name:<36} {human_number(v.value, 6):>12} +- {human_number(v.sigma, 3):<9} {unit}")
        else:
            print(f"  {name:<36} {'not identified':>12}    {v.reason}")
    if args.out is not None:
        print(args.out)
    return 0
