"""Consistency without truth: the running NIS, whiteness, gating and NEES statistics against
seeded draws with known answers (tolerances from the sample size), streaming equal to one block,
the flags; then replay JSON and ``bench --log`` on a nominal log and on one whose outer gyro is
3x noisier than the filter's model."""

import json

import numpy as np
import pytest
from scipy import stats

from ranger_est.cli.main import main
from ranger_est.datasets.consistency import ROW_FIELDS, ConsistencyScore
from ranger_est.datasets.dataset import write_dataset
from ranger_est.datasets.replay import replay
from ranger_est.datasets.scenarios import generate
from ranger_est.fusion.base import INNOVATION_DTYPE

N = 20000


def innovations(rng, n, *, rows=3, scale=1.0, rho=0.0):
    """Innovations of ``rows`` rows with random variances; normalised values N(0, scale^2),
    AR(1) with coefficient ``rho``; NIS their sum of squares (independent rows: S diagonal)."""
    out = np.full(n, np.nan, dtype=INNOVATION_DTYPE)
    nis = np.zeros(n)
    for _, nu, var in ROW_FIELDS[:rows]:
        s = rng.uniform(0.5, 2.0, n)
        w = rng.normal(size=n)
        e = np.empty(n)
        e[0] = w[0]
        for k in range(1, n):
            e[k] = rho * e[k - 1] + np.sqrt(1 - rho**2) * w[k]
        e *= scale
        out[nu], out[var] = e * np.sqrt(s), s
        nis += e**2
    out["nis"] = nis
    return out


def test_nis_band_fraction_and_whiteness_of_a_consistent_filter():
    rng = np.random.default_rng(1)
    innov = innovations(rng, N)
    score = ConsistencyScore()
    score.add_block(np.zeros(N, dtype=int), innov)
    c = score.summary()
    se = np.sqrt(0.95 * 0.05 / N)
    assert abs(c["nis_in_band_fraction"] - 0.95) < 6 * se
    assert abs(c["mean_nis_per_dof"] - 1.0) < 6 * np.sqrt(2 / (3 * N))
    for row, _, _ in ROW_FIELDS[:3]:
        w = c["whiteness"][row]
        assert w["samples"] == N and abs(w["lag1_autocorrelation"]) < 6 / np.sqrt(N)
        assert abs(w["variance"] - 1.0) < 6 * np.sqrt(2 / N)
        assert w["white_band"] == pytest.approx(1.96 / np.sqrt(N - 1))
    assert set(c["whiteness"]) == {r for r, _, _ in ROW_FIELDS[:3]}
    assert c["update_fraction"] == 1.0 and c["flags"] == []


def test_correlated_and_too_large_innovations_are_measured_and_flagged():
    rng = np.random.default_rng(2)
    innov = innovations(rng, N, rho=0.5)
    # A row unused on every other tick: the lag-1 pairs skip the gaps.
    nu, var = ROW_FIELDS[0][1], ROW_FIELDS[0][2]
    e = innov[nu] / np.sqrt(innov[var])
    score = ConsistencyScore()
    score.add_block(np.zeros(N, dtype=int), innov)
    reference = np.corrcoef(e[:-1], e[1:])[0, 1]
    assert score.summary()["whiteness"][ROW_FIELDS[0][0]]["lag1_autocorrelation"] == pytest.approx(reference, abs=1e-9)
    assert abs(reference - 0.5) < 6 * (1 - 0.25) / np.sqrt(N)
    noisy = ConsistencyScore()
    noisy.add_block(np.zeros(N, dtype=int), innovations(rng, N, scale=3.0))
    c = noisy.summary()
    assert c["mean_nis_per_dof"] == pytest.approx(9.0, rel=0.05)
    assert "nis_outside_band" in c["flags"]


def test_streaming_equals_one_block_and_gaps_break_lag_pairs():
    rng = np.random.default_rng(3)
    innov = innovations(rng, 1000)
    innov[ROW_FIELDS[1][1]][::3] = np.nan
    gated = rng.integers(0, 2, 1000)
    whole = ConsistencyScore()
    whole.add_block(gated, innov)
    parts = ConsistencyScore()
    for a in range(0, 1000, 137):
        parts.add_block(gated[a:a + 137], innov[a:a + 137])
    a, b = whole.summary(), parts.summary()
    for key in ("nis_in_band_fraction", "mean_nis_per_dof", "gated_ticks", "gated_rows", "update_fraction"):
        assert a[key] == pytest.approx(b[key], rel=1e-12)
    for row in a["whiteness"]:
        for key, value in a["whiteness"][row].items():
            assert b["whiteness"][row][key] == pytest.approx(value, rel=1e-9)
    e = innov[ROW_FIELDS[1][1]] / np.sqrt(innov[ROW_FIELDS[1][2]])
    both = np.isfinite(e[:-1]) & np.isfinite(e[1:])
    assert a["whiteness"][ROW_FIELDS[1][0]]["white_band"] == pytest.approx(1.96 / np.sqrt(both.sum()))
    assert a["gated_ticks"] == np.count_nonzero(gated) and a["gated_rows"] == gated.sum()


def test_nees_band_and_a_filter_that_only_holds_its_prior():
    rng = np.random.default_rng(4)
    A = rng.normal(size=(4, 4))
    P = A @ A.T + 0.1 * np.eye(4)
    err = rng.multivariate_normal(np.zeros(4), P, N)
    score = ConsistencyScore()
    score.add_block(np.zeros(N, dtype=int), None, err, np.broadcast_to(P, (N, 4, 4)))
    c = score.summary()
    lo, hi = stats.chi2.ppf([0.025, 0.975], 4)
    nees = np.einsum("ij,jk,ik->i", err, np.linalg.inv(P), err)
    assert c["nees_in_band_fraction"] == pytest.approx(np.mean((nees >= lo) & (nees <= hi)), abs=1e-12)
    assert abs(c["nees_in_band_fraction"] - 0.95) < 6 * np.sqrt(0.95 * 0.05 / N)
    assert c["nis_in_band_fraction"] is None and c["whiteness"] is None and c["flags"] == []
    coasting = ConsistencyScore()
    none_used = np.full(100, np.nan, dtype=INNOVATION_DTYPE)
    coasting.add_block(np.zeros(100, dtype=int), none_used)
    assert coasting.summary()["flags"] == ["holds_prior"] and coasting.summary()["update_fraction"] == 0.0


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("consistency")
    paths = {}
    for name, overrides in (("nominal", None),
                            ("noisy", {"sensors.hardware.gyro_outer.noise_density_rad_s_rthz": 3 * 7.12e-4})):
        paths[name] = d / f"{name}.mcap"
        write_dataset(paths[name], generate("balance", 6, 12.0, overrides=overrides))
    return paths


def test_replay_json_reports_consistency_and_flags_only_the_noisy_gyro(logs, tmp_path):
    nominal = replay(logs["nominal"], ["ekf"], tmp_path / "a.mcap").as_json()
    noisy = replay(logs["noisy"], ["ekf"], tmp_path / "b.mcap").as_json()
    c = nominal["consistency"]["ekf"]
    assert c["nis_in_band_fraction"] >= 0.9 and c["flags"] == []  # the target
    # NEES over the 10 s after the hold, start-up included (0.89 here; 0.93 over a minute).
    assert c["nees_in_band_fraction"] >= 0.85
    n = noisy["consistency"]["ekf"]
    assert "nis_outside_band" in n["flags"]
    # The outer gyro's normalised innovation variance shows which sensor: about 3^2 where it
    # dominates S, against about 1 on the nominal log.
    assert n["whiteness"]["gyro_outer"]["variance"] > 4 * c["whiteness"]["gyro_outer"]["variance"]


def test_bench_log_flags_the_noisy_gyro(logs, tmp_path, capsys):
    assert main(["bench", "--log", str(logs["noisy"]), "--estimators", "ekf", "--out", str(tmp_path / "r"),
                 "--quiet"]) == 0
    assert "flagged: ekf: nis_outside_band" in capsys.readouterr().out
    results = json.loads((tmp_path / "r" / "results.json").read_text())
    assert "nis_outside_band" in results["log"]["consistency"]["ekf"]["flags"]
    assert "Consistency: innovations, NIS and NEES" in (tmp_path / "r" / "report.md").read_text()
