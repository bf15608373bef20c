"""Smoothed estimates of any estimator that records its transitions (:mod:`.smoother`).

:func:`smoothed_estimates` turns a chunk of filtered estimates and the smoothed states of the
same ticks into smoothed estimate records; :func:`smooth_run` runs an estimator over frames held
in memory, recording, and returns both the filtered and the smoothed estimates.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from .base import Estimates, Estimator
from .smoother import SmoothingLayout, TransitionRecorder


def smoothed_estimates(layout: SmoothingLayout, filtered: Estimates, x_post: np.ndarray,
                       xs: np.ndarray, Ps: np.ndarray) -> Estimates:
    """Smoothed estimate records of the ticks of ``filtered``.

    Each field the layout names moves by the smoothing correction ``xs - x_post`` of its state;
    the stance and swing leg angles move with theta, and with phi for the leg that is the inner
    one (stance label 1: the stance leg is theta + phi); flags and labels stay the filter's. The
    covariance is the smoothed one of [theta, theta_dot, phi, phi_dot]; a smoothed estimate has
    no innovations of its own.

    Parameters
    ----------
    layout : SmoothingLayout
    filtered : Estimates
        The filter's estimates of c ticks.
    x_post : (c, n) array
        The filter's posterior states of those ticks (its records).
    xs, Ps : (c, n), (c, n, n) arrays
        Smoothed means and covariances.
    """
    records = filtered.records.copy()
    delta = xs - x_post
    names = dict(layout.fields)
    for name, index in layout.fields:
        records[name] = records[name] + delta[:, index]
    d_theta, d_phi = delta[:, names["theta"]], delta[:, names["phi"]]
    inner = records["stance"] == 1
    records["stance_leg_angle"] = records["stance_leg_angle"] + d_theta + np.where(inner, d_phi, 0.0)
    records["swing_leg_angle"] = records["swing_leg_angle"] + d_theta + np.where(inner, 0.0, d_phi)
    cs = layout.covariance_states
    return Estimates(records, np.ascontiguousarray(Ps[:, cs][:, :, cs]))


def smooth_run(estimator: Estimator, frames: np.ndarray, *, spool: bool = False) -> tuple[Estimates, Estimates]:
    """Run ``estimator`` over ``frames`` recording its transitions, then smooth.

    Returns
    -------
    filtered, smoothed : Estimates
        The estimator's own ``run(frames)`` and its fixed-interval RTS smoothing.

    Raises
    ------
    ParameterError
        The estimator keeps no record to smooth (no :meth:`Estimator.smoothing_layout`).
    """
    layout = estimator.smoothing_layout()
    if layout is None:
        raise ParameterError(f"the {estimator.name!r} estimator cannot be smoothed: it records no transitions")
    with TransitionRecorder(layout.n_state, layout.n_block, spool=spool) as recorder:
        estimator.record_transitions(recorder)
        try:
            filtered = estimator.run(frames)
        finally:
            estimator.record_transitions(None)
        records = np.empty(len(frames), dtype=filtered.records.dtype)
        cov = np.empty((len(frames), 4, 4))
        for start, chunk, xs, Ps, _ in recorder.smoothed_chunks():
            stop = start + len(xs)
            part = Estimates(filtered.records[start:stop], None)
            out = smoothed_estimates(layout, part, chunk.x_post, xs, Ps)
            records[start:stop] = out.records
            cov[start:stop] = out.covariance
    return filtered, Estimates(records, cov)
