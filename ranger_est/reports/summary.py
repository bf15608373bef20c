"""The report's headline summary, and the flags on degenerate figures.

A figure is *degenerate* when it reads as a quality but is not one:

* **an exact zero** (drift, rate-noise bound, RMSE) of an estimator that is not the truth oracle:
  the estimate equalled the truth at every sample, which an estimator does only by holding a
  value the truth happens to have (e.g. the EKF holds the rates at their prior 0 while the robot
  rests), so it says nothing about noise or drift. The oracle (every RMSE exactly 0) is exact by
  construction and not flagged;
* **a mean NEES outside its 95 % band** (:func:`ranger_est.reports.metrics.nees`): the
  covariance does not describe the errors (above the band it is too small, e.g. NEES 4e3 on a
  4-state filter; below it too large).

Flagged cells carry :data:`FLAG` and the table a note saying why; the headline lists them all.
"""

from __future__ import annotations

import math

#: Marker of a flagged (degenerate) figure in a table cell.
FLAG = "⚠"

ZERO_NOTE = (
    f"{FLAG} an exact 0 from an estimator that is not the truth oracle: its estimate equalled the "
    "truth at every sample, i.e. it held a value the truth happens to have (a prior, or rates "
    "held at 0 while the robot rests), so the figure is not a measure of noise or drift. The "
    "oracle's zeros are exact by construction and not marked."
)
NEES_NOTE = (
    f"{FLAG} a mean NEES outside the 95 % band of a consistent filter: above the band the "
    "covariance is too small for the errors (overconfident), below it too large; the filter's "
    "uncertainty cannot be taken at its word on this dataset."
)


def is_exact(scores: dict) -> bool:
    """Whether an estimator's scores are those of an exact estimate (every RMSE exactly 0)."""
    rmse = scores.get("rmse") or {}
    return bool(rmse) and all(v == 0.0 for v in rmse.values())


def zero_flagged(value, scores: dict) -> bool:
    """Whether ``value`` is an exact 0 of an estimator that is not exact (:data:`ZERO_NOTE`)."""
    return value == 0.0 and not is_exact(scores)


def nees_verdict(nees: dict | None) -> str | None:
    """"covariance too small" / "covariance too large" where the mean NEES lies outside its
    95 % band, else None (no NEES, or consistent)."""
    if not nees:
        return None
    mean, lower, upper = nees.get("mean_nees"), nees.get("band_lower"), nees.get("band_upper")
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (mean, lower, upper)):
        return None
    if mean > upper:
        return "covariance too small"
    if mean < lower:
        return "covariance too large"
    return None


def flag_cell(text: str, flagged: bool) -> str:
    """A table cell's text with the flag appended when ``flagged``."""
    return f"{text} {FLAG}" if flagged else text


def _fmt(x) -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.3g}"


def _ok(estimators: dict) -> dict:
    return {n: s for n, s in estimators.items() if s.get("status") == "ok"}


_LABELS = {"theta": "θ", "phi": "φ", "theta_dot": "θ̇", "phi_dot": "φ̇", "theta_rad": "θ",
           "theta_dot_rad_s": "θ̇", "phi_rad": "φ", "phi_dot_rad_s": "φ̇",
           "stance_leg_angle_rad": "stance leg angle", "swing_leg_angle_rad": "swing leg angle"}


def findings(results: dict) -> list[str]:
    """Every flagged figure of a benchmark's results, one sentence each, dataset by dataset."""
    out = []
    for dataset, d in results.get("datasets", {}).items():
        for name, s in _ok(d["estimators"]).items():
            zeros = []
            for rate, per in s.get("rate_noise", {}).items():
                zeros += [f"{_LABELS.get(rate, rate)} rate-noise {key[1:3]} % bound" for key, v in per.items()
                          if key.endswith("_rad_s") and zero_flagged(v, s)]
            zeros += [f"RMSE {_LABELS.get(key, key)}" for key, v in s.get("rmse", {}).items() if zero_flagged(v, s)]
            for angle, per in s.get("drift", {}).items():
                if any(zero_flagged(v.get("mean_rad"), s) for v in per.values()):
                    zeros.append(f"{_LABELS.get(angle, angle)} drift")
            if zeros:
                out.append(f"`{name}` on `{dataset}`: exact 0 in " + ", ".join(zeros) + " (held, not measured)")
            verdict = nees_verdict(s.get("nees"))
            if verdict:
                n = s["nees"]
                out.append(f"`{name}` on `{dataset}`: mean NEES {_fmt(n['mean_nees'])} outside "
                           f"{_fmt(n['band_lower'])} – {_fmt(n['band_upper'])} ({verdict})")
    return out


def _ranking(estimators: dict) -> str | None:
    ranked = sorted(((s["rmse"]["theta_rad"], n) for n, s in _ok(estimators).items()
                     if not is_exact(s) and s.get("rmse", {}).get("theta_rad") is not None),
                    key=lambda item: item[0])
    if not ranked:
        return None
    return ", ".join(f"`{n}` {_fmt(v)}" for v, n in ranked)


def headline_blocks(results: dict) -> list:
    """The summary at the top of a benchmark report: RMSE θ per dataset (best first, the oracle
    left out), the closed loop's balanced fractions, the flagged figures; then the contents."""
    items = []
    for dataset, d in results.get("datasets", {}).items():
        ranking = _ranking(d["estimators"])
        if ranking:
            items.append(f"`{dataset}`: RMSE θ (rad), best first: {ranking}.")
    closed = results.get("closed_loop")
    if closed and closed.get("status") == "ok":
        fractions = [f"`{r['estimator']}` with {r['controller']} {_fmt(r['balanced_fraction'])}"
                     for r in closed["results"] if r.get("status") == "ok"]
        if fractions:
            items.append(f"Closed loop, fraction of {closed['trials']} trials balanced: " + ", ".join(fractions) + ".")
    flagged = findings(results)
    if flagged:
        items.append(f"{len(flagged)} flagged ({FLAG}) degenerate figures: " + "; ".join(flagged) + ".")
    else:
        items.append("No figure flagged degenerate.")
    return [("h2", "Summary"), ("list", items), ("toc",)]
