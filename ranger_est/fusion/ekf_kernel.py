"""The EKF's per-tick logic, written once as numba-compilable pieces, and its compiled fast path.

One tick (:func:`filter_tick`) is

1. :func:`tick_begin`: the gyro calibration at rest, the tick length, and what to do — hold
   (robot in cal_gyros), initialize (first tick, or first tick after a calibration), or run;
2. :func:`initialize` or :func:`ekf_models.transition` + :func:`ekf_models.process_noise` +
   :func:`predict` (``P = F P F^T + Q``);
3. :func:`measurements`: the measurement vector, predicted values, Jacobian and noise of the rows
   present this tick (NaN readings skip their row and flag ``input_missing``);
4. :func:`gate`: per-row Mahalanobis test ``nu_i^2 / S_ii > gate_threshold`` on the prior;
5. :func:`update`: the joint update of the accepted rows, Joseph form, evaluated row by row
   (equal to filterpy's joint update for rows linearized at the prior; no allocation: the
   kernel reuses scratch kept in the filter memory, :func:`workspace_views`);
6. :func:`write_estimate`.

The filterpy reference path (:mod:`.ekf`) runs steps 1, 3, 4 and 6 through these same functions
and replaces 2 and 5 by ``ExtendedKalmanFilter.predict`` / ``update``; the tests hold the two to
1e-9. :func:`run_batch` loops the compiled tick over a frame array; :func:`run_one` runs it for one
frame (streaming), with the same code, so ``step`` and ``run`` agree bit for bit.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba.extending import register_jitable

from ..jit import kernel
from . import frontend as fe
from .ekf_models import (
    KINEMATIC,
    N_DYNAMIC,
    N_PROCESS,
    N_ROBOT,
    N_ROWS,
    N_STATE,
    Q_TORQUE_VAR,
    X_ACCEL_X,
    X_ACCEL_Z,
    X_BACKLASH,
    X_BIAS_INNER,
    X_BIAS_OUTER,
    X_PHI,
    X_PHI_DOT,
    X_SCALE_INNER,
    X_SCALE_OUTER,
    X_THETA,
    X_THETA_DOT,
    X_TORQUE,
    Y_ACCEL_X,
    Y_ACCEL_Z,
    Y_DOUBLE_STANCE,
    Y_GYRO_INNER,
    Y_GYRO_OUTER,
    Y_HIP,
    measure,
    process_noise,
    transition,
)

# Packed filter settings (:func:`ranger_est.fusion.ekf.pack_settings`).
(K_KIND, K_GATE, K_R_GYRO_OUTER, K_R_GYRO_INNER, K_R_HIP, K_R_HIP_PLAY, K_R_ACCEL, K_R_ACCEL_WALK,
 K_R_DOUBLE_STANCE, K_USE_ACCEL_Z, K_USE_ACCEL_X, K_DT_S, K_THETA0, K_SD_THETA, K_SD_RATE,
 K_SD_PHI, K_SD_BIAS, K_Q_BIAS_OUTER, K_Q_BIAS_INNER, K_SD_ACCEL_OFFSET, K_BACKLASH0,
 K_SD_BACKLASH, K_SETTLE_TICKS, K_SD_SCALE, K_REPEAT_TICKS) = range(25)
N_SETTINGS = 25

# Scalar filter state.
(S_INITIALIZED, S_T_PREV, S_TORQUE_PREV, S_STANCE, S_CONTACT_OUTER_PREV,
 S_CONTACT_INNER_PREV, S_DS_Z, S_DS_SLOPE) = range(8)
N_SCALARS = 8

#: Actions of :func:`tick_begin`.
HOLD, INITIALIZE, RUN = 0, 1, 2

# Columns of the per-tick output row (:func:`write_estimate`), in ESTIMATE_FIELDS order.
(O_T_MS, O_THETA, O_THETA_DOT, O_PHI, O_PHI_DOT, O_STANCE_ANGLE, O_SWING_ANGLE, O_STANCE,
 O_BIAS_OUTER, O_BIAS_INNER, O_GATED, O_MISSING, O_RESET) = range(13)
N_OUT = 13


@register_jitable
def torque_sign(torque):
    """sign(T_cmd) as the backlash side: +1, -1, or 0 (no torque, or unknown)."""
    if torque > 0.0:
        return 1.0
    if torque < 0.0:
        return -1.0
    return 0.0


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
def double_stance_input(z, ds_z, ds_slope, S, action):
    """The double-stance row (z_ds, slope) a tick uses, NaNs for none; keeps the last solution.

    A fresh solution is used and remembered (``S_DS_Z``, ``S_DS_SLOPE``) while both contacts
    stay set; leaving double stance forgets it. The ticks that start from a prior (INITIALIZE at
    the end of the gyro calibration, HOLD during it) reuse the remembered solution when the feet
    are still both down: the absolute angles of a robot calibrated standing on both feet then
    come from the double-stance geometry from the first tick on (C-2.2.2's initialisation).
    """
    both = z[fe.M_CONTACT_OUTER] > 0.5 and z[fe.M_CONTACT_INNER] > 0.5
    if not both:
        S[S_DS_Z] = math.nan
        S[S_DS_SLOPE] = math.nan
        return math.nan, math.nan
    if not math.isnan(ds_z):
        S[S_DS_Z] = ds_z
        S[S_DS_SLOPE] = ds_slope
        return ds_z, ds_slope
    if action != RUN:
        return S[S_DS_Z], S[S_DS_SLOPE]
    return math.nan, math.nan


@register_jitable
def tick_begin(z, G, S, K):
    """Calibration, tick length and action of one tick.

    Returns
    -------
    action : int
        HOLD (robot held in cal_gyros: the filter waits and re-initializes afterwards),
        INITIALIZE or RUN.
    dt : float
        Time since the previous frame, s (the nominal tick if the clock did not advance).
    torque_prev : float
        The hip torque commanded on the previous frame and held over this tick (0 if unknown).
    """
    t = z[fe.M_T]
    dt = K[K_DT_S]
    if not math.isnan(S[S_T_PREV]) and t > S[S_T_PREV]:
        dt = t - S[S_T_PREV]
    if not math.isnan(t):
        S[S_T_PREV] = t
    torque_prev = S[S_TORQUE_PREV]
    if math.isnan(torque_prev):
        torque_prev = 0.0
    S[S_TORQUE_PREV] = z[fe.M_TORQUE]
    if fe.calibration_update(G, z[fe.M_MODE], z[fe.M_GYRO_OUTER], z[fe.M_GYRO_INNER]):
        S[S_INITIALIZED] = 0.0
        return HOLD, dt, torque_prev
    if S[S_INITIALIZED] == 0.0:
        S[S_INITIALIZED] = 1.0
        return INITIALIZE, dt, torque_prev
    return RUN, dt, torque_prev


@register_jitable
def initialize(z, G, K, N, x, P):
    """Prior of a fresh start (after calibration or at the first frame), in place.

    theta at ``theta0`` (upright); rates zero (the robot starts at rest); phi from the encoder
    minus the expected backlash side; the disturbance torque at its stationary prior; residual
    gyro biases zero with the calibration's standard
    error plus the bias wander during the calibration window, or the turn-on spread without one.
    """
    for i in range(N_STATE):
        x[i] = 0.0
        for j in range(N_STATE):
            P[i, j] = 0.0
    s = torque_sign(z[fe.M_TORQUE])
    x[X_THETA] = K[K_THETA0]
    x[X_BACKLASH] = K[K_BACKLASH0]
    phi = z[fe.M_HIP]
    x[X_PHI] = 0.0 if math.isnan(phi) else phi - s * K[K_BACKLASH0]
    P[X_THETA, X_THETA] = K[K_SD_THETA] ** 2
    P[X_THETA_DOT, X_THETA_DOT] = K[K_SD_RATE] ** 2
    P[X_PHI_DOT, X_PHI_DOT] = K[K_SD_RATE] ** 2
    P[X_PHI, X_PHI] = K[K_SD_PHI] ** 2 if not math.isnan(phi) else 1.0
    n_cal = G[fe.G_COUNT]
    if n_cal >= 2.0:
        window = n_cal * K[K_DT_S]
        # The mean over a window of a random walk differs from its end value by var q T / 3.
        P[X_BIAS_OUTER, X_BIAS_OUTER] = fe.calibration_standard_error(G, 0) ** 2 + K[K_Q_BIAS_OUTER] * window / 3.0
        P[X_BIAS_INNER, X_BIAS_INNER] = fe.calibration_standard_error(G, 1) ** 2 + K[K_Q_BIAS_INNER] * window / 3.0
    else:
        P[X_BIAS_OUTER, X_BIAS_OUTER] = K[K_SD_BIAS] ** 2
        P[X_BIAS_INNER, X_BIAS_INNER] = K[K_SD_BIAS] ** 2
    P[X_ACCEL_Z, X_ACCEL_Z] = K[K_SD_ACCEL_OFFSET] ** 2
    P[X_ACCEL_X, X_ACCEL_X] = K[K_SD_ACCEL_OFFSET] ** 2
    P[X_BACKLASH, X_BACKLASH] = K[K_SD_BACKLASH] ** 2
    P[X_TORQUE, X_TORQUE] = N[Q_TORQUE_VAR]
    P[X_SCALE_OUTER, X_SCALE_OUTER] = K[K_SD_SCALE] ** 2
    P[X_SCALE_INNER, X_SCALE_INNER] = K[K_SD_SCALE] ** 2


@register_jitable
def predict(P, F, Q, T):
    """Covariance prediction ``P = F P F^T + Q`` in place, for the block-diagonal ``F`` of
    :func:`ekf_models.transition` (dynamic block, identity elsewhere): the products are taken
    over the dynamic block only. ``T`` (N_STATE, N_STATE) is scratch."""
    nd = N_DYNAMIC
    for i in range(nd):
        for j in range(N_STATE):
            acc = 0.0
            for m in range(nd):
                acc += F[i, m] * P[m, j]
            T[i, j] = acc
    for i in range(nd, N_STATE):
        for j in range(N_STATE):
            T[i, j] = P[i, j]
    for i in range(N_STATE):
        for j in range(nd):
            acc = 0.0
            for m in range(nd):
                acc += T[i, m] * F[j, m]
            P[i, j] = acc + Q[i, j]
        for j in range(nd, N_STATE):
            P[i, j] = T[i, j] + Q[i, j]


@register_jitable
def measurements(z, ds_z, ds_slope, x, G, K, Rb, y, h, H, r, active, work_A):
    """Measurement vector ``y``, prediction ``h``, Jacobian ``H``, noise variances ``r`` and the
    rows present (``active``) this tick, in place. Returns True when a used reading is NaN.
    ``work_A`` (4, N_DYNAMIC) is scratch.

    Gyro readings are corrected by the calibration offsets (rad/s). The hip row uses the
    commanded torque's sign as the backlash side; with no torque the play adds its variance.
    The accelerometer rows use the dynamic model's theta_ddot; with the kinematic model they are
    used only in single stance on the outer legs (where the pinned-foot model applies), with the
    walking model-error variance added.
    """
    torque = z[fe.M_TORQUE]
    s = torque_sign(torque)
    if math.isnan(torque):
        torque = 0.0
    kind = int(K[K_KIND])
    measure(x, torque, s, ds_slope if not math.isnan(ds_slope) else 0.0, kind, K[K_USE_ACCEL_X] > 0.0,
            Rb, h, H, work_A)
    for i in range(N_ROWS):
        active[i] = False
    missing = False
    off_o = G[fe.G_MEAN_OUTER] if G[fe.G_COUNT] > 0.0 else 0.0
    off_i = G[fe.G_MEAN_INNER] if G[fe.G_COUNT] > 0.0 else 0.0
    y[Y_GYRO_OUTER] = z[fe.M_GYRO_OUTER] - off_o
    y[Y_GYRO_INNER] = z[fe.M_GYRO_INNER] - off_i
    y[Y_HIP] = z[fe.M_HIP]
    y[Y_ACCEL_Z] = z[fe.M_ACCEL_Z]
    y[Y_ACCEL_X] = z[fe.M_ACCEL_X]
    y[Y_DOUBLE_STANCE] = ds_z
    r[Y_GYRO_OUTER] = K[K_R_GYRO_OUTER]
    r[Y_GYRO_INNER] = K[K_R_GYRO_INNER]
    r[Y_HIP] = K[K_R_HIP] + (K[K_R_HIP_PLAY] if s == 0.0 else 0.0)
    r[Y_ACCEL_Z] = K[K_R_ACCEL]
    r[Y_ACCEL_X] = K[K_R_ACCEL]
    r[Y_DOUBLE_STANCE] = K[K_R_DOUBLE_STANCE]
    use_accel_z = K[K_USE_ACCEL_Z] > 0.0
    use_accel_x = K[K_USE_ACCEL_X] > 0.0
    if kind == KINEMATIC:
        if z[fe.M_CONTACT_OUTER] > 0.5 and z[fe.M_CONTACT_INNER] > 0.5:
            # Standing on both feet the rates are nearly zero and their estimates are gyro
            # noise: the scale columns (the rate estimates) would correlate the scale errors
            # with that noise and walk them away (measured: -0.94 after 60 s standing), which
            # takes the gyros' hold on the rates with them. The scales are learnt while the
            # legs swing, and held here.
            H[Y_GYRO_OUTER, X_SCALE_OUTER] = 0.0
            H[Y_GYRO_INNER, X_SCALE_INNER] = 0.0
        single_outer = z[fe.M_CONTACT_OUTER] > 0.5 and not z[fe.M_CONTACT_INNER] > 0.5
        if not single_outer:
            use_accel_z = False
            use_accel_x = False
        r[Y_ACCEL_Z] += K[K_R_ACCEL_WALK]
        r[Y_ACCEL_X] += K[K_R_ACCEL_WALK]
    for i in range(Y_DOUBLE_STANCE):
        used = True
        if i == Y_ACCEL_Z:
            used = use_accel_z
        elif i == Y_ACCEL_X:
            used = use_accel_x
        if used:
            if math.isnan(y[i]):
                missing = True
            else:
                active[i] = True
    active[Y_DOUBLE_STANCE] = not math.isnan(ds_z)
    if kind != KINEMATIC and math.isnan(z[fe.M_TORQUE]):
        missing = True
    return missing


@register_jitable
def hold_rows(active):
    """Keep only the double-stance row (a HOLD tick: the prior plus the standing geometry)."""
    for i in range(N_ROWS):
        if i != Y_DOUBLE_STANCE:
            active[i] = False


@register_jitable
def gate(P, H, r, y, h, active, threshold):
    """Reject active rows whose innovation fails ``nu^2 / S_ii <= threshold``; returns the count.

    ``S_ii = H_i P H_i^T + r_i`` on the prior: each row is tested on its own marginal, so one bad
    reading cannot hide behind the others.
    """
    n_gated = 0
    for i in range(N_ROWS):
        if not active[i]:
            continue
        hi = H[i]
        s_ii = r[i]
        for a in range(N_STATE):
            acc = 0.0
            for b in range(N_STATE):
                acc += P[a, b] * hi[b]
            s_ii += hi[a] * acc
        nu = y[i] - h[i]
        if nu * nu > threshold * s_ii:
            active[i] = False
            n_gated += 1
    return n_gated


@register_jitable
def update(x, P, y, h, H, r, active, W):
    """Joint update with the accepted rows, in place, processed one row at a time.

    All rows are linearized at the prior ``x0`` (``h`` and ``H``), so the update is that of a
    linear model, and with independent rows (diagonal R) processing them in turn, each with the
    innovation ``y_i - h_i - H_i (x - x0)``, gives exactly the joint update
    ``K = P H^T (H P H^T + R)^-1`` (filterpy's) up to rounding.

    Each row uses the Joseph form ``P = (I - k h^T) P (I - k h^T)^T + r k k^T`` as a product:
    ``T = (I - k h^T) P = P - k v^T`` with ``v = P h``, then ``T (I - h k^T) + r k k^T =
    T - (T h) k^T + r k k^T``, which keeps P symmetric positive semi-definite for any gain. The
    result is symmetric, so only its lower triangle is computed (T's entries on the fly) and
    mirrored before the next row. ``W`` is the tuple of :func:`workspace_views`.
    """
    vec = W.vectors
    x0, v, w, k = vec[0], vec[1], vec[2], vec[3]
    n = N_STATE
    for j in range(n):
        x0[j] = x[j]
    for i in range(N_ROWS):
        if not active[i]:
            continue
        hi = H[i]
        nu = y[i] - h[i]
        for j in range(n):
            nu -= hi[j] * (x[j] - x0[j])
        s = r[i]
        for a in range(n):
            acc = 0.0
            for j in range(n):
                acc += P[a, j] * hi[j]
            v[a] = acc
            s += hi[a] * acc
        for a in range(n):
            k[a] = v[a] / s
            x[a] += k[a] * nu
        # w = T h with T[a, j] = P[a, j] - k[a] v[j].
        for a in range(n):
            ka = k[a]
            acc = 0.0
            for j in range(n):
                acc += (P[a, j] - ka * v[j]) * hi[j]
            w[a] = acc
        ri = r[i]
        for a in range(n):
            ka = k[a]
            wa = w[a]
            rka = ri * ka
            for b in range(a + 1):
                P[a, b] = (P[a, b] - ka * v[b]) - wa * k[b] + rka * k[b]
        for a in range(n):
            for b in range(a + 1, n):
                P[a, b] = P[b, a]


#: Layout of the float scratch buffer: (name, shape) in order (:func:`workspace_views`).
_FLOAT_WORK = (
    ("F", (N_STATE, N_STATE)),
    ("Q", (N_STATE, N_STATE)),
    ("prior", (N_STATE,)),
    ("y", (N_ROWS,)),
    ("h", (N_ROWS,)),
    ("H", (N_ROWS, N_STATE)),
    ("r", (N_ROWS,)),
    ("A", (4, N_DYNAMIC)),
    ("matrix", (N_STATE, N_STATE)),
    ("vectors", (4, N_STATE)),
)
FLOAT_WORK_SIZE = sum(int(np.prod(shape)) for _, shape in _FLOAT_WORK)
#: The scratch arrays by name (:func:`workspace_views`); ``active`` holds the row flags.
Workspace = namedtuple("Workspace", ("F", "Q", "prior", "y", "h", "H", "r", "active", "A", "matrix",
                                     "vectors"))


@register_jitable
def workspace_views(fw, bw):
    """The scratch arrays as views of the float scratch ``fw`` (FLOAT_WORK_SIZE, the tail of the
    filter memory, :func:`memory_views`) and the row flags ``bw`` (N_ROWS bools).

    Returns a :data:`Workspace` (fields named as in :data:`_FLOAT_WORK`, plus ``active``).
    """
    n, m, nd = N_STATE, N_ROWS, N_DYNAMIC
    o = 0
    F = fw[o:o + n * n].reshape((n, n))
    o += n * n
    Q = fw[o:o + n * n].reshape((n, n))
    o += n * n
    prior = fw[o:o + n]
    o += n
    y = fw[o:o + m]
    o += m
    h = fw[o:o + m]
    o += m
    H = fw[o:o + m * n].reshape((m, n))
    o += m * n
    r = fw[o:o + m]
    o += m
    A = fw[o:o + 4 * nd].reshape((4, nd))
    o += 4 * nd
    matrix = fw[o:o + n * n].reshape((n, n))
    o += n * n
    vectors = fw[o:o + 4 * n].reshape((4, n))
    return Workspace(F, Q, prior, y, h, H, r, bw, A, matrix, vectors)


@register_jitable
def write_estimate(out, t_ms, x, P, cov, S, G, n_gated, missing, reset):
    """One output row (ESTIMATE_FIELDS order) and the 4 x 4 covariance of [theta, theta_dot,
    phi, phi_dot]. Gyro biases reported in full: calibration offset plus residual state."""
    out[O_T_MS] = t_ms
    out[O_THETA] = x[X_THETA]
    out[O_THETA_DOT] = x[X_THETA_DOT]
    out[O_PHI] = x[X_PHI]
    out[O_PHI_DOT] = x[X_PHI_DOT]
    inner = S[S_STANCE] > 0.5
    theta_inner = x[X_THETA] + x[X_PHI]
    out[O_STANCE_ANGLE] = theta_inner if inner else x[X_THETA]
    out[O_SWING_ANGLE] = x[X_THETA] if inner else theta_inner
    out[O_STANCE] = S[S_STANCE]
    off_o = G[fe.G_MEAN_OUTER] if G[fe.G_COUNT] > 0.0 else 0.0
    off_i = G[fe.G_MEAN_INNER] if G[fe.G_COUNT] > 0.0 else 0.0
    out[O_BIAS_OUTER] = off_o + x[X_BIAS_OUTER]
    out[O_BIAS_INNER] = off_i + x[X_BIAS_INNER]
    out[O_GATED] = n_gated
    out[O_MISSING] = 1.0 if missing else 0.0
    out[O_RESET] = 1.0 if reset else 0.0
    for i in range(4):
        for j in range(4):
            cov[i, j] = P[i, j]


@register_jitable
def filter_tick(z, t_ms, ds_z, ds_slope, x, P, S, G, K, Rb, N, out, cov, fw, bw):
    """One EKF tick on a measurement vector ``z`` (module docstring), compiled path.

    ``fw, bw``: the float scratch and row flags of :func:`workspace_views`.
    """
    W = workspace_views(fw, bw)
    update_stance(S, z[fe.M_CONTACT_OUTER], z[fe.M_CONTACT_INNER], z[fe.M_HIP])
    action, dt, torque_prev = tick_begin(z, G, S, K)
    ds_z, ds_slope = double_stance_input(z, ds_z, ds_slope, S, action)
    y, h, H, r, active = W.y, W.h, W.H, W.r, W.active
    if action == HOLD:
        # Held in cal_gyros: report the prior a fresh start would have, set by the double
        # stance when the robot stands on both feet.
        initialize(z, G, K, N, x, P)
        n_gated = 0
        if not math.isnan(ds_z):
            measurements(z, ds_z, ds_slope, x, G, K, Rb, y, h, H, r, active, W.A)
            hold_rows(active)
            n_gated = gate(P, H, r, y, h, active, K[K_GATE])
            update(x, P, y, h, H, r, active, W)
        write_estimate(out, t_ms, x, P, cov, S, G, n_gated, False, False)
        return
    F, Q, xn = W.F, W.Q, W.prior
    if action == INITIALIZE:
        initialize(z, G, K, N, x, P)
    else:
        kind = int(K[K_KIND])
        process_noise(dt, kind, N, Q)
        transition(x, torque_prev, dt, kind, Rb, N, xn, F, W.A)
        for i in range(N_STATE):
            x[i] = xn[i]
        predict(P, F, Q, W.matrix)
    missing = measurements(z, ds_z, ds_slope, x, G, K, Rb, y, h, H, r, active, W.A)
    n_gated = gate(P, H, r, y, h, active, K[K_GATE])
    update(x, P, y, h, H, r, active, W)
    write_estimate(out, t_ms, x, P, cov, S, G, n_gated, missing, action == INITIALIZE)


# Layout of a filter's mutable memory (:func:`memory_views`) and constants (:func:`constant_views`).
MEMORY_SIZE = (N_STATE + N_STATE * N_STATE + N_SCALARS + fe.N_CALIBRATION + N_OUT + fe.N_MEASUREMENTS + 1
               + 9 + FLOAT_WORK_SIZE)
CONSTANTS_SIZE = N_SETTINGS + N_ROBOT + N_PROCESS + fe.N_CONSTANTS


@register_jitable
def memory_views(mem):
    """(x, P, scalars, calibration, out row, measurement vector, double-stance counter, counter
    unwrapping state, float scratch) as views of one float buffer of MEMORY_SIZE."""
    n = N_STATE
    o = 0
    x = mem[o:o + n]
    o += n
    P = mem[o:o + n * n].reshape((n, n))
    o += n * n
    S = mem[o:o + N_SCALARS]
    o += N_SCALARS
    G = mem[o:o + fe.N_CALIBRATION]
    o += fe.N_CALIBRATION
    out = mem[o:o + N_OUT]
    o += N_OUT
    z = mem[o:o + fe.N_MEASUREMENTS]
    o += fe.N_MEASUREMENTS
    D = mem[o:o + 1]
    o += 1
    U = mem[o:o + 9].reshape((3, 3))
    o += 9
    fw = mem[o:o + FLOAT_WORK_SIZE]
    return x, P, S, G, out, z, D, U, fw


@register_jitable
def constant_views(consts):
    """(settings K, robot constants, process-noise parameters, front-end conversion constants)
    as views of one buffer of CONSTANTS_SIZE."""
    o = 0
    K = consts[o:o + N_SETTINGS]
    o += N_SETTINGS
    Rb = consts[o:o + N_ROBOT]
    o += N_ROBOT
    N = consts[o:o + N_PROCESS]
    o += N_PROCESS
    C = consts[o:o + fe.N_CONSTANTS]
    return K, Rb, N, C


@register_jitable
def write_record(out, records, i):
    """Copy an output row into record ``i`` of an array of ESTIMATE_DTYPE."""
    rec = records[i]
    rec.t_ms = np.int64(out[O_T_MS])
    rec.theta = out[O_THETA]
    rec.theta_dot = out[O_THETA_DOT]
    rec.phi = out[O_PHI]
    rec.phi_dot = out[O_PHI_DOT]
    rec.stance_leg_angle = out[O_STANCE_ANGLE]
    rec.swing_leg_angle = out[O_SWING_ANGLE]
    rec.stance = np.uint8(out[O_STANCE])
    rec.gyro_bias_outer_rad_s = out[O_BIAS_OUTER]
    rec.gyro_bias_inner_rad_s = out[O_BIAS_INNER]
    rec.gated = np.uint8(out[O_GATED])
    rec.input_missing = np.uint8(out[O_MISSING])
    rec.reset_applied = np.uint8(out[O_RESET])


@kernel
def front_batch(frames, mem, consts, Z, events):
    """Convert a frame array and mark the double-stance events (one pass, compiled)."""
    K, _, _, C = constant_views(consts)
    _, _, _, _, _, _, D, U, _ = memory_views(mem)
    settle = K[K_SETTLE_TICKS]
    repeat = K[K_REPEAT_TICKS]
    for k in range(frames.shape[0]):
        fe.convert_tick(frames[k], C, U, Z[k])
        events[k] = double_stance_event(D, Z[k], settle, repeat) if settle > 0 else False


@kernel
def run_batch(Z, t_ms, ds_z, ds_slope, mem, consts, bw, cov, out):
    """The compiled filter over measurement vectors ``Z`` (n, N_MEASUREMENTS); output rows
    ``out`` (n, N_OUT) and covariances ``cov`` (n, 4, 4)."""
    x, P, S, G, _, _, _, _, fw = memory_views(mem)
    K, Rb, N, _ = constant_views(consts)
    for k in range(Z.shape[0]):
        filter_tick(Z[k], t_ms[k], ds_z[k], ds_slope[k], x, P, S, G, K, Rb, N, out[k], cov[k], fw, bw)


@kernel
def step_front(frames, mem, consts, bw, covs, records, i):
    """Streaming tick, fused: convert the frame and, unless a double-stance event needs the
    solver, filter it and fill ``records[i]`` and ``covs[i]``. Returns True when the tick is
    done; False leaves the measurement vector in memory for :func:`step_finish`."""
    x, P, S, G, out, z, D, U, fw = memory_views(mem)
    K, Rb, N, C = constant_views(consts)
    fe.convert_tick(frames[0], C, U, z)
    settle = K[K_SETTLE_TICKS]
    if settle > 0 and double_stance_event(D, z, settle, K[K_REPEAT_TICKS]):
        return False
    filter_tick(z, frames[0]["t_ms"], math.nan, math.nan, x, P, S, G, K, Rb, N, out, covs[i], fw, bw)
    write_record(out, records, i)
    return True


@register_jitable
def loop_step(frames, truth, k, estimates, state):
    """The compiled step the EKF publishes (``Estimator.kernel``): :func:`step_front` on
    ``frames[k]`` into ``estimates[k]``; False at a double-stance event (its solver runs in
    Python, :meth:`ExtendedKalmanEstimator.step`). ``state`` is (memory, constants, row flags,
    covariance scratch (1, 4, 4))."""
    memory, consts, active, cov = state
    return step_front(frames[k:k + 1], memory, consts, active, cov, estimates[k:k + 1], 0)


@kernel
def step_finish(t_ms, ds_z, ds_slope, mem, consts, bw, covs, records, i):
    """Second half of a streaming tick with a double-stance measurement (:func:`step_front`)."""
    x, P, S, G, out, z, _, _, fw = memory_views(mem)
    K, Rb, N, _ = constant_views(consts)
    filter_tick(z, t_ms, ds_z, ds_slope, x, P, S, G, K, Rb, N, out, covs[i], fw, bw)
    write_record(out, records, i)
