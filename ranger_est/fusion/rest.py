"""Rest detection without a calibration mode, the online gyro offsets it gives, and the EKF's
zero-rate update at rest.

The paper zeroes the gyros only while the operator holds the robot in ``cal_gyros`` (C-1.1.2,
:class:`~ranger_est.fusion.frontend.GyroCalibration`). A real log need not contain that mode
(issue 12: the 2015 robot standing idle, feet unloaded, outer gyro offset about -0.0106 rad/s,
which an estimator integrating it turns into a drift of 0.23 rad in 22 s). This module detects
rest from the readings themselves.

**Rest.** Time is cut into blocks of ``block_s`` (the clock's, from the first frame). A block is
*still* when it has at least ``min_readings`` new outer-gyro readings and

* the sample standard deviation of each gyro's new readings is at most ``gyro_std_max_rad_s``
  (noise, not motion);
* its mean differs from the previous block's by at most ``gyro_mean_step_rad_s`` (no slow
  rotation of the whole robot: its rate would change from block to block as a pendulum's does);
* each encoder angle (hip, both ankles; those read) spans at most ``encoder_span_rad`` over
  the block.

The robot is *at rest* from the end of the second consecutive still block until an encoder
leaves the span of the last still block by more than ``encoder_span_rad`` (immediately), or a
block ends not still. At rest, the gyro offsets are the mean of the new readings of the still
blocks of this rest (Welford), in rad/s.

Motion of the whole robot without joint motion that stays under the step threshold for a
block (at most ``gyro_mean_step_rad_s`` of rate change per ``block_s``) is not told from rest: a
robot that is lifted and turned slowly is taken as still for up to one block.

The state is a float vector (:data:`N_REST`) kept in an estimator's memory; :func:`rest_update`
runs in the compiled kernels. :func:`zero_rate_update` is the EKF's pseudo-measurement at rest
(theta_dot = 0 and phi_dot = 0, one scalar update each), which makes the gyro bias states
observable and stops theta from integrating the offset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
from numba.extending import register_jitable

from ..errors import ParameterError
from . import frontend as fe

# Rest state: block start (s), the current block's Welford sums of the two gyros and encoder
# spans, the previous block's mean and whether it was still, the rest flag, the offsets' sums.
(R_BLOCK_T0, R_N_O, R_MEAN_O, R_M2_O, R_N_I, R_MEAN_I, R_M2_I, R_HIP_MIN, R_HIP_MAX, R_AO_MIN,
 R_AO_MAX, R_AI_MIN, R_AI_MAX, R_PREV_STILL, R_PREV_MEAN_O, R_PREV_MEAN_I, R_AT_REST,
 R_OFF_N_O, R_OFF_O, R_OFF_N_I, R_OFF_I, R_REF_HIP, R_REF_AO, R_REF_AI, R_PEND_N_O, R_PEND_O,
 R_PEND_N_I, R_PEND_I) = range(28)
N_REST = 28

# Settings vector of :func:`rest_update` (:meth:`RestDetection.pack`).
(RC_ENABLED, RC_BLOCK_S, RC_MIN_READINGS, RC_GYRO_STD, RC_GYRO_STEP, RC_ENCODER_SPAN,
 RC_ZERO_RATE_STD) = range(7)
N_REST_SETTINGS = 7


@dataclass(frozen=True)
class RestDetection:
    """Settings of the rest detector (module docstring) and of the EKF's zero-rate update.

    Attributes
    ----------
    enabled : bool
        Detect rest (default True for the complementary filter and the EKF; the legacy estimator
        has it as an option, off by default: the paper's behaviour).
    block_s : float
        Length of a block, s (assumption: 0.6 s; three readings of a channel read every 185 ms,
        600 at 1 kHz; rest is declared after two blocks, 1.2 s).
    min_readings : int
        New outer-gyro readings a block needs to be judged (assumption: 3).
    gyro_std_max_rad_s : float
        Largest standard deviation of a still gyro's readings, rad/s (assumption: 0.1; twice
        the white noise of the inner gyro at 1 kHz, 2.27e-3 * sqrt(500) = 0.05 rad/s, hardware
        facts; a walking leg swings at about 1 rad/s).
    gyro_mean_step_rad_s : float
        Largest change of a gyro's block mean between two still blocks, rad/s (assumption:
        0.01; 2.4 standard errors of the difference for three readings of the 2015 gyro's
        0.0051 rad/s noise; the offset itself wanders 1.3e-3 rad/s in a second).
    encoder_span_rad : float
        Largest span of an encoder angle over a still block, rad (assumption: 0.003; a few
        hip-encoder counts, above the 2015 firmware's angle noise of about 2e-4 rad; a balancing
        robot's hip moves by centiradians).
    zero_rate_std_rad_s : float
        Standard deviation of the EKF's zero-rate pseudo-measurement, rad/s (assumption: 1e-3:
        a robot at rest moves by less than a milliradian in a second).
    """

    enabled: bool = True
    block_s: float = 0.6
    min_readings: int = 3
    gyro_std_max_rad_s: float = 0.1
    gyro_mean_step_rad_s: float = 0.01
    encoder_span_rad: float = 0.003
    zero_rate_std_rad_s: float = 1e-3

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ParameterError(f"RestDetection.enabled must be a bool, got {self.enabled!r}")
        if isinstance(self.min_readings, bool) or not isinstance(self.min_readings, int) or self.min_readings < 2:
            raise ParameterError(f"RestDetection.min_readings must be an int >= 2, got {self.min_readings!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not (math.isfinite(value) and value > 0.0):
                raise ParameterError(f"RestDetection.{f.name} must be a finite number > 0, got {value!r}")

    @classmethod
    def off(cls) -> RestDetection:
        """Detection disabled."""
        return cls(enabled=False)

    def pack(self) -> np.ndarray:
        """The settings vector of :func:`rest_update`, shape (N_REST_SETTINGS,)."""
        rc = np.zeros(N_REST_SETTINGS)
        rc[RC_ENABLED] = 1.0 if self.enabled else 0.0
        rc[RC_BLOCK_S] = self.block_s
        rc[RC_MIN_READINGS] = self.min_readings
        rc[RC_GYRO_STD] = self.gyro_std_max_rad_s
        rc[RC_GYRO_STEP] = self.gyro_mean_step_rad_s
        rc[RC_ENCODER_SPAN] = self.encoder_span_rad
        rc[RC_ZERO_RATE_STD] = self.zero_rate_std_rad_s
        return rc


def rest_options(options: dict, enabled: bool) -> tuple[dict, RestDetection]:
    """Split ``rest_*`` keys off an estimator's options: (other options, RestDetection).

    ``rest`` (bool) switches detection; ``rest_block_s`` etc. set the fields (without the
    ``rest_`` prefix). ``enabled`` is the estimator's default.
    """
    other, settings = {}, {"enabled": enabled}
    names = {f.name for f in fields(RestDetection)}
    for key, value in options.items():
        if key == "rest":
            settings["enabled"] = value
        elif key.startswith("rest_") and key[5:] in names and key[5:] != "enabled":
            settings[key[5:]] = value
        elif key.startswith("rest_"):
            raise ParameterError(f"unknown rest option {key!r}; known: rest, "
                                 + ", ".join(f"rest_{n}" for n in sorted(names - {'enabled'})))
        else:
            other[key] = value
    return other, RestDetection(**settings)


@register_jitable
def rest_reset(R):
    """Forget everything (a new run)."""
    for i in range(N_REST):
        R[i] = 0.0
    R[R_BLOCK_T0] = math.nan
    _new_block(R, math.nan)


@register_jitable
def _new_block(R, t0):
    R[R_BLOCK_T0] = t0
    R[R_N_O] = 0.0
    R[R_MEAN_O] = 0.0
    R[R_M2_O] = 0.0
    R[R_N_I] = 0.0
    R[R_MEAN_I] = 0.0
    R[R_M2_I] = 0.0
    for k in (R_HIP_MIN, R_AO_MIN, R_AI_MIN):
        R[k] = math.inf
    for k in (R_HIP_MAX, R_AO_MAX, R_AI_MAX):
        R[k] = -math.inf


@register_jitable
def _span_ok(lo, hi, limit):
    """An encoder's span over a block: not read, or within the limit."""
    return not (hi >= lo) or hi - lo <= limit


@register_jitable
def _moved(value, ref, limit):
    return not math.isnan(value) and not math.isnan(ref) and abs(value - ref) > limit


@register_jitable
def _welford(R, n, mean, m2, x):
    """One more reading ``x`` in the block's count ``R[n]``, mean and squared deviations."""
    R[n] += 1.0
    fe.running_mean_add(R, mean, m2, R[n], x)


@register_jitable
def _end_block(R, rc):
    """Judge the block that just ended; update the rest flag and the offsets."""
    n_o = R[R_N_O]
    still = n_o >= rc[RC_MIN_READINGS]
    if still:
        still = math.sqrt(R[R_M2_O] / (n_o - 1.0)) <= rc[RC_GYRO_STD]
    if still and R[R_N_I] >= 2.0:
        still = math.sqrt(R[R_M2_I] / (R[R_N_I] - 1.0)) <= rc[RC_GYRO_STD]
    span = rc[RC_ENCODER_SPAN]
    still = (still and _span_ok(R[R_HIP_MIN], R[R_HIP_MAX], span) and _span_ok(R[R_AO_MIN], R[R_AO_MAX], span)
             and _span_ok(R[R_AI_MIN], R[R_AI_MAX], span))
    if still and R[R_PREV_STILL] == 1.0:
        step = rc[RC_GYRO_STEP]
        if abs(R[R_MEAN_O] - R[R_PREV_MEAN_O]) > step:
            still = False
        if R[R_N_I] > 0.0 and not math.isnan(R[R_PREV_MEAN_I]) and abs(R[R_MEAN_I] - R[R_PREV_MEAN_I]) > step:
            still = False
    if still:
        if R[R_PREV_STILL] == 1.0 and R[R_AT_REST] == 0.0:
            # Rest begins: the offsets from the previous block (pending) and this one.
            R[R_AT_REST] = 1.0
            R[R_OFF_N_O] = R[R_PEND_N_O]
            R[R_OFF_O] = R[R_PEND_O]
            R[R_OFF_N_I] = R[R_PEND_N_I]
            R[R_OFF_I] = R[R_PEND_I]
        if R[R_AT_REST] == 1.0:
            _merge(R, R_OFF_N_O, R_OFF_O, n_o, R[R_MEAN_O])
            _merge(R, R_OFF_N_I, R_OFF_I, R[R_N_I], R[R_MEAN_I])
        R[R_PEND_N_O] = n_o
        R[R_PEND_O] = R[R_MEAN_O]
        R[R_PEND_N_I] = R[R_N_I]
        R[R_PEND_I] = R[R_MEAN_I]
        R[R_REF_HIP] = 0.5 * (R[R_HIP_MIN] + R[R_HIP_MAX]) if R[R_HIP_MAX] >= R[R_HIP_MIN] else math.nan
        R[R_REF_AO] = 0.5 * (R[R_AO_MIN] + R[R_AO_MAX]) if R[R_AO_MAX] >= R[R_AO_MIN] else math.nan
        R[R_REF_AI] = 0.5 * (R[R_AI_MIN] + R[R_AI_MAX]) if R[R_AI_MAX] >= R[R_AI_MIN] else math.nan
    else:
        R[R_AT_REST] = 0.0
    R[R_PREV_STILL] = 1.0 if still else 0.0
    R[R_PREV_MEAN_O] = R[R_MEAN_O]
    R[R_PREV_MEAN_I] = R[R_MEAN_I] if R[R_N_I] > 0.0 else math.nan


@register_jitable
def _merge(R, n_slot, mean_slot, n, mean):
    if n <= 0.0:
        return
    total = R[n_slot] + n
    R[mean_slot] += (mean - R[mean_slot]) * n / total
    R[n_slot] = total


@register_jitable(inline="always")
def rest_update(R, rc, z):
    """Feed one measurement vector (``frontend`` layout: only new readings are finite) to the
    detector; returns True while the robot is at rest. Updates ``R`` in place."""
    if rc[RC_ENABLED] == 0.0:
        return False
    t = z[fe.M_T]
    if math.isnan(t):
        return R[R_AT_REST] == 1.0
    if math.isnan(R[R_BLOCK_T0]):
        _new_block(R, t)
    elif t - R[R_BLOCK_T0] >= rc[RC_BLOCK_S]:
        _end_block(R, rc)
        if t - R[R_BLOCK_T0] >= 2.0 * rc[RC_BLOCK_S]:
            # A gap of more than a block: nothing is known of the time between.
            R[R_PREV_STILL] = 0.0
            R[R_AT_REST] = 0.0
        _new_block(R, t)
    span = rc[RC_ENCODER_SPAN]
    hip, ao, ai = z[fe.M_HIP], z[fe.M_ANKLE_OUTER], z[fe.M_ANKLE_INNER]
    if R[R_PREV_STILL] == 1.0 and (_moved(hip, R[R_REF_HIP], span) or _moved(ao, R[R_REF_AO], span)
                                   or _moved(ai, R[R_REF_AI], span)):
        R[R_AT_REST] = 0.0
        R[R_PREV_STILL] = 0.0
    w_o, w_i = z[fe.M_GYRO_OUTER], z[fe.M_GYRO_INNER]
    if not math.isnan(w_o):
        _welford(R, R_N_O, R_MEAN_O, R_M2_O, w_o)
    if not math.isnan(w_i):
        _welford(R, R_N_I, R_MEAN_I, R_M2_I, w_i)
    if not math.isnan(hip):
        R[R_HIP_MIN] = min(R[R_HIP_MIN], hip)
        R[R_HIP_MAX] = max(R[R_HIP_MAX], hip)
    if not math.isnan(ao):
        R[R_AO_MIN] = min(R[R_AO_MIN], ao)
        R[R_AO_MAX] = max(R[R_AO_MAX], ao)
    if not math.isnan(ai):
        R[R_AI_MIN] = min(R[R_AI_MIN], ai)
        R[R_AI_MAX] = max(R[R_AI_MAX], ai)
    return R[R_AT_REST] == 1.0


@register_jitable
def rest_offset(R, which):
    """The gyro offset (0 outer, 1 inner) of the current rest, rad/s; NaN when not known."""
    n = R[R_OFF_N_O] if which == 0 else R[R_OFF_N_I]
    if R[R_AT_REST] == 0.0 or n <= 0.0:
        return math.nan
    return R[R_OFF_O] if which == 0 else R[R_OFF_I]


@register_jitable
def zero_rate_update(x, P, i, variance, column):
    """The scalar Kalman update of ``x[i] = 0`` with noise ``variance``, in place:
    ``K = P[:, i] / (P[i, i] + r)``, ``x -= K x[i]``, ``P -= P[:, i] P[i, :] / (P[i, i] + r)``
    (the Joseph form reduces to this for ``H = e_i``). ``column`` (n,) is scratch."""
    n = x.shape[0]
    s = P[i, i] + variance
    xi = x[i]
    for k in range(n):
        column[k] = P[k, i]
    for k in range(n):
        x[k] -= column[k] / s * xi
    for a in range(n):
        for b in range(n):
            P[a, b] -= column[a] * column[b] / s
