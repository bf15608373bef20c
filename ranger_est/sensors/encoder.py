"""Quadrature encoders on the motor shafts: joint angle to 16-bit counter and edge-timed rate.

Chain for one joint (hip: q = phi; ankles: q = psi), in joint radians:

    p = q + compliance * torque                (cable stretch, C-2.2.3: Corrected = Encoder - k T)
    m = play(p; torque_cmd)                    (gearbox backlash, C-2.2.1 / C-3.1)
    c = count_sign * counts_per_rad * m + phase  (continuous count position; phase: where within
                                                one count the shaft sat when the counter was zeroed)
    counter = wrap16(initial + edges(c) - edges(phase))

``play``: the motor side sits within +-backlash/2 of p; a commanded torque above the engage
threshold presses it to ``sign(torque_cmd) * backlash/2``; otherwise the joint drags it along
(a play operator). ``edges(c)`` counts quadrature edges at positions n + e[n mod 4] (e: the
per-trial position errors of the four edges of a line). The counter reads ``initial`` with the
joint at zero and the gears centred in their backlash: the state the encoder calibration of
C-3.1 establishes.

The rate is measured from edge times (C-1.1.3, C-2.2.3: "dividing the radians per tick by the
average time between ticks"): each edge is stamped by a timer of ``timer_resolution_s``, motion
between loop ticks being taken as linear. At a loop tick with new edges the rate is the count
change since the last edge of the previous edge-bearing tick, divided by the time between the
two stamps (an average over all edges in between). At a tick without edges the last rate is
held until the time since the last edge exceeds it (the rate is then bounded by one count per
elapsed time) and drops to zero after ``rate_timeout_s``. At low speed a single edge interval,
with its edge-position error, sets the reading, so it is noisy there (Figure C-4(b)); a
backlash crossing gives a burst of counts in one tick, a spike in the rate.
"""

from __future__ import annotations

import math

import numpy as np
from numba.extending import register_jitable

from .parameters import EncoderNominal


@register_jitable
def wrap_counter(counts, bits):
    """Signed two's-complement wrap of integer counts to ``bits`` bits."""
    half = 1 << (bits - 1)
    return ((counts + half) & ((1 << bits) - 1)) - half


@register_jitable
def edge_count(x, edges, base):
    """Number of the last quadrature edge at or below count position x (int).

    Edge n sits at n + edges[base + n mod 4] with |edges| < 1/2, so the count is floor(x),
    corrected by one where x falls between floor(x) and a displaced edge.
    """
    n0f = np.floor(x)
    n0 = int(n0f)
    below = int(x < n0f + edges[base + (n0 & 3)])
    above = int(x >= (n0f + 1.0) + edges[base + ((n0 + 1) & 3)])
    return n0 - below + above


@register_jitable
def engage_sign(torque_cmd_nm, threshold_nm):
    """+1 / -1 where the commanded torque presses the gears to one side, 0 where it does not."""
    if torque_cmd_nm > threshold_nm:
        return 1
    if torque_cmd_nm < -threshold_nm:
        return -1
    return 0


@register_jitable
def play_step(m_prev, p, engage, half_backlash):
    """Backlash play operator, one tick: the new motor-side angle (joint radians)."""
    if engage > 0:
        return p + half_backlash
    if engage < 0:
        return p - half_backlash
    lo = p - half_backlash
    hi = p + half_backlash
    m = m_prev
    if m < lo:
        m = lo
    if m > hi:
        m = hi
    return m


@register_jitable
def edge_stamp(k, c_prev, c_now, cnt_now, moving_up, edges, base, ticks_per_loop):
    """Timer stamp (integer timer ticks) of the last edge crossed between loop ticks k-1 and k.

    Motion between the ticks is taken as linear; the stamp is the first timer tick at or after
    the edge. ``edges[base:base + 4]`` are the edge-position errors.
    """
    if moving_up:
        e = float(cnt_now) + edges[base + (cnt_now & 3)]
        frac = (e - c_prev) / (c_now - c_prev)
    else:
        e = float(cnt_now + 1) + edges[base + ((cnt_now + 1) & 3)]
        frac = (c_prev - e) / (c_prev - c_now)
    within = min(max(int(np.ceil(frac * float(ticks_per_loop))), 1), ticks_per_loop)
    return (k - 1) * ticks_per_loop + within


@register_jitable
def held_rate(rate_last, since_ticks, timer_s, timeout_s):
    """Rate reported between edges: held, bounded by one count per elapsed time, 0 at timeout."""
    elapsed = float(since_ticks) * timer_s
    if elapsed >= timeout_s:
        return 0.0
    bound = 1.0 / elapsed
    if abs(rate_last) <= bound:
        return rate_last
    return math.copysign(bound, rate_last)


def ticks_per_loop(nominal: EncoderNominal, loop_rate_hz: float) -> int:
    """Timer ticks per loop period (an integer by :class:`NominalConstants` validation)."""
    return int(round(1.0 / (loop_rate_hz * nominal.timer_resolution_s)))


# ------------------------------------------------------------------------------------------
# Nominal conversions (the estimator's side)
# ------------------------------------------------------------------------------------------


def unwrap_counts(counts, bits: int = 16) -> np.ndarray:
    """Undo counter wrap-around in a series of readings (assumes < half a wrap per tick), int64."""
    counts = np.asarray(counts).astype(np.int64)
    if counts.size == 0:
        return counts
    half, full = 1 << (bits - 1), 1 << bits
    steps = (np.diff(counts) + half) % full - half
    return np.concatenate([counts[:1], counts[0] + np.cumsum(steps)])


def counts_to_rad(counts, nominal: EncoderNominal):
    """Joint angle from counter readings, rad, model convention (hip: phi; ankles: psi).

    ``count_sign * (counts - initial_counts) / counts_per_rad``: the firmware's
    AngleEncoderHip = gain x counter and AngleEncoderInner = (counter + 25000) x gain
    (C-2.2.1, C-2.2.3). Pass unwrapped counts (:func:`unwrap_counts`) if the counter may wrap.
    """
    return (nominal.count_sign * (np.asarray(counts, dtype=float) - nominal.initial_counts)
            / nominal.counts_per_rad)


def rate_counts_to_rad_s(rate_counts_s, nominal: EncoderNominal):
    """Joint rate from the encoder rate field, rad/s, model convention."""
    return nominal.count_sign * np.asarray(rate_counts_s, dtype=float) / nominal.counts_per_rad
