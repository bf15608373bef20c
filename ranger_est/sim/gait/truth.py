"""Walking truth from a step plan: angles, hip motion, loads, contacts and torques per tick."""

from __future__ import annotations

import numpy as np

from ...errors import ParameterError
from ...model.feet import SoleContact, hip_to_lowest_point, lowest_part, up_vector
from ...model.parameters import RobotParameters
from ...records import empty_truth
from .geometry import double_stance, stance_centre
from .jet import Jet, smoothstep, time_jet
from .parameters import INNER, OUTER, GaitParameters, Step
from .plan import plan_steps
from .stepper import Stepper


def _swing_hip_torque(robot: RobotParameters, leg: int, theta: Jet, hip: tuple) -> np.ndarray:
    """Hip torque on the inner legs that swings leg ``leg`` as prescribed (inverse dynamics).

    For a leg pair of mass m, centre of mass d below the hip and inertia I_c about it, hanging from
    a hip accelerating at (x'', y''): ``tau = (I_c + m d^2) theta'' + m d (sin(theta) y'' +
    cos(theta) x'') + m g d sin(theta)``. The torque on the inner legs is ``tau`` when the inner
    legs swing and ``-tau`` (the reaction) when the outer legs swing.
    """
    if leg == INNER:
        m, d, i_c, sign = robot.m_b, robot.b, robot.I_b, 1.0
    else:
        m, d, i_c, sign = robot.m_a, robot.l - robot.a, robot.I_a, -1.0
    s, c = np.sin(theta.v), np.cos(theta.v)
    tau = (i_c + m * d**2) * theta.dd + m * d * (s * hip[1].dd + c * hip[0].dd) + m * robot.g * d * s
    return sign * tau


def truth_from_steps(
    steps: tuple[Step, ...], seconds: float, *, dt_s: float = 0.001, gait: GaitParameters = GaitParameters()
) -> np.ndarray:
    """Evaluate a step plan (:func:`plan_steps`) on the tick grid ``t = i dt_s``, ``0 <= t < seconds``.

    Returns
    -------
    numpy structured array of ``records.TRUTH_DTYPE``, shape ``(round(seconds / dt_s),)``
    """
    if not (0.0 < dt_s < float("inf")):
        raise ParameterError(f"dt_s must be positive and finite, got {dt_s!r}")
    if not (0.0 < seconds < float("inf")):
        raise ParameterError(f"seconds must be positive and finite, got {seconds!r}")
    return truth_at_times(steps, np.arange(int(round(seconds / dt_s))) * dt_s, gait=gait)


def truth_at_times(steps: tuple[Step, ...], t_s, *, gait: GaitParameters = GaitParameters()) -> np.ndarray:
    """Evaluate a step plan at arbitrary times (e.g. jittered sensor timestamps).

    Parameters
    ----------
    steps : tuple of Step
        A plan from :func:`plan_steps` (with the same ``gait``).
    t_s : (n,) array_like, s
        Times, in any order, within the plan (from its second heel-strike to its last).
    gait : GaitParameters

    Returns
    -------
    numpy structured array of ``records.TRUTH_DTYPE``, shape ``(n,)``, in the order of ``t_s``

    Raises
    ------
    ParameterError
        If a time lies outside the plan, or the gait is geometrically impossible with these
        parameters (an ankle beyond its retracted stop, a rolling contact off the sole, the
        swing foot below the ground).
    """
    geometry, robot = gait.geometry, gait.robot
    t_grid = np.asarray(t_s, dtype=float).reshape(-1)
    first, last = steps[1].t_heel_strike_s, steps[-1].t_heel_strike_s
    if t_grid.size and not (np.all(np.isfinite(t_grid)) and t_grid.min() >= first and t_grid.max() < last):
        raise ParameterError(f"times must lie in the plan's span [{first:.4f}, {last:.4f}) s")
    truth = empty_truth(t_grid.size)
    truth["t_s"] = t_grid
    with np.errstate(invalid="raise"):
        try:
            stepper = Stepper(gait, steps)
        except FloatingPointError as exc:
            raise ParameterError(
                "the swing foot cannot start its descent at foot_lift_m with this gait; lower "
                "foot_lift_m or change descent_delay_s"
            ) from exc

    # Swing torques at the two ends of each double stance: the landing leg's, the lifting leg's.
    tau_start = {
        k: float(_swing_hip_torque(robot, steps[k].leg, p.theta[steps[k].leg], p.hip)[0])
        for k, p in stepper.ds_start.items()
    }
    tau_end = {
        k: float(_swing_hip_torque(robot, steps[k - 1].leg, p.theta[steps[k - 1].leg], p.hip)[0])
        for k, p in stepper.ds_end.items()
    }
    m_total = robot.total_mass
    d_outer = robot.l - robot.a
    for lo, hi, kind, k, on_heel, phase in stepper.segments():
        sel = np.nonzero((t_grid >= lo) & (t_grid < hi))[0]
        if sel.size == 0:
            continue
        t = time_jet(t_grid[sel])
        stance, back = steps[k], steps[k - 1]
        with np.errstate(invalid="raise"):
            try:
                if kind == "double":
                    pose = double_stance(gait, back, stance, t, on_heel)
                else:
                    pose = stepper.single_stance(k, t, on_heel, phase)
            except FloatingPointError as exc:
                raise ParameterError(
                    f"the gait is geometrically impossible near t = {lo:.3f} s (the swing foot cannot "
                    "descend from foot_lift_m, or the legs cannot span the feet); lower foot_lift_m "
                    "or change the step"
                ) from exc
        rec = truth[sel]
        for leg, name in ((OUTER, "outer"), (INNER, "inner")):
            th, ps = pose.theta[leg], pose.psi[leg]
            rec[f"theta_{name}"] = th.v
            rec[f"theta_{name}_dot"] = th.d
            rec[f"theta_{name}_ddot"] = th.dd
            rec[f"psi_{name}"] = np.broadcast_to(ps.v, sel.shape)
            rec[f"psi_{name}_dot"] = np.broadcast_to(ps.d, sel.shape)
        hx, hy = pose.hip
        rec["hip_x"], rec["hip_x_dot"], rec["hip_x_ddot"] = hx.v, hx.d, hx.dd
        rec["hip_y"], rec["hip_y_dot"], rec["hip_y_ddot"] = hy.v, hy.d, hy.dd

        # Total normal force M (g + y_com''), centre of mass from the leg-pair masses (Table 1).
        y_com = hy - (
            robot.m_a * d_outer * np.cos(pose.theta[OUTER]) + robot.m_b * robot.b * np.cos(pose.theta[INNER])
        ) / m_total
        normal = m_total * (robot.g + y_com.dd)
        if kind == "double":
            w = (t_grid[sel] - stance.t_heel_strike_s) / gait.double_stance_s
            share = smoothstep(w)
            loads = {stance.leg: normal * share, back.leg: normal * (1.0 - share)}
            rec["hip_torque_nm"] = (1.0 - w) * tau_start[k] + w * tau_end[k]
        else:
            loads = {stance.leg: normal}
            rec["hip_torque_nm"] = _swing_hip_torque(robot, back.leg, pose.theta[back.leg], pose.hip)
        for leg, name in ((OUTER, "outer"), (INNER, "inner")):
            if leg not in loads:
                continue
            on = stance if leg == stance.leg else back
            heel = leg == stance.leg and on_heel
            f = pose.theta[leg].v - pose.psi[leg].v
            ox, _ = stance_centre(geometry, on, f, heel)
            ankle_x = ox - geometry.l1 * up_vector(f)[0]
            contact_x = on.touchdown_x_m if heel else ox
            rec[f"load_{name}_n"] = loads[leg]
            rec[f"contact_{name}"] = 1
            rec[f"heel_contact_{name}"] = 1 if heel else 0
            rec[f"ankle_{name}_torque_nm"] = (contact_x - ankle_x) * loads[leg]
        rec["stance"] = stance.leg
        truth[sel] = rec
    _check_geometry(truth, gait)
    return truth


def _check_geometry(truth: np.ndarray, gait: GaitParameters) -> None:
    """Raise ParameterError where the walk is impossible with the chosen parameters."""
    geometry = gait.geometry
    for name in ("outer", "inner"):
        psi = truth[f"psi_{name}"]
        if np.any(psi < -1e-9):
            i = int(np.argmin(psi))
            raise ParameterError(
                f"the {name} ankle goes {-psi[i]:.4f} rad beyond its retracted stop at "
                f"t = {truth['t_s'][i]:.3f} s; raise stance_ankle_rad or lower heel_overshoot_rad"
            )
        on_arc = truth[f"contact_{name}"].astype(bool) & ~truth[f"heel_contact_{name}"].astype(bool)
        part = lowest_part(geometry, truth[f"theta_{name}"][on_arc], psi[on_arc])
        if np.any(part != SoleContact.ARC):
            raise ParameterError(
                f"the {name} foot rolls off its sole arc while on the ground; adjust "
                "stance_ankle_rad, touchdown_sole_angle_rad or the step length"
            )
    for name in ("outer", "inner"):
        swing = truth[f"contact_{name}"] == 0
        if not np.any(swing):
            continue
        _, y_low, _ = hip_to_lowest_point(geometry, truth[f"theta_{name}"][swing], truth[f"psi_{name}"][swing])
        clearance = truth["hip_y"][swing] + y_low
        if np.any(clearance < -1e-9):
            i = int(np.argmin(clearance))
            raise ParameterError(
                f"the swinging {name} foot goes {-clearance[i] * 1e3:.2f} mm below the ground; "
                "raise stance_ankle_rad or lower foot_lift_m"
            )


def walking_truth(
    seconds: float, rng, *, dt_s: float = 0.001, gait: GaitParameters = GaitParameters()
) -> np.ndarray:
    """Truth of a walk on flat ground, ``seconds`` long at ``dt_s`` (seeded, deterministic).

    Parameters
    ----------
    seconds : float
        Duration, s; the array has ``round(seconds / dt_s)`` ticks at ``t = i dt_s``.
    rng : numpy.random.Generator or int
        Step-to-step variability (:func:`plan_steps`).
    dt_s : float
        Tick, s.
    gait : GaitParameters

    Returns
    -------
    numpy structured array of ``records.TRUTH_DTYPE``
        Model-convention angles (theta CCW from vertical of the foot->hip axis; psi per
        :mod:`ranger_est.model.feet`), hip position, velocity and acceleration (world x forward,
        y up, ground at y = 0), loads, contacts, heel-corner contacts, stance leg (C-2.1: the leg
        that struck last, so the front leg in double stance) and torques.
    """
    steps = plan_steps(seconds, rng, gait)
    return truth_from_steps(steps, seconds, dt_s=dt_s, gait=gait)
