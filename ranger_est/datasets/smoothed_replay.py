"""The smoothed topic of a replay (``replay LOG --smooth``): fixed-interval RTS over the whole log.

During the forward pass (:func:`ranger_est.datasets.replay.replay`) each smoothed estimator
writes its per-tick records into a :class:`~ranger_est.fusion.smoother.TransitionRecorder`
(spooled to a temporary file chunk by chunk), and :class:`SmoothedTopic` spools beside them the
filtered estimate rows as logged and the truth each tick is scored against. After the last
frame, :meth:`SmoothedTopic.finish` runs the backward pass chunk by chunk from the end of the
log, writes the smoothed rows to a third temporary file at their ticks' offsets, then reads that
file forward once to write ``/ranger/estimate/NAME-smoothed`` (and ``/ranger/error/...`` when
the log has truth) and score it like any estimator. Memory is one chunk of each file; the disk
holds :attr:`SmoothedTopic.bytes_per_tick` per tick until the replay ends (docs/fusion.md).
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from ..errors import ParameterError
from ..fusion.base import ESTIMATE_DTYPE, Estimates
from ..fusion.smoother import DEFAULT_CHUNK_TICKS, TransitionRecorder
from ..fusion.smoothing import smoothed_estimates
from .codec import codec
from .schema import COVARIANCE_FIELDS, ESTIMATE_UNIT_NAMES, INNOVATION_LOG_FIELDS

#: Suffix of a smoothed estimator's topic name: ``/ranger/estimate/ekf-smoothed``.
SMOOTHED_SUFFIX = "-smoothed"

#: Per-tick truth columns spooled for scoring: truth present (1/0), theta, theta_dot, phi,
#: phi_dot, stance and swing leg angles (rad, rad/s), seconds since the log's first frame, and
#: whether the tick counts for NEES (1/0, :func:`.consistency.outside_hold`).
TRUTH_COLUMNS = 9

_UPPER = np.triu_indices(4)


def smoothed_name(name: str) -> str:
    """Topic name of an estimator's smoothed estimates."""
    return name + SMOOTHED_SUFFIX


class SmoothedTopic:
    """One estimator's smoothing during a replay (module docstring).

    Parameters
    ----------
    name : str
        The filtered estimator's name.
    model : Estimator
        The estimator instance the replay steps; it starts recording here.
    chunk_ticks : int
        Ticks per chunk of the backward pass and of every spool.
    directory : path-like, optional
        Where the temporary files go (default: the system's temporary directory).

    Raises
    ------
    ParameterError
        The estimator records nothing to smooth.
    """

    def __init__(self, name: str, model, *, chunk_ticks: int = DEFAULT_CHUNK_TICKS,
                 directory: str | os.PathLike | None = None) -> None:
        layout = model.smoothing_layout()
        if layout is None:
            raise ParameterError(f"--smooth: the {name!r} estimator cannot be smoothed "
                                 "(it records no priors, posteriors and Jacobians; docs/fusion.md)")
        self.name = name
        self.smoothed = smoothed_name(name)
        self.layout = layout
        self.model = model
        self.recorder = TransitionRecorder(layout.n_state, layout.n_block, chunk_ticks=chunk_ticks,
                                           directory=directory)
        self._codec = codec("estimate")
        self._dtype = self._codec.dtype
        self._rows = tempfile.TemporaryFile(prefix="ranger_est-filtered-", dir=directory)
        self._truth = tempfile.TemporaryFile(prefix="ranger_est-truth-", dir=directory)
        self._directory = directory
        self.ticks = 0
        self.prior_not_positive_definite = 0
        model.record_transitions(self.recorder)

    @property
    def bytes_per_tick(self) -> int:
        """Temporary-file bytes a tick takes: the transition records, the filtered row, its truth
        and the smoothed row."""
        return self.recorder.bytes_per_tick + 2 * self._dtype.itemsize + 8 * TRUTH_COLUMNS

    def add(self, rows: list[tuple], truth_columns: np.ndarray) -> None:
        """Spool the logged rows of ticks just stepped (value tuples in the estimate codec's field
        order) and their truth columns, shape (len(rows), :data:`TRUTH_COLUMNS`)."""
        if len(rows) != len(truth_columns):
            raise ValueError(f"{len(rows)} estimate rows but {len(truth_columns)} truth rows")
        np.array(rows, dtype=self._dtype).tofile(self._rows)
        np.ascontiguousarray(truth_columns, dtype=np.float64).tofile(self._truth)
        self.ticks += len(rows)

    def finish(self, writer, estimate_channel: int, error_channel: int | None, score, consistency) -> int:
        """Smooth, write the smoothed topic (and its errors) and add them to ``score``
        (:class:`~ranger_est.datasets.error_score.ErrorScore`) and ``consistency``
        (:class:`~ranger_est.datasets.consistency.ConsistencyScore`: NEES only, a smoothed
        estimate has no innovations). Returns the ticks written."""
        self.model.record_transitions(None)
        recorder = self.recorder
        recorder.close()
        if recorder.ticks != self.ticks:
            raise RuntimeError(f"{self.name}: {recorder.ticks} recorded transitions for {self.ticks} estimates "
                               "(every step must record one)")
        size = self._dtype.itemsize
        with tempfile.TemporaryFile(prefix="ranger_est-smoothed-", dir=self._directory) as out:
            for start, chunk, xs, Ps, failures in recorder.smoothed_chunks():
                self.prior_not_positive_definite += failures
                filtered = self._read(self._rows, self._dtype, start, len(xs))
                out.seek(start * size)
                self._smoothed_rows(filtered, chunk.x_post, xs, Ps).tofile(out)
            self._write_forward(out, writer, estimate_channel, error_channel, score, consistency)
        self.discard()
        return self.ticks

    def _smoothed_rows(self, filtered: np.ndarray, x_post: np.ndarray, xs: np.ndarray,
                       Ps: np.ndarray) -> np.ndarray:
        """Logged rows of the smoothed estimates of a chunk (filtered rows as logged)."""
        records = np.empty(len(filtered), dtype=ESTIMATE_DTYPE)
        for name in ESTIMATE_DTYPE.names:  # the logged names carry units (schema.ESTIMATE_UNIT_NAMES)
            records[name] = filtered[ESTIMATE_UNIT_NAMES.get(name, name)]
        smoothed = smoothed_estimates(self.layout, Estimates(records, None), x_post, xs, Ps)
        rows = filtered.copy()
        for name in ESTIMATE_DTYPE.names:
            rows[ESTIMATE_UNIT_NAMES.get(name, name)] = smoothed.records[name]
        upper = smoothed.covariance[:, _UPPER[0], _UPPER[1]]
        for j, field in enumerate(COVARIANCE_FIELDS):
            rows[field.name] = upper[:, j]
        for field in INNOVATION_LOG_FIELDS:  # a smoothed estimate has no innovations of its own
            rows[field.name] = np.nan
        return rows

    def _write_forward(self, out, writer, estimate_channel, error_channel, score, consistency) -> None:
        step = self.recorder.chunk_ticks
        state = [self._codec.names.index(n) for n in ("theta_rad", "theta_dot_rad_s", "phi_rad", "phi_dot_rad_s")]
        angles = [self._codec.names.index(n) for n in ("stance_leg_angle_rad", "swing_leg_angle_rad")]
        covariance_columns = [self._codec.names.index(f.name) for f in COVARIANCE_FIELDS]
        error_codec = codec("error")
        add = writer.add
        for start in range(0, self.ticks, step):
            c = min(step, self.ticks - start)
            rows = self._read(out, self._dtype, start, c)
            truth = self._read(self._truth, np.float64, start * TRUTH_COLUMNS, c * TRUTH_COLUMNS)
            truth = truth.reshape(c, TRUTH_COLUMNS)
            values = rows.tolist()
            t_ms = rows["t_ms"]
            for t, payload in zip(t_ms.tolist(), self._codec.encode_rows(values), strict=True):
                add(estimate_channel, t, payload)
            if error_channel is None:
                consistency.add_block(rows["gated"])
                continue
            with_truth = truth[:, 0] > 0.5
            as_float = np.array(values, dtype=float)[with_truth]
            covariance = np.empty((len(as_float), 4, 4))
            covariance[:, _UPPER[0], _UPPER[1]] = as_float[:, covariance_columns]
            covariance[:, _UPPER[1], _UPPER[0]] = as_float[:, covariance_columns]
            err = as_float[:, state] - truth[with_truth, 1:5]
            angle_err = as_float[:, angles] - truth[with_truth, 5:7]
            err_rows = [(t,) + tuple(e) for t, e in zip(t_ms[with_truth].tolist(),
                                                         np.hstack([err, angle_err]).tolist(), strict=True)]
            for row, payload in zip(err_rows, error_codec.encode_rows(err_rows), strict=True):
                add(error_channel, row[0], payload)
            score.add_block(err, truth[with_truth, 7])
            counted = truth[with_truth, 8] > 0.5
            consistency.add_block(rows["gated"], None, err[counted], covariance[counted])

    @staticmethod
    def _read(file, dtype, start: int, count: int) -> np.ndarray:
        file.seek(start * np.dtype(dtype).itemsize)
        out = np.fromfile(file, dtype=dtype, count=count)
        if len(out) != count:
            raise RuntimeError(f"smoothing spool: read {len(out)} of {count} rows at {start}")
        return out

    def discard(self) -> None:
        """Stop recording and delete the temporary files."""
        self.model.record_transitions(None)
        self.recorder.discard()
        for f in (self._rows, self._truth):
            f.close()
