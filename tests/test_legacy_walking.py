"""The legacy estimator (Appendix C) on generated walking data: accuracy against the truth.

Data: the robot stands 1 s in the calibration pose (``cal_gyros``: GyroZero and the isosceles
triangle), 0.1 s of ``standby`` (the operator presses Walk; the stale contact bits of the rest
pose settle), then walks (``walk``). Ideal sensors: no noise, offset, gain error, backlash or
cable stretch, so the readings are exact up to ADC codes and encoder counts.

Independent answers: the truth itself, counts per radian of the nominal constants, the
resolution propagated through Eq. C-2 by finite differences, the general double-stance solver
for heel-corner contact, and scipy's Butterworth filter for the firmware's gyro low-pass.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from ranger_est.fusion.legacy import LegacyEstimator, LegacyParameters
from ranger_est.model.double_stance import eq_c2, swing_angle_from_double_stance
from ranger_est.model.feet import SoleContact, WalkerGeometry, lowest_part
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import NominalConstants, SensorSuite, SensorSuiteParameters
from ranger_est.sim.gait import GaitParameters, walking_truth
from ranger_est.sim.rest import rest_truth

CAL_TICKS = 1000  # 1 s of cal_gyros at 1 kHz
STANDBY_TICKS = 100
NOMINAL = NominalConstants()
GEOMETRY = WalkerGeometry()
HIP_RES = 1.0 / NOMINAL.hip_encoder.counts_per_rad  # rad per count
ANKLE_RES = 1.0 / NOMINAL.ankle_encoder.counts_per_rad


def walking_frames(seconds: float, seed: int, gait: GaitParameters | None = None,
                   sensors: SensorSuiteParameters | None = None):
    """Truth and frames: calibration pose, standby, walk (robot_mode set per tick)."""
    rest = rest_truth(CAL_TICKS * NOMINAL.dt_s)
    walk = walking_truth(seconds, seed, gait=gait or GaitParameters())
    walk["t_s"] += CAL_TICKS * NOMINAL.dt_s
    truth = np.concatenate([rest, walk])
    frames = SensorSuite(sensors or SensorSuiteParameters.ideal()).frames(truth, np.random.default_rng(seed))
    frames["robot_mode"] = ROBOT_MODES["walk"]
    frames["robot_mode"][:CAL_TICKS] = ROBOT_MODES["cal_gyros"]
    frames["robot_mode"][CAL_TICKS:CAL_TICKS + STANDBY_TICKS] = ROBOT_MODES["standby"]
    return truth, frames


def true_swing_legacy(truth):
    """The truth's swing-leg angle in the legacy sign (+ from vertical to back)."""
    return -np.where(truth["stance"] == 1, truth["theta_outer"], truth["theta_inner"])


def c2_resolution(psi_a, phi, psi_c):
    """Worst-case error of Eq. C-2 from one count on each input (finite-difference gradient)."""
    h = 1e-6
    l1, l2 = GEOMETRY.l1, GEOMETRY.l2
    d_a = (eq_c2(psi_a + h, phi, psi_c, l1, l2) - eq_c2(psi_a - h, phi, psi_c, l1, l2)) / (2 * h)
    d_h = (eq_c2(psi_a, phi + h, psi_c, l1, l2) - eq_c2(psi_a, phi - h, psi_c, l1, l2)) / (2 * h)
    d_c = (eq_c2(psi_a, phi, psi_c + h, l1, l2) - eq_c2(psi_a, phi, psi_c - h, l1, l2)) / (2 * h)
    return np.abs(d_a) * ANKLE_RES + np.abs(d_h) * HIP_RES + np.abs(d_c) * ANKLE_RES


@pytest.fixture(scope="module")
def arc_walk():
    truth, frames = walking_frames(8.0, seed=3)
    run = LegacyEstimator().run_variables(frames)
    return truth, frames, run


@pytest.fixture(scope="module")
def heel_walk():
    truth, frames = walking_frames(6.0, seed=3, gait=GaitParameters(heel_landing_probability=1.0))
    run = LegacyEstimator().run_variables(frames)
    return truth, frames, run


def test_encoder_angles_equal_truth_to_one_count(arc_walk):
    truth, _, run = arc_walk
    v, est = run.variables, run.estimates
    walking = slice(CAL_TICKS + STANDBY_TICKS, None)
    phi_true = truth["theta_inner"] - truth["theta_outer"]
    # AngleEncoderHip is + with the inner foot in front: model phi; the estimate's phi agrees.
    assert np.max(np.abs(v["AngleEncoderHip"] - phi_true)) < HIP_RES
    assert np.max(np.abs(est["phi"][walking] - phi_true[walking])) < HIP_RES
    assert np.max(np.abs(v["AngleEncoderInner"] - truth["psi_inner"])) < ANKLE_RES
    assert np.max(np.abs(v["AngleEncoderOuter"] - truth["psi_outer"])) < ANKLE_RES


def test_calibration_pose_is_the_isosceles_triangle(arc_walk):
    truth, _, run = arc_walk
    v, est = run.variables, run.estimates
    last_cal = CAL_TICKS - 1
    half = 0.5 * (truth["theta_inner"][0] - truth["theta_outer"][0])
    assert v["StanceLeg"][last_cal] == 1
    assert v["AngleStanceLeg"][last_cal] == pytest.approx(-half, abs=HIP_RES)
    assert v["AngleSwingLeg"][last_cal] == pytest.approx(half, abs=HIP_RES)
    assert v["AngleGyroInner"][last_cal] == v["AngleStanceLeg"][last_cal]
    assert v["AngleGyroOuter"][last_cal] == v["AngleSwingLeg"][last_cal]
    # Ideal gyros at rest read the nominal zero code (to the filter's rounding): GyroZero finds it.
    assert v["OffsetGyroInner"][last_cal] == pytest.approx(NOMINAL.gyro.zero_code, abs=1e-9)
    assert v["OffsetGyroOuter"][last_cal] == pytest.approx(NOMINAL.gyro.zero_code, abs=1e-9)
    assert est["theta"][last_cal] == pytest.approx(truth["theta_outer"][last_cal], abs=HIP_RES)


def test_heel_strikes_follow_the_truth(arc_walk):
    truth, _, run = arc_walk
    v = run.variables
    true_strikes = np.flatnonzero(np.diff(truth["stance"].astype(int)) != 0) + 1
    strikes = np.flatnonzero(v["HeelStrike"] == 1)
    assert len(strikes) == len(true_strikes)
    lag = strikes - true_strikes
    # The contact bit (10 Hz filter, threshold 850) rises within the 60 ms double stance.
    assert np.all((lag > 0) & (lag < 60))
    assert np.array_equal(v["StanceLeg"][strikes], truth["stance"][strikes].astype(float))
    resets = np.flatnonzero(v["GyroReset"] == 1)
    assert np.array_equal(resets, strikes + LegacyParameters().reset_gyro_delay_ms)


def test_arc_reset_equals_true_swing_angle_to_encoder_resolution(arc_walk):
    truth, _, run = arc_walk
    v = run.variables
    resets = np.flatnonzero(v["GyroReset"] == 1)
    assert len(resets) >= 12
    # Both feet down and on their arcs at every reset.
    assert np.all(truth["contact_inner"][resets] == 1) and np.all(truth["contact_outer"][resets] == 1)
    for leg in ("inner", "outer"):
        parts = lowest_part(GEOMETRY, truth[f"theta_{leg}"][resets], truth[f"psi_{leg}"][resets])
        assert np.all(parts == SoleContact.ARC)
    tol = c2_resolution(np.abs(v["AngleSwingFoot"][resets]), np.abs(v["CorrectedAngleEncoderHip"][resets]),
                        np.abs(v["AngleStanceFoot"][resets]))
    swing_err = v["AngleSwingLeg"][resets] - true_swing_legacy(truth)[resets]
    assert np.all(np.abs(swing_err) <= tol)
    true_stance = -np.where(truth["stance"] == 1, truth["theta_inner"], truth["theta_outer"])
    stance_err = v["AngleStanceLeg"][resets] - true_stance[resets]
    assert np.all(np.abs(stance_err) <= tol + HIP_RES)
    # The struck leg's gyro angle is reset to the stance angle; the other one is not.
    inner = v["StanceLeg"][resets] == 1
    assert np.array_equal(v["AngleGyroInner"][resets[inner]], v["AngleStanceLeg"][resets[inner]])
    assert np.array_equal(v["AngleGyroOuter"][resets[~inner]], v["AngleStanceLeg"][resets[~inner]])
    assert not np.any(v["AngleGyroOuter"][resets[inner]] == v["AngleSwingLeg"][resets[inner]])


def test_integrated_angles_are_the_filtered_rates_summed(arc_walk):
    """Between resets each angle is its reset value plus the rectangle-rule sum of the
    firmware-filtered gyro rate: the only departure from the truth is that filter's lag."""
    truth, _, run = arc_walk
    v, est = run.variables, run.estimates
    dt = NOMINAL.dt_s
    b, a = scipy.signal.butter(2, NOMINAL.filters.gyro_cutoff_hz, fs=NOMINAL.loop_rate_hz)
    gain = 1.0 / NOMINAL.gyro.codes_per_rad_s
    # Worst case of ADC quantization: half a code per tick, through the filter's |h| sum.
    impulse = scipy.signal.lfilter(b, a, np.r_[1.0, np.zeros(4999)])
    per_tick = 0.5 * gain * np.abs(impulse).sum() * dt
    resets = np.flatnonzero(v["GyroReset"] == 1)
    for leg in ("inner", "outer"):
        rate = truth[f"theta_{leg}_dot"]
        filtered = -scipy.signal.lfilter(b, a, rate, zi=scipy.signal.lfilter_zi(b, a) * rate[0])[0]
        angle = v[f"AngleGyro{leg.capitalize()}"]
        own = resets[v["StanceLeg"][resets] == (1 if leg == "inner" else 0)]
        for start, stop in zip(own[:-1], own[1:], strict=True):
            expected = angle[start] + np.cumsum(filtered[start + 1:stop]) * dt
            bound = per_tick * np.arange(1, stop - start)
            assert np.all(np.abs(angle[start + 1:stop] - expected) <= bound)
    # Measured against the truth, the integrated angles lag by the 20 Hz filter's delay.
    after = resets[1]
    err = est["theta"][after:] - truth["theta_outer"][after:]
    lag_bound = 1.2 * np.sqrt(2) / (2 * np.pi * NOMINAL.filters.gyro_cutoff_hz) * np.abs(truth["theta_outer_dot"]).max()
    assert np.abs(err).max() < lag_bound


def test_heel_corner_reset_is_off_by_what_the_general_solver_explains(heel_walk):
    truth, _, run = heel_walk
    v = run.variables
    resets = np.flatnonzero(v["GyroReset"] == 1)
    assert len(resets) >= 8
    front_heel = np.where(truth["stance"][resets] == 1, truth["heel_contact_inner"][resets],
                          truth["heel_contact_outer"][resets])
    assert np.all(front_heel == 1)
    hip = v["CorrectedAngleEncoderHip"][resets]
    swing_foot, stance_foot = v["AngleSwingFoot"][resets], v["AngleStanceFoot"][resets]
    stance_inner = v["StanceLeg"][resets] == 1
    tol = c2_resolution(np.abs(swing_foot), np.abs(hip), np.abs(stance_foot))
    err = v["AngleSwingLeg"][resets] - true_swing_legacy(truth)[resets]
    # Eq. C-2 misses by more than the encoders can explain ...
    assert np.all(np.abs(err) > 1.5 * tol)
    # ... by exactly what the general solver with the heel corner accounts for.
    heel = swing_angle_from_double_stance(GEOMETRY, hip, swing_foot, stance_foot, stance_inner,
                                          SoleContact.ARC, SoleContact.HEEL)
    assert np.all(np.abs(heel - true_swing_legacy(truth)[resets]) <= tol)
    assert np.all(np.abs(err - (v["AngleSwingLeg"][resets] - heel)) <= tol)
    # With both feet assumed on their arcs the general solver is Eq. C-2 itself.
    arcs = swing_angle_from_double_stance(GEOMETRY, hip, swing_foot, stance_foot, stance_inner)
    np.testing.assert_allclose(arcs, v["AngleSwingLeg"][resets], rtol=0, atol=1e-12)


def test_step_equals_run_exactly(arc_walk):
    _, frames, run = arc_walk
    est = LegacyEstimator()
    stepped = [est.step(f) for f in frames]
    records = np.array([s.record for s in stepped], dtype=run.estimates.records.dtype)
    assert records.tobytes() == run.estimates.records.tobytes()
    assert est.variables.tobytes() == run.variables[-1].tobytes()
    assert LegacyEstimator().run(frames).records.tobytes() == run.estimates.records.tobytes()


def test_compiled_equals_interpreted_kernel(arc_walk):
    _, frames, run = arc_walk
    first_reset = int(np.flatnonzero(run.variables["GyroReset"] == 1)[0])
    est = LegacyEstimator()
    plain = np.array([est.step_interpreted(f).record for f in frames[:first_reset + 5]])
    compiled = run.estimates.records[:first_reset + 5]
    for name in ("theta", "theta_dot", "phi", "phi_dot", "stance_leg_angle", "swing_leg_angle"):
        np.testing.assert_allclose(plain[name], compiled[name], rtol=1e-12, atol=1e-15)
    for name in ("stance", "reset_applied", "input_missing"):
        assert np.array_equal(plain[name], compiled[name])
