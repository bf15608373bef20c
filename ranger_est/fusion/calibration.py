"""Calibration from a log: the EKF smoothed over the whole log, then batch fits (``docs/fusion.md``).

:func:`calibrate` estimates every parameter of :data:`.calibration_record.PARAMETERS` that the
log reveals, each with a 1-sigma uncertainty, and says for each other one why the log does not:

1. **The smoothed EKF.** The EKF (:mod:`.ekf`) carries the gyro biases and scale errors, the hip
   half backlash and the accelerometer offsets as constant (random-walk) states. Run over the
   log recording its transitions and smoothed backwards (:mod:`.smoother`), the smoothed state
   at the release (:func:`release_tick`: the first tick after the ``cal_gyros`` hold) holds what the whole log says about them, and its smoothed covariance
   their uncertainty. A state whose smoothed sigma is above half its prior sigma is reported as
   not identified (the log does not constrain it: e.g. the accelerometer in walking, which the
   kinematic model does not read; the backlash without a change of hip-torque sign).
2. **Batch fits** (:mod:`.calibration_fits`) for what the EKF does not carry or cannot see here:
   the accelerometer offsets from the still hold at the smoothed pose; the hip backlash and the
   ankle compliances from a C-3.1 routine in the log (``cal_encoders``); the centre-of-mass
   offsets and the balance reference from the momentum balance of a balance-mode log.

When both give a value, the smaller sigma wins (the hold fit for the accelerometer in walking,
the EKF in balance; the routine for the backlash when the log has one).
"""

from __future__ import annotations

import math

import numpy as np

from ..records import ROBOT_MODES
from . import ekf_memory as mem
from . import ekf_models as models
from . import frontend as fe
from .base import EstimatorContext
from .calibration_fits import (
    Fitted,
    accelerometer_hold_fit,
    balance_point_fit,
    encoder_routine_fit,
    gyro_scale_fit,
)
from .calibration_record import CalibratedValue, Calibration
from .ekf import ExtendedKalmanEstimator
from .ekf_parameters import EKFParameters
from .smoother import TransitionRecorder

#: A smoothed sigma above this fraction of the prior sigma: the log does not identify the state.
IDENTIFIED_FRACTION = 0.5

_SMOOTHED = "EKF smoothed over the log (RTS), state at the release"
_EKF_STATES = (
    ("gyro_offset_outer_rad_s", models.X_BIAS_OUTER, 1.0),
    ("gyro_offset_inner_rad_s", models.X_BIAS_INNER, 1.0),
    ("gyro_scale_error_outer", models.X_SCALE_OUTER, 1.0),
    ("gyro_scale_error_inner", models.X_SCALE_INNER, 1.0),
    ("hip_backlash_rad", models.X_BACKLASH, 2.0),  # the state is half the backlash
    ("accel_offset_z_m_s2", models.X_ACCEL_Z, 1.0),
    ("accel_offset_x_m_s2", models.X_ACCEL_X, 1.0),
)


def release_tick(robot_mode: np.ndarray) -> int | None:
    """The release: the first tick after the log's first ``cal_gyros`` hold, the first tick of a
    log without one; None when the log ends held. (The EKF keeps running through the hold, so
    the smoothing intervals do not mark it.)"""
    held = np.asarray(robot_mode) == ROBOT_MODES["cal_gyros"]
    if not held.any():
        return 0 if len(held) else None
    after = np.flatnonzero(~held[int(np.argmax(held)):])
    return int(np.argmax(held)) + int(after[0]) if len(after) else None


class SmoothedRun:
    """The smoothed EKF over a log: the release tick, its smoothed state and covariance, the
    filter's prior sigma there, the calibration offsets added to the bias states, and the smoothed
    motion [theta, theta_dot, phi, phi_dot] of every tick (n, 4)."""

    def __init__(self, context: EstimatorContext, frames: np.ndarray, params: EKFParameters | None = None):
        ekf = ExtendedKalmanEstimator(context, params)
        self.settings = ekf.settings
        n = len(frames)
        self.ekf = ekf
        self.motion = np.full((n, 4), np.nan)
        self.bias = np.full((n, 2), np.nan)
        self.release: int | None = None
        with TransitionRecorder(models.N_STATE, models.N_DYNAMIC) as recorder:
            ekf.record_transitions(recorder)
            try:
                filtered = ekf.run(frames)
            finally:
                ekf.record_transitions(None)
            chunks = list(recorder.smoothed_chunks())[::-1]
            self.release = release_tick(frames["robot_mode"])
            bias_fields = ("gyro_bias_outer_rad_s", "gyro_bias_inner_rad_s")
            for start, records, xs, Ps, _ in chunks:
                stop = start + len(xs)
                self.motion[start:stop] = xs[:, :4]
                # The bias fields are the calibration mean plus the state: moved by the smoothing.
                delta = xs[:, [models.X_BIAS_OUTER, models.X_BIAS_INNER]] - \
                    records.x_post[:, [models.X_BIAS_OUTER, models.X_BIAS_INNER]]
                self.bias[start:stop] = np.stack([filtered.records[f][start:stop] for f in bias_fields], axis=1) + delta
                if self.release is not None and start <= self.release < start + len(xs):
                    i = self.release - start
                    self.x = xs[i].copy()
                    self.P = Ps[i].copy()
                    # The bias fields of the estimate are the calibration offset plus the state.
                    rec = filtered.records[self.release]
                    self.bias_constant = (float(rec["gyro_bias_outer_rad_s"]) - records.x_post[i, models.X_BIAS_OUTER],
                                          float(rec["gyro_bias_inner_rad_s"]) - records.x_post[i, models.X_BIAS_INNER])
        # Prior sigma of each constant state at a fresh start (the filter's own initialization;
        # the bias states' prior without an at-rest calibration, the wider of the two).
        cfg = self.settings
        self.initial_sd = np.full(models.N_STATE, np.inf)
        self.initial_sd[[models.X_BIAS_OUTER, models.X_BIAS_INNER]] = cfg[mem.CFG_SD_BIAS]
        self.initial_sd[[models.X_ACCEL_Z, models.X_ACCEL_X]] = cfg[mem.CFG_SD_ACCEL_OFFSET]
        self.initial_sd[models.X_BACKLASH] = cfg[mem.CFG_SD_BACKLASH]
        self.initial_sd[[models.X_SCALE_OUTER, models.X_SCALE_INNER]] = cfg[mem.CFG_SD_SCALE]

    def state(self, index: int, factor: float = 1.0) -> tuple[Fitted, bool]:
        """The smoothed state ``index`` times ``factor`` (the bias states plus the calibration
        offset) and whether the log identifies it (:data:`IDENTIFIED_FRACTION`)."""
        value = float(self.x[index])
        if index == models.X_BIAS_OUTER:
            value += self.bias_constant[0]
        elif index == models.X_BIAS_INNER:
            value += self.bias_constant[1]
        sd = math.sqrt(max(float(self.P[index, index]), 0.0))
        return Fitted(factor * value, factor * sd), sd <= IDENTIFIED_FRACTION * self.initial_sd[index]


def _better(a: CalibratedValue | None, b: CalibratedValue | None) -> CalibratedValue | None:
    """The identified one with the smaller sigma; neither: the second (the more specific
    reason, when given)."""
    candidates = [v for v in (a, b) if v is not None and v.identified]
    return min(candidates, key=lambda v: v.sigma) if candidates else (b or a)


def calibrate(frames: np.ndarray, context: EstimatorContext) -> Calibration:
    """Estimate the parameters a log reveals (module docstring).

    Parameters
    ----------
    frames : ndarray of FRAME_DTYPE, (n,)
        The log's frames.
    context : EstimatorContext
        The log's nominal robot and sensors and its mode (``datasets.replay.estimator_context``).

    Returns
    -------
    Calibration
    """
    frames = fe._as_frames(frames)
    nominal = context.sensors.nominal
    Z = fe.FrontEnd(context.sensors).convert(frames)
    mode = Z[:, fe.M_MODE]
    values: dict[str, CalibratedValue] = {}
    run = SmoothedRun(context, frames)
    release = run.release
    no_motion = "no release in the log: it ends held in cal_gyros"
    for name, index, factor in _EKF_STATES:
        if release is None:
            values[name] = CalibratedValue.not_identified(_SMOOTHED, no_motion)
            continue
        fitted, ok = run.state(index, factor)
        values[name] = (CalibratedValue(fitted.value, fitted.sigma, _SMOOTHED) if ok else
                        CalibratedValue.not_identified(
                            _SMOOTHED, f"the log does not constrain the EKF's state: smoothed sigma "
                                       f"{fitted.sigma:.3g} is over {IDENTIFIED_FRACTION:g} x its prior sigma"))
    # Gyro scales: the turn between double stances (the EKF's bilinear row is biased by the
    # gyro noise, docs/fusion.md).
    if release is not None:
        for name, fitted in _scales_between_double_stances(run, Z, frames, context, release).items():
            if fitted is not None:
                values[name] = CalibratedValue(fitted.value, fitted.sigma, _SCALE_METHOD)
    # Accelerometer: the still hold at the smoothed pose of the release.
    hold = np.flatnonzero(mode == ROBOT_MODES["cal_gyros"])
    if release is not None and len(hold) >= 2 and hold[-1] < release:
        theta = Fitted(float(run.x[models.X_THETA]), math.sqrt(float(run.P[models.X_THETA, models.X_THETA])))
        fit = accelerometer_hold_fit(Z[hold, fe.M_ACCEL_Z], Z[hold, fe.M_ACCEL_X], theta,
                                     nominal.accelerometer.gravity_m_s2)
        method = "mean reading over the cal_gyros hold minus g (cos, sin) of the smoothed pose"
        for name, axis in (("accel_offset_z_m_s2", fit.z), ("accel_offset_x_m_s2", fit.x)):
            hold_value = (CalibratedValue(axis.value, axis.sigma, method) if axis is not None else
                          CalibratedValue.not_identified(method, "the log has no reading on this axis"))
            values[name] = _better(values[name], hold_value)
    # The C-3.1 routine: hip backlash and ankle compliances.
    routine = mode == ROBOT_MODES["cal_encoders"]
    method = "C-3.1 routine: hip reading pressed forward minus back; ankle reading vs commanded torque"
    compliance = {"ankle_compliance_outer_rad_per_nm": None, "ankle_compliance_inner_rad_per_nm": None}
    if routine.any():
        fit = encoder_routine_fit(
            Z[:, fe.M_HIP], Z[:, fe.M_ANKLE_OUTER], Z[:, fe.M_ANKLE_INNER],
            frames["hip_pwm"].astype(float), frames["ankle_outer_torque_cmd_nm"].astype(float),
            frames["ankle_inner_torque_cmd_nm"].astype(float), routine,
            hip_rad_per_count=1.0 / nominal.hip_encoder.counts_per_rad,
            ankle_rad_per_count=1.0 / nominal.ankle_encoder.counts_per_rad)
        if fit.hip_backlash_rad is not None:
            b = fit.hip_backlash_rad
            values["hip_backlash_rad"] = _better(values["hip_backlash_rad"], CalibratedValue(b.value, b.sigma, method))
        compliance = {"ankle_compliance_outer_rad_per_nm": fit.ankle_compliance_outer,
                      "ankle_compliance_inner_rad_per_nm": fit.ankle_compliance_inner}
    for name, fitted in compliance.items():
        values[name] = (CalibratedValue(fitted.value, fitted.sigma, method) if fitted is not None else
                        CalibratedValue.not_identified(method, (
                            "needs the C-3.1 routine (cal_encoders frames at two ankle torques, feet at "
                            "their stops); in walking the ankle angles enter only the double-stance "
                            "closure, whose error the smoother also gives to theta")))
    values.update(_balance_point(run, mode, context))
    return Calibration(values, context.hardware, release)


_SCALE_METHOD = ("least squares of the gyro's turn between double stances against the "
                 "double-stance angles (smoothed biases removed)")


def double_stance_events(Z: np.ndarray, first: int, settle_ticks: int) -> np.ndarray:
    """The middle tick of each run of both contacts set from tick ``first`` on, runs of at least
    ``settle_ticks`` (the EKF's double-stance settle time)."""
    both = (Z[:, fe.M_CONTACT_OUTER] > 0.5) & (Z[:, fe.M_CONTACT_INNER] > 0.5)
    both[:first] = False
    edges = np.diff(np.concatenate([[0], both.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    long = stops - starts >= max(1, settle_ticks)
    return ((starts + stops) // 2)[long]


def _scales_between_double_stances(run: SmoothedRun, Z, frames, context, release) -> dict:
    """The two scale errors by :func:`.calibration_fits.gyro_scale_fit` (None: too few double
    stances). The outer gyro turns with theta, the inner with theta + phi; theta at a double
    stance is the EKF's double-stance solution at the smoothed phi."""
    events = double_stance_events(Z, release, int(run.settings[mem.CFG_SETTLE_TICKS]))
    theta = np.full(len(Z), np.nan)
    for k in events:
        z_ds, slope = run.ekf.double_stance_measurement(
            Z[k], float(frames["ankle_outer_torque_cmd_nm"][k]), float(frames["ankle_inner_torque_cmd_nm"][k]))
        theta[k] = z_ds + slope * run.motion[k, 2]
    events = events[np.isfinite(theta[events])]
    dt = context.sensors.nominal.dt_s
    return {
        "gyro_scale_error_outer": gyro_scale_fit(Z[:, fe.M_GYRO_OUTER], run.bias[:, 0], theta, dt, events),
        "gyro_scale_error_inner": gyro_scale_fit(Z[:, fe.M_GYRO_INNER], run.bias[:, 1], theta + run.motion[:, 2],
                                                 dt, events),
    }


def _balance_point(run: SmoothedRun, mode: np.ndarray, context: EstimatorContext) -> dict:
    method = "least squares over 2 s windows of the momentum about the outer foot (balance mode)"
    names = ("com_offset_outer_m", "com_offset_inner_m", "balance_reference_theta_rad")
    balance = np.flatnonzero(mode == ROBOT_MODES["balance"])
    reason = None
    if context.mode != "balance" or not len(balance):
        reason = ("needs a balance-mode log: in walking both feet carry ground torques in double "
                  "stance and the feet roll, so the momentum about one foot is not gravity's alone")
    elif run.release is None:
        reason = "no smoothed motion in balance mode"
    fit = None
    if reason is None:
        first = max(int(balance[0]), run.release)
        stop = int(balance[-1]) + 1
        x = run.motion[first:stop]
        if np.isnan(x).any():
            reason = "the balance part of the log has resets or gaps; fit needs one unbroken interval"
        else:
            fit = balance_point_fit(x, context.sensors.nominal.dt_s, context.robot,
                                    float(run.x[models.X_PHI]))
            if fit is None:
                reason = "balance part shorter than 10 momentum windows (20 s)"
    if fit is None:
        return {n: CalibratedValue.not_identified(method, reason) for n in names}
    return {n: CalibratedValue(f.value, f.sigma, method) for n, f in
            zip(names, (fit.com_offset_outer, fit.com_offset_inner, fit.balance_reference_theta), strict=True)}
