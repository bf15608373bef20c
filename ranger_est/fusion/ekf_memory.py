"""The EKF's memory: settings, scalar state, output row and scratch as views of two flat buffers.

A filter keeps all its mutable state in one float buffer (:func:`memory_views`: the state, its
covariance, the scalar state, the gyro calibration, the output row, the measurement vector, the
counter unwrapping, and the float scratch of :func:`workspace_views`) and its constants in
another (:func:`constant_views`), so that the compiled kernel takes two arrays and the Python
object shares them. The per-tick logic is :mod:`.ekf_kernel`.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba.extending import register_jitable

from . import frontend as fe
from .ekf_models import (
    N_DYNAMIC,
    N_PROCESS,
    N_ROBOT,
    N_ROWS,
    N_STATE,
    X_ACCEL_X,
    X_ACCEL_Z,
    X_BIAS_INNER,
    X_BIAS_OUTER,
    X_SCALE_INNER,
    X_SCALE_OUTER,
)
from .rest import N_REST, N_REST_SETTINGS

# Packed filter settings ``cfg`` (:func:`ranger_est.fusion.ekf_parameters.pack_settings`), named CFG_ so that
# no setting reads like the Kalman gain K.
(CFG_KIND, CFG_GATE, CFG_R_GYRO_OUTER, CFG_R_GYRO_INNER, CFG_R_HIP, CFG_R_HIP_PLAY, CFG_R_ACCEL, CFG_R_ACCEL_WALK,
 CFG_R_DOUBLE_STANCE, CFG_USE_ACCEL_Z, CFG_USE_ACCEL_X, CFG_DT_S, CFG_THETA0, CFG_SD_THETA, CFG_SD_RATE,
 CFG_SD_PHI, CFG_SD_BIAS, CFG_Q_BIAS_OUTER, CFG_Q_BIAS_INNER, CFG_SD_ACCEL_OFFSET, CFG_BACKLASH0,
 CFG_SD_BACKLASH, CFG_SETTLE_TICKS, CFG_SD_SCALE, CFG_REPEAT_TICKS, CFG_ANKLE_COMPLIANCE,
 CFG_ANKLE_HALF_BACKLASH, CFG_FOOT_L1, CFG_FOOT_L2, CFG_FOOT_RADIUS, CFG_FOOT_HEEL, CFG_FOOT_TOE,
 CFG_HIP_ADAPT_RATE, CFG_HIP_ADAPT_GAIN2, CFG_HIP_VAR_MIN, CFG_CROSSING_S, CFG_MAX_GAP_S) = range(37)
#: Calibrated priors (:data:`PRIOR_STATES`): means from CFG_PRIOR_MEAN, sigmas from CFG_PRIOR_SD,
#: NaN where the calibration gives none (:meth:`ranger_est.fusion.ekf_parameters.EKFParameters.
#: with_calibration`).
CFG_PRIOR_MEAN = 37
#: The states a calibration sets, in prior-slot order (the gyro bias slots hold the absolute
#: offset; the state is the offset minus the at-rest calibration's mean).
PRIOR_STATES = (X_BIAS_OUTER, X_BIAS_INNER, X_ACCEL_Z, X_ACCEL_X, X_SCALE_OUTER, X_SCALE_INNER)
N_PRIOR = len(PRIOR_STATES)
CFG_PRIOR_SD = CFG_PRIOR_MEAN + N_PRIOR
#: The rest detector's settings (:func:`ranger_est.fusion.rest.rest_update`) from CFG_REST on.
CFG_REST = CFG_PRIOR_SD + N_PRIOR
N_SETTINGS = CFG_REST + N_REST_SETTINGS

# Scalar filter state.
(S_INITIALIZED, S_T_PREV, S_TORQUE_PREV, S_STANCE, S_CONTACT_OUTER_PREV,
 S_CONTACT_INNER_PREV, S_DS_Z, S_DS_SLOPE, S_HIP_MEAN_SQUARE, S_TORQUE_SIDE, S_SIDE_AGE_S,
 S_HOLD_DS) = range(12)
#: The rest detector's state (:data:`ranger_est.fusion.rest.N_REST`) from S_REST on.
S_REST = 12
N_SCALARS = S_REST + N_REST

# Columns of the per-tick output row (:func:`write_estimate`), in ESTIMATE_FIELDS order (the
# EKF does not tell ``no_ground_reference``, the last field: it is written 0).
(O_T_MS, O_THETA, O_THETA_DOT, O_PHI, O_PHI_DOT, O_STANCE_ANGLE, O_SWING_ANGLE, O_STANCE,
 O_BIAS_OUTER, O_BIAS_INNER, O_GATED, O_MISSING, O_RESET) = range(13)
#: Columns of the estimate record; the innovation columns follow (:mod:`.ekf_innovations`,
#: INNOVATION_FIELDS order: innovation and variance per measurement row, then NIS).
N_RECORD = 13
O_INNOVATIONS = N_RECORD
N_OUT = N_RECORD + 2 * N_ROWS + 1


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
    ("vectors", (5, N_STATE)),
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
    vectors = fw[o:o + 5 * n].reshape((5, n))
    return Workspace(F, Q, prior, y, h, H, r, bw, A, matrix, vectors)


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
    """(settings cfg, robot constants, process-noise parameters, front-end conversion constants)
    as views of one buffer of CONSTANTS_SIZE."""
    o = 0
    cfg = consts[o:o + N_SETTINGS]
    o += N_SETTINGS
    Rb = consts[o:o + N_ROBOT]
    o += N_ROBOT
    N = consts[o:o + N_PROCESS]
    o += N_PROCESS
    C = consts[o:o + fe.N_CONSTANTS]
    return cfg, Rb, N, C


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
    rec.no_ground_reference = np.uint8(0)  # not told (schema version 3)
