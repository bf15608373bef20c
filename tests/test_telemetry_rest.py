"""A real robot at rest without a calibration mode (issue 12): rest detection with online gyro
offsets (complementary filter, EKF), the legacy estimator on the firmware's loop grid with its
filtered gyro computed from the raw one, and rate noise counted over new readings only.

The log is synthetic (tests/daq_telemetry.py): the 2015 robot idle, feet unloaded, outer gyro
offset -0.0106 rad/s, each channel read about every 185 ms, ~22 s.
"""

import numpy as np
import pytest
import scipy.signal
from daq_telemetry import GYRO_NOISE_RAD_S, GYRO_OFFSET_RAD_S, rest_telemetry

from ranger_est.datasets.dataset import read_dataset
from ranger_est.datasets.ranger_daq import import_daq
from ranger_est.datasets.replay import estimator_context
from ranger_est.errors import ParameterError
from ranger_est.fusion import frontend as fe
from ranger_est.fusion import rest
from ranger_est.fusion.legacy_input import FILL_LIMIT_S, FirmwareInput, firmware_input
from ranger_est.fusion.registry import create
from ranger_est.records import ALL_FRESH, FRESH_BITS, empty_frames
from ranger_est.reports.log_report import bench_log
from ranger_est.sensors.gyro import gyro_codes_to_rate_rad_s


@pytest.fixture(scope="module")
def rest_log(tmp_path_factory):
    d = tmp_path_factory.mktemp("rest")
    text = rest_telemetry(seed=3).write(d / "rest.txt")
    import_daq(text, d / "rest.mcap")
    return d / "rest.mcap", read_dataset(d / "rest.mcap")


def _run(data, name, **options):
    context = estimator_context(data.metadata, options)
    return create(name, context).run(data.frames)


def _drift_after_2s(data, est):
    t = (data.frames["t_ms"] - data.frames["t_ms"][0]) / 1000.0
    k = int(np.argmax(t >= 2.0))
    return float(np.max(np.abs(est["theta"][k:] - est["theta"][k])))


@pytest.mark.parametrize("name", ["complementary", "ekf"])
def test_theta_holds_at_rest_without_a_calibration_mode(rest_log, name):
    """Target: within 5 mrad of the value at 2 s for the whole log (before: the EKF drifted
    219 mrad; the complementary filter, which did not integrate without a loaded foot, stayed
    at exactly its initial value; measured now: complementary 4.9, EKF 2.9 mrad). The
    complementary filter integrates (theta moves by the offset's integral until rest is
    detected, 1.2 s) and flags every tick of the unloaded robot ``no_ground_reference``."""
    _, data = rest_log
    est = _run(data, name)
    assert _drift_after_2s(data, est) < 5e-3
    if name == "complementary":
        assert est["no_ground_reference"].all()
        t = (data.frames["t_ms"] - data.frames["t_ms"][0]) / 1000.0
        early = est["theta"][np.argmax(t >= 1.0)] - est["theta"][0]
        assert early == pytest.approx(GYRO_OFFSET_RAD_S * 1.0, rel=0.3)  # the offset, integrated
    # The offset is learnt: the outer gyro bias estimate at the end is the simulated offset
    # to within 3 standard errors of the ~100 readings of the last rest blocks.
    assert est["gyro_bias_outer_rad_s"][-1] == pytest.approx(GYRO_OFFSET_RAD_S, abs=3 * GYRO_NOISE_RAD_S / np.sqrt(100))


@pytest.mark.parametrize("name", ["complementary", "ekf"])
def test_without_rest_detection_theta_integrates_the_offset(rest_log, name):
    """The mechanism: with rest detection off, theta drifts at about the offset, as issue 12
    measured of the EKF (0.229 rad in 22 s): the gyros are integrated over the time between the
    sparse log's frames, not per frame at the loop's tick."""
    _, data = rest_log
    drift = _drift_after_2s(data, _run(data, name, rest=False))
    seconds = (data.frames["t_ms"][-1] - data.frames["t_ms"][0]) / 1000.0 - 2.0
    assert drift == pytest.approx(abs(GYRO_OFFSET_RAD_S) * seconds, rel=0.2)


def test_legacy_computes_the_firmware_filtered_gyro_and_integrates_it(rest_log):
    """The legacy estimator on a log without filtered gyros: its theta is not identically 0 and
    follows the paper's integration of the firmware filter (20 Hz 2nd-order Butterworth at the
    500 Hz loop, here scipy's lfilter on the held raw code, an independent evaluation) at every
    loop tick, sampled at the log's frames."""
    _, data = rest_log
    est = _run(data, "legacy")
    theta = est["theta"]
    assert np.ptp(theta) > 0.1  # the paper's estimator integrates the uncalibrated offset
    context = estimator_context(data.metadata)
    nominal = context.sensors.nominal
    tick_ms = 1000.0 / nominal.loop_rate_hz
    t = data.frames["t_ms"].astype(float)
    grid_t = np.arange(t[0], t[-1] + tick_ms / 2, tick_ms)
    raw = data.frames["gyro_outer_adc"]
    have = np.isfinite(raw)
    last = np.searchsorted(t[have], grid_t, side="right") - 1
    first = int(np.argmax(last >= 0))
    held = raw[have][last[first:]]
    b, a = scipy.signal.butter(nominal.filters.order, nominal.filters.gyro_cutoff_hz, fs=nominal.loop_rate_hz)
    filtered = scipy.signal.lfilter(b, a, held, zi=scipy.signal.lfilter_zi(b, a) * held[0])[0]
    rate = gyro_codes_to_rate_rad_s(filtered, nominal.gyro)
    # theta integrates the outer leg's rate each loop tick (C-2.2.2, Euler), offset not zeroed.
    angle = np.cumsum(rate) * tick_ms / 1000.0
    at = np.ceil((t - t[0]) / tick_ms - 1e-9).astype(int) - first  # seen at the next loop tick
    ok = at >= 0
    expected = angle[at[ok]] - angle[at[ok][0]]
    got = theta[ok] - theta[ok][0]
    np.testing.assert_allclose(got, expected, atol=2e-4)
    assert np.isfinite(est["theta_dot"][ok]).all()


def test_legacy_rest_option_removes_the_offset_found_at_rest(rest_log):
    """Option ``rest`` (off by default, the paper's behaviour): the drift after 2 s falls from
    the offset's 0.2 rad to what the filtered gyro noise integrates (measured: 12 mrad, against 219)."""
    _, data = rest_log
    assert _drift_after_2s(data, _run(data, "legacy")) > 0.15
    assert _drift_after_2s(data, _run(data, "legacy", rest=True)) < 0.03
    with pytest.raises(ParameterError, match="LegacyParameters.rest must be a bool"):
        _run(data, "legacy", rest="yes")


def test_bench_log_rate_noise_counts_new_readings_only(rest_log):
    """Target: the rate noise of an estimator whose rate is the gyro's (complementary, legacy)
    within +-30 % of the raw channel's own 60 / 90 % bounds (before: 3-5x understated)."""
    path, _ = rest_log
    rep = bench_log(path, ["complementary", "legacy", "ekf"])
    log = rep.results["log"]
    raw = log["raw_rate_noise_highpass"]["gyro_outer_rad_s"]
    assert raw["samples"] > 100 and raw["window_samples"] == 3
    for name in ("complementary", "legacy"):
        noise = log["estimators"][name]["rate_noise_highpass"]["theta_dot"]
        for key in ("p60_rad_s", "p90_rad_s"):
            assert noise[key] == pytest.approx(raw[key], rel=0.3), (name, key)
    # Independent check of the raw bound: white noise minus the mean of 3 has sd sqrt(2/3) sigma;
    # |x| 90 % bound 1.645 sd (seeded, ~115 samples: 15 % tolerance).
    assert raw["p90_rad_s"] == pytest.approx(1.645 * np.sqrt(2 / 3) * GYRO_NOISE_RAD_S, rel=0.15)


def _z(t, w_o, hip=0.1, w_i=np.nan):
    z = np.full(fe.N_MEASUREMENTS, np.nan)
    z[fe.M_T], z[fe.M_GYRO_OUTER], z[fe.M_GYRO_INNER], z[fe.M_HIP] = t, w_o, w_i, hip
    return z


def test_rest_detector_blocks_offsets_and_motion():
    """Two still blocks start a rest whose offset is the mean of their readings (numpy's mean);
    a hip that moves ends it at once; a block whose rate moved more than the step does too."""
    rc = rest.RestDetection(block_s=1.0).pack()
    R = np.zeros(rest.N_REST)
    rest.rest_reset(R)
    rng = np.random.default_rng(1)
    w = -0.01 + 0.005 * rng.standard_normal(40)
    t = np.arange(40) * 0.1  # 10 readings per 1 s block
    flags = [rest.rest_update(R, rc, _z(t[k], w[k])) for k in range(25)]
    assert not any(flags[:20]) and all(flags[20:25])  # judged at the end of the second block
    assert rest.rest_offset(R, 0) == pytest.approx(np.mean(w[:20]), abs=1e-15)
    assert np.isnan(rest.rest_offset(R, 1))
    assert not rest.rest_update(R, rc, _z(2.6, w[26], hip=0.1 + 0.004))  # hip moved 4 mrad
    R2 = np.zeros(rest.N_REST)
    rest.rest_reset(R2)
    ramp = [rest.rest_update(R2, rc, _z(t[k], 0.02 * (k // 10))) for k in range(40)]
    assert not any(ramp)  # the mean steps by 0.02 rad/s a block: a slow rotation, not rest
    assert not rest.rest_update(np.zeros(rest.N_REST), rest.RestDetection.off().pack(), _z(0.0, 0.0))


def test_rest_options_are_checked():
    _, settings = rest.rest_options({"rest_block_s": 2.0}, True)
    assert settings.block_s == 2.0 and settings.enabled
    with pytest.raises(ParameterError, match="unknown rest option 'rest_blok_s'"):
        rest.rest_options({"rest_blok_s": 2.0}, True)
    with pytest.raises(ParameterError, match="gyro_std_max_rad_s must be a finite number > 0"):
        rest.RestDetection(gyro_std_max_rad_s=0.0)
    with pytest.raises(ParameterError, match="enabled must be a bool"):
        rest.rest_options({"rest": 1}, True)


@pytest.mark.parametrize("name, options", [("legacy", {}), ("legacy", {"rest": True}), ("complementary", {}),
                                           ("ekf", {})])
def test_streaming_equals_batch_on_the_sparse_unsorted_log(rest_log, name, options):
    """``step`` frame by frame equals ``run`` bit for bit on the sparse DAQ log (lines not in time
    order in the file, sorted on import; a frame every ~16 ms, each channel every ~185 ms).
    Before, the legacy estimator's loop grid, computed filtered gyro and option ``rest`` were
    ``run``'s alone: its streamed theta differed by up to 0.24 rad (0.023 with ``rest``)."""
    _, data = rest_log
    batch = _run(data, name, **options)
    model = create(name, estimator_context(data.metadata, options))
    streamed = np.array([model.step(frame).record for frame in data.frames])
    for field in streamed.dtype.names:
        assert np.array_equal(streamed[field], batch[field], equal_nan=True), field


def _odd_frames():
    """Frames with what the loop grid must handle: two frames in one loop tick, a time that steps
    back, a gap over the fill limit, a reading flagged new but NaN, readings held (bit clear), a
    filtered gyro logged after the raw one (computed from the raw one all the same), a second
    gyro whose filtered code comes first (used as logged)."""
    frames = empty_frames(9)
    frames["t_ms"] = [1000, 1001, 1010, 1010, 1009, 1030, 3500, 3520, 3600]
    rng = np.random.default_rng(5)
    frames["gyro_outer_adc"] = 2048 + rng.normal(0, 3, 9)
    frames["gyro_outer_filtered"][4:] = 2050.0
    frames["gyro_inner_filtered"] = 2040 + rng.normal(0, 3, 9)
    frames["gyro_inner_adc"] = 2041.0
    frames["hip_counts"] = np.arange(9) * 10.0
    frames["hip_counts"][7] = np.nan  # bit set, NaN: absent
    frames["contact_outer"] = [1, np.nan, np.nan, 0, np.nan, 1, np.nan, np.nan, 0]
    frames["fresh"][[1, 2, 4, 6, 7]] = ALL_FRESH & ~FRESH_BITS["contact_outer"]
    return frames


def test_the_loop_grid_streamed_equals_the_loop_grid_built_at_once():
    """FirmwareInput.rows frame by frame gives the rows firmware_input builds for the whole log
    (every field, bit for bit), on frames with the grid's corner cases; and the rules hold:
    a frame a tick of its own, the gap shortened to the fill limit, an absent reading NaN at
    its tick and held after it, the outer filtered gyro computed (scipy's lfilter on the held
    raw code at the loop rate, an independent evaluation), the inner one as logged."""
    nominal = estimator_context(None).sensors.nominal
    frames = _odd_frames()
    for rest_settings in (None, rest.RestDetection()):
        grid, index = firmware_input(frames, nominal, rest_settings)
        feed = FirmwareInput(nominal, rest_settings)
        streamed = np.concatenate([feed.rows(f).copy() for f in frames])
        assert streamed.tobytes() == grid.tobytes()
    tick_ms = 1000.0 / nominal.loop_rate_hz
    ticks = np.round((frames["t_ms"] - 1000) / tick_ms).astype(int)
    limit = int(round(FILL_LIMIT_S * 1000.0 / tick_ms))
    # Own ticks: the second frame at 1010 ms one tick late, the one back at 1009 ms one more;
    # the 2.47 s gap shortened to the fill limit.
    assert index.tolist() == [*ticks[:3], ticks[2] + 1, ticks[2] + 2, ticks[5], ticks[5] + limit,
                              ticks[7] - ticks[6] + ticks[5] + limit, ticks[8] - ticks[6] + ticks[5] + limit]
    assert len(grid) == index[-1] + 1 and grid["t_ms"][index].tolist() == frames["t_ms"].tolist()
    assert np.isnan(grid["hip_counts"][index[7]]) and grid["hip_counts"][index[7] + 1] == frames["hip_counts"][6]
    assert grid["contact_outer"][index[2]] == 1.0 and grid["contact_outer"][index[3]] == 0.0  # held, then read
    held = np.array([frames["gyro_outer_adc"][np.searchsorted(index, i, side="right") - 1] for i in range(len(grid))])
    b, a = scipy.signal.butter(nominal.filters.order, nominal.filters.gyro_cutoff_hz, fs=nominal.loop_rate_hz)
    expected = scipy.signal.lfilter(b, a, held, zi=scipy.signal.lfilter_zi(b, a) * held[0])[0]
    np.testing.assert_allclose(grid["gyro_outer_filtered"], expected, rtol=0, atol=1e-9)
    logged = np.array([frames["gyro_inner_filtered"][np.searchsorted(index, i, side="right") - 1]
                       for i in range(len(grid))])
    assert np.array_equal(grid["gyro_inner_filtered"], logged)
