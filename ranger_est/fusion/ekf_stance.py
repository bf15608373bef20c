"""The EKF's stance bookkeeping: which leg stands (from the contacts and the hip encoder), and
when a double stance gives the kinematic row (:func:`.ekf_update.double_stance_row`).

Registered with numba and inlined into the compiled tick (:mod:`.ekf_kernel`), which also calls
them for the filterpy reference path (:mod:`.ekf`).
"""

from __future__ import annotations

import math

from numba.extending import register_jitable

from . import frontend as fe
from .ekf_memory import (
    CFG_REPEAT_TICKS,
    CFG_SETTLE_TICKS,
    S_CONTACT_INNER_PREV,
    S_CONTACT_OUTER_PREV,
    S_STANCE,
)
from .ekf_update import double_stance_row


@register_jitable
def update_stance(S, contact_outer, contact_inner, phi_enc):
    """Stance leg (0 outer, 1 inner) from the contact bits; a leg that touches down while the
    other is on the ground becomes the stance leg (heel-strike, C-2.1). Both feet coming down
    together (or already down at the first frame: a robot put down or standing) make the front
    foot the stance foot, as a heel-strike would (C-2.2.4): the inner one when the hip encoder
    reads ``phi_enc > 0``. Updates S in place."""
    c_o = contact_outer > 0.5
    c_i = contact_inner > 0.5
    if c_o and not c_i:
        S[S_STANCE] = 0.0
    elif c_i and not c_o:
        S[S_STANCE] = 1.0
    elif c_o and c_i:
        prev_o = S[S_CONTACT_OUTER_PREV] > 0.5
        prev_i = S[S_CONTACT_INNER_PREV] > 0.5
        if not prev_o and prev_i:
            S[S_STANCE] = 0.0
        elif not prev_i and prev_o:
            S[S_STANCE] = 1.0
        elif not prev_o and not prev_i and not math.isnan(phi_enc):
            S[S_STANCE] = 1.0 if phi_enc > 0.0 else 0.0
    if not math.isnan(contact_outer):
        S[S_CONTACT_OUTER_PREV] = contact_outer
    if not math.isnan(contact_inner):
        S[S_CONTACT_INNER_PREV] = contact_inner


@register_jitable
def double_stance_event(D, z, settle_ticks, repeat_ticks):
    """True on the tick at which both contacts have been set for ``settle_ticks`` ticks, and
    then every ``repeat_ticks`` ticks while they stay set (0: never again).

    ``D`` (1,) counts the ticks of the current double stance (updated in place).

    One absolute-angle measurement per walking double stance (60 ms, shorter than the repeat
    period): its errors (ankle backlash and cable stretch, sole geometry) are the same for every
    tick of one double stance, so repeating it each tick would count one error many times and
    cost a solve per tick. A robot standing on both feet (standby, cal_gyros, a long pause) has
    no other absolute reference in the kinematic model, so the measurement is repeated at a low
    rate: it keeps theta and, through it, the gyro biases observable (``docs/fusion.md``).
    """
    if z[fe.M_CONTACT_OUTER] > 0.5 and z[fe.M_CONTACT_INNER] > 0.5:
        D[0] += 1.0
    else:
        D[0] = 0.0
        return False
    n = D[0] - settle_ticks
    if n == 0.0:
        return True
    return repeat_ticks > 0 and n > 0.0 and n % repeat_ticks == 0.0



@register_jitable
def tick_double_stance(frame, z, D, cfg):
    """(event, z_ds, slope) of this tick: whether a double-stance event falls on it
    (:func:`double_stance_event`), and its row (:func:`.ekf_update.double_stance_row`; NaNs
    without an event)."""
    settle = cfg[CFG_SETTLE_TICKS]
    if settle > 0 and double_stance_event(D, z, settle, cfg[CFG_REPEAT_TICKS]):
        ds_z, slope = double_stance_row(z, frame["ankle_outer_torque_cmd_nm"],
                                        frame["ankle_inner_torque_cmd_nm"], cfg)
        return True, ds_z, slope
    return False, math.nan, math.nan
