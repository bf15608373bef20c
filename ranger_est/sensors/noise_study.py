"""The paper's drift and noise study at rest (Section 7, Tables 2-4), and the gyro derivation.

A trial: the robot is held still in the gyro-calibration pose (:func:`ranger_est.sim.rest.
rest_truth`) for ``calibration_s`` (firmware mode ``cal_gyros``), then for ``seconds`` more
(``standby``). An estimator maps the trial's raw frames to model-convention estimates; its
*drift* is the change of its error from the last calibration tick to the end, and its *rate
noise* the error of its rates at every tick after calibration. Over a seeded Monte Carlo the
study reports what Table 3 (mean and max |drift| of theta and phi after 10 s) and Table 4
(60 % and 90 % bounds of |rate error| of theta_dot and phi_dot) report.

The reference estimator is :class:`TableTwoIntegration`: GyroZero (mean filtered code at rest)
followed by the legacy integration of Table 2. Any callable mapping frames to estimates can be
studied instead (the legacy estimator of ``ranger_est.fusion`` plugs in the same way).

:func:`derive_gyro_noise` inverts the same statistics analytically: from the four table targets
it returns the gyro noise densities and bias random walks that the defaults of
:class:`~ranger_est.sensors.parameters.GyroImperfections` use (derivation in
``docs/sensors.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

from ..records import ROBOT_MODES, model_state
from ..sim.rest import rest_truth
from .encoder import counts_to_rad
from .filters import DigitalFilter
from .gyro import gyro_codes_to_rate_rad_s
from .parameters import NominalConstants, SensorSuiteParameters
from .suite import SensorSuite, commands_from_truth

#: Table 3: approximate angle error after 10 s of integration drift, rad.
PAPER_TABLE_3 = {"theta_mean": 0.02, "theta_max": 0.075, "phi_mean": 0.035, "phi_max": 0.04}
#: Table 4: bounds within which 60 % / 90 % of the rate-noise samples lie, rad/s.
PAPER_TABLE_4 = {"theta_p60": 0.004, "theta_p90": 0.007, "phi_p60": 0.012, "phi_p90": 0.0175}
#: Length of the gyro calibration at rest before a trial, s (assumption: GyroZero averages for
#: about one second; the paper does not say how long).
CALIBRATION_S = 1.0
#: Length of a trial after calibration, s (Table 3: "after 10 s").
TRIAL_S = 10.0

Estimator = Callable[[np.ndarray], object]


class TableTwoIntegration:
    """GyroZero at rest, then the legacy integration of Table 2, in the model convention.

    * Zero codes: the mean of each gyro's firmware-filtered code over the calibration ticks
      (GyroZero, C-1.1.2: "the average signal is measured ... while the gyro is not rotating").
    * Rates: :func:`~ranger_est.sensors.gyro.gyro_codes_to_rate_rad_s` of the filtered codes
      (ReadGyroRate, C-2.2.2), theta_dot = outer rate, phi_dot = inner - outer (Table 2).
    * Angles: at the end of calibration the isosceles-triangle assumption of C-2.2.2,
      theta_outer = -phi_enc / 2 and theta_inner = +phi_enc / 2 from the hip encoder; then each
      gyro angle integrates its rate (rectangle rule, one loop period per tick);
      theta = outer angle, phi = inner - outer (Table 2).

    Parameters
    ----------
    nominal : NominalConstants
        Conversion constants (never the true ones).
    calibration_s : float
        Length of the calibration at the start of the frames, s.

    Calling it on frames (n,) returns the states (n, 4) [theta, theta_dot, phi, phi_dot]; during
    calibration the angles hold their initial values.
    """

    def __init__(self, nominal: NominalConstants, calibration_s: float = CALIBRATION_S) -> None:
        if not calibration_s > 0.0:
            raise ValueError(f"calibration_s must be > 0 s (GyroZero needs samples), got {calibration_s!r}")
        self.nominal = nominal
        self.calibration_ticks = int(round(calibration_s * nominal.loop_rate_hz))

    def __call__(self, frames: np.ndarray) -> np.ndarray:
        nom = self.nominal
        k0 = self.calibration_ticks
        if len(frames) <= k0:
            raise ValueError(f"{len(frames)} frames do not outlast the {k0}-tick gyro calibration")
        rates = []
        for side in ("outer", "inner"):
            codes = np.asarray(frames[f"gyro_{side}_filtered"], dtype=float)
            rates.append(gyro_codes_to_rate_rad_s(codes, nom.gyro, zero_code=codes[:k0].mean()))
        rate_outer, rate_inner = rates
        phi_enc = float(counts_to_rad(frames["hip_counts"][k0 - 1], nom.hip_encoder))
        dt = nom.dt_s
        angle_outer = np.full(len(frames), -0.5 * phi_enc)
        angle_inner = np.full(len(frames), 0.5 * phi_enc)
        angle_outer[k0:] += np.cumsum(rate_outer[k0:] * dt)
        angle_inner[k0:] += np.cumsum(rate_inner[k0:] * dt)
        return np.stack([angle_outer, rate_outer, angle_inner - angle_outer, rate_inner - rate_outer], axis=-1)


def _states(estimate: object, n: int) -> np.ndarray:
    """(n, 4) model-convention states from an estimator's output (array or ``.states``)."""
    states = np.asarray(getattr(estimate, "states", estimate), dtype=float)
    if states.shape != (n, 4):
        raise ValueError(
            f"the estimator returned shape {states.shape}; expected ({n}, 4) states "
            "[theta, theta_dot, phi, phi_dot] (or an object with such .states)"
        )
    return states


@dataclass(frozen=True)
class RestNoiseResult:
    """Outcome of :func:`rest_noise_study`.

    Attributes
    ----------
    trials : int
    seconds : float
        Trial length after calibration, s.
    calibration_s : float
    drift_theta_rad, drift_phi_rad : (trials,) arrays
        Signed change of the theta / phi error from the end of calibration to the end, rad.
    rate_noise_theta_p60, rate_noise_theta_p90, rate_noise_phi_p60, rate_noise_phi_p90 : float
        60th / 90th percentiles of |theta_dot error| and |phi_dot error| over all post-calibration
        ticks of all trials, rad/s.
    """

    trials: int
    seconds: float
    calibration_s: float
    drift_theta_rad: np.ndarray
    drift_phi_rad: np.ndarray
    rate_noise_theta_p60: float
    rate_noise_theta_p90: float
    rate_noise_phi_p60: float
    rate_noise_phi_p90: float

    def summary(self) -> dict:
        """The figures of Tables 3 and 4 (the ``ranger-est sensors noise --json`` object)."""
        return {
            "drift_theta_mean_rad": float(np.mean(np.abs(self.drift_theta_rad))),
            "drift_theta_max_rad": float(np.max(np.abs(self.drift_theta_rad))),
            "drift_phi_mean_rad": float(np.mean(np.abs(self.drift_phi_rad))),
            "drift_phi_max_rad": float(np.max(np.abs(self.drift_phi_rad))),
            "rate_noise_theta_p60": self.rate_noise_theta_p60,
            "rate_noise_theta_p90": self.rate_noise_theta_p90,
            "rate_noise_phi_p60": self.rate_noise_phi_p60,
            "rate_noise_phi_p90": self.rate_noise_phi_p90,
            "trials": self.trials,
        }


def rest_noise_study(
    estimator: Estimator | None = None,
    *,
    trials: int = 100,
    seconds: float = TRIAL_S,
    calibration_s: float = CALIBRATION_S,
    seed: int = 0,
    params: SensorSuiteParameters | None = None,
    progress: Callable[[Iterable, int], Iterable] | None = None,
) -> RestNoiseResult:
    """Seeded Monte Carlo of the drift and rate noise of an estimator at rest (Tables 3 and 4).

    Parameters
    ----------
    estimator : callable, optional
        Maps a trial's frames (FRAME_DTYPE, (n,)) to estimates: an (n, 4) array of
        [theta, theta_dot, phi, phi_dot] or an object with such ``.states`` (e.g.
        ``fusion.base.Estimates``); an object with a ``run(frames)`` method (an ``Estimator``)
        is run. Default: :class:`TableTwoIntegration` with the nominal constants.
    trials : int
        Number of trials (>= 1); trial i draws from child i of ``SeedSequence(seed)``.
    seconds : float
        Trial length after calibration, s.
    calibration_s : float
        Calibration at rest before each trial, s (> 0).
    seed : int
    params : SensorSuiteParameters, optional
        Sensors (default: the paper-calibrated defaults).
    progress : callable, optional
        ``progress(iterable, total)`` wrapper for the trial loop (e.g. ``cli.common.progress``).
    """
    if not (isinstance(trials, int | np.integer) and trials >= 1):
        raise ValueError(f"trials must be a positive integer, got {trials!r}")
    if not (math.isfinite(seconds) and seconds > 0.0):
        raise ValueError(f"seconds must be a positive duration, got {seconds!r}")
    if not (math.isfinite(calibration_s) and calibration_s > 0.0):
        raise ValueError(f"calibration_s must be a positive duration, got {calibration_s!r}")
    params = params or SensorSuiteParameters()
    nominal = params.nominal
    if estimator is None:
        estimator = TableTwoIntegration(nominal, calibration_s)
    run = estimator.run if hasattr(estimator, "run") else estimator
    suite = SensorSuite(params)
    truth = rest_truth(calibration_s + seconds, dt_s=nominal.dt_s)
    n = len(truth)
    k0 = int(round(calibration_s * nominal.loop_rate_hz))
    if not 0 < k0 < n:
        raise ValueError(f"calibration of {k0} ticks leaves no trial in {n} ticks")
    mode = np.where(np.arange(n) < k0, ROBOT_MODES["cal_gyros"], ROBOT_MODES["standby"]).astype(float)
    commands = commands_from_truth(truth, nominal, robot_mode=mode)
    true_states = model_state(truth)
    children = np.random.SeedSequence(seed).spawn(int(trials))
    drift = np.empty((int(trials), 2))
    rate_errors = np.empty((2, int(trials), n - k0))
    indices: Iterable[int] = range(int(trials))
    if progress is not None:
        indices = progress(indices, int(trials))
    for i in indices:
        frames = suite.frames(truth, np.random.default_rng(children[i]), commands)
        error = _states(run(frames), n) - true_states
        drift[i] = error[-1, [0, 2]] - error[k0 - 1, [0, 2]]
        rate_errors[0, i] = error[k0:, 1]
        rate_errors[1, i] = error[k0:, 3]
    theta_p = np.percentile(np.abs(rate_errors[0]), [60.0, 90.0])
    phi_p = np.percentile(np.abs(rate_errors[1]), [60.0, 90.0])
    return RestNoiseResult(
        trials=int(trials), seconds=float(seconds), calibration_s=float(calibration_s),
        drift_theta_rad=drift[:, 0], drift_phi_rad=drift[:, 1],
        rate_noise_theta_p60=float(theta_p[0]), rate_noise_theta_p90=float(theta_p[1]),
        rate_noise_phi_p60=float(phi_p[0]), rate_noise_phi_p90=float(phi_p[1]),
    )


# ------------------------------------------------------------------------------------------
# Derivation of the gyro parameters from Tables 3 and 4
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GyroNoiseDerivation:
    """Gyro noise parameters that reproduce Tables 3 and 4 (see :func:`derive_gyro_noise`).

    Attributes
    ----------
    outer_density_rad_s_rthz, inner_density_rad_s_rthz : float
        White rate-noise densities (one-sided), (rad/s)/sqrt(Hz).
    outer_random_walk_rad_s_rts, inner_random_walk_rad_s_rts : float
        Bias random walks, (rad/s)/sqrt(s).
    sigma_rate_theta, sigma_rate_phi : float
        Target standard deviations of the theta_dot and phi_dot errors, rad/s.
    sigma_drift_theta, sigma_drift_phi : float
        Target standard deviations of the 10 s theta and phi drift, rad.
    filter_noise_gain : float
        Output/input standard deviation of the firmware filter for white input.
    """

    outer_density_rad_s_rthz: float
    outer_random_walk_rad_s_rts: float
    inner_density_rad_s_rthz: float
    inner_random_walk_rad_s_rts: float
    sigma_rate_theta: float
    sigma_rate_phi: float
    sigma_drift_theta: float
    sigma_drift_phi: float
    filter_noise_gain: float


def gaussian_sigma_from_bounds(p60: float, p90: float) -> float:
    """Standard deviation of the zero-mean Gaussian whose |x| best matches 60 % / 90 % bounds.

    For |x| with x ~ N(0, s^2), 60 % lie within s z60 and 90 % within s z90, z60 = Phi^-1(0.8)
    = 0.8416 and z90 = Phi^-1(0.95) = 1.6449 (ratio 1.95). Bounds with another ratio cannot both
    be met; s = sqrt(p60 p90 / (z60 z90)) misses both by the same factor, in opposite directions.
    """
    return math.sqrt(p60 * p90 / (norm.ppf(0.8) * norm.ppf(0.95)))


def derive_gyro_noise(
    table3: dict | None = None,
    table4: dict | None = None,
    *,
    seconds: float = TRIAL_S,
    calibration_s: float = CALIBRATION_S,
    nominal: NominalConstants | None = None,
) -> GyroNoiseDerivation:
    """Gyro white-noise densities and bias random walks that reproduce Tables 3 and 4.

    Model per gyro: white rate noise of one-sided density nu (raw sample variance nu^2 f_s / 2
    plus the ADC's q^2 / 12), filtered by the firmware filter (noise gain gamma), and a bias
    random walk of intensity K; calibrated by the mean over Tc, then integrated for T. After
    calibration the rate error pooled over the trial and the drift at T have variances

        s_rate^2  = gamma^2 (nu^2 f_s/2 + q^2/12) + (nu^2/2 + q^2/(12 f_s)) / Tc + K^2 (T/2 + Tc/3)
        s_drift^2 = (nu^2/2 + q^2/(12 f_s)) (T + T^2/Tc) + K^2 (T^3/3 + T^2 Tc/3)

    (white noise in the rate, its calibration average, its integral; the random walk's value
    against its calibration average, and its integral), both linear in (nu^2, K^2). Targets:
    theta from the outer gyro alone (s_rate from Table 4's theta bounds by
    :func:`gaussian_sigma_from_bounds`, s_drift = mean|drift| sqrt(pi/2) from Table 3); phi =
    inner - outer with independent gyros, so the inner gyro takes the variance phi has beyond
    theta's. The 2 x 2 linear system per gyro gives (nu, K).

    Returns
    -------
    GyroNoiseDerivation
    """
    t3 = {**PAPER_TABLE_3, **(table3 or {})}
    t4 = {**PAPER_TABLE_4, **(table4 or {})}
    nom = nominal or NominalConstants()
    fs, T, Tc = nom.loop_rate_hz, float(seconds), float(calibration_s)
    gamma = DigitalFilter.butterworth(nom.filters.order, nom.filters.gyro_cutoff_hz, fs).noise_gain()
    q2 = (1.0 / nom.gyro.codes_per_rad_s) ** 2 / 12.0  # ADC quantization variance, (rad/s)^2
    white_per_nu2 = 0.5  # nu^2 / 2: two-sided white level, (rad/s)^2 / Hz per nu^2
    quant_level = q2 / fs
    system = np.array([
        [gamma**2 * fs / 2.0 + white_per_nu2 / Tc, T / 2.0 + Tc / 3.0],
        [white_per_nu2 * (T + T * T / Tc), T**3 / 3.0 + T * T * Tc / 3.0],
    ])
    offset = np.array([gamma**2 * q2 + quant_level / Tc, quant_level * (T + T * T / Tc)])

    sigma_rate_theta = gaussian_sigma_from_bounds(t4["theta_p60"], t4["theta_p90"])
    sigma_rate_phi = gaussian_sigma_from_bounds(t4["phi_p60"], t4["phi_p90"])
    sigma_drift_theta = t3["theta_mean"] * math.sqrt(math.pi / 2.0)
    sigma_drift_phi = t3["phi_mean"] * math.sqrt(math.pi / 2.0)
    inner_rate2 = sigma_rate_phi**2 - sigma_rate_theta**2
    inner_drift2 = sigma_drift_phi**2 - sigma_drift_theta**2
    if inner_rate2 <= 0.0 or inner_drift2 <= 0.0:
        raise ValueError("phi's noise and drift must exceed theta's (phi = inner - outer gyro)")

    def solve(rate2: float, drift2: float) -> tuple[float, float]:
        nu2, k2 = np.linalg.solve(system, np.array([rate2, drift2]) - offset)
        if nu2 <= 0.0 or k2 <= 0.0:
            raise ValueError(f"no positive noise/random-walk pair meets the targets (nu^2={nu2:.3g}, K^2={k2:.3g})")
        return math.sqrt(nu2), math.sqrt(k2)

    nu_o, k_o = solve(sigma_rate_theta**2, sigma_drift_theta**2)
    nu_i, k_i = solve(inner_rate2, inner_drift2)
    return GyroNoiseDerivation(nu_o, k_o, nu_i, k_i, sigma_rate_theta, sigma_rate_phi,
                               sigma_drift_theta, sigma_drift_phi, gamma)
