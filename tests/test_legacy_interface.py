"""The legacy estimator's boundaries: sign table, sensor conversions, modes, options, registry,
bad input, and ``ranger-est replay --estimators legacy``."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import scipy.signal

from ranger_est.cli.main import main
from ranger_est.datasets.dataset import write_dataset
from ranger_est.datasets.scenarios import generate
from ranger_est.errors import ParameterError
from ranger_est.fusion import EstimatorContext, create
from ranger_est.fusion.legacy import (
    LEGACY_DTYPE,
    LegacyEstimator,
    LegacyParameters,
    legacy_to_model,
    model_from_variables,
)
from ranger_est.model import RobotParameters
from ranger_est.model.truth_record import model_state
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import (
    NominalConstants,
    SensorSuite,
    SensorSuiteParameters,
    counts_to_rad,
    gyro_codes_to_rate_rad_s,
    rate_counts_to_rad_s,
)
from ranger_est.sim.gait import walking_truth

NOMINAL = NominalConstants()


@pytest.fixture(scope="module")
def walk():
    truth = walking_truth(3.0, 7)
    frames = SensorSuite().frames(truth, np.random.default_rng(8))
    frames["robot_mode"] = ROBOT_MODES["walk"]
    return truth, frames, LegacyEstimator().run_variables(frames)


def test_sign_table_maps_truth_written_in_legacy_signs_back_to_the_truth(walk):
    truth = walk[0]
    x = model_state(truth)
    inner = truth["stance"] == 1
    stance = np.where(inner, truth["theta_inner"], truth["theta_outer"])
    swing = np.where(inner, truth["theta_outer"], truth["theta_inner"])
    stance_rate = np.where(inner, truth["theta_inner_dot"], truth["theta_outer_dot"])
    swing_rate = np.where(inner, truth["theta_outer_dot"], truth["theta_inner_dot"])
    for k in range(0, len(truth), 97):
        # C-2.1: leg angles + from vertical to back (foot behind hip) = -theta; AngleHip + from
        # the back swing leg to the front stance leg; AngleGyroHip + with the inner leg in front.
        legacy = dict(
            stance_leg=int(truth["stance"][k]),
            angle_stance_leg=-stance[k], angle_rate_stance_leg=-stance_rate[k],
            angle_swing_leg=-swing[k], angle_rate_swing_leg=-swing_rate[k],
            angle_hip=swing[k] * -1 + stance[k], angle_rate_hip=-swing_rate[k] + stance_rate[k],
            angle_gyro_outer=-truth["theta_outer"][k], angle_rate_gyro_outer=-truth["theta_outer_dot"][k],
            angle_gyro_hip=x[k, 2], angle_rate_gyro_hip=x[k, 3],
        )
        for table2 in (False, True):
            out = legacy_to_model(table2, *legacy.values())
            np.testing.assert_allclose(out[:4], x[k], rtol=0, atol=1e-15)
            np.testing.assert_allclose(out[4:], (stance[k], swing[k]), rtol=0, atol=1e-15)


def test_boundary_on_a_trace_equals_the_estimates(walk):
    _, _, run = walk
    model = model_from_variables(run.variables)
    for name, values in model.items():
        np.testing.assert_array_equal(values, run.estimates[name])
    with pytest.raises(ValueError, match="LEGACY_DTYPE"):
        model_from_variables(run.estimates.records)


def test_conversions_are_the_sensor_helpers(walk):
    _, frames, run = walk
    v = run.variables
    for leg in ("inner", "outer"):
        Leg = leg.capitalize()
        helper = gyro_codes_to_rate_rad_s(frames[f"gyro_{leg}_filtered"], NOMINAL.gyro, zero_code=v[f"OffsetGyro{Leg}"])
        np.testing.assert_allclose(v[f"AngleRateGyro{Leg}"], -helper, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(v[f"AngleEncoder{Leg}"], counts_to_rad(frames[f"ankle_{leg}_counts"], NOMINAL.ankle_encoder),
                                   rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(v[f"AngleRateEncoder{Leg}"],
                                   rate_counts_to_rad_s(frames[f"ankle_{leg}_rate_counts_s"], NOMINAL.ankle_encoder),
                                   rtol=1e-12)
    np.testing.assert_allclose(v["AngleEncoderHip"], counts_to_rad(frames["hip_counts"], NOMINAL.hip_encoder),
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v["AngleRateEncoderHip"], rate_counts_to_rad_s(frames["hip_rate_counts_s"], NOMINAL.hip_encoder),
                               rtol=1e-12)
    # The estimate's gyro biases are the helper's rate at the offset code (model convention).
    est = run.estimates
    np.testing.assert_allclose(est["gyro_bias_inner_rad_s"], gyro_codes_to_rate_rad_s(v["OffsetGyroInner"], NOMINAL.gyro),
                               rtol=1e-12, atol=1e-15)


def test_derived_variables_follow_the_paper_definitions(walk):
    _, _, run = walk
    v = run.variables
    inner = v["StanceLeg"] == 1
    np.testing.assert_array_equal(v["AngleGyroHip"], v["AngleGyroOuter"] - v["AngleGyroInner"])
    np.testing.assert_array_equal(v["AngleRateGyroHip"], v["AngleRateGyroOuter"] - v["AngleRateGyroInner"])
    np.testing.assert_array_equal(v["AngleHip"], np.where(inner, v["AngleEncoderHip"], -v["AngleEncoderHip"]))
    np.testing.assert_array_equal(v["AngleRateHip"], v["AngleRateSwingLeg"] - v["AngleRateStanceLeg"])
    np.testing.assert_array_equal(v["AngleRateStanceLeg"], np.where(inner, v["AngleRateGyroInner"], v["AngleRateGyroOuter"]))
    np.testing.assert_array_equal(v["AngleStanceFoot"], np.where(inner, v["AngleEncoderInner"], v["AngleEncoderOuter"]))
    np.testing.assert_array_equal(v["AngleSwingFoot"], np.where(inner, v["AngleEncoderOuter"], v["AngleEncoderInner"]))
    np.testing.assert_allclose(v["DistanceToHeelStrike"], np.cos(v["AngleStanceLeg"]) - np.cos(v["AngleSwingLeg"]),
                               rtol=0, atol=1e-15)
    # Heel-strikes happen, and the swing foot is then at the ground by the printed measure
    # to the paper's "consistent to within ~5 mm" (Figure C-8).
    strikes = np.flatnonzero(v["HeelStrike"] == 1)
    assert len(strikes) >= 4
    distance = v["DistanceToHeelStrike"][strikes[1:] - 1]  # after the first reset
    assert np.ptp(distance) < 0.005


def test_balance_mode_is_table_2_from_the_reference_at_entry():
    """Balance truth, ideal sensors: theta and phi track the truth from the entry reference
    by the integrated gyro angles, lagged by the firmware's 20 Hz filter."""
    data = generate("balance", 4, 3.0)
    truth = data.truth
    frames = SensorSuite(SensorSuiteParameters.ideal()).frames(truth, np.random.default_rng(4))
    frames["robot_mode"] = ROBOT_MODES["balance"]
    x = model_state(truth)
    params = LegacyParameters(balance_reference_theta_rad=float(x[0, 0]))
    run = LegacyEstimator(params=params, mode="balance").run_variables(frames)
    est, v = run.estimates, run.variables
    # The outer gyro's codes (ideal part: nominal transduction, rounded to the nearest code),
    # the firmware filter, the nominal conversion, the rectangle rule.
    g = NOMINAL.gyro
    volts = g.zero_v + g.mounting_sign * g.sensitivity_v_per_rad_s * x[:, 1]
    codes = np.floor(volts / g.adc.lsb_v + 0.5)
    b, a = scipy.signal.butter(2, NOMINAL.filters.gyro_cutoff_hz, fs=NOMINAL.loop_rate_hz)
    filtered = scipy.signal.lfilter(b, a, codes, zi=scipy.signal.lfilter_zi(b, a) * codes[0])[0]
    rate = gyro_codes_to_rate_rad_s(filtered, g)
    expected = x[0, 0] + np.r_[0.0, np.cumsum(rate[1:]) * NOMINAL.dt_s]
    np.testing.assert_allclose(est["theta"], expected, rtol=0, atol=1e-9)
    # Against the truth the integrated angle lags by the filter (and the codes' rounding).
    assert np.max(np.abs(est["theta"] - x[:, 0])) < 2e-3
    assert np.max(np.abs(est["theta_dot"] + v["AngleRateGyroOuter"])) == 0.0
    np.testing.assert_array_equal(est["phi"], v["AngleGyroHip"])
    np.testing.assert_array_equal(est["phi_dot"], v["AngleRateGyroHip"])
    assert est["phi"][0] == pytest.approx(x[0, 2], abs=1.0 / NOMINAL.hip_encoder.counts_per_rad)
    assert np.all(est["stance"] == 0) and not np.any(v["HeelStrike"])


def test_missing_robot_mode_uses_the_context_mode(walk):
    _, frames, run = walk
    bare = frames.copy()
    bare["robot_mode"] = np.nan
    walking = LegacyEstimator(mode="walking").run(bare)
    assert walking.records.tobytes() == run.estimates.records.tobytes()
    balance = LegacyEstimator(mode="balance").run_variables(bare)
    assert np.all(balance.variables["RobotMode"] == ROBOT_MODES["balance"])
    assert not np.any(balance.variables["HeelStrike"])


def test_nan_reading_holds_the_last_value_and_is_flagged(walk):
    _, frames, run = walk
    damaged = frames.copy()
    held = frames.copy()
    for k, name in ((500, "gyro_inner_filtered"), (900, "hip_counts"), (1300, "contact_outer")):
        damaged[name][k] = np.nan
        held[name][k] = held[name][k - 1]
    est_damaged = LegacyEstimator().run(damaged)
    est_held = LegacyEstimator().run(held)
    flagged = np.flatnonzero(est_damaged["input_missing"])
    assert flagged.tolist() == [500, 900, 1300]
    for name in ("theta", "theta_dot", "phi", "phi_dot", "stance"):
        np.testing.assert_array_equal(est_damaged[name], est_held[name])


def test_registry_factory_takes_context_and_options():
    context = EstimatorContext(robot=RobotParameters(), sensors=SensorSuiteParameters(), mode="walking",
                               options={"auto_gyro_calibration": True, "reset_gyro_delay_ms": 5})
    est = create("legacy", context)
    assert isinstance(est, LegacyEstimator)
    assert est.params.auto_gyro_calibration and est.params.reset_gyro_delay_ms == 5
    slow = replace(NOMINAL, loop_rate_hz=500.0)
    est = create("legacy", EstimatorContext(robot=None, sensors=slow, mode="balance"))
    assert est.nominal.dt_s == 0.002 and est.mode == "balance"
    with pytest.raises(ParameterError, match="unknown legacy estimator option.*reset_delay"):
        create("legacy", EstimatorContext(robot=None, sensors=None, options={"reset_delay": 3}))
    with pytest.raises(ParameterError, match="sensors must be"):
        create("legacy", EstimatorContext(robot=None, sensors=object()))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"reset_gyro_delay_ms": -1}, "reset_gyro_delay_ms"), ({"gain_fraction": 1.5}, "gain_fraction"),
     ({"gyro_gain_scale_inner": 0.0}, "gyro_gain_scale_inner"), ({"hip_angle_source": "accel"}, "hip_angle_source")],
)
def test_bad_parameters_name_themselves(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        LegacyParameters(**kwargs)


def test_bad_mode_and_frames_are_rejected():
    with pytest.raises(ParameterError, match="mode"):
        LegacyEstimator(mode="running")
    with pytest.raises(ValueError, match="FRAME_DTYPE"):
        LegacyEstimator().run(np.zeros(3))
    assert LegacyEstimator().variables.dtype == LEGACY_DTYPE


def test_replay_cli_runs_the_legacy_estimator(tmp_path, capsys):
    data = generate("walking", 2, 2.0)
    log = tmp_path / "walk.mcap"
    write_dataset(log, data)
    out = tmp_path / "out.mcap"
    assert main(["replay", str(log), "--estimators", "legacy", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    scores = doc["estimators"]["legacy"]
    # Encoder-measured phi is within a few counts plus the backlash; theta drifts (uncalibrated).
    assert scores["rmse_phi_rad"] < 0.02
    assert np.isfinite(scores["rmse_theta_rad"])
    assert out.exists()
