"""The step plan of a walk: drawn lengths and periods, solved touchdowns and rolling rates."""

from __future__ import annotations

from math import ceil

import numpy as np
from scipy.optimize import brentq
from scipy.special import ndtri

from ...errors import ParameterError
from ...model.feet import SoleContact, WalkerGeometry, up_vector
from .geometry import double_stance_at, hip_over_stance, leg_at_attitude
from .jet import Jet
from .parameters import GaitParameters, Step


def _rng(rng) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _touchdown_orientation(gait: GaitParameters, part: int) -> float:
    if part == SoleContact.HEEL:
        return -gait.geometry.heel_angle_rad + gait.heel_overshoot_rad
    return -gait.touchdown_sole_angle_rad


def _on_heel_at(geometry: WalkerGeometry, step: Step, f) -> bool:
    """Whether a heel-landed foot at attitude ``f`` still rests on its heel corner."""
    return step.part == SoleContact.HEEL and f > -geometry.heel_angle_rad


def _touchdown(gait: GaitParameters, stance: Step, f_s: float, part_next: int):
    """Touchdown point, attitude and ankle angle of the next foot (values only).

    The stance foot rests at attitude ``f_s`` with its ankle at ``heel_strike_ankle_rad``; the
    landing foot has its touchdown attitude. Returns NaN where the foot cannot reach the ground.
    """
    geometry = gait.geometry
    psi_s = gait.heel_strike_ankle_rad
    hx, hy = hip_over_stance(geometry, stance, f_s + psi_s, psi_s, _on_heel_at(geometry, stance, f_s))
    f_n = _touchdown_orientation(gait, part_next)
    with np.errstate(invalid="ignore"):
        theta_n = leg_at_attitude(geometry, hy, f_n, part_next)
    ax, _ = up_vector(theta_n)
    cx, _ = up_vector(f_n)
    ox = hx - geometry.l2 * ax + geometry.l1 * cx
    if part_next == SoleContact.HEEL:
        ux, _ = up_vector(f_n + geometry.heel_angle_rad)
        x = ox - geometry.sole_radius_m * ux
    else:
        x = ox
    return float(x), f_n, float(theta_n - f_n)


def _final_attitude(miss, f_touch: float) -> float | None:
    """Attitude at the next heel-strike where ``miss`` changes sign from - (short) to + (long).

    An attitude rolled too little leaves the stance leg so upright that the landing foot cannot
    reach the ground (``miss`` is NaN), so the bracket is found on a grid before Brent's method.
    """
    attitudes = f_touch - np.linspace(1e-3, 1.5, 300)
    values = np.array([miss(f) for f in attitudes])
    for i in range(len(attitudes) - 1):
        lo, hi = values[i], values[i + 1]
        if np.isfinite(lo) and np.isfinite(hi) and lo < 0.0 <= hi:
            return float(brentq(miss, attitudes[i + 1], attitudes[i], xtol=1e-15, rtol=1e-15))
    return None


def _double_stance_rates(gait: GaitParameters, back: Step, front: Step):
    """Attitude rates (back, front) in a double stance: front ankle held, back ankle pushing.

    The double-stance velocities are linear in the two attitude rates; the rates solve
    ``psi_front' = 0`` and ``psi_back' = push_off_rate_rad_s`` at the instant of touchdown.
    """
    t_k = front.t_heel_strike_s
    on_heel = front.part == SoleContact.HEEL
    columns = []
    for unit_back, unit_front in ((1.0, 0.0), (0.0, 1.0)):
        f_b = Jet(np.array([back.final_attitude_rad]), unit_back)
        f_f = Jet(np.array([front.touchdown_attitude_rad]), unit_front)
        pose = double_stance_at(gait, back, front, f_b, f_f, on_heel)
        columns.append((pose.psi[front.leg].d.item(), pose.psi[back.leg].d.item()))
    jacobian = np.array(columns).T
    rates = np.linalg.solve(jacobian, np.array([0.0, gait.push_off_rate_rad_s]))
    if not np.all(rates < 0.0):
        raise ParameterError(
            f"the double stance at t = {t_k:.3f} s needs a foot to roll backwards; raise "
            "push_off_rate_rad_s or change the step"
        )
    return float(rates[0]), float(rates[1])


def plan_steps(seconds: float, rng, gait: GaitParameters = GaitParameters()) -> tuple[Step, ...]:
    """Draw the steps of a walk covering ``[0, seconds)`` (seeded, deterministic).

    Step lengths and periods are normal about their means, clipped at 3 standard deviations;
    each step lands on its heel corner with ``gait.heel_landing_probability``. Each stance
    foot's rolling rate is solved (Brent) so the next touchdown falls at the drawn length. The
    draws are made per step in a fixed order, so a longer walk starts with the same steps.

    Parameters
    ----------
    seconds : float
        Duration the plan must cover, s.
    rng : numpy.random.Generator or int
        Source of the step-to-step variability.
    gait : GaitParameters

    Returns
    -------
    tuple of Step
        Two steps before t = 0, then steps up to two periods past ``seconds``.
    """
    if not (0.0 < seconds < float("inf")):
        raise ParameterError(f"seconds must be positive and finite, got {seconds!r}")
    gen = _rng(rng)
    p_min = gait.step_period_s - 3.0 * gait.step_period_sd_s
    n = int(ceil((seconds + gait.first_heel_strike_s + 3.0 * gait.step_period_s) / p_min)) + 4
    u = gen.random((n, 3))
    z = np.clip(ndtri(np.clip(u[:, :2], 1e-300, 1.0 - 1e-16)), -3.0, 3.0)
    lengths = gait.step_length_m + gait.step_length_sd_m * z[:, 0]
    periods = gait.step_period_s + gait.step_period_sd_s * z[:, 1]
    parts = np.where(u[:, 2] < gait.heel_landing_probability, int(SoleContact.HEEL), int(SoleContact.ARC))
    t = np.empty(n)
    t[2] = gait.first_heel_strike_s
    t[1] = t[2] - periods[1]
    t[0] = t[1] - periods[0]
    t[3:] = t[2] + np.cumsum(periods[2:-1])
    first_leg = 1 - gait.stance_at_start  # the leg that lands at the first heel-strike

    # Touchdown points and attitudes: each stance foot's final attitude puts the next touchdown
    # at the drawn step length (values only; timing does not enter).
    rows = []
    x, f_touch = 0.0, _touchdown_orientation(gait, int(parts[0]))
    for j in range(n - 1):
        leg = (first_leg + j - 2) % 2
        step = Step(float(t[j]), leg, int(parts[j]), float(periods[j]), float(lengths[j]), x, f_touch, 0.0, 0.0, 0.0)

        def miss(f, s=step, j=j):
            return _touchdown(gait, s, f, int(parts[j + 1]))[0] - s.touchdown_x_m - s.length_m

        f_final = _final_attitude(miss, f_touch)
        if f_final is None:
            raise ParameterError(
                f"no stance roll reaches step length {lengths[j]:.4f} m with this geometry; shorten "
                "step_length_m"
            )
        rows.append(step._replace(final_attitude_rad=f_final))
        x, f_touch, psi_touch = _touchdown(gait, rows[-1], f_final, int(parts[j + 1]))
        if psi_touch < 0.0:
            raise ParameterError(
                f"step {j + 1}: the landing ankle would have to be {psi_touch:.4f} rad, beyond its "
                "retracted stop; reduce heel_overshoot_rad (or touchdown_sole_angle_rad) or "
                "lengthen the step"
            )
        if float(t[j + 1]) > seconds + 2.0 * gait.step_period_s:
            break
    # Attitude rates in each double stance: front ankle held, back ankle pushing off.
    steps = list(rows)
    for j in range(1, len(rows)):
        w_back, w_front = _double_stance_rates(gait, rows[j - 1], rows[j])
        steps[j - 1] = steps[j - 1]._replace(back_roll_rate_rad_s=w_back)
        steps[j] = steps[j]._replace(front_roll_rate_rad_s=w_front)
    return tuple(steps)
