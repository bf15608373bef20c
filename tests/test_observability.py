"""Observability of the EKF's models per sensor suite: the Gramian against a closed form, the
structural claims of the issue (Z alone sees no tilt; the dynamics or the double stance make theta
observable; X confounds tilt with its offset), the Riccati steady state against the running EKF,
and the docs table against the code."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ranger_est.control.lqr import PAPER_FINAL_DESIGN
from ranger_est.fusion import observability as O
from ranger_est.fusion.ekf import ExtendedKalmanEstimator
from ranger_est.model.parameters import TABLE1_ROBOT

ROBOT = PAPER_FINAL_DESIGN.plant(TABLE1_ROBOT)
DOCS = Path(__file__).resolve().parents[1] / "docs" / "fusion.md"


def test_gramian_of_a_double_integrator_is_the_closed_form():
    dt, r, n = 0.01, 0.3, 1000  # 1000 = 512 by doubling + 488 one by one
    F = np.array([[1.0, dt], [0.0, 1.0]])
    H = np.array([[1.0, 0.0]])
    W = O.gramian(F, H, np.array([[r]]), n)
    k = np.arange(n)
    expected = np.array([[n, dt * k.sum()], [dt * k.sum(), dt**2 * (k**2).sum()]]) / r
    np.testing.assert_allclose(W, expected, rtol=1e-12)


def test_z_accelerometer_alone_sees_no_tilt_at_upright():
    res = O.analyse(O.SensorCase("Z", "kinematic", False), robot=ROBOT)
    assert not res.is_observable("theta")
    assert not res.is_observable("gyro_bias_outer")  # theta and the bias are both lost
    assert res.is_observable("phi") and res.is_observable("accel_offset_z")
    assert np.isinf(res.condition_number)


def test_the_dynamics_make_theta_observable_from_the_gyros_and_encoder():
    for axes in ("none", "Z", "ZX"):
        res = O.analyse(O.SensorCase(axes, "dynamic", False), robot=ROBOT)
        assert all(res.observable), axes
        assert res.rank == len(res.states) and np.isfinite(res.condition_number)


def test_double_stance_makes_theta_observable_without_dynamics():
    for axes in ("none", "Z", "ZX"):
        res = O.analyse(O.SensorCase(axes, "kinematic", True), robot=ROBOT)
        assert all(res.observable), axes


def test_x_axis_confounds_tilt_with_its_offset_without_dynamics():
    case = O.SensorCase("ZX", "kinematic", False)
    res = O.analyse(case, robot=ROBOT)
    assert not res.is_observable("theta") and not res.is_observable("accel_offset_x")
    assert res.is_observable("theta_dot") and res.is_observable("gyro_bias_outer")
    # The unobservable direction: X reads g theta + c_x, so (d theta, d c_x) = (1, -g).
    F, H, R, _, _, idx = O.linearization(case, robot=ROBOT)
    W = O.gramian(F, H, R, 1000)
    i, j = res.states.index("theta"), res.states.index("accel_offset_x")
    d = np.zeros(len(idx))
    d[i], d[j] = 1.0, -9.81
    assert d @ W @ d <= 1e-9 * np.trace(W) * (d @ d)


def test_riccati_steady_state_matches_the_running_filter():
    from test_ekf import CONTEXT, N_CAL, balance_case

    # The analysis takes the hip torque as commanded: compare once the filter's hip torque error
    # has adapted to this drive, which delivers its command (from 45 s, fifteen time constants).
    truth, run = balance_case(60.0, 3)
    est = ExtendedKalmanEstimator(CONTEXT)
    out = est.run(run.frames)
    sd = O.steady_state_std(O.SensorCase("Z", "dynamic", False), robot=ROBOT)
    running = np.sqrt(np.median(out.covariance[N_CAL + 45000:, 0, 0]))
    assert sd["theta"] == pytest.approx(running, rel=0.15)
    assert sd["theta"] < 0.002


def test_steady_state_needs_observability():
    with pytest.raises(ValueError, match="not every state is observable"):
        O.steady_state_std(O.SensorCase("Z", "kinematic", False), robot=ROBOT)


def test_bad_case_is_refused():
    with pytest.raises(ValueError, match="accel_axes"):
        O.SensorCase("Y", "dynamic", False)


def test_docs_table_is_the_computed_one():
    table = O.markdown_table(O.table(robot=ROBOT))
    assert table in DOCS.read_text()
