"""Table 3 reproduced by the legacy estimator: integration drift after 10 s at rest.

The paper's conditions: the robot held still in the calibration pose, gyro calibration
(``cal_gyros``: GyroZero and the isosceles-triangle initialisation), then balance standby, where
the estimator integrates the rates (Section 5) and theta, phi follow Table 2. Default sensors
(turn-on offsets, bias random walk and white noise derived from Tables 3 and 4). The statistic:
|estimate - truth| 10 s after the end of calibration, mean over 120 seeded trials, against
Table 3's averages (0.02 rad, 0.035 rad) within +-25 %: about three standard errors of a mean of
120 trials of these spreads (the test prints nothing; ``docs/legacy.md`` has the figures).
"""

from __future__ import annotations

import numpy as np
import pytest

from ranger_est.fusion.legacy import LegacyEstimator
from ranger_est.records import ROBOT_MODES, model_state
from ranger_est.sensors import SensorSuite, SensorSuiteParameters
from ranger_est.sim.rest import rest_truth

CALIBRATION_S = 2.0
DRIFT_S = 10.0
TRIALS = 120
TABLE_3 = {"theta": 0.02, "phi": 0.035}


@pytest.fixture(scope="module")
def drift():
    params = SensorSuiteParameters()
    dt = params.nominal.dt_s
    truth = rest_truth(CALIBRATION_S + DRIFT_S + dt)
    x = model_state(truth)
    calibration_ticks = int(round(CALIBRATION_S / dt))
    mark = calibration_ticks + int(round(DRIFT_S / dt))
    suite = SensorSuite(params)
    est = LegacyEstimator(params.nominal)
    out = {"theta": [], "phi": []}
    for seed in range(TRIALS):
        frames = suite.frames(truth, np.random.default_rng(seed))
        frames["robot_mode"] = ROBOT_MODES["standby"]
        frames["robot_mode"][:calibration_ticks] = ROBOT_MODES["cal_gyros"]
        e = est.run(frames)
        out["theta"].append(abs(e["theta"][mark] - x[mark, 0]))
        out["phi"].append(abs(e["phi"][mark] - x[mark, 2]))
        # At the end of calibration the estimate is the pose (the isosceles triangle, half the
        # hip angle, which the uncalibrated hip backlash may shift by up to half its width).
        half_play = 0.25 * params.hardware.hip_encoder.backlash_rad
        assert abs(e["theta"][calibration_ticks - 1] - x[0, 0]) < half_play + 1e-4
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("angle", ["theta", "phi"])
def test_mean_drift_after_10_s_reproduces_table_3(drift, angle):
    values = drift[angle]
    assert values.mean() == pytest.approx(TABLE_3[angle], rel=0.25)
    # The tolerance is about three standard errors of the mean.
    assert 0.25 * TABLE_3[angle] > 2.5 * values.std(ddof=1) / np.sqrt(TRIALS)


def test_theta_drift_maximum_is_of_table_3_size(drift):
    # Table 3: "observed to be as high as .075 rad"; the largest of 120 trials is of that size.
    assert 0.04 < drift["theta"].max() < 0.12
