"""``ranger-est simulate``: one closed-loop balance trial, linear (Section 4.1) or nonlinear (4.2)."""

from __future__ import annotations

import argparse

from ..control.lqr import DEFAULT_DESIGN, BalanceDesign
from ..control.outputs import OUTPUTS
from ..model.parameters import TABLE1_ROBOT
from ..sim.batch import DEFAULT_CRITERION, BalanceCriterion
from ..sim.linear import simulate_linear
from ..sim.nonlinear import simulate_nonlinear
from .common import print_json


def register(subparsers) -> None:
    """Add the ``simulate`` command."""
    p = subparsers.add_parser(
        "simulate",
        help="simulate one LQR balance trial from an initial state",
        description=(
            "Simulate the LQR-balanced double pendulum from an initial state (nonlinear with hip "
            "torque saturation by default, or the linear model with --linear) and report whether "
            "it balances (|theta| below the fall angle for the whole horizon)."
        ),
    )
    p.add_argument("--theta0", type=float, default=0.0, help="initial stance-leg angle, rad (default 0)")
    p.add_argument("--phi0", type=float, default=0.0, help="initial swing-leg angle, rad")
    p.add_argument("--theta-dot0", type=float, default=0.0, help="initial theta rate, rad/s")
    p.add_argument("--phi-dot0", type=float, default=0.0, help="initial phi rate, rad/s")
    p.add_argument("--R", type=float, default=DEFAULT_DESIGN.R, help="control-effort weight (default 0.03)")
    p.add_argument("--output", choices=OUTPUTS, default=DEFAULT_DESIGN.output,
                   help="balance output regulated: stance angle or centre of mass (default theta)")
    p.add_argument("--foot-mass", type=float, default=0.0, help="mass added at the swing foot, kg")
    p.add_argument("--saturation", type=float, default=DEFAULT_DESIGN.saturation_nm,
                   help="hip torque limit, N m (default 5)")
    p.add_argument("--seconds", type=float, default=DEFAULT_CRITERION.horizon_s,
                   help="horizon, s (default 30)")
    p.add_argument("--fall-angle", type=float, default=DEFAULT_CRITERION.fall_angle_rad,
                   help="fall threshold on |theta|, rad (default 0.5)")
    p.add_argument("--dt", type=float, default=1e-3, help="sample interval, s (default 0.001)")
    p.add_argument("--linear", action="store_true", help="simulate the linearized model (no saturation)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=_simulate)


#: Most samples a run holds in memory (an hour at the default 1 ms; the trajectory is kept whole).
MAX_SAMPLES = 3_600_000


def _simulate(args: argparse.Namespace) -> int:
    if args.dt > 0 and args.seconds / args.dt > MAX_SAMPLES:
        raise ValueError(f"--seconds {args.seconds:g} at --dt {args.dt:g} is {args.seconds / args.dt:.3g} samples; "
                         f"at most {MAX_SAMPLES:,} are simulated (the trajectory is held in memory)")
    design = BalanceDesign(R=args.R, output=args.output, foot_mass_kg=args.foot_mass,
                           saturation_nm=args.saturation)
    criterion = BalanceCriterion(fall_angle_rad=args.fall_angle, horizon_s=args.seconds)
    x0 = [args.theta0, args.theta_dot0, args.phi0, args.phi_dot0]
    run = simulate_linear if args.linear else simulate_nonlinear
    resp = run(x0, design, TABLE1_ROBOT, dt_s=args.dt, criterion=criterion)
    gain = design.gain(TABLE1_ROBOT)
    eigenvalues = design.closed_loop_eigenvalues(TABLE1_ROBOT)
    result = {
        "model": "linear" if args.linear else "nonlinear",
        "balanced": resp.balanced,
        "fall_time_s": resp.fall_time_s,
        "peak_command_nm": resp.peak_torque_nm,
        "peak_applied_nm": resp.peak_applied_nm,
        "saturated": resp.saturated,
        "gain": gain.tolist(),
        "closed_loop_eigenvalues": [[float(e.real), float(e.imag)] for e in eigenvalues],
        "max_abs_theta_rad": float(abs(resp.theta).max()),
        "final_state": resp.state[-1].tolist(),
    }
    if args.json:
        print_json(result)
        return 0
    if resp.balanced:
        verdict = "balances"
    elif resp.fall_time_s == 0.0:
        verdict = f"fallen at t = 0 s: |theta0| = {abs(args.theta0):g} rad is beyond the fall angle"
    else:
        verdict = f"falls at t = {resp.fall_time_s:.3f} s"
    print(f"{result['model']} simulation, R = {design.R:g}, {design.output} output, "
          f"foot mass {design.foot_mass_kg:g} kg, limit {design.saturation_nm:g} N m")
    print(f"x0 = [theta, theta_dot, phi, phi_dot] = {x0}")
    print(f"result: {verdict} (|theta| < {criterion.fall_angle_rad:g} rad for {criterion.horizon_s:g} s)")
    applied = "" if args.linear else f", applied {resp.peak_applied_nm:.4f} N m"
    print(f"peak commanded torque {resp.peak_torque_nm:.4f} N m{applied}"
          + (" (saturates the hip motor)" if resp.saturated else " (within the limit)"))
    print("gain K (T = -K x): " + ", ".join(f"{k:.4g}" for k in gain))
    print("closed-loop eigenvalues: " + ", ".join(f"{e.real:.4f}{e.imag:+.4f}j" for e in eigenvalues))
    return 0
