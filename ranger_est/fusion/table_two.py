"""The paper's reference integration at rest: GyroZero, then the legacy integration of Table 2.

:class:`TableTwoIntegration` is a plain array estimator of the model-convention state from a
trial's raw frames, the reference against which the rest noise study
(:mod:`ranger_est.reports.noise_study`) and the legacy estimator are checked.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..sensors.encoder import counts_to_rad
from ..sensors.gyro import gyro_codes_to_rate_rad_s
from ..sensors.gyro_noise import CALIBRATION_S
from ..sensors.parameters import NominalConstants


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
            raise ParameterError(f"calibration_s must be > 0 s (GyroZero needs samples), got {calibration_s!r}")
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
