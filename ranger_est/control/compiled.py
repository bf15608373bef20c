"""A controller's command inside a compiled loop, from the kernel it publishes.

:func:`command` is what a compiled closed loop calls once per tick with a controller's
:class:`~.controllers.ControllerKernel`: the same arithmetic as the controllers' ``step``
(:mod:`.laws`, :func:`.lqg.lqg_tick`), so a compiled trial equals the Python one. Registered with
:func:`numba.extending.register_jitable`.
"""

from __future__ import annotations

import math

from numba.extending import register_jitable

from .controllers import LAW_DELAYED, LAW_LQG, LAW_STATIC
from .laws import delayed_state_feedback, saturate, state_feedback
from .lqg import lqg_tick


@register_jitable
def command(law, gain, state, estimate, measurement, applied, balancing):
    """The command for the next tick, N m (0 while not balancing, except that the LQG filter
    averages its calibration samples then).

    Parameters
    ----------
    law, gain, state
        The fields of a :class:`~.controllers.ControllerKernel`.
    estimate : record of ESTIMATE_DTYPE
        This tick's estimate (x_hat = theta, theta_dot, phi, phi_dot). The LQG controller writes
        its own filter's posterior there while balancing (it is what the controller used).
    measurement : (3,) float array
        :data:`~.controllers.LQG_MEASUREMENTS` of this tick (only read by the LQG law; its hip
        entry is overwritten with the backlash-corrected reading).
    applied : float
        Torque applied during this tick, N m.
    balancing : bool
        Balance mode (False during the calibration hold).
    """
    half_backlash, rows, IKH, L, F, G, sat, prior, post, stats = state
    if law == LAW_LQG:
        c = lqg_tick(measurement, applied, balancing, half_backlash, rows, IKH, L, F, G, gain, sat,
                     prior, post, stats)
        if balancing:
            estimate["theta"] = post[0]
            estimate["theta_dot"] = post[1]
            estimate["phi"] = post[2]
            estimate["phi_dot"] = post[3]
        return c
    if not balancing:
        return 0.0
    x0, x1, x2, x3 = estimate["theta"], estimate["theta_dot"], estimate["phi"], estimate["phi_dot"]
    if not math.isfinite(x0 + x1 + x2 + x3):
        return 0.0
    if law == LAW_STATIC:
        return saturate(state_feedback(gain[0], gain[1], gain[2], gain[3], x0, x1, x2, x3), sat)
    if law == LAW_DELAYED:
        return saturate(delayed_state_feedback(gain[0], gain[1], gain[2], gain[3], gain[4],
                                               x0, x1, x2, x3, applied), sat)
    return 0.0
