"""The paper's drift and noise study at rest (Section 7, Tables 2-4): a seeded Monte Carlo.

A trial: the robot is held still in the gyro-calibration pose (:func:`ranger_est.sim.rest.
rest_truth`) for ``calibration_s`` (firmware mode ``cal_gyros``), then for ``seconds`` more
(``standby``). An estimator maps the trial's raw frames to model-convention estimates; its
*drift* is the change of its error from the last calibration tick to the end, and its *rate
noise* the error of its rates at every tick after calibration. Over a seeded Monte Carlo the
study reports what Table 3 (mean and max |drift| of theta and phi after 10 s) and Table 4
(60 % and 90 % bounds of |rate error| of theta_dot and phi_dot) report.

The reference estimator is :class:`~ranger_est.fusion.table_two.TableTwoIntegration`: GyroZero
(mean filtered code at rest) followed by the legacy integration of Table 2. Any callable mapping
frames to estimates can be studied instead (the legacy estimator of ``ranger_est.fusion`` plugs
in the same way). :func:`ranger_est.sensors.gyro_noise.derive_gyro_noise` inverts the same
statistics analytically.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..fusion.table_two import TableTwoIntegration
from ..model.truth_record import model_state
from ..records import ROBOT_MODES
from ..sensors.gyro_noise import CALIBRATION_S, TRIAL_S
from ..sensors.parameters import SensorSuiteParameters
from ..sensors.suite import SensorSuite, commands_from_truth
from ..sim.rest import rest_truth

Estimator = Callable[[np.ndarray], object]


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
        raise ParameterError(f"trials must be a positive integer, got {trials!r}")
    if not (math.isfinite(seconds) and seconds > 0.0):
        raise ParameterError(f"seconds must be a positive duration, got {seconds!r}")
    if not (math.isfinite(calibration_s) and calibration_s > 0.0):
        raise ParameterError(f"calibration_s must be a positive duration, got {calibration_s!r}")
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
        raise ParameterError(f"calibration of {k0} ticks leaves no trial in {n} ticks")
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
