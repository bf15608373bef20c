"""The EKF's hip torque error state (issue 11): its spread adapted to the data by covariance
matching, and the backlash-crossing allowance on the hip encoder row.

The torque the gears deliver differs from the command (motor friction, the rotor's inertia, a
dead-band crossing, a mass model that is off); the error is a state of the dynamic model
(:mod:`.ekf_models`, Ornstein-Uhlenbeck), whose stationary spread these functions set each tick.
Registered with numba and inlined into the compiled tick (:mod:`.ekf_kernel`).
"""

from __future__ import annotations

from numba.extending import register_jitable

from .ekf_memory import (
    CFG_CROSSING_S,
    CFG_HIP_ADAPT_GAIN2,
    CFG_HIP_ADAPT_RATE,
    CFG_HIP_VAR_MIN,
    CFG_KIND,
    S_HIP_MEAN_SQUARE,
    S_SIDE_AGE_S,
)
from .ekf_models import (
    KINEMATIC,
    Q_HIP_VAR,
    X_HIP_TORQUE,
)


@register_jitable
def hip_torque_variance(S, cfg, N):
    """Stationary variance of the hip torque error this tick, (N m)^2.

    Covariance matching: ``gain^2`` times the running mean square of the estimated hip torque
    error, within [minimum, configured]; without adaptation (rate 0) the configured variance.
    With a drive that delivers its command (no friction, the mass model right) the estimate
    stays near zero and the variance shrinks, so Eq. 2 holds theta as the torque-exact model
    does; with friction the estimate is large, the variance stays, and theta comes from the
    momentum about the foot (Eq. 1), which no hip torque enters. A fresh start takes the
    configured variance (:func:`restart_hip_adaptation`): a drive is not assumed ideal before
    the data say so.
    """
    if cfg[CFG_HIP_ADAPT_RATE] <= 0.0:
        return N[Q_HIP_VAR]
    return min(max(cfg[CFG_HIP_ADAPT_GAIN2] * S[S_HIP_MEAN_SQUARE], cfg[CFG_HIP_VAR_MIN]), N[Q_HIP_VAR])


@register_jitable
def restart_hip_adaptation(S, cfg, N):
    """The running mean square at a fresh start: the configured variance over ``gain^2``."""
    S[S_HIP_MEAN_SQUARE] = N[Q_HIP_VAR] / cfg[CFG_HIP_ADAPT_GAIN2] if cfg[CFG_HIP_ADAPT_GAIN2] > 0.0 else 0.0


@register_jitable
def adapt_hip_torque(S, cfg, x, dt):
    """Running mean square of the posterior hip torque error (first-order, time constant
    ``1 / rate``; dynamic model only: the kinematic one has no torque)."""
    rate = cfg[CFG_HIP_ADAPT_RATE]
    if rate > 0.0 and int(cfg[CFG_KIND]) != KINEMATIC:
        a = min(rate * dt, 1.0)
        S[S_HIP_MEAN_SQUARE] += a * (x[X_HIP_TORQUE] * x[X_HIP_TORQUE] - S[S_HIP_MEAN_SQUARE])


@register_jitable
def backlash_crossing(S, cfg):
    """Whether the motor may still be crossing the backlash: the commanded torque took its side
    less than ``CFG_CROSSING_S`` ago (the hip row then carries the play's variance)."""
    return S[S_SIDE_AGE_S] < cfg[CFG_CROSSING_S]
