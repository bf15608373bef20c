"""The EKF's measurement update, one tick: rows present, gating, Joseph-form update.

:func:`measurements` builds this tick's measurement vector, its prediction, Jacobian and noise
for the rows present (NaN readings skip their row); :func:`gate` rejects rows whose innovation
fails the Mahalanobis test on the prior; :func:`update` applies the accepted rows jointly, in the
Joseph form, row by row (equal to filterpy's joint update for rows linearized at the prior), with
scratch from :func:`.ekf_memory.workspace_views`. Registered with
:func:`numba.extending.register_jitable`: the compiled kernel (:mod:`.ekf_kernel`) and the
filterpy reference path (:mod:`.ekf`) run the same functions.
"""

from __future__ import annotations

import math

from numba.extending import register_jitable

from ..model.double_stance import solve_outer_resting
from ..model.feet import FootGeometry
from . import frontend as fe
from .ekf_memory import (
    CFG_ANKLE_COMPLIANCE,
    CFG_ANKLE_HALF_BACKLASH,
    CFG_FOOT_HEEL,
    CFG_FOOT_L1,
    CFG_FOOT_L2,
    CFG_FOOT_RADIUS,
    CFG_FOOT_TOE,
    CFG_KIND,
    CFG_R_ACCEL,
    CFG_R_ACCEL_WALK,
    CFG_R_DOUBLE_STANCE,
    CFG_R_GYRO_INNER,
    CFG_R_GYRO_OUTER,
    CFG_R_HIP,
    CFG_R_HIP_PLAY,
    CFG_USE_ACCEL_X,
    CFG_USE_ACCEL_Z,
)
from .ekf_models import (
    KINEMATIC,
    N_ROWS,
    N_STATE,
    X_SCALE_INNER,
    X_SCALE_OUTER,
    Y_ACCEL_X,
    Y_ACCEL_Z,
    Y_DOUBLE_STANCE,
    Y_GYRO_INNER,
    Y_GYRO_OUTER,
    Y_HIP,
    measure,
)


@register_jitable
def torque_sign(torque):
    """sign(T_cmd) as the backlash side: +1, -1, or 0 (no torque, or unknown)."""
    if torque > 0.0:
        return 1.0
    if torque < 0.0:
        return -1.0
    return 0.0


# The front-end channel of each reading row (Y_GYRO_OUTER .. Y_ACCEL_X).
_ROW_CHANNEL = (fe.B_GYRO_OUTER, fe.B_GYRO_INNER, fe.B_HIP, fe.B_ACCEL_Z, fe.B_ACCEL_X)


@register_jitable
def corrected_ankle(psi, torque_nm, cfg):
    """Ankle angle corrected for cable stretch and gearbox backlash with the commanded ankle
    torque (C-2.2.3): ``psi - compliance T - sign(T) half_backlash``, rad; an unknown (NaN)
    torque leaves it as read."""
    if not math.isfinite(torque_nm):
        return psi
    return (psi - cfg[CFG_ANKLE_COMPLIANCE] * torque_nm
            - torque_sign(torque_nm) * cfg[CFG_ANKLE_HALF_BACKLASH])


#: Step of the central difference of the double-stance slope ``dTheta/dphi``, rad.
DOUBLE_STANCE_EPS_RAD = 1e-5


@register_jitable
def double_stance_row(z, ankle_outer_torque_nm, ankle_inner_torque_nm, cfg):
    """(z_ds, slope) of the double-stance row, or NaNs when the solver has no clean answer.

    The ankle angles are first corrected (:func:`corrected_ankle`). The general solver, each foot
    resting on its lowest part (arc, heel or toe corner;
    :func:`ranger_est.model.double_stance.solve_outer_resting`, the same compiled geometry the
    batch solver loops), gives ``Theta(phi, psi_outer, psi_inner)``, the outer leg angle. The
    encoder's phi carries the backlash, which the state knows better; linearized about the
    encoder's phi (``Theta(phi) = Theta(phi_enc) + slope (phi - phi_enc)``, slope by a central
    difference of :data:`DOUBLE_STANCE_EPS_RAD`; the neglected term is
    ``Theta'' beta^2 / 2 < 1e-5 rad``) the row is ``theta - slope phi = z_ds``. No clean answer:
    a reading missing, a stance that does not stand, or the touching parts change within the
    difference.
    """
    phi = z[fe.M_HIP]
    psi_o = corrected_ankle(z[fe.M_ANKLE_OUTER], ankle_outer_torque_nm, cfg)
    psi_i = corrected_ankle(z[fe.M_ANKLE_INNER], ankle_inner_torque_nm, cfg)
    if not (math.isfinite(phi) and math.isfinite(psi_o) and math.isfinite(psi_i)):
        return math.nan, math.nan
    geo = FootGeometry(cfg[CFG_FOOT_L1], cfg[CFG_FOOT_L2], cfg[CFG_FOOT_RADIUS], cfg[CFG_FOOT_HEEL],
                       cfg[CFG_FOOT_TOE])
    eps = DOUBLE_STANCE_EPS_RAD
    low, low_o, low_i, low_ok = solve_outer_resting(geo, phi - eps, psi_o, psi_i)
    mid, mid_o, mid_i, mid_ok = solve_outer_resting(geo, phi, psi_o, psi_i)
    high, high_o, high_i, high_ok = solve_outer_resting(geo, phi + eps, psi_o, psi_i)
    same_parts = low_o == mid_o and high_o == mid_o and low_i == mid_i and high_i == mid_i
    if not (low_ok and mid_ok and high_ok and same_parts):
        return math.nan, math.nan
    slope = (high - low) / (2.0 * eps)
    return mid - slope * phi, slope


@register_jitable
def measurements(z, ds_z, ds_slope, x, G, cfg, Rb, y, h, H, r, active, work_A, crossing):
    """Measurement vector ``y``, prediction ``h``, Jacobian ``H``, noise variances ``r`` and the
    rows present (``active``) this tick, in place. Returns True when a used reading is missing
    (NaN although new: a held reading is absent, not missing).
    ``work_A`` (4, N_DYNAMIC) is scratch.

    Gyro readings are corrected by the calibration offsets (rad/s). The hip row uses the
    commanded torque's sign as the backlash side; with no torque, or while the motor may still be
    crossing the dead band after the torque changed side (``crossing``), the play adds its
    variance.
    The accelerometer rows use the dynamic model's theta_ddot; with the kinematic model they are
    used only in single stance on the outer legs (where the pinned-foot model applies), with the
    walking model-error variance added.
    """
    torque = z[fe.M_TORQUE]
    s = torque_sign(torque)
    if math.isnan(torque):
        torque = 0.0
    kind = int(cfg[CFG_KIND])
    measure(x, torque, s, ds_slope if not math.isnan(ds_slope) else 0.0, kind, cfg[CFG_USE_ACCEL_X] > 0.0,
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
    r[Y_GYRO_OUTER] = cfg[CFG_R_GYRO_OUTER]
    r[Y_GYRO_INNER] = cfg[CFG_R_GYRO_INNER]
    r[Y_HIP] = cfg[CFG_R_HIP] + (cfg[CFG_R_HIP_PLAY] if (s == 0.0 or crossing) else 0.0)
    r[Y_ACCEL_Z] = cfg[CFG_R_ACCEL]
    r[Y_ACCEL_X] = cfg[CFG_R_ACCEL]
    r[Y_DOUBLE_STANCE] = cfg[CFG_R_DOUBLE_STANCE]
    use_accel_z = cfg[CFG_USE_ACCEL_Z] > 0.0
    use_accel_x = cfg[CFG_USE_ACCEL_X] > 0.0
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
        r[Y_ACCEL_Z] += cfg[CFG_R_ACCEL_WALK]
        r[Y_ACCEL_X] += cfg[CFG_R_ACCEL_WALK]
    for i in range(Y_DOUBLE_STANCE):
        used = True
        if i == Y_ACCEL_Z:
            used = use_accel_z
        elif i == Y_ACCEL_X:
            used = use_accel_x
        if used:
            if math.isnan(y[i]):
                # A held reading (not new this tick, frontend) is absent but not missing.
                missing = missing or (int(z[fe.M_MISSING]) & _ROW_CHANNEL[i]) != 0
            else:
                active[i] = True
    active[Y_DOUBLE_STANCE] = not math.isnan(ds_z)
    if kind != KINEMATIC and math.isnan(z[fe.M_TORQUE]):
        missing = True
    return missing


@register_jitable
def hold_rows(active, measured):
    """The rows of a tick held in cal_gyros: the double-stance row only, and only until one has
    been used in this hold (``measured``).

    Held still, every error of a reading that depends on the pose is constant over the hold, so
    repeated readings would count one error many times: the standing geometry is taken once,
    and with no hip torque the encoder reads phi within the gears' play (the fresh start's phi
    prior, from the encoder within ``phi_std_rad``, stands for it). The gyros' readings make
    the calibration's offsets (taken at the release); the accelerometer model assumes the
    pendulum free.
    """
    for i in range(N_ROWS):
        if i != Y_DOUBLE_STANCE or measured:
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
    result is symmetric, so only its lower triangle is computed (T's entries on the fly), read
    back as the symmetric matrix it stands for, and mirrored once after the last row. ``W`` is
    the tuple of :func:`workspace_views`.
    """
    vec = W.vectors
    x0, v, w, k, nz = vec[0], vec[1], vec[2], vec[3], vec[4]
    n = N_STATE
    for j in range(n):
        x0[j] = x[j]
    for i in range(N_ROWS):
        if not active[i]:
            continue
        hi = H[i]
        # A row has 2-5 nonzero entries of N_STATE: the products with it run over those only,
        # in index order (``nz``, as floats in the scratch). Leaving out exact zeros changes no
        # sum (x + 0.0 * y == x for finite y), so this is the dense loop's arithmetic.
        m = 0
        for j in range(n):
            if hi[j] != 0.0:
                nz[m] = j
                m += 1
        nu = y[i] - h[i]
        for q in range(m):
            j = int(nz[q])
            nu -= hi[j] * (x[j] - x0[j])
        s = r[i]
        for a in range(n):
            acc = 0.0
            for q in range(m):
                j = int(nz[q])
                acc += (P[a, j] if a >= j else P[j, a]) * hi[j]
            v[a] = acc
        for q in range(m):
            j = int(nz[q])
            s += hi[j] * v[j]
        for a in range(n):
            k[a] = v[a] / s
            x[a] += k[a] * nu
        # w = T h with T[a, j] = P[a, j] - k[a] v[j].
        for a in range(n):
            ka = k[a]
            acc = 0.0
            for q in range(m):
                j = int(nz[q])
                acc += ((P[a, j] if a >= j else P[j, a]) - ka * v[j]) * hi[j]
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
