"""The operator's hold before a run: the robot kept still for the gyro calibration, then let go.

On the robot every run starts in MODECALGYROS with the robot motionless (Appendix C-1.1.2, the
gyro zeroing; Section 5, "the operator attempts to balance the passive robot manually"), so a
dataset whose estimator has to calibrate its gyros must begin with such a hold. Two truths here:

* :func:`held_then_balancing` — the robot held still at a small lean ``x0`` for ``hold_s``, then
  released into the truth-fed balance loop (:func:`ranger_est.sim.balance_truth.simulate_balance`)
  from that state at rest. The lean is the operator's imprecision: it is the initial estimate
  error of an estimator that sets its reference angles to zero when balance mode starts.
* :func:`held_then_walking` — a walk (:mod:`ranger_est.sim.gait`) whose clock is warped: the
  robot stands still in a double-stance pose of the walk for ``hold_s`` (inner leg in front, as
  the legacy calibration assumes, C-2.2.2), then the walk's own time ``s(t)`` speeds up smoothly
  from rest to real time over ``ramp_s``. Walking along the same path at another speed keeps every
  pose geometrically exact (both feet on the ground whenever both contacts are set); rates and
  accelerations follow by the chain rule, d/dt = s' d/ds and d²/dt² = s'² d²/ds² + s'' d/ds.

The walk's ground loads contain its vertical centre-of-mass acceleration; under the warp their
dynamic part (load − share of the weight) is scaled by s'², and the s'' term, at most
1.875 / ramp_s times the centre of mass's vertical speed (about 2 % of the weight for the default
ramp), is neglected. The walk is kinematic (dynamic consistency is not required of it), so its hip
and ankle torques are kept as the walk has them at the same pose.
"""

from __future__ import annotations

import numpy as np

from ..control.lqr import PAPER_FINAL_DESIGN, BalanceDesign
from ..errors import ParameterError
from ..model.parameters import RobotParameters
from ..model.truth_record import balance_truth
from .balance_truth import DEFAULT_DISTURBANCE, BalanceDisturbance, simulate_balance
from .gait import INNER, GaitParameters, plan_steps, truth_at_times

#: Default hold, s: long enough for the gyro zeroing average (assumption; the paper gives none).
DEFAULT_HOLD_S = 2.0
#: Default time for the walk to come up to speed after the hold, s (assumption).
DEFAULT_RAMP_S = 1.0


def _check_durations(seconds: float, hold_s: float, extra_s: float = 0.0) -> None:
    if not (0.0 <= hold_s < float("inf")):
        raise ParameterError(f"hold_s must be a non-negative duration in s, got {hold_s!r}")
    if not (seconds > hold_s + extra_s) or seconds == float("inf"):
        raise ParameterError(
            f"seconds must be finite and longer than the hold (and ramp), {hold_s + extra_s} s; "
            f"got {seconds!r}"
        )


def held_then_balancing(
    seconds: float,
    rng: np.random.Generator,
    *,
    x0: np.ndarray,
    hold_s: float = DEFAULT_HOLD_S,
    dt_s: float = 0.001,
    design: BalanceDesign = PAPER_FINAL_DESIGN,
    params: RobotParameters | None = None,
    disturbance: BalanceDisturbance = DEFAULT_DISTURBANCE,
) -> np.ndarray:
    """Truth of a hold at ``x0`` for ``hold_s``, then balance on the true state until ``seconds``.

    Parameters
    ----------
    seconds : float
        Total duration, s; ``round(seconds / dt_s)`` ticks at t = i dt_s.
    rng : numpy.random.Generator
        Source of the balance disturbances.
    x0 : (4,) array
        The held state [theta, 0, phi, 0], rad (rates must be zero: the robot is held still).
    hold_s : float
        Duration of the hold, s.
    dt_s, design, params, disturbance
        As :func:`ranger_est.sim.balance_truth.simulate_balance`; the plant is
        ``design.plant(params)`` (with the design's foot mass).

    Returns
    -------
    numpy structured array of ``records.TRUTH_DTYPE``, outer legs on the ground throughout
    """
    _check_durations(seconds, hold_s)
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (4,) or not np.all(np.isfinite(x0)) or x0[1] != 0.0 or x0[3] != 0.0:
        raise ParameterError(f"x0 must be [theta, 0, phi, 0] with finite angles, got {x0!r}")
    params = RobotParameters() if params is None else params
    n = int(round(seconds / dt_s))
    n_hold = int(round(hold_s / dt_s))
    traj = simulate_balance((n - n_hold) * dt_s, rng, dt_s=dt_s, design=design, params=params,
                            disturbance=disturbance, x0=x0)
    state = np.vstack([np.tile(x0, (n_hold, 1)), traj.state])
    state_dot = np.vstack([np.zeros((n_hold, 4)), traj.state_dot])
    torque = np.concatenate([np.zeros(n_hold), traj.hip_torque_nm])
    return balance_truth(design.plant(params), np.arange(n) * dt_s, state, state_dot, torque)


def _warp(t_s: np.ndarray, hold_s: float, ramp_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Walk time elapsed w(t), its rate s' and acceleration s'' (quintic smoothstep for s')."""
    tau = np.clip((t_s - hold_s) / ramp_s, 0.0, 1.0)
    rate = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    accel = np.where((tau > 0.0) & (tau < 1.0), 30.0 * tau**2 * (1.0 - tau) ** 2 / ramp_s, 0.0)
    elapsed = ramp_s * tau**4 * (2.5 - 3.0 * tau + tau**2) + np.maximum(t_s - hold_s - ramp_s, 0.0)
    return elapsed, rate, accel


def held_then_walking(
    seconds: float,
    rng: np.random.Generator,
    *,
    hold_s: float = DEFAULT_HOLD_S,
    ramp_s: float = DEFAULT_RAMP_S,
    dt_s: float = 0.001,
    gait: GaitParameters | None = None,
) -> np.ndarray:
    """Truth of a hold in a double-stance pose of the walk, then the walk coming up to speed.

    The pose held is the middle of the first double stance in which the inner leg lands (so the
    inner, stance leg is in front during the calibration, as C-2.2.2 assumes).

    Parameters
    ----------
    seconds : float
        Total duration, s; ``round(seconds / dt_s)`` ticks at t = i dt_s.
    rng : numpy.random.Generator
        Step-to-step variability of the walk (:func:`ranger_est.sim.gait.plan_steps`).
    hold_s, ramp_s : float
        Hold, then time over which the walk's clock rate rises from 0 to 1, s.
    dt_s : float
    gait : GaitParameters

    Returns
    -------
    numpy structured array of ``records.TRUTH_DTYPE``
    """
    _check_durations(seconds, hold_s, ramp_s)
    if not (0.0 < ramp_s < float("inf")):
        raise ParameterError(f"ramp_s must be a positive duration in s, got {ramp_s!r}")
    gait = GaitParameters() if gait is None else gait
    t_s = np.arange(int(round(seconds / dt_s))) * dt_s
    elapsed, rate, accel = _warp(t_s, hold_s, ramp_s)
    # Plan long enough for the walk's own clock: it starts at the held pose, up to ~3 periods in.
    steps = plan_steps(seconds + 4.0 * gait.step_period_s, rng, gait)
    landing = next(s for s in steps[2:] if s.leg == INNER)
    s0 = landing.t_heel_strike_s + 0.5 * gait.double_stance_s
    truth = truth_at_times(steps, s0 + elapsed, gait=gait)
    truth["t_s"] = t_s
    for name in ("theta_outer", "theta_inner", "hip_x", "hip_y"):
        d, dd = f"{name}_dot", f"{name}_ddot"
        truth[dd] = truth[dd] * rate**2 + truth[d] * accel
        truth[d] = truth[d] * rate
    for name in ("psi_outer_dot", "psi_inner_dot"):
        truth[name] = truth[name] * rate
    weight = gait.robot.total_mass * gait.robot.g
    total = truth["load_outer_n"] + truth["load_inner_n"]
    for name in ("load_outer_n", "load_inner_n"):
        share = np.divide(truth[name], total, out=np.zeros_like(total), where=total > 0.0)
        truth[name] = share * weight + (truth[name] - share * weight) * rate**2
    return truth
