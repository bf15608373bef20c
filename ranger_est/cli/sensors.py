"""``ranger-est sensors``: the sensor models' drift and noise at rest against Tables 3 and 4."""

from __future__ import annotations

import argparse

from ..reports.noise_study import rest_noise_study
from ..sensors.gyro_noise import PAPER_TABLE3, PAPER_TABLE4
from .common import print_json


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "sensors",
        help="sensor-model studies (drift and noise at rest, Tables 3-4)",
        description="Studies of the simulated sensors.",
    )
    commands = parser.add_subparsers(dest="sensors_command", metavar="STUDY", required=True)
    noise = commands.add_parser(
        "noise",
        help="gyro drift and rate noise at rest (Tables 3 and 4)",
        description=(
            "Seeded Monte Carlo of trials at rest: gyro calibration (GyroZero), then the legacy "
            "integration of Table 2; reports Table 3 (drift after the trial) and Table 4 (60 % "
            "and 90 % bounds of the rate noise) beside the paper's values."
        ),
    )
    noise.add_argument("--trials", type=int, default=100, help="number of trials (default 100)")
    noise.add_argument("--seconds", type=float, default=10.0,
                       help="trial length after calibration, s (default 10, as in Table 3)")
    noise.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo (default 0)")
    noise.add_argument("--json", action="store_true", help="print one JSON object")
    noise.set_defaults(handler=_noise)


#: Longest trial, s: a trial's truth and frames are held in memory (about 0.5 MB per second).
MAX_SECONDS = 600.0


def _noise(args: argparse.Namespace) -> int:
    if args.trials < 1:
        raise ValueError(f"--trials must be at least 1, got {args.trials}")
    if not 0.0 < args.seconds <= MAX_SECONDS:
        raise ValueError(f"--seconds must be positive and at most {MAX_SECONDS:g} (each trial is generated in "
                         f"memory, about 0.5 MB per second), got {args.seconds}")
    result = rest_noise_study(
        trials=args.trials, seconds=args.seconds, seed=args.seed,
        progress=None if args.progress is None else (lambda items, total: args.progress(items, total, "trials")),
    )
    summary = result.summary()
    if args.json:
        print_json(summary)
        return 0
    rows3 = (
        ("mean |dtheta|", summary["drift_theta_mean_rad"], PAPER_TABLE3["theta"]["mean_rad"]),
        ("max  |dtheta|", summary["drift_theta_max_rad"], PAPER_TABLE3["theta"]["max_rad"]),
        ("mean |dphi|", summary["drift_phi_mean_rad"], PAPER_TABLE3["phi"]["mean_rad"]),
        ("max  |dphi|", summary["drift_phi_max_rad"], PAPER_TABLE3["phi"]["max_rad"]),
    )
    rows4 = (
        ("theta_dot 60 %", summary["rate_noise_theta_p60"], PAPER_TABLE4["theta_dot"]["p60_rad_s"]),
        ("theta_dot 90 %", summary["rate_noise_theta_p90"], PAPER_TABLE4["theta_dot"]["p90_rad_s"]),
        ("phi_dot   60 %", summary["rate_noise_phi_p60"], PAPER_TABLE4["phi_dot"]["p60_rad_s"]),
        ("phi_dot   90 %", summary["rate_noise_phi_p90"], PAPER_TABLE4["phi_dot"]["p90_rad_s"]),
    )
    print(f"{result.trials} trials at rest, {result.calibration_s:g} s gyro calibration, then "
          f"{result.seconds:g} s of Table 2 integration (seed {args.seed})")
    print()
    for title, unit, rows in ((f"Table 3: angle drift after {result.seconds:g} s", "rad", rows3),
                              ("Table 4: rate-noise bounds", "rad/s", rows4)):
        print(f"{title:<30}{'simulated':>12}{'paper':>10}{'ratio':>8}   ({unit})")
        for name, ours, paper in rows:
            print(f"  {name:<28}{ours:>12.4f}{paper:>10.4f}{ours / paper:>8.2f}")
        print()
    print("Table 3 came from a handful of robot trials: compare means; the maxima of "
          f"{result.trials} trials run higher (docs/sensors.md).")
    return 0
