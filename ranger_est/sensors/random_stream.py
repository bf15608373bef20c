"""Per-tick standard normals from a counter-based generator: tick k always gets the same row.

A trial's per-tick noise is a function of (noise seed, tick, channel) only: the normal of
channel c at tick k is drawn by the ziggurat method (Marsaglia and Tsang 2000, in Doornik's
ZIGNOR form with 128 layers) from 64-bit words ``h_j = splitmix64(key + counter_j * gamma)``,
where ``counter_j`` enumerates (k, c, j) and j counts the words that normal consumes (one in
98.8 % of cases). So a whole trajectory at once, chunks of it, or one tick at a time give the
same numbers without any stream to keep in step, and every channel is drawn whether or not its
sensor or noise term is switched on (changing one noise level leaves the other channels' draws
alone: common random numbers across parameter studies). The generator is compiled with numba;
its statistics are tested against the normal distribution.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Ticks per block handed to the streaming mode.
BLOCK_TICKS = 1024

#: Column of each per-tick noise channel.
CHANNELS = (
    "gyro_outer_white",
    "gyro_inner_white",
    "gyro_outer_bias_step",
    "gyro_inner_bias_step",
    "accel_z_white",
    "accel_x_white",
    "accel_z_bias_step",
    "accel_x_bias_step",
    "contact_outer_white",
    "contact_inner_white",
    "out_of_plane_drive",
)
N_CHANNELS = len(CHANNELS)
CHANNEL = {name: i for i, name in enumerate(CHANNELS)}

# Ziggurat tables (Doornik, "An improved ziggurat method to generate normal random samples",
# 2005: ZIGNOR with C = 128 layers, R = 3.442619855899, V = 9.91256303526217e-3).
_LAYERS = 128
_R = 3.442619855899
_V = 9.91256303526217e-3


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray]:
    x = np.zeros(_LAYERS + 1)
    f = math.exp(-0.5 * _R * _R)
    x[0] = _V / f
    x[1] = _R
    for i in range(2, _LAYERS):
        x[i] = math.sqrt(-2.0 * math.log(_V / x[i - 1] + f))
        f = math.exp(-0.5 * x[i] * x[i])
    ratio = x[1:] / x[:-1]
    return x, ratio


_ZIG_X, _ZIG_RATIO = _ziggurat_tables()
_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_WORDS_PER_NORMAL = 256  # counter stride: j < 256 words per normal (more would need 255 rejections)
_UNIT = 2.0**-53


@numba.njit(cache=True, inline="always")
def _mix(z):  # pragma: no cover - compiled
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True, inline="always")
def _uniform(word):  # pragma: no cover - compiled
    """A double in (0, 1) from the top 53 bits of a word."""
    return (float(word >> np.uint64(11)) + 0.5) * _UNIT


@numba.njit(cache=True)
def _normal_slow(key, counter, j):  # pragma: no cover - compiled
    """The ziggurat's rare paths: the wedges, the tail, and new attempts, from word j on."""
    x = 0.0
    while j < np.uint64(_WORDS_PER_NORMAL - 3):
        word = _mix(key + (counter + j) * _GAMMA)
        j += np.uint64(1)
        u = 2.0 * _uniform(word) - 1.0
        i = np.int64(word & np.uint64(_LAYERS - 1))
        if abs(u) < _ZIG_RATIO[i]:
            return u * _ZIG_X[i]
        if i == 0:  # the base layer: a sample from the tail beyond R
            while j < np.uint64(_WORDS_PER_NORMAL - 1):
                a = math.log(_uniform(_mix(key + (counter + j) * _GAMMA))) / _R
                b = math.log(_uniform(_mix(key + (counter + j + np.uint64(1)) * _GAMMA)))
                j += np.uint64(2)
                if -2.0 * b >= a * a:
                    return a - _R if u < 0.0 else _R - a
            return _R if u > 0.0 else -_R
        x = u * _ZIG_X[i]
        f0 = math.exp(-0.5 * (_ZIG_X[i] * _ZIG_X[i] - x * x))
        f1 = math.exp(-0.5 * (_ZIG_X[i + 1] * _ZIG_X[i + 1] - x * x))
        v = _uniform(_mix(key + (counter + j) * _GAMMA))
        j += np.uint64(1)
        if f1 + v * (f0 - f1) < 1.0:
            return x
    return x


@numba.njit(cache=True, inline="always")
def _normal(key, counter):  # pragma: no cover - compiled
    """One standard normal from the words of ``counter`` (ziggurat, ZIGNOR form).

    The first word decides in 98.8 % of cases (a point inside a layer's rectangle); otherwise
    :func:`_normal_slow` tests the wedge or samples the tail, drawing further words.
    """
    word = _mix(key + counter * _GAMMA)
    u = 2.0 * _uniform(word) - 1.0
    i = np.int64(word & np.uint64(_LAYERS - 1))
    if abs(u) < _ZIG_RATIO[i]:
        return u * _ZIG_X[i]
    return _normal_slow(key, counter, np.uint64(0))


@numba.njit(cache=True)
def _fill(seed, first_tick, out):  # pragma: no cover - compiled
    key = _mix(np.uint64(seed) * _GAMMA + _GAMMA)
    n_channels = out.shape[1]
    for r in range(out.shape[0]):
        base = (np.uint64(first_tick + r) * np.uint64(n_channels)) * np.uint64(_WORDS_PER_NORMAL)
        for c in range(n_channels):
            out[r, c] = _normal(key, base + np.uint64(c * _WORDS_PER_NORMAL))


def fill_ticks(seed: int, first_tick: int, out: np.ndarray) -> np.ndarray:
    """Write the normals of ticks ``first_tick ..`` into ``out`` (rows, N_CHANNELS); returns it."""
    if out.ndim != 2 or out.shape[1] != N_CHANNELS or out.dtype != np.float64:
        raise ValueError(f"out must be a float64 array of shape (n, {N_CHANNELS}), got {out.shape} {out.dtype}")
    _fill(int(seed), int(first_tick), out)
    return out


def draw_ticks(seed: int, n_ticks: int) -> np.ndarray:
    """Standard normals for ticks 0 .. n_ticks - 1, shape (n_ticks, N_CHANNELS)."""
    return fill_ticks(seed, 0, np.empty((n_ticks, N_CHANNELS)))


def noise_chunks(seed: int, n_ticks: int, chunk_ticks: int = 16 * BLOCK_TICKS):
    """Yield the rows of :func:`draw_ticks` ``chunk_ticks`` at a time (the buffer is reused)."""
    buffer = np.empty((chunk_ticks, N_CHANNELS))
    for start in range(0, n_ticks, chunk_ticks):
        yield fill_ticks(seed, start, buffer[: min(chunk_ticks, n_ticks - start)])


class NoiseBlocks:
    """Hands out the rows tick by tick (streaming mode), filling ``BLOCK_TICKS`` rows at a time."""

    __slots__ = ("_seed", "_block", "_row", "_next_tick")

    def __init__(self, seed: int) -> None:
        self._seed = int(seed)
        self._block = np.empty((BLOCK_TICKS, N_CHANNELS))
        self._row = BLOCK_TICKS
        self._next_tick = 0

    def next_row(self) -> tuple[np.ndarray, int]:
        """(block, row): the next tick's N_CHANNELS normals are ``block[row]``."""
        if self._row == BLOCK_TICKS:
            fill_ticks(self._seed, self._next_tick, self._block)
            self._next_tick += BLOCK_TICKS
            self._row = 0
        row = self._row
        self._row += 1
        return self._block, row
