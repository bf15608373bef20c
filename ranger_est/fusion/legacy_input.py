"""The legacy estimator's input as its firmware saw it: a frame each loop tick, registers held
between readings, and the firmware-filtered gyros computed from the raw ones when a log lacks
them; one definition, streamed frame by frame (:class:`FirmwareInput`, ``step``) or built for a
whole log at once (:func:`firmware_input`, ``run``), with identical rows (tested).

The firmware runs its estimator once per loop tick on whatever its registers hold (C-2): a
reading stays until the next one replaces it, and the filtered gyro is the firmware's low-pass
(``FirmwareFilterNominal``: 2nd-order Butterworth, 20 Hz at the loop rate, C-2.2.2) of the raw
code held that way. A log of the robot's own loop has a frame per tick and both gyro codes; a
lab DAQ log (``--format ranger-daq``) has a frame only where a reading arrived, tens of
milliseconds apart, and no filtered gyro. The rows rebuild what the firmware saw:

* **the loop grid**: a tick every loop period from the first frame on; each frame at the first
  tick at or after its time (``ceil``), or at the tick after the previous frame's if that one
  is not earlier (two frames never share a tick: a stream must answer at every frame, before
  it can know whether another reading will arrive within the same tick; such a frame is seen
  one tick late). A step longer than :data:`FILL_LIMIT_S` is a gap, not filled: the grid
  resumes one :data:`FILL_LIMIT_S` after the frame before it;
* **registers**: every field holds its last new reading (a finite value whose ``fresh`` bit is
  set, :func:`ranger_est.records.new_readings`; NaN before the first); at a frame's own tick a
  field whose bit is set but whose value is NaN (a reading that should be there and is not)
  is NaN, so the estimator flags it ``input_missing``, as it does on a log with a frame each
  tick; ticks between frames hold every register; ``fresh`` is all set;
* **filtered gyros** (``gyro_*_filtered``) where the log's first reading of that gyro is a raw
  code, not a filtered one (a DAQ log has no filtered gyro at all): the firmware's filter run
  over the held raw code from its first reading on, primed at that reading's steady state, one
  sample a tick (:func:`_filter_codes`, the operation order of scipy's ``lfilter``); logged
  filtered readings of that gyro are then not used.

A log with a frame every tick, every reading new and filtered gyros gives rows equal to its
frames in every field the estimator reads (so the standard datasets' legacy results are those
of the paper's firmware, bit for bit). The estimator runs on the rows and reports, at each
input frame, its own tick's estimate stamped with the frame's time.

The option ``rest`` (off by default, C-4) removes the gyro offsets found at rest (:mod:`.rest`)
from the rows' gyro codes, as the rows are made (:meth:`FirmwareInput.zero_rest`).
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import kernel
from ..records import ALL_FRESH, FRAME_DTYPE, FRESH_BITS, FRESH_FIELDS, empty_frames, new_readings
from ..sensors.filters import DigitalFilter
from ..sensors.parameters import NominalConstants
from .frontend import C_GYRO_1, N_MEASUREMENTS, FrontEnd
from .rest import N_REST, RestDetection, rest_offset, rest_reset, rest_update

#: Longest step between two frames filled tick by tick, s: a longer one is a gap in the log (the
#: grid resumes at the next frame), not a slow channel (assumption: 1 s, five times the 2015
#: DAQ's 185 ms channel period; also keeps the grid's size proportional to the log's).
FILL_LIMIT_S = 1.0

#: Gyro code fields and their firmware-filtered counterparts.
GYRO_FIELDS = (("gyro_outer_adc", "gyro_outer_filtered"), ("gyro_inner_adc", "gyro_inner_filtered"))

_N_FIELDS = len(FRESH_FIELDS)
_BITS = np.array([FRESH_BITS[name] for name in FRESH_FIELDS], dtype=np.int64)
# The reading fields are consecutive float64 in FRAME_DTYPE (no padding): a frame's readings are
# a float view of its bytes (the streaming path reads them without 23 field look-ups).
_FIRST = FRAME_DTYPE.fields[FRESH_FIELDS[0]][1]
assert all(FRAME_DTYPE.fields[name] == (np.dtype("f8"), _FIRST + 8 * i) for i, name in enumerate(FRESH_FIELDS))
_UNDECIDED, _LOGGED, _COMPUTED = 0, 1, 2


@kernel
def _filter_codes(codes, b, a, zi_unit, z, primed, out):  # pragma: no cover
    """The firmware filter over held codes (NaN before the first reading), one sample at a time,
    continuing state ``z`` (``primed[0]``: 1 once set at the first reading's steady state).

    Transposed direct form II in the operation order of scipy's ``lfilter``:
    ``y = z0 + b0 x;  z_i = z_{i+1} + x b_{i+1} - y a_{i+1};  z_last = x b_n - y a_n``.
    """
    n = z.shape[0]
    for k in range(codes.shape[0]):
        x = codes[k]
        if math.isnan(x):
            out[k] = math.nan
            continue
        if primed[0] == 0:
            for i in range(n):
                z[i] = zi_unit[i] * x
            primed[0] = 1
        y = z[0] + b[0] * x
        for i in range(n - 1):
            z[i] = z[i + 1] + x * b[i + 1] - y * a[i + 1]
        z[n - 1] = x * b[n] - y * a[n]
        out[k] = y


@kernel
def _rest_offsets(Z, rc, R, last, offsets):  # pragma: no cover
    """The rest detector over measurement rows ``Z``; ``offsets`` (n, 2) gets the latest rest
    offsets (outer, inner, rad/s; NaN before the first rest), carried forward in ``last`` (2,)."""
    for k in range(Z.shape[0]):
        if rest_update(R, rc, Z[k]):
            o = rest_offset(R, 0)
            i = rest_offset(R, 1)
            if not math.isnan(o):
                last[0] = o
            if not math.isnan(i):
                last[1] = i
        offsets[k, 0] = last[0]
        offsets[k, 1] = last[1]


class FirmwareInput:
    """The legacy estimator's input rows, made frame by frame (module docstring).

    Parameters
    ----------
    nominal : NominalConstants
        Loop rate, firmware filter and gyro transduction.
    rest : RestDetection or None
        Settings of the option ``rest`` (None: off).
    """

    def __init__(self, nominal: NominalConstants, rest: RestDetection | None = None) -> None:
        self.nominal = nominal
        self.tick_ms = 1000.0 / nominal.loop_rate_hz
        self.limit = max(1, int(round(FILL_LIMIT_S * 1000.0 / self.tick_ms)))
        f = nominal.filters
        design = DigitalFilter.butterworth(f.order, f.gyro_cutoff_hz, nominal.loop_rate_hz)
        self._b, self._a = np.array(design.b), np.array(design.a)
        self._zi = np.array(design.zi_unit)
        self.rest = rest
        self._rc = rest.pack() if rest is not None else None
        self._front = FrontEnd(nominal)
        self._code_rad_s = self._front.constants[C_GYRO_1]
        self._raw_col = [FRESH_FIELDS.index(raw) for raw, _ in GYRO_FIELDS]
        self._filt_col = [FRESH_FIELDS.index(filtered) for _, filtered in GYRO_FIELDS]
        self._frame = np.zeros(1, dtype=FRAME_DTYPE)
        self._readings = self._frame.view(np.uint8)[_FIRST:_FIRST + 8 * _N_FIELDS].view(np.float64)
        self._t_ms = self._frame["t_ms"]
        self._fresh = self._frame["fresh"]
        self.reset()

    def reset(self) -> None:
        """No frame seen."""
        self._count = 0
        self._t_first = 0
        self._t_prev = 0
        self._r_prev = 0
        self._base = 0
        self._index = -1
        self._registers = np.full(_N_FIELDS, np.nan)
        self._source = [_UNDECIDED, _UNDECIDED]
        self._z = np.zeros((2, len(self._b) - 1))
        self._primed = np.zeros((2, 1), dtype=np.int64)
        self._front.reset()
        self._R = np.zeros(N_REST)
        rest_reset(self._R)
        self._last_rest = np.full(2, np.nan)

    def tick_of(self, t_ms: int) -> int:
        """The grid tick of the next frame, at ``t_ms`` (advances the tick bookkeeping)."""
        if self._count == 0:
            self._t_first = t_ms
            r = 0
        else:
            r = int(math.ceil((t_ms - self._t_first) / self.tick_ms - 1e-9))
            step = r - self._r_prev
            if step > self.limit:
                self._base -= step - self.limit
        self._r_prev = r
        return max(self._index + 1, self._base + r)

    def rows(self, frame: np.void) -> np.ndarray:
        """The rows of the ticks since the previous frame, this frame's own tick last:
        (k,) array of FRAME_DTYPE, k >= 1, valid until the next call (copy it to keep it)."""
        self._frame[0] = frame
        t_ms = int(self._t_ms[0])
        fresh = int(self._fresh[0])
        index = self.tick_of(t_ms)
        n = index - self._index
        values = self._readings
        finite = np.isfinite(values)
        new = finite if fresh == ALL_FRESH else finite & ((fresh & _BITS) != 0)
        if _UNDECIDED in self._source:
            for g in range(2):
                if self._source[g] == _UNDECIDED:
                    if new[self._filt_col[g]]:
                        self._source[g] = _LOGGED
                    elif new[self._raw_col[g]]:
                        self._source[g] = _COMPUTED
        if n == 1 and fresh == ALL_FRESH and self._rc is None and _COMPUTED not in self._source:
            # A frame on the next tick with every reading new: its row is the frame itself (a
            # NaN reading flagged new stays NaN), as the general path below would make it.
            np.copyto(self._registers, values, where=new)
            self._count += 1
            self._index = index
            self._t_prev = t_ms
            return self._frame
        bit = (fresh & _BITS) != 0
        held = np.tile(self._registers, (n, 1))
        self._registers[new] = values[new]
        held[-1] = self._registers
        shown = held.copy()
        shown[-1, bit & np.isnan(values)] = np.nan  # a reading that should be there and is not
        grid = empty_frames(n)
        grid["t_ms"][:-1] = self._t_prev + np.rint(np.arange(1, n) * self.tick_ms).astype(np.int64)
        grid["t_ms"][-1] = t_ms
        for c, name in enumerate(FRESH_FIELDS):
            grid[name] = shown[:, c]
        for g in range(2):
            if self._source[g] == _COMPUTED:
                out = np.empty(n)
                _filter_codes(np.ascontiguousarray(held[:, self._raw_col[g]]), self._b, self._a, self._zi,
                              self._z[g], self._primed[g], out)
                grid[GYRO_FIELDS[g][1]] = out
        grid["fresh"] = ALL_FRESH
        self._count += 1
        self._index = index
        self._t_prev = t_ms
        if self._rc is not None:
            grid = self.zero_rest(grid)
        return grid

    def zero_rest(self, rows: np.ndarray) -> np.ndarray:
        """Rows with the latest rest offset removed from the gyro codes (raw and filtered).

        The rest detector of :mod:`.rest` runs on the rows (in SI units through the front-end,
        continuing its counter unwrapping); from the end of each rest on, the gyro codes lose
        the offset that rest measured, converted to codes by the nominal transduction, so the
        paper's integration (unchanged) no longer integrates it. Not the paper's behaviour
        (C-4), hence an option.
        """
        z = np.empty((len(rows), N_MEASUREMENTS))
        self._front.convert_more(rows, z)
        offsets = np.empty((len(rows), 2))
        _rest_offsets(z, self._rc, self._R, self._last_rest, offsets)
        for column, (raw, filtered) in enumerate(GYRO_FIELDS):
            shift = np.nan_to_num(offsets[:, column] / self._code_rad_s)
            rows[raw] = rows[raw] - shift
            rows[filtered] = rows[filtered] - shift
        return rows


def firmware_input(frames: np.ndarray, nominal: NominalConstants,
                   rest: RestDetection | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The rows of a whole log at once: equal to :meth:`FirmwareInput.rows` over its frames.

    Parameters
    ----------
    frames : (n,) array of FRAME_DTYPE, time order
    nominal : NominalConstants
        Loop rate, firmware filter and gyro transduction.
    rest : RestDetection or None
        The option ``rest`` (None: off).

    Returns
    -------
    grid : (m,) array of FRAME_DTYPE
        One row per loop tick from the first frame to the last (module docstring).
    index : (n,) int array
        The grid tick of each input frame (strictly increasing).
    """
    feed = FirmwareInput(nominal, rest)
    n = len(frames)
    if n == 0:
        return empty_frames(0), np.zeros(0, dtype=np.int64)
    t = frames["t_ms"].astype(np.int64)
    # Tick of each frame (FirmwareInput.tick_of): ceil onto the grid, gaps shortened to the fill
    # limit, and never the tick of the frame before: index_j = max(index_{j-1} + 1, natural_j),
    # i.e. index_j - j = running max of natural_j - j.
    r = np.ceil((t - t[0]) / feed.tick_ms - 1e-9).astype(np.int64)
    r[0] = 0
    excess = np.clip(np.diff(r) - feed.limit, 0, None)
    natural = r - np.r_[0, np.cumsum(excess)]
    j = np.arange(n)
    index = j + np.maximum.accumulate(natural - j)
    m = int(index[-1]) + 1
    grid = empty_frames(m)
    owner = np.full(m, -1, dtype=np.int64)
    owner[index] = j
    base = np.maximum.accumulate(owner)
    grid["t_ms"] = t[base] + np.rint((np.arange(m) - index[base]) * feed.tick_ms).astype(np.int64)
    grid["t_ms"][index] = t
    held_columns = {}  # registers before the NaN of an absent reading: the filter's input
    for name in FRESH_FIELDS:
        new = new_readings(frames, name)
        source = np.full(m, -1, dtype=np.int64)
        source[index[new]] = np.flatnonzero(new)
        source = np.maximum.accumulate(source)
        column = np.full(m, np.nan)
        have = source >= 0
        column[have] = np.asarray(frames[name], dtype=float)[source[have]]
        held_columns[name] = column.copy()
        bit = (frames["fresh"].astype(np.int64) & FRESH_BITS[name]) != 0
        absent = bit & np.isnan(np.asarray(frames[name], dtype=float))
        column[index[absent]] = np.nan
        grid[name] = column
    for raw, filtered in GYRO_FIELDS:
        first_raw = np.flatnonzero(new_readings(frames, raw))
        first_filtered = np.flatnonzero(new_readings(frames, filtered))
        if first_raw.size and (not first_filtered.size or first_raw[0] < first_filtered[0]):
            out = np.empty(m)
            _filter_codes(held_columns[raw], feed._b, feed._a, feed._zi, np.zeros(len(feed._b) - 1),
                          np.zeros(1, dtype=np.int64), out)
            grid[filtered] = out
    grid["fresh"] = ALL_FRESH
    if rest is not None:
        grid = feed.zero_rest(grid)
    return grid, index


def at_input_ticks(estimates: np.ndarray, index: np.ndarray, t_ms: np.ndarray) -> np.ndarray:
    """Grid estimates at the input frames' ticks, stamped with the input frames' times."""
    out = estimates[index].copy()
    out["t_ms"] = t_ms
    return out

