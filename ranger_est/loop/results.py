"""The outcome of one closed-loop trial: scalar results and, on request, the per-tick series."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .spectra import SHAKE_BAND_HZ, band_rms, dominant_frequency_hz


@dataclass(frozen=True)
class TrialSeries:
    """Per-tick records of a trial (time-major, one row per tick up to the fall or the end).

    Attributes
    ----------
    truth : ndarray of TRUTH_DTYPE
    frames : ndarray of FRAME_DTYPE
    estimates : ndarray of ESTIMATE_DTYPE
        What the controller was given (for ``lqg``: its own Kalman filter's posterior).
    command_nm : (n,) array
        c_k, the command computed at each tick, N m.
    applied_nm : (n,) array
        a_k, the command applied (held) during each tick, N m.
    transmitted_nm : (n,) array
        Mean torque the mesh transmitted over each tick, N m.
    gap_rad : (n,) array
        Mesh side (motor shaft minus joint) at each tick, rad.
    release_tick : int
        First tick of balance mode.
    """

    truth: np.ndarray
    frames: np.ndarray
    estimates: np.ndarray
    command_nm: np.ndarray
    applied_nm: np.ndarray
    transmitted_nm: np.ndarray
    gap_rad: np.ndarray
    release_tick: int


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one trial.

    Attributes
    ----------
    trial : int
    estimator, controller : str
    balanced : bool
        Stayed up for ``balance_s`` after the release.
    fall_time_s : float
        Time from the release to the fall, s; NaN when balanced.
    torque_rms_nm : float
        RMS of the applied command over balance mode, N m.
    torque_peak_hz : float
        Dominant frequency of the applied command over balance mode (largest periodogram peak
        above 0.2 Hz of the mean-removed series), Hz; NaN when balance mode lasted under 1 s.
    torque_hf_rms_nm : float
        RMS of the command's content above :data:`SHAKE_BAND_HZ` (the "rapid oscillation" of
        Section 6, well above the 0.6 Hz balance dynamics), N m.
    torque_hf_peak_hz : float
        Dominant frequency of the command above :data:`SHAKE_BAND_HZ`, Hz.
    theta_error_rms_rad : float
        RMS of (estimate - truth) of theta over balance mode, rad.
    theta_error_end_rad : float
        |estimate - truth| of theta at the last tick, rad.
    saturated_fraction : float
        Fraction of balance-mode ticks with the command at its limit.
    balance_ticks : int
        Balance-mode ticks the statistics above are over (up to the fall).
    hip_swing_rms_rad : float
        RMS of the true hip angle phi over balance mode, rad: how far the inner legs swing.
    nonfinite_estimates : int
        Balance-mode ticks whose estimate [theta, theta_dot, phi, phi_dot] was not finite; the
        controller then commands no torque (an estimator that failed, not a robot that fell).
    series : TrialSeries or None
        The per-tick records, when requested.
    """

    trial: int
    estimator: str
    controller: str
    balanced: bool
    fall_time_s: float
    torque_rms_nm: float
    torque_peak_hz: float
    torque_hf_rms_nm: float
    torque_hf_peak_hz: float
    theta_error_rms_rad: float
    theta_error_end_rad: float
    saturated_fraction: float
    balance_ticks: int
    hip_swing_rms_rad: float = math.nan
    nonfinite_estimates: int = 0
    series: TrialSeries | None = None

    def summary(self) -> dict:
        """The scalar outcome as a JSON-ready dict (no series)."""
        return {
            "trial": self.trial, "estimator": self.estimator, "controller": self.controller,
            "balanced": self.balanced, "fall_time_s": self.fall_time_s,
            "torque_rms_nm": self.torque_rms_nm, "torque_peak_hz": self.torque_peak_hz,
            "torque_hf_rms_nm": self.torque_hf_rms_nm, "torque_hf_peak_hz": self.torque_hf_peak_hz,
            "theta_error_rms_rad": self.theta_error_rms_rad,
            "theta_error_end_rad": self.theta_error_end_rad,
            "saturated_fraction": self.saturated_fraction,
            "balance_ticks": self.balance_ticks,
            "hip_swing_rms_rad": self.hip_swing_rms_rad,
            "nonfinite_estimates": self.nonfinite_estimates,
        }


def trial_result(config, estimator, controller, trial, plant, estimates, command, n, n_cal,
                 fall_tick, record) -> TrialResult:
    """The :class:`TrialResult` of a finished trial: statistics over balance mode up to the end
    (``n`` ticks run) or the fall tick (which has no estimate), and the series if ``record``."""
    dt = config.dt_s
    sat = config.actuator.saturation_nm
    fell = fall_tick >= 0
    # Balance mode up to the end, or up to (not including) the fall tick, which has no estimate.
    bal = slice(n_cal, fall_tick if fell else n)
    a = plant.applied[bal]
    err = estimates["theta"][bal] - plant.truth["theta_outer"][bal]
    series = None
    if record:
        series = TrialSeries(plant.truth[:n].copy(), plant.frames[:n].copy(), estimates[:n].copy(),
                             command[:n].copy(), plant.applied[:n].copy(),
                             plant.transmitted[:n].copy(), plant.gap[:n].copy(), n_cal)
    finite = err[np.isfinite(err)]
    finite_state = np.isfinite(estimates["theta"][bal] + estimates["theta_dot"][bal] + estimates["phi"][bal]
                               + estimates["phi_dot"][bal])  # the loop's own test (a sum is NaN if any is)
    phi = plant.truth["theta_inner"][bal] - plant.truth["theta_outer"][bal]
    return TrialResult(
        trial=trial,
        estimator=estimator,
        controller=controller,
        balanced=not fell,
        fall_time_s=(fall_tick - n_cal) * dt if fell else math.nan,
        torque_rms_nm=float(np.sqrt(np.mean(a**2))) if a.size else math.nan,
        torque_peak_hz=dominant_frequency_hz(a, dt),
        torque_hf_rms_nm=band_rms(a, dt, SHAKE_BAND_HZ),
        torque_hf_peak_hz=dominant_frequency_hz(a, dt, SHAKE_BAND_HZ),
        theta_error_rms_rad=float(np.sqrt(np.mean(finite**2))) if finite.size else math.nan,
        theta_error_end_rad=float(abs(err[-1])) if err.size and np.isfinite(err[-1]) else math.nan,
        saturated_fraction=float(np.mean(np.abs(a) >= sat * (1.0 - 1e-12))) if a.size else math.nan,
        balance_ticks=int(a.size),
        hip_swing_rms_rad=float(np.sqrt(np.mean(phi**2))) if phi.size else math.nan,
        nonfinite_estimates=int(finite_state.size - np.count_nonzero(finite_state)),
        series=series,
    )
