"""The sensor suite: batch, compiled streaming and plain-Python streaming give the same bytes."""

from __future__ import annotations

import numpy as np
import pytest

from ranger_est.records import FRAME_DTYPE, TRUTH_DTYPE, empty_truth
from ranger_est.sensors import (
    TRUTH_FIELDS_READ,
    SensorSuite,
    SensorSuiteParameters,
    commands_from_truth,
    empty_commands,
    kernel,
    packed,
)
from ranger_est.sim.rest import rest_truth


def moving_truth(n: int = 3000, dt: float = 0.001) -> np.ndarray:
    """A truth trajectory that exercises every sensor: swinging legs, ankles, torques, loads."""
    t = np.arange(n) * dt
    truth = empty_truth(n)
    truth["t_s"] = t
    w = 2 * np.pi * 1.3
    truth["theta_outer"] = 0.2 * np.sin(w * t)
    truth["theta_outer_dot"] = 0.2 * w * np.cos(w * t)
    truth["theta_outer_ddot"] = -0.2 * w * w * np.sin(w * t)
    truth["theta_inner"] = -0.3 * np.sin(0.7 * w * t)
    truth["theta_inner_dot"] = -0.3 * 0.7 * w * np.cos(0.7 * w * t)
    truth["psi_outer"] = 0.5 + 0.5 * np.sin(0.5 * w * t)
    truth["psi_inner"] = 0.02 * t
    truth["hip_x_ddot"] = 0.5 * np.cos(w * t)
    truth["hip_y_ddot"] = -0.3 * np.sin(w * t)
    truth["load_outer_n"] = 27.0 + 27.0 * np.sin(w * t)
    truth["load_inner_n"] = 54.0 - truth["load_outer_n"]
    truth["heel_contact_outer"] = (np.sin(w * t) > 0.5).astype(np.uint8)
    truth["hip_torque_nm"] = 2.0 * np.sign(np.sin(3 * w * t)) * (np.abs(np.sin(3 * w * t)) > 0.2)
    truth["ankle_outer_torque_nm"] = 0.8 * np.sin(2 * w * t)
    truth["ankle_inner_torque_nm"] = -0.4
    return truth


def all_options() -> SensorSuiteParameters:
    """Defaults plus the optional X axis and out-of-plane pick-up, so every path runs."""
    from dataclasses import replace

    p = SensorSuiteParameters().with_x_axis()
    hw = p.hardware
    hw = replace(
        hw,
        out_of_plane=replace(hw.out_of_plane, rate_std_rad_s=0.05),
        gyro_outer=replace(hw.gyro_outer, cross_axis_sensitivity=0.02),
    )
    return replace(p, hardware=hw)


@pytest.mark.parametrize("params", [SensorSuiteParameters(), all_options()], ids=["default", "options"])
def test_batch_equals_streaming_compiled_and_plain(params):
    truth = moving_truth()
    suite = SensorSuite(params)
    frames = suite.frames(truth, np.random.default_rng(11))
    stream = suite.stream(np.random.default_rng(11))
    streamed = np.array([stream.step(r) for r in truth], dtype=FRAME_DTYPE)
    assert streamed.tobytes() == frames.tobytes()
    plain = suite.stream(np.random.default_rng(11), compiled=False)
    head = np.array([plain.step(r) for r in truth[:1200]], dtype=FRAME_DTYPE)
    assert head.tobytes() == frames[:1200].tobytes()
    # the trajectory really exercised the encoders and the contacts
    assert np.count_nonzero(frames["hip_rate_counts_s"]) > 100
    assert set(np.unique(frames["contact_outer"])) == {0.0, 1.0}


def test_batch_equals_streaming_with_commands():
    truth = moving_truth(2000)
    commands = commands_from_truth(truth, robot_mode=4.0)
    commands["hip_torque_cmd_nm"] = -commands["hip_torque_cmd_nm"]  # the command differs from truth
    suite = SensorSuite()
    frames = suite.frames(truth, 5, commands)
    stream = suite.stream(5)
    streamed = np.array([stream.step(r, c) for r, c in zip(truth, commands, strict=True)], dtype=FRAME_DTYPE)
    assert streamed.tobytes() == frames.tobytes()
    np.testing.assert_array_equal(frames["robot_mode"], 4.0)
    np.testing.assert_array_equal(frames["hip_torque_cmd_nm"], commands["hip_torque_cmd_nm"])


def test_default_commands_equal_commands_from_truth():
    truth = moving_truth(1500)
    suite = SensorSuite()
    implicit = suite.frames(truth, 3)
    explicit = suite.frames(truth, 3, commands_from_truth(truth))
    assert implicit.tobytes() == explicit.tobytes()


def test_same_seed_same_bytes_and_different_seed_differs():
    truth = rest_truth(1.0)
    suite = SensorSuite()
    a = suite.frames(truth, np.random.default_rng(1))
    b = suite.frames(truth, np.random.default_rng(1))
    c = suite.frames(truth, np.random.default_rng(2))
    assert a.tobytes() == b.tobytes()
    assert a.tobytes() != c.tobytes()


def test_truth_checks_name_the_problem():
    suite = SensorSuite()
    truth = rest_truth(0.1, dt_s=0.002)
    with pytest.raises(ValueError, match="loop runs every 0.001 s"):
        suite.frames(truth, 0)
    bad = np.zeros(3, dtype=[("t_s", "f8")])
    with pytest.raises(ValueError, match="lack the field"):
        suite.frames(bad, 0)
    with pytest.raises(ValueError, match="3 truth records but commands"):
        suite.frames(rest_truth(0.003), 0, empty_commands(2))


def test_truth_fields_read_exist_in_the_contract():
    assert set(TRUTH_FIELDS_READ) <= set(TRUTH_DTYPE.names)


def test_compiled_batch_cache_follows_the_model_modules():
    """The compiled batch loop's cache is stamped with the model modules it inlines (was: a
    hand-updated digest; the invalidation itself is tested in test_jit.py)."""
    from ranger_est import jit

    stamped = {p.replace("\\", "/").rsplit("/", 1)[-1] for p in jit.source_files([kernel])}
    assert {"adc.py", "gyro.py", "accelerometer.py", "contact.py", "encoder.py", "filters.py",
            "packed.py"} <= stamped
    assert jit.cache_location(kernel.run_batch) is not None


def test_batch_spanning_several_noise_chunks_equals_streaming():
    from ranger_est.sensors.random_stream import BLOCK_TICKS, NoiseBlocks, draw_ticks, noise_chunks

    n = 2 * 16 * BLOCK_TICKS + 500  # three chunks of the batch mode
    truth = moving_truth(n)
    suite = SensorSuite()
    frames = suite.frames(truth, 21)
    stream = suite.stream(21)
    streamed = np.array([stream.step(r) for r in truth], dtype=FRAME_DTYPE)
    assert streamed.tobytes() == frames.tobytes()
    # the three ways of drawing the per-tick noise hand out the same rows
    reference = draw_ticks(99, 3000)
    chunked = np.concatenate([c.copy() for c in noise_chunks(99, 3000, chunk_ticks=BLOCK_TICKS)])
    blocks = NoiseBlocks(99)
    rows = np.array([block[row].copy() for block, row in (blocks.next_row() for _ in range(3000))])
    assert reference.tobytes() == chunked.tobytes() == rows.tobytes()


def test_simulate_returns_hidden_truth_and_frames_equal_to_frames():
    truth = moving_truth(2000)
    suite = SensorSuite()
    run = suite.simulate(truth, 8)
    assert run.frames.tobytes() == suite.frames(truth, 8).tobytes()
    assert set(run.hidden) == set(packed.HIDDEN_NAMES)
    assert all(v.shape == (2000,) for v in run.hidden.values())
    stream = suite.stream(8)
    for record in truth[:50]:
        stream.step(record)
    assert stream.hidden["gyro_bias_outer_rad_s"] == run.hidden["gyro_bias_outer_rad_s"][49]



def test_a_sensor_read_at_a_lower_rate_holds_its_reading_and_clears_its_fresh_bits():
    """SamplingNominal: the gyros every 5 ticks, the encoders every 4; the per-tick noise and the
    other sensors are those of the default run (same realization), and batch equals streaming."""
    from dataclasses import replace

    from ranger_est.records import ALL_FRESH, FRESH_BITS, new_readings
    from ranger_est.sensors import SamplingNominal

    truth = moving_truth(1000)
    base_params = SensorSuiteParameters()
    nominal = replace(base_params.nominal, sampling=SamplingNominal(gyro_ticks=5, encoder_ticks=4))
    params = replace(base_params, nominal=nominal)
    base = SensorSuite(base_params).frames(truth, 11)
    slow = SensorSuite(params).frames(truth, 11)
    k = np.arange(len(truth))
    read = k % 5 == 0
    for name in ("gyro_outer_adc", "gyro_inner_adc"):
        np.testing.assert_array_equal(slow[name][read], base[name][read])
        held = np.maximum.accumulate(np.where(read, k, 0))
        np.testing.assert_array_equal(slow[name], slow[name][held])
        assert (new_readings(slow, name) == read).all()
        assert (new_readings(slow, name.replace("_adc", "_filtered")) == read).all()
    enc = k % 4 == 0
    for name in ("hip_counts", "ankle_outer_counts", "hip_rate_counts_s"):
        np.testing.assert_array_equal(slow[name][enc], base[name][enc])
        assert (new_readings(slow, name) == enc).all()
    for name in ("accel_z_adc", "contact_outer_raw", "contact_inner", "hip_torque_cmd_nm"):
        np.testing.assert_array_equal(slow[name], base[name])
        assert new_readings(slow, name).all()
    assert (base["fresh"] == ALL_FRESH).all()
    assert slow["fresh"][1] == ALL_FRESH & ~(FRESH_BITS["gyro_outer_adc"] | FRESH_BITS["gyro_inner_adc"]
                                            | FRESH_BITS["gyro_outer_filtered"] | FRESH_BITS["gyro_inner_filtered"]
                                            | FRESH_BITS["hip_counts"] | FRESH_BITS["ankle_outer_counts"]
                                            | FRESH_BITS["ankle_inner_counts"] | FRESH_BITS["hip_rate_counts_s"]
                                            | FRESH_BITS["ankle_outer_rate_counts_s"]
                                            | FRESH_BITS["ankle_inner_rate_counts_s"])
    stream = SensorSuite(params).stream(11)
    streamed = np.array([stream.step(r) for r in truth], dtype=FRAME_DTYPE)
    assert streamed.tobytes() == slow.tobytes()


def test_sampling_periods_must_be_positive_ints():
    from ranger_est.errors import ParameterError
    from ranger_est.sensors import SamplingNominal

    for bad in (0, 1.5, True):
        with pytest.raises(ParameterError, match="gyro_ticks must be an int >= 1"):
            SamplingNominal(gyro_ticks=bad)
