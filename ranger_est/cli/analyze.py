"""``ranger-est analyze damping|basin|robustness``: the tuning analyses of Section 4.4 over R."""

from __future__ import annotations

import argparse

import numpy as np

from ..control.outputs import OUTPUTS
from ..sim.analyses import (
    STATE_UNITS,
    STATES,
    closed_loop_eigenvalues,
    max_initial_condition,
    max_measurement_offset,
)
from ..sim.batch import DEFAULT_CRITERION, ENGINES, BalanceCriterion
from .common import float_list, print_json

_KEY = {"damping": "eigenvalues", "basin": "max_initial", "robustness": "max_offset"}


def register(subparsers) -> None:
    """Add the ``analyze`` command."""
    p = subparsers.add_parser(
        "analyze",
        help="closed-loop damping, basin of attraction or robustness as functions of R",
        description=(
            "damping: eigenvalues of the linearized closed loop (Section 4.4.1). basin: the "
            "largest initial value of one state that still balances (4.4.2). robustness: the "
            "largest constant measurement offset on one state that still balances from rest "
            "(4.4.3). basin and robustness bisect on the batch simulator, all R values at once."
        ),
    )
    p.add_argument("analysis", choices=tuple(_KEY), help="which analysis")
    p.add_argument("--R", required=True, help="comma-separated R values, e.g. 0.01,0.03,0.3")
    p.add_argument("--state", choices=STATES, default="theta", help="state displaced or offset (default theta)")
    p.add_argument("--output", choices=OUTPUTS, default="theta", help="balance output (default theta)")
    p.add_argument("--foot-mass", type=float, default=0.0, help="mass added at the swing foot, kg")
    p.add_argument("--tol", type=float, default=1e-4, help="bisection tolerance in the state's unit (default 1e-4)")
    p.add_argument("--seconds", type=float, default=DEFAULT_CRITERION.horizon_s, help="horizon, s (default 30)")
    p.add_argument("--fall-angle", type=float, default=DEFAULT_CRITERION.fall_angle_rad,
                   help="fall threshold on |theta|, rad (default 0.5)")
    p.add_argument("--engine", choices=ENGINES, default="numba", help="batch implementation (default numba)")
    p.add_argument("--json", action="store_true", help="print one JSON list")
    p.set_defaults(handler=_analyze)


def _analyze(args: argparse.Namespace) -> int:
    R = np.array(float_list(args.R))
    if not np.all(np.isfinite(R) & (R > 0.0)):
        raise ValueError(f"--R values must be positive finite numbers, got {args.R}")
    rows = []
    if args.analysis == "damping":
        ev = closed_loop_eigenvalues(R, output=args.output, foot_mass_kg=args.foot_mass)
        for r, e in zip(R, ev, strict=True):
            rows.append({"R": float(r), "eigenvalues": [[float(z.real), float(z.imag)] for z in e]})
    else:
        criterion = BalanceCriterion(fall_angle_rad=args.fall_angle, horizon_s=args.seconds)
        fn = max_initial_condition if args.analysis == "basin" else max_measurement_offset
        values = fn(args.state, R, output=args.output, foot_mass_kg=args.foot_mass, tol=args.tol,
                    criterion=criterion, engine=args.engine, progress=args.progress)
        for r, v in zip(R, values, strict=True):
            rows.append({"R": float(r), _KEY[args.analysis]: float(v), "state": args.state,
                         "unit": STATE_UNITS[args.state]})
    if args.json:
        print_json(rows)
        return 0
    print(f"{args.analysis}: {args.output} output, foot mass {args.foot_mass:g} kg")
    if args.analysis == "damping":
        for row in rows:
            cells = ", ".join(f"{re:.4f}{im:+.4f}j" for re, im in row["eigenvalues"])
            print(f"R = {row['R']:<10g} {cells}")
        return 0
    name = ("" if args.analysis == "basin" else "delta-") + args.state + "*"
    print(f"{'R':>10}  {name} ({STATE_UNITS[args.state]})")
    for row in rows:
        value = row[_KEY[args.analysis]]
        text = "> search cap" if value == float("inf") else f"{value:.6g}"
        print(f"{row['R']:>10g}  {text}")
    print(f"(balanced: |theta| < {args.fall_angle:g} rad for {args.seconds:g} s; tolerance {args.tol:g})")
    return 0
