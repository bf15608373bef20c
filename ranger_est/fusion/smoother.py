"""Fixed-interval Rauch-Tung-Striebel smoothing over a filter's stored per-tick records.

A filter that can be smoothed records, at every tick k (:class:`TransitionRecords`; the contract
is in ``docs/extending.md``):

* ``link[k]``: True when the prior of tick k is the transition of tick k-1's posterior (False at
  the first tick, at a re-initialization and on every tick of a hold: tick k starts a new
  smoothing interval);
* ``x_prior[k]``, ``P_prior[k]``: the prior (predicted) mean and covariance, shapes (n,), (n, n);
* ``x_post[k]``, ``P_post[k]``: the posterior after the tick's measurement update;
* ``F[k]``: the Jacobian of the transition from tick k-1 to tick k, its leading (m, m) block; the
  rest of the n x n Jacobian is the identity (an EKF whose constants are random walks has
  ``m < n``; a general filter records ``m = n``).

The backward pass (Rauch, Tung and Striebel 1965; Sarkka, *Bayesian Filtering and Smoothing*,
Eqs. 8.6 and 9.1 for the extended form) runs from the last tick of each interval to its first:

    C_k   = P_post[k] F[k+1]^T P_prior[k+1]^-1
    xs_k  = x_post[k] + C_k (xs_{k+1} - x_prior[k+1])
    Ps_k  = P_post[k] + C_k (Ps_{k+1} - P_prior[k+1]) C_k^T

with ``xs = x_post``, ``Ps = P_post`` at an interval's last tick. For a linear model it equals
filterpy's ``KalmanFilter.rts_smoother`` (tested); for an EKF the stored nonlinear prediction
``x_prior`` stands where a linear filter has ``F x_post``. ``P_prior^-1`` is applied through its
Cholesky factor; a prior that is not positive definite ends the interval there (counted).

Memory is flat in the log length: :class:`TransitionRecorder` keeps one chunk of records in
memory and spools full chunks to a temporary file (rows packed: covariances as their upper
triangles, 8 bytes a value); :meth:`TransitionRecorder.smoothed_chunks` reads them back from the
end, one chunk at a time, carrying the smoothed state across chunk boundaries.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..errors import ParameterError
from ..jit import kernel

#: Records kept in memory before a chunk is spooled (4096 ticks: 13.1 MB for the EKF's 13 states
#: and 6 x 6 transition block).
DEFAULT_CHUNK_TICKS = 4096


class TransitionRecords(NamedTuple):
    """Per-tick filter records (module docstring), time-major; a chunk or a whole run.

    Attributes
    ----------
    link : (c,) bool
    x_prior, x_post : (c, n) float
    P_prior, P_post : (c, n, n) float
    F : (c, m, m) float
    """

    link: np.ndarray
    x_prior: np.ndarray
    P_prior: np.ndarray
    x_post: np.ndarray
    P_post: np.ndarray
    F: np.ndarray


def empty_records(ticks: int, n_state: int, n_block: int) -> TransitionRecords:
    """Uninitialized records for ``ticks`` ticks of an ``n_state`` filter with an
    ``n_block`` x ``n_block`` transition block."""
    return TransitionRecords(
        np.zeros(ticks, dtype=np.bool_),
        np.empty((ticks, n_state)),
        np.empty((ticks, n_state, n_state)),
        np.empty((ticks, n_state)),
        np.empty((ticks, n_state, n_state)),
        np.empty((ticks, n_block, n_block)),
    )


@dataclass(frozen=True)
class SmoothingLayout:
    """How a smoothable estimator's state maps to its estimate record.

    Attributes
    ----------
    n_state : int
        Length n of the recorded state.
    n_block : int
        Size m of the recorded transition block (``m <= n``; identity beyond it).
    fields : tuple of (str, int)
        Estimate fields that are a state component plus a constant of the tick (the EKF's gyro
        biases: the calibration offset plus the residual bias state), by state index. The
        smoothed record is the filtered one with each such field moved by ``xs - x_post``; the
        stance and swing leg angles move with theta (and phi, for the leg that is not the outer
        one). The four covariance states ``theta, theta_dot, phi, phi_dot`` must be among them.
    """

    n_state: int
    n_block: int
    fields: tuple[tuple[str, int], ...]

    def __post_init__(self) -> None:
        if not 1 <= self.n_block <= self.n_state:
            raise ParameterError(f"SmoothingLayout: need 1 <= n_block <= n_state, got {self.n_block}, {self.n_state}")
        names = dict(self.fields)
        missing = [s for s in ("theta", "theta_dot", "phi", "phi_dot") if s not in names]
        if missing:
            raise ParameterError(f"SmoothingLayout.fields lacks the state(s) {', '.join(missing)}")
        bad = [f"{n}={i}" for n, i in self.fields if not 0 <= i < self.n_state]
        if bad:
            raise ParameterError(f"SmoothingLayout.fields: state index out of range: {', '.join(bad)}")

    @property
    def covariance_states(self) -> list[int]:
        """State indices of [theta, theta_dot, phi, phi_dot] (the estimate's 4 x 4 covariance)."""
        names = dict(self.fields)
        return [names[s] for s in ("theta", "theta_dot", "phi", "phi_dot")]


# --------------------------------------------------------------------------------- backward pass
@kernel
def rts_backward(link, x_prior, P_prior, x_post, P_post, F, carry_valid, carry_link, carry_x_prior,
                 carry_P_prior, carry_F, carry_xs, carry_Ps, xs, Ps):
    """The RTS backward pass over one chunk of records, from its last row to its first.

    ``carry_*`` describe the tick after the chunk's last row (the first row of the next chunk,
    already smoothed): its link, prior, transition block and smoothed mean and covariance;
    ``carry_valid`` is False at the end of the run. On return they describe the chunk's first
    row, ready for the chunk before it. Smoothed means and covariances go to ``xs`` (c, n) and
    ``Ps`` (c, n, n). Returns the number of ticks at which ``P_prior`` was not positive definite
    (each ends its interval).

    Every inner loop runs along a row (row-major arrays): ``C`` is solved row by row from
    ``C L L^T = P_post F^T`` with the Cholesky factor ``L`` and its transpose.
    """
    c, n = x_post.shape
    m = F.shape[1]
    L = np.zeros((n, n))
    Lt = np.zeros((n, n))
    C = np.empty((n, n))
    D = np.empty((n, n))
    E = np.empty((n, n))
    a = np.empty(n)
    u = np.empty(n)
    dx = np.empty(n)
    failures = 0
    valid = carry_valid[0]
    for k in range(c - 1, -1, -1):
        smoothed = False
        if valid and carry_link[0]:
            # Cholesky of the successor's prior, lower triangle (fails: the interval ends here).
            ok = True
            for i in range(n):
                for j in range(i + 1):
                    s = carry_P_prior[i, j]
                    for q in range(j):
                        s -= L[i, q] * L[j, q]
                    if i == j:
                        if not s > 0.0:
                            ok = False
                            break
                        L[i, i] = math.sqrt(s)
                    else:
                        L[i, j] = s / L[j, j]
                    Lt[j, i] = L[i, j]
                if not ok:
                    break
            if not ok:
                failures += 1
            else:
                for i in range(n):
                    # Row i of A = P_post F^T (F: the block, identity beyond it).
                    for j in range(m):
                        s = 0.0
                        for q in range(m):
                            s += P_post[k, i, q] * carry_F[j, q]
                        a[j] = s
                    for j in range(m, n):
                        a[j] = P_post[k, i, j]
                    # Row i of C: u L^T = a (forward), then C_i L = u (backward).
                    for j in range(n):
                        s = a[j]
                        for q in range(j):
                            s -= L[j, q] * u[q]
                        u[j] = s / L[j, j]
                    for j in range(n - 1, -1, -1):
                        s = u[j]
                        for q in range(j + 1, n):
                            s -= Lt[j, q] * C[i, q]
                        C[i, j] = s / L[j, j]
                for i in range(n):
                    dx[i] = carry_xs[i] - carry_x_prior[i]
                    for j in range(n):
                        D[i, j] = carry_Ps[i, j] - carry_P_prior[i, j]
                for i in range(n):
                    s = x_post[k, i]
                    for q in range(n):
                        s += C[i, q] * dx[q]
                    xs[k, i] = s
                # E = C D, then Ps = P_post + E C^T (lower triangle, mirrored).
                for i in range(n):
                    for j in range(n):
                        E[i, j] = 0.0
                    for q in range(n):
                        ciq = C[i, q]
                        for j in range(n):
                            E[i, j] += ciq * D[q, j]
                for i in range(n):
                    for j in range(i + 1):
                        s = P_post[k, i, j]
                        for q in range(n):
                            s += E[i, q] * C[j, q]
                        Ps[k, i, j] = s
                        Ps[k, j, i] = s
                smoothed = True
        if not smoothed:
            for i in range(n):
                xs[k, i] = x_post[k, i]
                for j in range(n):
                    Ps[k, i, j] = P_post[k, i, j]
        # This row becomes the successor of the row before it.
        valid = True
        carry_link[0] = link[k]
        for i in range(n):
            carry_x_prior[i] = x_prior[k, i]
            carry_xs[i] = xs[k, i]
            for j in range(n):
                carry_P_prior[i, j] = P_prior[k, i, j]
                carry_Ps[i, j] = Ps[k, i, j]
        for i in range(m):
            for j in range(m):
                carry_F[i, j] = F[k, i, j]
    carry_valid[0] = valid
    return failures


@kernel
def pack_rows(link, x_prior, P_prior, x_post, P_post, F, count, rows):
    """The first ``count`` records as packed rows (:class:`TransitionRecorder`)."""
    n = x_post.shape[1]
    m = F.shape[1]
    for k in range(count):
        o = 0
        rows[k, o] = 1.0 if link[k] else 0.0
        o += 1
        for P, x in ((P_prior, x_prior), (P_post, x_post)):
            for i in range(n):
                rows[k, o] = x[k, i]
                o += 1
            for i in range(n):
                for j in range(i, n):
                    rows[k, o] = P[k, i, j]
                    o += 1
        for i in range(m):
            for j in range(m):
                rows[k, o] = F[k, i, j]
                o += 1


@kernel
def unpack_rows(rows, link, x_prior, P_prior, x_post, P_post, F):
    """Records from packed rows (:func:`pack_rows`); the covariances mirrored from their upper
    triangles."""
    n = x_post.shape[1]
    m = F.shape[1]
    for k in range(rows.shape[0]):
        o = 0
        link[k] = rows[k, o] > 0.5
        o += 1
        for P, x in ((P_prior, x_prior), (P_post, x_post)):
            for i in range(n):
                x[k, i] = rows[k, o]
                o += 1
            for i in range(n):
                for j in range(i, n):
                    P[k, i, j] = rows[k, o]
                    P[k, j, i] = rows[k, o]
                    o += 1
        for i in range(m):
            for j in range(m):
                F[k, i, j] = rows[k, o]
                o += 1


class _Carry:
    """The successor of a chunk's last row (:func:`rts_backward`)."""

    def __init__(self, n: int, m: int) -> None:
        self.valid = np.zeros(1, dtype=np.bool_)
        self.link = np.zeros(1, dtype=np.bool_)
        self.x_prior = np.zeros(n)
        self.P_prior = np.zeros((n, n))
        self.F = np.zeros((m, m))
        self.xs = np.zeros(n)
        self.Ps = np.zeros((n, n))

    def run(self, records: TransitionRecords, xs: np.ndarray, Ps: np.ndarray) -> int:
        return int(rts_backward(*records, self.valid, self.link, self.x_prior, self.P_prior, self.F,
                                self.xs, self.Ps, xs, Ps))


@dataclass(frozen=True)
class Smoothed:
    """Smoothed means and covariances of a whole run held in memory.

    Attributes
    ----------
    x : (ticks, n) array
    P : (ticks, n, n) array
    prior_not_positive_definite : int
        Ticks whose successor's prior could not be factored (each ended its interval).
    """

    x: np.ndarray
    P: np.ndarray
    prior_not_positive_definite: int


def smooth(records: TransitionRecords) -> Smoothed:
    """RTS-smooth records held in memory (module docstring); every interval separately."""
    n = records.x_post.shape[1]
    m = records.F.shape[1]
    xs = np.empty_like(records.x_post)
    Ps = np.empty_like(records.P_post)
    failures = _Carry(n, m).run(records, xs, Ps)
    return Smoothed(xs, Ps, failures)


# ------------------------------------------------------------------------------ chunked storage
class TransitionRecorder:
    """Per-tick records written by an estimator, kept one chunk in memory and spooled to disk.

    The estimator writes row :attr:`count` of :attr:`chunk` (its compiled kernel takes the
    arrays) and calls :meth:`advance`; full chunks are packed into a temporary file (rows of
    ``1 + 2 n + n (n + 1) + m^2`` float64: link, x_prior, the upper triangle of P_prior, x_post,
    that of P_post, the F block), so memory does not grow with the log. With ``spool=False``
    the packed chunks are kept in memory instead (short runs, tests).

    Parameters
    ----------
    n_state, n_block : int
        The filter's state length n and transition block m.
    chunk_ticks : int
        Rows per chunk.
    spool : bool
        Spool full chunks to a temporary file (default) or keep them in memory.
    directory : path-like, optional
        Where the temporary file goes (default: the system's temporary directory).
    """

    def __init__(self, n_state: int, n_block: int, *, chunk_ticks: int = DEFAULT_CHUNK_TICKS,
                 spool: bool = True, directory: str | os.PathLike | None = None) -> None:
        if not 1 <= n_block <= n_state:
            raise ParameterError(f"TransitionRecorder: need 1 <= n_block <= n_state, got {n_block}, {n_state}")
        if chunk_ticks < 1:
            raise ParameterError(f"TransitionRecorder: chunk_ticks must be positive, got {chunk_ticks}")
        self.n, self.m = n_state, n_block
        self.chunk_ticks = chunk_ticks
        self.chunk = empty_records(chunk_ticks, n_state, n_block)
        self.count = 0
        self.ticks = 0
        self.row_width = 1 + 2 * n_state + n_state * (n_state + 1) + n_block * n_block
        self._packed: list[np.ndarray] = []
        self._file = tempfile.TemporaryFile(prefix="ranger_est-rts-", dir=directory) if spool else None
        self._closed = False

    @property
    def bytes_per_tick(self) -> int:
        """Bytes a spooled tick takes."""
        return 8 * self.row_width

    def advance(self, rows: int = 1) -> None:
        """``rows`` more rows of :attr:`chunk` are filled; a full chunk is spooled."""
        self.count += rows
        if self.count > self.chunk_ticks:
            raise ParameterError(f"TransitionRecorder: {self.count} rows in a chunk of {self.chunk_ticks}")
        if self.count == self.chunk_ticks:
            self._spool()

    def _spool(self) -> None:
        if self.count == 0:
            return
        c = self.count
        rows = np.empty((c, self.row_width))
        pack_rows(*self.chunk, c, rows)
        if self._file is None:
            self._packed.append(rows)
        else:
            rows.tofile(self._file)
        self.ticks += c
        self.count = 0

    def close(self) -> None:
        """Spool the partly filled chunk; no more rows may be written."""
        if not self._closed:
            self._spool()
            self._closed = True

    def _read_rows(self, start: int, stop: int) -> np.ndarray:
        if self._file is None:
            # In memory: chunks were packed at multiples of chunk_ticks.
            c = start // self.chunk_ticks
            return self._packed[c][: stop - start]
        self._file.seek(8 * self.row_width * start)
        rows = np.fromfile(self._file, dtype=np.float64, count=(stop - start) * self.row_width)
        return rows.reshape(stop - start, self.row_width)

    def _unpack(self, rows: np.ndarray) -> TransitionRecords:
        out = empty_records(len(rows), self.n, self.m)
        unpack_rows(np.ascontiguousarray(rows), *out)
        return out

    def records(self, start: int, stop: int) -> TransitionRecords:
        """Rows ``start:stop`` of one chunk (``start`` a multiple of :attr:`chunk_ticks`)."""
        return self._unpack(self._read_rows(start, stop))

    def smoothed_chunks(self) -> Iterator[tuple[int, TransitionRecords, np.ndarray, np.ndarray, int]]:
        """The backward pass, chunk by chunk from the end.

        Yields
        ------
        start : int
            Index of the chunk's first tick.
        records : TransitionRecords
            The chunk's filter records.
        xs, Ps : (c, n), (c, n, n) arrays
            Smoothed means and covariances of its ticks.
        failures : int
            Ticks of the chunk whose successor's prior was not positive definite.
        """
        self.close()
        carry = _Carry(self.n, self.m)
        last = (self.ticks - 1) // self.chunk_ticks if self.ticks else -1
        for c in range(last, -1, -1):
            start = c * self.chunk_ticks
            stop = min(start + self.chunk_ticks, self.ticks)
            records = self.records(start, stop)
            xs = np.empty((stop - start, self.n))
            Ps = np.empty((stop - start, self.n, self.n))
            failures = carry.run(records, xs, Ps)
            yield start, records, xs, Ps, failures

    def discard(self) -> None:
        """Delete the temporary file (also on garbage collection)."""
        self._closed = True
        self._packed = []
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TransitionRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.discard()
