"""Tables 3 and 4 reproduced by the legacy estimator at rest, through the sensor package's study.

:func:`ranger_est.reports.noise_study.rest_noise_study` holds the robot still in the calibration
pose (``cal_gyros``), then in balance standby (``standby``), with the default sensors, and
measures the change of the estimator's theta / phi error over the 10 s after calibration
(Table 3) and its rate errors (Table 4) over seeded trials. The legacy estimator runs there as
it runs anywhere: GyroZero and the isosceles triangle in ``cal_gyros``, integration and the
Table 2 mapping in ``standby``.

Independent answers: the paper's tables, and the study's own reference,
:class:`~ranger_est.fusion.table_two.TableTwoIntegration`, a separate array implementation
of GyroZero plus Table 2 by the sensor package.
"""

from __future__ import annotations

import numpy as np
import pytest

from ranger_est.fusion.legacy import LegacyEstimator
from ranger_est.reports.noise_study import rest_noise_study
from ranger_est.sensors import SensorSuiteParameters
from ranger_est.sensors.gyro_noise import PAPER_TABLE3, PAPER_TABLE4

TRIALS = 120
REFERENCE_TRIALS = 30  # trial i has the same seed in both studies (child i of the seed)


@pytest.fixture(scope="module")
def studies():
    nominal = SensorSuiteParameters().nominal
    legacy = rest_noise_study(LegacyEstimator(nominal), trials=TRIALS, seed=0)
    reference = rest_noise_study(trials=REFERENCE_TRIALS, seed=0)
    return legacy, reference


def test_legacy_drift_equals_the_study_reference_trial_by_trial(studies):
    legacy, reference = studies
    first = slice(0, REFERENCE_TRIALS)
    np.testing.assert_allclose(legacy.drift_theta_rad[first], reference.drift_theta_rad, rtol=0, atol=1e-9)
    np.testing.assert_allclose(legacy.drift_phi_rad[first], reference.drift_phi_rad, rtol=0, atol=1e-9)


@pytest.mark.parametrize("angle", ["theta", "phi"])
def test_mean_drift_after_10_s_reproduces_table_3(studies, angle):
    legacy, _ = studies
    drift = np.abs(legacy.drift_theta_rad if angle == "theta" else legacy.drift_phi_rad)
    target = PAPER_TABLE3[angle]["mean_rad"]
    assert drift.mean() == pytest.approx(target, rel=0.25)
    # The +-25 % tolerance is more than 2.5 standard errors of a mean of TRIALS trials.
    assert 0.25 * target > 2.5 * drift.std(ddof=1) / np.sqrt(TRIALS)


def test_theta_drift_maximum_is_of_table_3_size(studies):
    legacy, _ = studies
    # Table 3: theta "observed to be as high as .075 rad".
    assert 0.04 < np.abs(legacy.drift_theta_rad).max() < 0.12


@pytest.mark.parametrize("rate", sorted(PAPER_TABLE4))
@pytest.mark.parametrize("bound", ["p60", "p90"])
def test_rate_noise_bounds_reproduce_table_4(studies, rate, bound):
    legacy, _ = studies
    ours = legacy.summary()[f"rate_noise_{rate.removesuffix('_dot')}_{bound}"]
    assert ours == pytest.approx(PAPER_TABLE4[rate][f"{bound}_rad_s"], rel=0.25)
