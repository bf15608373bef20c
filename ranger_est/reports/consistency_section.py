"""The log report's consistency section: NIS against its band, innovation whiteness per sensor,
gating, NEES where the log has truth, and the flags of :mod:`ranger_est.datasets.consistency`.

:func:`log_consistency` scores each estimator's run over the log; :func:`consistency_blocks`
renders the ``results.json`` entry as report blocks.
"""

from __future__ import annotations

import math

import numpy as np

from ..datasets.consistency import (
    MIN_IN_BAND_FRACTION,
    MIN_UPDATE_FRACTION,
    NEES_PER_DOF_RANGE,
    NIS_PER_DOF_RANGE,
    ConsistencyScore,
    outside_hold,
)
from ..fusion.base import STATE_NAMES, Estimates
from ..model.truth_record import model_state


def log_consistency(runs: dict[str, Estimates], robot_mode: np.ndarray, truth: np.ndarray | None) -> dict[str, dict]:
    """Per estimator, :meth:`ConsistencyScore.summary` of its run over the log (NEES against
    ``truth`` when given and the estimator reports a covariance, outside the calibration hold:
    ``robot_mode`` per tick)."""
    x = model_state(truth) if truth is not None else None
    counted = outside_hold(robot_mode)
    out = {}
    for name, est in runs.items():
        score = ConsistencyScore()
        err = cov = None
        if x is not None and est.covariance is not None:
            err = (np.stack([est[n] for n in STATE_NAMES], axis=-1) - x)[counted]
            cov = est.covariance[counted]
        score.add_block(est["gated"], est.innovations, err, cov)
        out[name] = score.summary()
    return out


def _fmt(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, int):
        return str(x)
    return f"{x:.{digits}g}"


def consistency_blocks(consistency: dict[str, dict]) -> list:
    """Report blocks of the consistency entry (``results["log"]["consistency"]``)."""
    if not consistency:
        return []
    b: list = [("h2", "Consistency: innovations, NIS and NEES")]
    b.append(("p", (
        "NIS: the normalised innovation squared of the rows used at a tick, chi-square with as many "
        "degrees of freedom for a consistent filter; *in band* is the fraction of ticks inside its "
        "two-sided 95 % band (0.95 expected), *NIS/dof* its mean per degree of freedom (1 expected). "
        "NEES of [θ, θ̇, φ, φ̇] against truth likewise (95 % χ²(4) band, mean 4 expected). Flagged: "
        f"NIS in band below {MIN_IN_BAND_FRACTION:g} or NIS/dof outside {NIS_PER_DOF_RANGE[0]:g}–"
        f"{NIS_PER_DOF_RANGE[1]:g}; NEES in band below {MIN_IN_BAND_FRACTION:g} or NEES/4 outside "
        f"{NEES_PER_DOF_RANGE[0]:g}–{NEES_PER_DOF_RANGE[1]:g}; an update on fewer than "
        f"{MIN_UPDATE_FRACTION:.0%} of ticks (the filter only holds its prior)."
    )))
    rows = [[f"`{n}`", _fmt(c["nis_in_band_fraction"]), _fmt(c["mean_nis_per_dof"]), _fmt(c["update_fraction"]),
             _fmt(c["gated_ticks"]), _fmt(c["nees_in_band_fraction"]), _fmt(c["mean_nees"]),
             ", ".join(c["flags"]) or "—"] for n, c in consistency.items()]
    b.append(("table", ["estimator", "NIS in band", "NIS/dof", "updated", "gated ticks", "NEES in band",
                        "mean NEES", "flags"], rows))
    white = [[f"`{n}`", row, _fmt(w["samples"]), _fmt(w["mean"]), _fmt(w["variance"]),
              _fmt(w["lag1_autocorrelation"]), _fmt(w["white_band"])]
             for n, c in consistency.items() if c["whiteness"] for row, w in c["whiteness"].items()]
    if white:
        b.append(("p", (
            "Whiteness per sensor: the normalised innovation ν/√S of each measurement row (mean 0, "
            "variance 1 for a consistent model) and its lag-1 autocorrelation over consecutive "
            "ticks, within ±band for white innovations."
        )))
        b.append(("table", ["estimator", "row", "samples", "mean", "variance", "lag-1 autocorrelation", "±band"],
                  white))
    return b
