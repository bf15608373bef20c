"""The legacy estimator's input as its firmware saw it: a frame each loop tick, registers held
between readings, and the firmware-filtered gyros computed from the raw ones when a log lacks
them.

The firmware runs its estimator once per loop tick on whatever its registers hold (C-2): a
reading stays until the next one replaces it, and the filtered gyro is the firmware's low-pass
(``FirmwareFilterNominal``: 2nd-order Butterworth, 20 Hz at the loop rate, C-2.2.2) of the raw
code held that way. A log of the robot's own loop has a frame per tick and both gyro codes; a
lab DAQ log (``--format ranger-daq``) has a frame only where a reading arrived, tens of
milliseconds apart, and no filtered gyro. For such a log :func:`firmware_input` rebuilds what
the firmware saw:

* the loop grid: a tick every loop period from the first frame on, each frame at the first
  tick at or after its time, when the loop would read it (two frames in one tick: the later
  reading of a field wins); a step longer than :data:`FILL_LIMIT_S` is a gap, not filled;
* every field held from its last reading (NaN before the first; a reading is a finite value
  whose ``fresh`` bit is set, :func:`ranger_est.records.new_readings`);
* ``gyro_*_filtered``, where the log has none at all but has the raw code: the firmware's filter
  run over the held raw code from its first reading on, primed at that reading's steady state
  (:meth:`ranger_est.sensors.filters.DigitalFilter.apply`).

The legacy estimator runs on the grid and reports at the input frames' ticks, with their times.
A log with a frame every tick and filtered gyros is passed through unchanged (so the standard
datasets' legacy results are those of the paper's firmware, bit for bit).

:func:`rest_zeroed` is the legacy estimator's option ``rest`` (off by default, C-4): the gyro
offsets found at rest (:mod:`.rest`) removed from its input.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import kernel
from ..records import ALL_FRESH, FRESH_FIELDS, empty_frames, new_readings
from ..sensors.filters import DigitalFilter
from ..sensors.parameters import NominalConstants
from .frontend import C_GYRO_1, FrontEnd
from .rest import N_REST, RestDetection, rest_offset, rest_reset, rest_update

#: Longest step between two frames filled tick by tick, s: a longer one is a gap in the log (the
#: grid resumes at the next frame), not a slow channel (assumption: 1 s, five times the 2015
#: DAQ's 185 ms channel period; also keeps the grid's size proportional to the log's).
FILL_LIMIT_S = 1.0

#: Gyro code fields and their firmware-filtered counterparts.
GYRO_FIELDS = (("gyro_outer_adc", "gyro_outer_filtered"), ("gyro_inner_adc", "gyro_inner_filtered"))


def needs_firmware_input(frames: np.ndarray, nominal: NominalConstants) -> bool:
    """Whether a frame array lacks what the firmware saw: a step longer than 1.5 loop ticks, or a
    filtered gyro absent from the whole log where its raw code is present."""
    if len(frames) == 0:
        return False
    tick_ms = 1000.0 / nominal.loop_rate_hz
    if len(frames) > 1 and float(np.max(np.diff(frames["t_ms"]))) > 1.5 * tick_ms:
        return True
    return any(_filter_wanted(frames, raw, filtered) for raw, filtered in GYRO_FIELDS)


def _filter_wanted(frames, raw, filtered) -> bool:
    return not np.isfinite(frames[filtered]).any() and np.isfinite(frames[raw]).any()


def firmware_input(frames: np.ndarray, nominal: NominalConstants) -> tuple[np.ndarray, np.ndarray]:
    """The loop-grid frames the firmware saw and the grid tick of each input frame.

    Parameters
    ----------
    frames : (n,) array of FRAME_DTYPE, time order
    nominal : NominalConstants
        Loop rate and firmware filter.

    Returns
    -------
    grid : (m,) array of FRAME_DTYPE
        One frame per loop tick from the first frame to the last (module docstring); every
        reading marked new (``fresh`` all set: a register holds what it holds).
    index : (n,) int array
        The grid tick of each input frame.
    """
    tick_ms = 1000.0 / nominal.loop_rate_hz
    t = frames["t_ms"].astype(np.int64)
    if len(t) == 0:
        return empty_frames(0), np.zeros(0, dtype=np.int64)
    # A reading is seen at the first tick at or after its time (1e-9: a time on the grid).
    steps = np.diff(np.ceil((t - t[0]) / tick_ms - 1e-9)).astype(np.int64)
    limit = max(1, int(round(FILL_LIMIT_S * 1000.0 / tick_ms)))
    steps = np.clip(steps, 0, limit)
    index = np.r_[0, np.cumsum(steps)].astype(np.int64)
    m = int(index[-1]) + 1
    grid = empty_frames(m)
    first_frame = np.full(m, -1, dtype=np.int64)
    first_frame[index[::-1]] = np.arange(len(t))[::-1]
    base = np.maximum.accumulate(first_frame)
    grid["t_ms"] = t[base] + np.rint((np.arange(m) - index[base]) * tick_ms).astype(np.int64)
    grid["fresh"] = ALL_FRESH
    wanted = [(raw, filtered) for raw, filtered in GYRO_FIELDS if _filter_wanted(frames, raw, filtered)]
    for name in FRESH_FIELDS:
        new = new_readings(frames, name)
        ticks, values = index[new], frames[name][new]
        if ticks.size == 0:
            continue
        # The last reading in each tick, then held until the next tick with a reading.
        last = np.r_[ticks[1:] != ticks[:-1], True]
        ticks, values = ticks[last], values[last]
        source = np.full(m, -1, dtype=np.int64)
        source[ticks] = np.arange(ticks.size)
        source = np.maximum.accumulate(source)
        held = source >= 0
        grid[name][held] = values[source[held]]
    f = nominal.filters
    design = DigitalFilter.butterworth(f.order, f.gyro_cutoff_hz, nominal.loop_rate_hz)
    for raw, filtered in wanted:
        codes = grid[raw]
        first = int(np.argmax(np.isfinite(codes)))
        grid[filtered][first:] = design.apply(codes[first:])
    return grid, index


def at_input_ticks(estimates: np.ndarray, index: np.ndarray, t_ms: np.ndarray) -> np.ndarray:
    """Grid estimates at the input frames' ticks, stamped with the input frames' times."""
    out = estimates[index].copy()
    out["t_ms"] = t_ms
    return out




@kernel
def _rest_offsets(Z, rc, R, offsets):
    """The rest detector over measurement rows ``Z``; ``offsets`` (n, 2) gets the latest rest
    offsets (outer, inner, rad/s; NaN before the first rest), carried forward."""
    last_o = math.nan
    last_i = math.nan
    for k in range(Z.shape[0]):
        if rest_update(R, rc, Z[k]):
            o = rest_offset(R, 0)
            i = rest_offset(R, 1)
            if not math.isnan(o):
                last_o = o
            if not math.isnan(i):
                last_i = i
        offsets[k, 0] = last_o
        offsets[k, 1] = last_i


def rest_zeroed(frames: np.ndarray, nominal: NominalConstants, settings: RestDetection) -> np.ndarray:
    """The legacy option ``rest``: gyro codes with the latest rest offset removed.

    The rest detector of :mod:`.rest` runs on the frames (loop grid, in SI units through the
    front-end); from the end of each rest on, the gyro codes (raw and filtered) lose the offset
    that rest measured, converted to codes by the nominal transduction, so the paper's
    integration (unchanged) no longer integrates it. Not the paper's behaviour (C-4), hence
    off by default. Returns a copy.
    """
    z = FrontEnd(nominal).convert(frames)
    R = np.zeros(N_REST)
    rest_reset(R)
    offsets = np.empty((len(frames), 2))
    _rest_offsets(z, settings.pack(), R, offsets)
    rad_s_per_code = FrontEnd(nominal).constants[C_GYRO_1]
    out = frames.copy()
    for column, (raw, filtered) in enumerate(GYRO_FIELDS):
        shift = np.nan_to_num(offsets[:, column] / rad_s_per_code)
        out[raw] = frames[raw] - shift
        out[filtered] = frames[filtered] - shift
    return out
