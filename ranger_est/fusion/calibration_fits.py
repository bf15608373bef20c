"""Batch fits of the constants the EKF does not carry as states (``docs/fusion.md``).

Three fits, each on the part of a log that reveals its parameters, each returning values with
1-sigma uncertainties:

* :func:`encoder_routine_fit` — the C-3.1 routine (``cal_encoders`` frames, legs and feet held at
  zero): the hip backlash is the hip reading with the gears pressed forward minus the one pressed
  back; each ankle's cable compliance is the slope of its reading against the commanded ankle
  torque (a straight-line least-squares fit over the routine's phase means).
* :func:`accelerometer_hold_fit` — the ``cal_gyros`` hold (robot still at a known pose):
  each axis's offset is its mean reading minus the nominal specific force ``g (cos, sin) theta``.
* :func:`balance_point_fit` — a balance log: the momentum about the outer foot changes only by
  gravity and external torques (:mod:`ranger_est.model.balance_point`), so over windows of the
  smoothed motion ``p(t2) - p(t1) = int G dt + Q0 (t2 - t1) + noise``; ``scipy.optimize.
  least_squares`` fits the centre-of-mass distances ``a + da``, ``b + db`` (which enter both p
  and G) and a constant torque Q0 (which also absorbs a constant tilt error of the smoothed
  theta); the covariance is ``(J^T J)^-1`` times the residual variance.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.optimize import least_squares

from ..model.balance_point import angular_momentum_about_foot, gravity_moment_about_foot
from ..model.parameters import RobotParameters


class Fitted(NamedTuple):
    """A fitted value and its 1-sigma uncertainty."""

    value: float
    sigma: float


def reading_sigma(rad_per_count: float, edge_error_counts: float = 0.1) -> float:
    """Error of one static encoder reading, rad: the counter's unknown phase within a count
    (uniform, ``q / sqrt(12)``) and the quadrature edge error (assumption: 0.1 count, as the
    suite's ``edge_error_std_counts``) in quadrature."""
    return rad_per_count * math.sqrt(1.0 / 12.0 + edge_error_counts**2)


def line_fit(x: np.ndarray, y: np.ndarray, y_sigma: float) -> tuple[Fitted, Fitted]:
    """Weighted straight line ``y = c0 + c1 x`` through points of equal error ``y_sigma``.

    Closed-form least squares (normal equations): ``c1 = S_xy / S_xx`` about the means, with
    ``sigma(c1) = y_sigma / sqrt(S_xx)`` and ``sigma(c0)`` from ``(X^T X)^-1``. Returns
    (intercept, slope). Needs two distinct x.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    xm, ym = x.mean(), y.mean()
    sxx = float(np.sum((x - xm) ** 2))
    if len(x) < 2 or sxx <= 0.0:
        raise ValueError("a line fit needs at least two distinct abscissae")
    slope = float(np.sum((x - xm) * (y - ym)) / sxx)
    intercept = float(ym - slope * xm)
    n = len(x)
    return (Fitted(intercept, y_sigma * math.sqrt(1.0 / n + xm**2 / sxx)),
            Fitted(slope, y_sigma / math.sqrt(sxx)))


class EncoderRoutine(NamedTuple):
    """What the C-3.1 routine of a log gives (None where the log lacks the phases)."""

    hip_backlash_rad: Fitted | None
    ankle_compliance_outer: Fitted | None
    ankle_compliance_inner: Fitted | None


def _phase_means(values: np.ndarray, phase_id: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``values`` over each run of equal ``phase_id`` (>= 0), and each run's id."""
    keys = np.unique(phase_id[phase_id >= 0])
    return np.array([np.nanmean(values[phase_id == k]) for k in keys]), keys


def encoder_routine_fit(hip_rad: np.ndarray, ankle_outer_rad: np.ndarray, ankle_inner_rad: np.ndarray,
                        hip_pwm: np.ndarray, ankle_outer_nm: np.ndarray, ankle_inner_nm: np.ndarray,
                        in_routine: np.ndarray, *, hip_rad_per_count: float,
                        ankle_rad_per_count: float, settle_ticks: int = 20) -> EncoderRoutine:
    """Hip backlash and ankle compliances from the ``cal_encoders`` ticks of a log.

    Parameters
    ----------
    hip_rad, ankle_outer_rad, ankle_inner_rad : (n,) arrays
        Unwrapped encoder angles, rad (only differences are used).
    hip_pwm, ankle_outer_nm, ankle_inner_nm : (n,) arrays
        Commanded hip PWM (its sign presses the hip gears to one side, C-2.2.1) and ankle
        torques, N m.
    in_routine : (n,) bool
        The routine's ticks (``robot_mode == cal_encoders``).
    hip_rad_per_count, ankle_rad_per_count : float
        Encoder resolutions, rad per count (:func:`reading_sigma`).
    settle_ticks : int
        Ticks skipped after each change of command (assumption: 20 ms for the filters and gears).

    Returns
    -------
    EncoderRoutine
        The backlash is ``mean(hip | pwm > 0) - mean(hip | pwm < 0)`` over the settled phases
        (sigma: two readings of :func:`reading_sigma`); each compliance the slope of :func:`line_fit` over the phase
        means at distinct commanded torques with the gears pressed (torque >= 0 after a
        positive command).
    """
    n = len(hip_rad)
    command = np.stack([np.sign(hip_pwm), ankle_outer_nm, ankle_inner_nm], axis=1)
    change = np.ones(n, dtype=bool)
    change[1:] = np.any(command[1:] != command[:-1], axis=1) | (in_routine[1:] != in_routine[:-1])
    phase = np.cumsum(change) - 1
    since = np.arange(n) - np.maximum.accumulate(np.where(change, np.arange(n), 0))
    settled = in_routine & (since >= settle_ticks) & np.isfinite(hip_rad)
    pid = np.where(settled, phase, -1)
    backlash = None
    sig_hip = reading_sigma(hip_rad_per_count)
    sides = []
    for s in (1.0, -1.0):
        means, _ = _phase_means(hip_rad, np.where(np.sign(hip_pwm) == s, pid, -1))
        sides.append(means)
    if len(sides[0]) and len(sides[1]):
        # The phases of one side rest at one position, so they share its reading error: the
        # difference of the two sides' means carries two readings' errors, however many phases.
        backlash = Fitted(float(sides[0].mean() - sides[1].mean()), sig_hip * math.sqrt(2.0))
    fits = []
    sig_ankle = reading_sigma(ankle_rad_per_count)
    for angle, torque in ((ankle_outer_rad, ankle_outer_nm), (ankle_inner_rad, ankle_inner_nm)):
        ok = np.where(np.isfinite(angle) & np.isfinite(torque), pid, -1)
        means, keys = _phase_means(angle, ok)
        torques = np.array([np.mean(torque[pid == k]) for k in keys])
        if len(np.unique(np.round(torques, 9))) < 2:
            fits.append(None)
            continue
        fits.append(line_fit(torques, means, sig_ankle)[1])
    return EncoderRoutine(backlash, fits[0], fits[1])


class AccelerometerHold(NamedTuple):
    """Offsets from a still hold (None for an axis the log lacks)."""

    z: Fitted | None
    x: Fitted | None


def accelerometer_hold_fit(accel_z: np.ndarray, accel_x: np.ndarray, theta: Fitted,
                           gravity_m_s2: float) -> AccelerometerHold:
    """Accelerometer offsets from the readings of a hold at ``theta`` (robot still).

    At rest the nominal specific force is ``f_z = g cos theta``, ``f_x = g sin theta``
    (:mod:`ranger_est.sensors.accelerometer`, rates zero); the offset is the mean reading minus
    it. Its variance is the reading scatter over the n samples (white noise: ``s^2 / n``) plus
    the pose's: ``(g sin theta sigma_theta)^2`` for Z, ``(g cos theta sigma_theta)^2`` for X.
    """
    out = []
    for values, force, slope in ((accel_z, gravity_m_s2 * math.cos(theta.value),
                                  gravity_m_s2 * math.sin(theta.value)),
                                 (accel_x, gravity_m_s2 * math.sin(theta.value),
                                  gravity_m_s2 * math.cos(theta.value))):
        values = values[np.isfinite(values)]
        if len(values) < 2:
            out.append(None)
            continue
        scatter = float(np.var(values, ddof=1)) / len(values)
        out.append(Fitted(float(values.mean()) - force, math.sqrt(scatter + (slope * theta.sigma) ** 2)))
    return AccelerometerHold(*out)


class BalancePoint(NamedTuple):
    """The balance-point fit: centre-of-mass distance errors, the constant torque, the
    balance reference, and the residual's size."""

    com_offset_outer: Fitted
    com_offset_inner: Fitted
    constant_torque_nm: Fitted
    balance_reference_theta: Fitted
    windows: int
    residual_rms: float


#: Window of the momentum balance, s (assumption: 2 s, ten correlation times of the balance
#: scenario's 1 Hz disturbance torque, so that window residuals are close to independent).
MOMENTUM_WINDOW_S = 2.0


class _MassModel(NamedTuple):
    """The fields of :class:`RobotParameters` that the momentum and gravity moment read, without
    its range checks (an iterate of the fit may pass through a < 0)."""

    m_a: float
    m_b: float
    I_a: float
    I_b: float
    a: float
    b: float
    l: float
    g: float


def _robot(nominal: RobotParameters, p: np.ndarray) -> _MassModel:
    n = nominal
    return _MassModel(n.m_a, n.m_b, n.I_a, n.I_b, n.a + float(p[0]), n.b + float(p[1]), n.l, n.g)


def momentum_residuals(p: np.ndarray, nominal: RobotParameters, x: np.ndarray, dt_s: float,
                       starts: np.ndarray, window_ticks: int) -> np.ndarray:
    """Per window: ``p(end) - p(start) - sum G dt - Q0 T``, N m s, for parameters
    ``p = [da, db, Q0]`` (m, m, N m) and motion ``x`` (n, 4). ``G`` by the trapezoid rule."""
    robot = _robot(nominal, p)
    momentum = angular_momentum_about_foot(robot, x)
    gravity = gravity_moment_about_foot(robot, x)
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (gravity[1:] + gravity[:-1]) * dt_s)])
    ends = starts + window_ticks
    span = window_ticks * dt_s
    return (momentum[ends] - momentum[starts]) - (integral[ends] - integral[starts]) - p[2] * span


def balance_reference(robot: RobotParameters | _MassModel, phi: float) -> float:
    """theta with the centre of mass over the outer foot at hip angle ``phi``: the root of
    ``G = g [(m_a a + m_b l) sin theta - m_b b sin(theta + phi)] = 0``,
    ``tan theta = m_b b sin phi / (m_a a + m_b l - m_b b cos phi)``."""
    A = robot.m_a * robot.a + robot.m_b * robot.l
    B = robot.m_b * robot.b
    return math.atan2(B * math.sin(phi), A - B * math.cos(phi))


def balance_point_fit(x: np.ndarray, dt_s: float, nominal: RobotParameters, hold_phi: float,
                      *, window_s: float = MOMENTUM_WINDOW_S) -> BalancePoint | None:
    """Fit (da, db, Q0) to the momentum balance over the motion ``x`` (n, 4) of balance mode.

    Returns None when the motion spans fewer than 10 windows. Covariance ``(J^T J)^-1 s^2`` at
    the solution, ``s^2`` the residual variance with 3 parameters removed. The balance
    reference at ``hold_phi`` and its sigma follow by propagating that covariance.
    """
    window = max(1, int(round(window_s / dt_s)))
    starts = np.arange(0, len(x) - window, window)
    if len(starts) < 10:
        return None
    fit = least_squares(momentum_residuals, np.zeros(3), args=(nominal, x, dt_s, starts, window),
                        x_scale=np.array([0.01, 0.01, 0.01]), method="lm")
    J = fit.jac
    dof = len(starts) - 3
    s2 = float(fit.fun @ fit.fun) / dof
    cov = np.linalg.inv(J.T @ J) * s2
    sd = np.sqrt(np.diag(cov))
    ref = balance_reference(_robot(nominal, fit.x), hold_phi)
    grad = np.zeros(3)
    for i in range(2):
        step = np.zeros(3)
        step[i] = 1e-6
        grad[i] = (balance_reference(_robot(nominal, fit.x + step), hold_phi) - ref) / 1e-6
    return BalancePoint(Fitted(float(fit.x[0]), float(sd[0])), Fitted(float(fit.x[1]), float(sd[1])),
                        Fitted(float(fit.x[2]), float(sd[2])),
                        Fitted(ref, float(math.sqrt(grad @ cov @ grad))), len(starts),
                        float(math.sqrt(s2)))


def gyro_scale_fit(rate_rad_s: np.ndarray, bias_rad_s: np.ndarray, angle_rad: np.ndarray,
                   dt_s: float, events: np.ndarray, *, max_interval_s: float = 2.0) -> Fitted | None:
    """A gyro's scale error from the angle it turns between absolute measurements.

    Between consecutive event ticks i, j (double stances) the gyro, less its bias, integrates
    ``(1 + g)`` times the change of the angle it sees: ``y = int (rate - bias) dt`` (trapezoid)
    against ``x = angle[j] - angle[i]`` (the double-stance angle). Least squares through the
    origin: ``1 + g = sum(x y) / sum(x^2)``, ``sigma = s / sqrt(sum(x^2))`` with ``s^2`` the
    residual variance (the gyro's integrated noise and the bias error over the interval). The
    regressor's own error (the double-stance angle's, about 1 mrad against swings of 0.3 rad)
    attenuates the slope by its variance ratio, about 1e-5: negligible. Unlike the EKF's bilinear
    row ``(1 + g) theta_dot``, whose rate state comes from the same noisy gyro, this does not
    correlate the noise with the regressor. Intervals longer than ``max_interval_s`` (a stop,
    a gap) are left out; None with fewer than 10 intervals.
    """
    integral = np.concatenate([[0.0], np.cumsum(0.5 * ((rate_rad_s - bias_rad_s)[1:]
                                                       + (rate_rad_s - bias_rad_s)[:-1]) * dt_s)])
    i, j = events[:-1], events[1:]
    keep = ((j - i) * dt_s <= max_interval_s) & np.isfinite(angle_rad[i]) & np.isfinite(angle_rad[j])
    keep &= np.isfinite(integral[j]) & np.isfinite(integral[i])
    i, j = i[keep], j[keep]
    if len(i) < 10:
        return None
    x = angle_rad[j] - angle_rad[i]
    y = integral[j] - integral[i]
    sxx = float(x @ x)
    slope = float(x @ y) / sxx
    residual = y - slope * x
    s2 = float(residual @ residual) / (len(x) - 1)
    return Fitted(slope - 1.0, math.sqrt(s2 / sxx))
