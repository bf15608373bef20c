"""The EKF's per-tick logic, written once as numba-compilable pieces, and its compiled fast path.

One tick (:func:`filter_tick`) is

1. :func:`tick_begin`: the gyro calibration at rest, the tick length, and what to do — start or
   continue a hold (robot in cal_gyros), initialize (first tick), release (first tick after a
   hold), restart (after a gap) or run;
2. :func:`initialize`, or :func:`ekf_models.transition` + :func:`ekf_models.process_noise` +
   :func:`ekf_models.predict` (``P = F P F^T + Q``; held: :func:`.ekf_hold.hold_predict`); at a
   release the calibration's measurement of the gyro offsets
   (:func:`.ekf_hold.apply_gyro_calibration`);
3. :func:`measurements`: the measurement vector, predicted values, Jacobian and noise of the rows
   present this tick (NaN readings skip their row and flag ``input_missing``);
4. :func:`gate`: per-row Mahalanobis test ``nu_i^2 / S_ii > gate_threshold`` on the prior,
   then the accepted rows' innovations, variances and NIS into the output row
   (:func:`.ekf_innovations.write_innovations`);
5. :func:`update`: the joint update of the accepted rows, Joseph form, evaluated row by row
   (equal to filterpy's joint update for rows linearized at the prior; no allocation: the
   kernel reuses scratch kept in the filter memory, :func:`workspace_views`);
6. :func:`write_estimate`;

and, when a smoother asks for them (:func:`record_prior`, :func:`record_posterior`), the tick's
prior, posterior and transition block are written into its record arrays
(:mod:`.smoother`); without a recorder the arrays are empty and the tick only tests their length.

The filterpy reference path (:mod:`.ekf`) runs steps 1, 3, 4 and 6 through these same functions
and replaces 2 and 5 by ``ExtendedKalmanFilter.predict`` / ``update``; the tests hold the two to
1e-9. :func:`run_batch` loops the compiled tick over a frame array; :func:`step_one` runs it for one
frame (streaming), with the same code, so ``step`` and ``run`` agree bit for bit; both take the
double-stance row from the same compiled solver (:func:`.ekf_update.double_stance_row`).
"""

from __future__ import annotations

import math

from numba.extending import register_jitable

from ..jit import kernel
from . import frontend as fe
from .ekf_hip_torque import (
    adapt_hip_torque,
    backlash_crossing,
    hip_torque_variance,
    restart_hip_adaptation,
)
from .ekf_hold import (
    apply_gyro_calibration,
    at_rest,
    calibrated_offsets,
    hold_measurements,
    hold_predict,
)
from .ekf_innovations import write_innovations
from .ekf_memory import (
    CFG_BACKLASH0,
    CFG_DT_S,
    CFG_GATE,
    CFG_KIND,
    CFG_MAX_GAP_S,
    CFG_PRIOR_MEAN,
    CFG_PRIOR_SD,
    CFG_Q_BIAS_INNER,
    CFG_Q_BIAS_OUTER,
    CFG_SD_ACCEL_OFFSET,
    CFG_SD_BACKLASH,
    CFG_SD_BIAS,
    CFG_SD_PHI,
    CFG_SD_RATE,
    CFG_SD_SCALE,
    CFG_SD_THETA,
    CFG_THETA0,
    N_PRIOR,
    O_BIAS_INNER,
    O_BIAS_OUTER,
    O_GATED,
    O_MISSING,
    O_PHI,
    O_PHI_DOT,
    O_RESET,
    O_STANCE,
    O_STANCE_ANGLE,
    O_SWING_ANGLE,
    O_T_MS,
    O_THETA,
    O_THETA_DOT,
    PRIOR_STATES,
    S_DS_SLOPE,
    S_DS_Z,
    S_HOLD_DS,
    S_INITIALIZED,
    S_SIDE_AGE_S,
    S_STANCE,
    S_T_PREV,
    S_TORQUE_PREV,
    S_TORQUE_SIDE,
    constant_views,
    memory_views,
    workspace_views,
    write_record,
)
from .ekf_models import (
    N_DYNAMIC,
    N_STATE,
    Q_HIP_VAR,
    Q_TORQUE_VAR,
    X_ACCEL_X,
    X_ACCEL_Z,
    X_BACKLASH,
    X_BIAS_INNER,
    X_BIAS_OUTER,
    X_HIP_TORQUE,
    X_PHI,
    X_PHI_DOT,
    X_SCALE_INNER,
    X_SCALE_OUTER,
    X_THETA,
    X_THETA_DOT,
    X_TORQUE,
    Y_DOUBLE_STANCE,
    predict,
    process_noise,
    transition,
)
from .ekf_stance import tick_double_stance, update_stance
from .ekf_update import gate, hold_rows, measurements, torque_sign, update

#: Actions of :func:`tick_begin`.
HOLD, INITIALIZE, RUN, RESTART, HOLD_START, RELEASE = 0, 1, 2, 3, 4, 5

#: ``S_INITIALIZED`` values: no tick yet, running, held in cal_gyros.
_FRESH, _RUNNING, _HOLDING = 0.0, 1.0, 2.0

@register_jitable
def double_stance_input(z, ds_z, ds_slope, S, action):
    """The double-stance row (z_ds, slope) a tick uses, NaNs for none; keeps the last solution.

    A fresh solution is used and remembered (``S_DS_Z``, ``S_DS_SLOPE``) while both contacts
    stay set; leaving double stance forgets it. The ticks that start from a prior (INITIALIZE,
    HOLD_START: the first tick, the first of a gyro calibration) reuse the remembered solution
    when the feet are still both down: the absolute angles of a robot standing on both feet
    then come from the double-stance geometry from the first tick on (C-2.2.2's
    initialisation). Every other tick uses fresh solutions only (the filter already holds the
    earlier ones).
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
    if action == INITIALIZE or action == HOLD_START:
        return S[S_DS_Z], S[S_DS_SLOPE]
    return math.nan, math.nan


@register_jitable
def tick_begin(z, G, S, cfg):
    """Calibration, tick length and action of one tick.

    Returns
    -------
    action : int
        HOLD_START (the first frame in cal_gyros: a fresh start), HOLD (held in cal_gyros: the
        robot is still, :func:`hold_predict`), RELEASE (the first frame after a hold: the
        filter goes on from the held state and takes the calibrated gyro offsets,
        :func:`apply_gyro_calibration`), INITIALIZE (the first frame, or the first after a hold
        that ended in a gap longer than ``max_gap_s``), RUN, or RESTART (the clock jumped by
        more than ``max_gap_s``: :func:`restart_motion`).
    dt : float
        Time since the previous frame, s (the nominal tick if the clock did not advance).
    torque_prev : float
        The hip torque commanded on the previous frame and held over this tick (0 if unknown).
    """
    t = z[fe.M_T]
    dt = cfg[CFG_DT_S]
    if not math.isnan(S[S_T_PREV]) and t > S[S_T_PREV]:
        dt = t - S[S_T_PREV]
    if not math.isnan(t):
        S[S_T_PREV] = t
    torque_prev = S[S_TORQUE_PREV]
    if math.isnan(torque_prev):
        torque_prev = 0.0
    S[S_TORQUE_PREV] = z[fe.M_TORQUE]
    # Time since the commanded torque took its side: after a reversal the motor crosses the
    # gearbox's dead band (its rotor's inertia, its friction), and the encoder on its shaft reads
    # neither side for a while.
    side = torque_sign(z[fe.M_TORQUE])
    if side != S[S_TORQUE_SIDE]:
        S[S_TORQUE_SIDE] = side
        S[S_SIDE_AGE_S] = 0.0
    else:
        S[S_SIDE_AGE_S] += dt
    if fe.calibration_update(G, z[fe.M_MODE], z[fe.M_GYRO_OUTER], z[fe.M_GYRO_INNER]):
        if S[S_INITIALIZED] == _HOLDING:
            return HOLD, dt, torque_prev
        S[S_INITIALIZED] = _HOLDING
        S[S_HOLD_DS] = 0.0
        return HOLD_START, dt, torque_prev
    state = S[S_INITIALIZED]
    S[S_INITIALIZED] = _RUNNING
    if state == _FRESH or (state == _HOLDING and dt > cfg[CFG_MAX_GAP_S]):
        return INITIALIZE, dt, torque_prev
    if state == _HOLDING:
        return RELEASE, dt, torque_prev
    if dt > cfg[CFG_MAX_GAP_S]:
        return RESTART, dt, torque_prev
    return RUN, dt, torque_prev


@register_jitable
def substeps(dt, cfg):
    """Prediction steps over a tick of ``dt`` s: 1 up to twice the nominal tick, else one per
    nominal tick (rounded up), so that a gap is predicted as the ticks it lost."""
    nominal = cfg[CFG_DT_S]
    if dt <= 2.0 * nominal:
        return 1
    return int(math.ceil(dt / nominal - 1e-9))


@register_jitable
def restart_motion(z, G, cfg, N, x, P, dt, keep_x, keep_P, Q):
    """After a gap longer than ``max_gap_s``: the motion block (theta, rates, phi, torque) from
    the prior of a fresh start (:func:`initialize`), the sensor states (biases, offsets,
    backlash, scales) kept with their covariance plus the process noise of ``dt`` s, in place.
    ``keep_x`` (N_STATE,), ``keep_P`` and ``Q`` (N_STATE, N_STATE) are scratch."""
    for i in range(N_STATE):
        keep_x[i] = x[i]
        for j in range(N_STATE):
            keep_P[i, j] = P[i, j]
    initialize(z, G, cfg, N, x, P)
    process_noise(dt, int(cfg[CFG_KIND]), N, Q, 0.0)  # only the sensor block of Q is used
    for i in range(N_DYNAMIC, N_STATE):
        x[i] = keep_x[i]
        for j in range(N_DYNAMIC, N_STATE):
            P[i, j] = keep_P[i, j] + Q[i, j]


@register_jitable
def initialize(z, G, cfg, N, x, P):
    """Prior of a fresh start (after calibration or at the first frame), in place.

    theta at ``theta0`` (upright); rates zero (the robot starts at rest); phi from the encoder
    minus the expected backlash side; the disturbance torque and the hip torque error at their
    stationary priors; residual
    gyro biases zero with the calibration's standard
    error plus the bias wander during the calibration window, or the turn-on spread without one;
    the states a calibration from a log gives (``CFG_PRIOR_*``) at its values and sigmas.
    """
    for i in range(N_STATE):
        x[i] = 0.0
        for j in range(N_STATE):
            P[i, j] = 0.0
    s = torque_sign(z[fe.M_TORQUE])
    x[X_THETA] = cfg[CFG_THETA0]
    x[X_BACKLASH] = cfg[CFG_BACKLASH0]
    phi = z[fe.M_HIP]
    x[X_PHI] = 0.0 if math.isnan(phi) else phi - s * cfg[CFG_BACKLASH0]
    P[X_THETA, X_THETA] = cfg[CFG_SD_THETA] ** 2
    P[X_THETA_DOT, X_THETA_DOT] = cfg[CFG_SD_RATE] ** 2
    P[X_PHI_DOT, X_PHI_DOT] = cfg[CFG_SD_RATE] ** 2
    P[X_PHI, X_PHI] = cfg[CFG_SD_PHI] ** 2 if not math.isnan(phi) else 1.0
    n_cal = G[fe.G_COUNT]
    if n_cal >= 2.0:
        window = n_cal * cfg[CFG_DT_S]
        # The mean over a window of a random walk differs from its end value by var q T / 3.
        P[X_BIAS_OUTER, X_BIAS_OUTER] = fe.calibration_standard_error(G, 0) ** 2 + cfg[CFG_Q_BIAS_OUTER] * window / 3.0
        P[X_BIAS_INNER, X_BIAS_INNER] = fe.calibration_standard_error(G, 1) ** 2 + cfg[CFG_Q_BIAS_INNER] * window / 3.0
    else:
        P[X_BIAS_OUTER, X_BIAS_OUTER] = cfg[CFG_SD_BIAS] ** 2
        P[X_BIAS_INNER, X_BIAS_INNER] = cfg[CFG_SD_BIAS] ** 2
    P[X_ACCEL_Z, X_ACCEL_Z] = cfg[CFG_SD_ACCEL_OFFSET] ** 2
    P[X_ACCEL_X, X_ACCEL_X] = cfg[CFG_SD_ACCEL_OFFSET] ** 2
    P[X_BACKLASH, X_BACKLASH] = cfg[CFG_SD_BACKLASH] ** 2
    P[X_TORQUE, X_TORQUE] = N[Q_TORQUE_VAR]
    P[X_HIP_TORQUE, X_HIP_TORQUE] = N[Q_HIP_VAR]
    P[X_SCALE_OUTER, X_SCALE_OUTER] = cfg[CFG_SD_SCALE] ** 2
    P[X_SCALE_INNER, X_SCALE_INNER] = cfg[CFG_SD_SCALE] ** 2
    # A calibration from a log (ekf_parameters.with_calibration) sets its states' priors; a gyro
    # offset is absolute, the bias state what is left after the at-rest mean.
    # (At the release after a hold, apply_gyro_calibration sets the offsets again, relative to
    # the hold's mean.)
    calibrated_offsets(x, P, G, cfg)
    for i in range(2, N_PRIOR):
        mean = cfg[CFG_PRIOR_MEAN + i]
        if not math.isnan(mean):
            s = PRIOR_STATES[i]
            x[s] = mean
            P[s, s] = cfg[CFG_PRIOR_SD + i] ** 2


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
def record_prior(rec, i, x, P, F, link):
    """Row ``i`` of the smoother's records (:class:`.smoother.TransitionRecords` ``rec``): the
    prior, the transition's dynamic block (identity beyond it; the identity at a fresh start)
    and whether the prior follows the previous tick's posterior."""
    rec_link, x_prior, P_prior, _, _, F_block = rec
    rec_link[i] = link
    for a in range(N_STATE):
        x_prior[i, a] = x[a]
        for b in range(N_STATE):
            P_prior[i, a, b] = P[a, b]
    for a in range(N_DYNAMIC):
        for b in range(N_DYNAMIC):
            F_block[i, a, b] = F[a, b] if link else (1.0 if a == b else 0.0)


@register_jitable
def record_posterior(rec, i, x, P):
    """The posterior of row ``i`` of the smoother's records."""
    x_post, P_post = rec[3], rec[4]
    for a in range(N_STATE):
        x_post[i, a] = x[a]
        for b in range(N_STATE):
            P_post[i, a, b] = P[a, b]


@register_jitable
def filter_tick(z, t_ms, ds_z, ds_slope, x, P, S, G, cfg, Rb, N, out, cov, fw, bw, rec, ri):
    """One EKF tick on a measurement vector ``z`` (module docstring), compiled path.

    ``fw, bw``: the float scratch and row flags of :func:`workspace_views`. ``rec``: the
    smoother's record arrays, written at row ``ri`` (empty arrays: no recording).
    """
    W = workspace_views(fw, bw)
    recording = rec[0].shape[0] > 0
    update_stance(S, z[fe.M_CONTACT_OUTER], z[fe.M_CONTACT_INNER], z[fe.M_HIP])
    action, dt, torque_prev = tick_begin(z, G, S, cfg)
    ds_z, ds_slope = double_stance_input(z, ds_z, ds_slope, S, action)
    y, h, H, r, active = W.y, W.h, W.H, W.r, W.active
    F, Q, xn = W.F, W.Q, W.prior
    held = action == HOLD or action == HOLD_START
    link = False
    if action == INITIALIZE or action == HOLD_START:
        restart_hip_adaptation(S, cfg, N)
        initialize(z, G, cfg, N, x, P)
    elif action == RESTART:
        restart_hip_adaptation(S, cfg, N)
        restart_motion(z, G, cfg, N, x, P, dt, xn, W.matrix, Q)
    elif action == HOLD:
        hold_predict(x, P, dt, Rb, N, F, Q, xn, W.matrix, W.A)
        link = True
    else:
        kind = int(cfg[CFG_KIND])
        n_steps = substeps(dt, cfg)
        step = dt / n_steps
        process_noise(step, kind, N, Q, hip_torque_variance(S, cfg, N))
        for _ in range(n_steps):
            transition(x, torque_prev, step, kind, Rb, N, xn, F, W.A)
            for i in range(N_STATE):
                x[i] = xn[i]
            predict(P, F, Q, W.matrix)
        # A tick predicted in sub-steps (a gap) does not link to the previous one.
        link = n_steps == 1
    if recording:
        record_prior(rec, ri, x, P, F, link)
    if action == RELEASE:
        apply_gyro_calibration(x, P, G, cfg, xn)
    missing = measurements(z, ds_z, ds_slope, x, G, cfg, Rb, y, h, H, r, active, W.A,
                           backlash_crossing(S, cfg))
    if held:
        hold_rows(active, S[S_HOLD_DS] > 0.0)
        missing = False
    n_gated = gate(P, H, r, y, h, active, cfg[CFG_GATE])
    if held and active[Y_DOUBLE_STANCE]:
        S[S_HOLD_DS] = 1.0
    write_innovations(out, P, H, r, y, h, active, W.matrix, W.vectors[0])
    update(x, P, y, h, H, r, active, W)
    if held:
        hold_measurements(x, P, cfg, xn)
    else:
        if action != RESTART:
            adapt_hip_torque(S, cfg, x, dt)
        at_rest(z, S, cfg, x, P, xn)
    if recording:
        record_posterior(rec, ri, x, P)
    write_estimate(out, t_ms, x, P, cov, S, G, n_gated, missing, action == INITIALIZE or action == RESTART)


@kernel
def front_batch(frames, mem, consts, Z, events, ds_z, ds_slope):
    """Convert a frame array, mark the double-stance events and take their rows (one pass,
    compiled): ``events`` (n,) bool, ``ds_z``, ``ds_slope`` (n,) NaN where no event or no clean
    answer."""
    cfg, _, _, C = constant_views(consts)
    _, _, _, _, _, _, D, U, _ = memory_views(mem)
    for k in range(frames.shape[0]):
        fe.convert_tick(frames[k], C, U, Z[k])
        events[k], ds_z[k], ds_slope[k] = tick_double_stance(frames[k], Z[k], D, cfg)


@kernel
def run_batch(Z, t_ms, ds_z, ds_slope, mem, consts, bw, cov, out, rec, rec_start):
    """The compiled filter over measurement vectors ``Z`` (n, N_MEASUREMENTS); output rows
    ``out`` (n, N_OUT) and covariances ``cov`` (n, 4, 4); smoother records, when ``rec`` is not
    empty, at rows ``rec_start + k``."""
    x, P, S, G, _, _, _, _, fw = memory_views(mem)
    cfg, Rb, N, _ = constant_views(consts)
    for k in range(Z.shape[0]):
        filter_tick(Z[k], t_ms[k], ds_z[k], ds_slope[k], x, P, S, G, cfg, Rb, N, out[k], cov[k], fw, bw,
                    rec, rec_start + k)


@kernel
def step_one(frames, mem, consts, bw, covs, records, i, rec, ri):
    """Streaming tick, fused and compiled, double stance included: convert ``frames[0]``, take
    its double-stance row at an event, filter it and fill ``records[i]`` and ``covs[i]`` (and row
    ``ri`` of the smoother's records ``rec`` when not empty)."""
    x, P, S, G, out, z, D, U, fw = memory_views(mem)
    cfg, Rb, N, C = constant_views(consts)
    fe.convert_tick(frames[0], C, U, z)
    _, ds_z, ds_slope = tick_double_stance(frames[0], z, D, cfg)
    filter_tick(z, frames[0]["t_ms"], ds_z, ds_slope, x, P, S, G, cfg, Rb, N, out, covs[i], fw, bw,
                rec, ri)
    write_record(out, records, i)


@register_jitable
def loop_step(frames, truth, k, estimates, state):
    """The compiled step the EKF publishes (``Estimator.kernel``): :func:`step_one` on
    ``frames[k]`` into ``estimates[k]``; always True (every tick, double stance included, runs
    compiled). ``state`` is (memory, constants, row flags, covariance scratch (1, 4, 4), empty
    smoother records)."""
    memory, consts, active, cov, rec = state
    step_one(frames[k:k + 1], memory, consts, active, cov, estimates[k:k + 1], 0, rec, 0)
    return True
