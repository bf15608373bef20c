"""The gyro noise parameters from the paper's Tables 3 and 4, derived analytically.

The paper measured, at rest right after a gyro calibration (GyroZero), the angle drift after
10 s (Table 3) and the bounds of the rate noise (Table 4). :func:`derive_gyro_noise` inverts
those statistics: from the four table targets it returns the gyro noise densities and bias
random walks that the defaults of :class:`~ranger_est.sensors.parameters.GyroImperfections` use
(derivation in ``docs/sensors.md``); :func:`ranger_est.reports.noise_study.rest_noise_study`
measures them back by simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

from ..errors import ParameterError
from .filters import DigitalFilter
from .parameters import NominalConstants

#: The paper's Table 3: magnitude of the angle error after 10 s of integration drift, mean and max
#: over the trials, rad (the form reports write: ``results.json`` ``paper.table3_after_10s``).
PAPER_TABLE3 = {"theta": {"mean_rad": 0.02, "max_rad": 0.075}, "phi": {"mean_rad": 0.035, "max_rad": 0.04}}
#: The paper's Table 4: bounds holding 60 % and 90 % of the rate-gyro noise samples, rad/s.
PAPER_TABLE4 = {
    "theta_dot": {"p60_rad_s": 0.004, "p90_rad_s": 0.007},
    "phi_dot": {"p60_rad_s": 0.012, "p90_rad_s": 0.0175},
}
#: Length of the gyro calibration at rest before a trial, s (assumption: GyroZero averages for
#: about one second; the paper does not say how long).
CALIBRATION_S = 1.0
#: Length of a trial after calibration, s (Table 3: "after 10 s").
TRIAL_S = 10.0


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

    Parameters
    ----------
    table3, table4 : dict, optional
        Targets replacing entries of :data:`PAPER_TABLE3` / :data:`PAPER_TABLE4`, in their form
        (e.g. ``{"phi": {"mean_rad": 0.03}}``); only ``mean_rad`` and the bounds enter.
    seconds, calibration_s : float
        Trial length after calibration and calibration length, s.
    nominal : NominalConstants, optional
        Loop rate, gyro scale and firmware filter (default: the nominal constants).

    Returns
    -------
    GyroNoiseDerivation
    """
    t3 = {angle: {**row, **(table3 or {}).get(angle, {})} for angle, row in PAPER_TABLE3.items()}
    t4 = {rate: {**row, **(table4 or {}).get(rate, {})} for rate, row in PAPER_TABLE4.items()}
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

    sigma_rate_theta = gaussian_sigma_from_bounds(t4["theta_dot"]["p60_rad_s"], t4["theta_dot"]["p90_rad_s"])
    sigma_rate_phi = gaussian_sigma_from_bounds(t4["phi_dot"]["p60_rad_s"], t4["phi_dot"]["p90_rad_s"])
    sigma_drift_theta = t3["theta"]["mean_rad"] * math.sqrt(math.pi / 2.0)
    sigma_drift_phi = t3["phi"]["mean_rad"] * math.sqrt(math.pi / 2.0)
    inner_rate2 = sigma_rate_phi**2 - sigma_rate_theta**2
    inner_drift2 = sigma_drift_phi**2 - sigma_drift_theta**2
    if inner_rate2 <= 0.0 or inner_drift2 <= 0.0:
        raise ParameterError("phi's noise and drift must exceed theta's (phi = inner - outer gyro)")

    def solve(rate2: float, drift2: float) -> tuple[float, float]:
        nu2, k2 = np.linalg.solve(system, np.array([rate2, drift2]) - offset)
        if nu2 <= 0.0 or k2 <= 0.0:
            raise ParameterError(f"no positive noise/random-walk pair meets the targets (nu^2={nu2:.3g}, K^2={k2:.3g})")
        return math.sqrt(nu2), math.sqrt(k2)

    nu_o, k_o = solve(sigma_rate_theta**2, sigma_drift_theta**2)
    nu_i, k_i = solve(inner_rate2, inner_drift2)
    return GyroNoiseDerivation(nu_o, k_o, nu_i, k_i, sigma_rate_theta, sigma_rate_phi,
                               sigma_drift_theta, sigma_drift_phi, gamma)
