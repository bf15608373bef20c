"""The EKF's innovations: the compiled kernel equals filterpy's own innovation ``y`` and
covariance ``S`` of the same update (NIS = y^T S^-1 y computed here with numpy), step equals run
bit for bit, rows not used are NaN, and on a nominal log the NIS is chi-square distributed."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from ranger_est.fusion import ekf_models as models
from ranger_est.fusion.base import INNOVATION_FIELDS, INNOVATION_ROWS
from ranger_est.fusion.ekf import EKFParameters, ExtendedKalmanEstimator
from tests.test_ekf import CONTEXT, N_CAL, balance_case

ROW_FIELDS = [(f"innov_{row}_{u}", f"innov_var_{row}_{v}") for row, u, v in INNOVATION_ROWS]


@pytest.fixture(scope="module")
def case():
    _, run = balance_case(6.0, 5)
    return run.frames


def test_rows_named_as_the_filters_measurement_rows():
    assert tuple(row for row, _, _ in INNOVATION_ROWS) == models.MEASUREMENT_ROWS
    assert [n for n, _, _ in INNOVATION_FIELDS][-1] == "nis"


def test_compiled_innovations_equal_filterpys_y_and_S(case, monkeypatch):
    frames = case[:N_CAL + 1500]
    reference = ExtendedKalmanEstimator(CONTEXT, EKFParameters(backend="filterpy"))
    seen: dict[int, tuple] = {}
    original = ExtendedKalmanEstimator._filterpy_update

    def capture(self, y, h, H, r, active):
        original(self, y, h, H, r, active)
        if active.any():
            seen[len(seen_ticks)] = (active.copy(), np.array(self._filterpy.y), np.array(self._filterpy.S))

    seen_ticks: list[int] = []
    monkeypatch.setattr(ExtendedKalmanEstimator, "_filterpy_update", capture)
    reference.reset()
    ref_innov = []
    for f in frames:
        ref_innov.append(reference.step(f).innovation.copy())
        seen_ticks.append(1)
    compiled = ExtendedKalmanEstimator(CONTEXT).run(frames).innovations
    checked = 0
    for k in range(N_CAL + 1, len(frames)):
        if k not in seen:
            assert np.isnan(compiled["nis"][k])
            continue
        active, y, S = seen[k]
        rows = np.flatnonzero(active)
        nis = float(y @ np.linalg.solve(S, y))
        assert compiled["nis"][k] == pytest.approx(nis, rel=1e-6)
        assert ref_innov[k]["nis"] == pytest.approx(nis, rel=1e-9)
        for j, i in enumerate(rows):
            nu, var = ROW_FIELDS[i]
            assert compiled[nu][k] == pytest.approx(y[j], rel=1e-6, abs=1e-12)
            assert compiled[var][k] == pytest.approx(S[j, j], rel=1e-6)
        for i in np.flatnonzero(~active):
            assert np.isnan(compiled[ROW_FIELDS[i][0]][k]) and np.isnan(compiled[ROW_FIELDS[i][1]][k])
        checked += 1
    assert checked > 1000


def test_step_equals_run_and_the_hold_reports_none(case):
    frames = case[:N_CAL + 800]
    est = ExtendedKalmanEstimator(CONTEXT)
    batch = est.run(frames).innovations
    est.reset()
    stepped = np.array([est.step(f).innovation for f in frames])
    assert batch.tobytes() == stepped.tobytes()
    assert np.isnan(batch["nis"][:N_CAL]).all()  # held in cal_gyros, no double stance in this pose


def test_nis_is_chi_square_on_a_nominal_log(case):
    """Over ticks after the start-up, NIS / (rows used) averages 1 within its spread (the hip
    row, quantized and inside the backlash, contributes less than its variance: it lowers the
    mean, bounded here from below by a loose 0.5) and the fraction inside the per-tick 95 %
    chi-square band is at least 0.9 (the issue's target)."""
    innov = ExtendedKalmanEstimator(CONTEXT).run(case).innovations
    k = slice(N_CAL + 1000, None)
    nis = innov["nis"][k]
    dof = sum(np.isfinite(innov[nu][k]).astype(int) for nu, _ in ROW_FIELDS)
    ok = np.isfinite(nis) & (dof > 0)
    lo, hi = stats.chi2.ppf(0.025, dof[ok]), stats.chi2.ppf(0.975, dof[ok])
    inside = np.mean((nis[ok] >= lo) & (nis[ok] <= hi))
    assert inside >= 0.9
    assert 0.5 < np.mean(nis[ok]) / np.mean(dof[ok]) < 1.5
