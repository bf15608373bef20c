"""Report metrics against hand-computed cases and scipy references."""

import math

import numpy as np
import pytest
from scipy import stats

from ranger_est.reports import metrics as m


def test_integration_start_skips_nan_and_calibration_ticks():
    t = np.arange(6) * 0.5
    finite = np.array([False, True, True, True, True, True])
    mode = np.array([1, 1, 1, 0, 0, 0], dtype=float)  # cal_gyros for the first three ticks
    assert m.integration_start_s(t, finite) == 0.5
    assert m.integration_start_s(t, finite, mode) == 1.5
    assert m.integration_start_s(t, finite, np.full(6, np.nan)) == 0.5  # unknown mode counts
    assert m.integration_start_s(t, finite, np.ones(6)) == 0.5  # calibration pose throughout
    again = np.array([1, 0, 0, 1, 0, 0], dtype=float)  # only the leading run is skipped
    assert m.integration_start_s(t, finite, again) == 0.5
    assert m.integration_start_s(t, np.array([0, 0, 0, 0, 1, 1], bool), again) == 2.0
    assert math.isnan(m.integration_start_s(t, np.zeros(6, bool)))


def test_error_after_picks_first_tick_at_or_after_the_mark():
    t = np.arange(0, 20.0, 0.1)  # 9.999999999999998 is stored for 100 * 0.1
    err = 0.001 * t - 0.002  # a linear drift from an initial error of -0.002 rad
    # start 2.0 s: 10 s later is t = 12.0 -> error 0.010 rad
    assert m.error_after(t, err, 10.0, start_s=2.0) == pytest.approx(0.010, abs=1e-12)
    # relative to the start: 0.010 - 0.000 at t = 2.0
    assert m.error_after(t, err, 10.0, start_s=2.0, relative_to_start=True) == pytest.approx(0.010)
    assert m.error_after(t, err, 10.0, start_s=0.0) == pytest.approx(0.008)
    assert m.error_after(t, err, 10.0, start_s=0.0, relative_to_start=True) == pytest.approx(0.010)
    assert m.error_after(t, -err, 1.0, start_s=0.0) == pytest.approx(0.001)  # absolute value
    assert math.isnan(m.error_after(t, err, 18.0, start_s=2.0))  # series ends at 19.9 s
    assert math.isnan(m.error_after(t, err, 1.0, start_s=math.nan))
    err[120] = np.nan
    assert math.isnan(m.error_after(t, err, 10.0, start_s=2.0))


def test_mean_and_max_leave_out_nan():
    assert m.mean_and_max([0.01, 0.03, np.nan, 0.02]) == pytest.approx((0.02, 0.03))
    mean, mx = m.mean_and_max([np.nan])
    assert math.isnan(mean) and math.isnan(mx)


def test_abs_quantiles_hand_computed():
    e = np.array([-1.0, 2, -3, 4, -5, 6, -7, 8, -9, 10, np.nan])
    # |e| sorted 1..10; linear quantile q sits at index q * 9: 0.6 -> 1 + 5.4 = 6.4, 0.9 -> 9.1
    assert m.abs_quantiles(e, (0.6, 0.9)) == pytest.approx([6.4, 9.1])
    assert m.abs_quantiles(e, (0.0, 1.0)) == pytest.approx([1.0, 10.0])
    assert np.isnan(m.abs_quantiles([np.nan], (0.6,))).all()
    with pytest.raises(ValueError, match="fractions"):
        m.abs_quantiles(e, (60,))


def test_abs_quantiles_of_gaussian_noise_match_the_half_normal():
    rng = np.random.default_rng(3)
    sigma = 0.004
    e = rng.normal(0.0, sigma, 200_000)
    got = m.abs_quantiles(e, (0.6, 0.9))
    want = stats.halfnorm.ppf([0.6, 0.9], scale=sigma)
    # standard error of a quantile: sqrt(q (1 - q) / n) / pdf(x_q); 6 of them
    pdf = stats.halfnorm.pdf(want, scale=sigma)
    se = np.sqrt(np.array([0.24, 0.09]) / e.size) / pdf
    assert np.all(np.abs(got - want) < 6 * se)


def test_rmse_and_max_abs_hand_computed():
    e = np.array([[3.0, -1.0], [-4.0, np.nan], [0.0, 1.0]])
    assert m.rmse(e) == pytest.approx([math.sqrt(25 / 3), 1.0])
    assert m.max_abs(e) == pytest.approx([4.0, 1.0])
    assert m.rmse(np.array([1.0, -1.0, 1.0, -1.0])) == 1.0
    assert isinstance(m.rmse(np.array([2.0])), float)
    assert math.isnan(m.rmse(np.array([np.nan])))
    assert np.isnan(m.max_abs(np.array([[np.nan, 1.0]]))[0])


def test_nees_hand_computed_and_against_inverse():
    e = np.array([[1.0, 2.0], [0.5, -0.5], [np.nan, 0.0]])
    P = np.array([np.diag([1.0, 4.0]), [[2.0, 1.0], [1.0, 2.0]], np.eye(2)])
    out = m.nees(e, P)
    assert out[0] == pytest.approx(1.0 + 1.0)  # 1^2/1 + 2^2/4
    assert out[1] == pytest.approx(e[1] @ np.linalg.inv(P[1]) @ e[1])  # = 0.5
    assert out[1] == pytest.approx(0.5)
    assert math.isnan(out[2])
    not_pd = m.nees(np.array([[1.0, 1.0]]), np.array([[[1.0, 2.0], [2.0, 1.0]]]))
    assert math.isnan(not_pd[0])
    with pytest.raises(ValueError, match="covariance"):
        m.nees(e, P[:, :1, :1])


def test_nees_band_equals_chi_square_quantiles():
    lo, hi = m.nees_band(4)
    assert (lo, hi) == pytest.approx((stats.chi2.ppf(0.025, 4), stats.chi2.ppf(0.975, 4)))
    assert (lo, hi) == pytest.approx((0.4844, 11.1433), abs=1e-4)  # printed chi-square tables
    lo50, hi50 = m.nees_band(4, n_runs=50)
    assert (lo50, hi50) == pytest.approx((stats.chi2.ppf(0.025, 200) / 50, stats.chi2.ppf(0.975, 200) / 50))
    with pytest.raises(ValueError):
        m.nees_band(0)


def test_nees_summary_of_a_consistent_gaussian_estimator():
    rng = np.random.default_rng(11)
    runs, n, k = 20, 2000, 4
    P = np.diag([1e-4, 4e-4, 1e-3, 9e-3])
    L = np.linalg.cholesky(P)
    e = rng.normal(size=(runs, n, k)) @ L.T
    per_run = np.stack([m.nees(e[r], np.broadcast_to(P, (n, k, k))) for r in range(runs)])
    s = m.nees_summary(per_run, k)
    # mean of runs*n chi2(4) samples: sd sqrt(8 / (runs n)); 6 standard errors
    assert abs(s["mean_nees"] - 4.0) < 6 * math.sqrt(8.0 / (runs * n))
    # fraction in the 95 % band: binomial over n ticks
    assert abs(s["fraction_in_band"] - 0.95) < 6 * math.sqrt(0.95 * 0.05 / n)
    assert s["n_runs"] == runs and s["ticks"] == n
    overconfident = m.nees_summary(per_run * 4.0, k)
    assert overconfident["fraction_in_band"] < 0.01


def test_gated_counts():
    assert m.gated_counts(np.array([0, 2, 0, 1, 0], dtype=np.uint8)) == {
        "gated_measurements": 3,
        "ticks_with_gating": 2,
    }


def test_time_to_fall_summary_hand_computed():
    t = np.array([1.0, 2.0, np.nan, 3.0, np.inf, 30.0, 4.0])  # 30.0 reaches the horizon
    s = m.time_to_fall_summary(t, horizon_s=30.0)
    assert s["trials"] == 7 and s["falls"] == 4
    assert s["balanced_fraction"] == pytest.approx(3 / 7)
    assert s["median_time_to_fall_s"] == pytest.approx(2.5)  # of 1, 2, 3, 4
    assert s["p10_time_to_fall_s"] == pytest.approx(1.3)  # index 0.3 of 1, 2, 3, 4
    assert s["min_time_to_fall_s"] == 1.0
    none_fell = m.time_to_fall_summary(np.full(3, np.nan), 30.0)
    assert none_fell["balanced_fraction"] == 1.0 and none_fell["median_time_to_fall_s"] is None


def test_high_pass_residual_removes_a_ramp_and_keeps_alternating_noise():
    n = 101
    ramp = 0.01 * np.arange(n)
    noise = 0.002 * (-1.0) ** np.arange(n)
    r = m.high_pass_residual(ramp + noise, 5)
    assert np.isnan(r[:2]).all() and np.isnan(r[-2:]).all()
    # mean of 5 alternating samples is +-0.0004 (one left over out of five): residual 0.8 of it
    assert np.allclose(np.abs(r[2:-2]), 0.002 - 0.0004)
    with pytest.raises(ValueError, match="odd"):
        m.high_pass_residual(ramp, 4)


def test_reset_corrections_hand_computed():
    t = np.array([0.0, 0.1, 0.2, 0.3])
    rate = np.array([1.0, 1.0, 1.0, 1.0])
    angle = np.array([0.0, 0.1, 0.25, 0.35])  # a jump of +0.05 rad at tick 2
    reset = np.array([True, False, True, False])
    assert m.reset_corrections(t, angle, rate, reset) == pytest.approx([0.05])


def test_agreement_rms():
    a = np.array([[0.0, 1.0], [1.0, 1.0]])
    b = np.array([[1.0, 1.0], [0.0, np.nan]])
    assert m.agreement_rms(a, b) == pytest.approx([1.0, 0.0])
