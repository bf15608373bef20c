"""Per-tick random numbers drawn in fixed-size blocks, so batch and streaming use them identically.

A trial's per-tick noise comes from its own generator (seeded once per trial, see
:class:`ranger_est.sensors.suite.SensorRealization`). Standard normals are drawn block by block,
``BLOCK_TICKS`` rows of ``N_CHANNELS`` columns, in the same order whether a whole trajectory is
generated at once or one tick at a time: tick k always uses row k. Every channel is drawn even
when its sensor or noise term is switched off, so changing one noise level leaves the other
channels' draws unchanged (common random numbers across parameter studies).
"""

from __future__ import annotations

import numpy as np

#: Ticks per block of draws.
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


def noise_generator(seed: int) -> np.random.Generator:
    """The per-trial noise generator (SFC64: fast, and fixed here so streams never change)."""
    return np.random.Generator(np.random.SFC64(seed))


def noise_chunks(seed: int, n_ticks: int, chunk_ticks: int = 16 * BLOCK_TICKS):
    """Yield the rows of :func:`draw_ticks` chunk by chunk (``chunk_ticks`` rows at a time).

    The chunk buffer is reused (copy a chunk to keep it); chunks are whole blocks, so the
    generator advances exactly as in :func:`draw_ticks`.
    """
    if chunk_ticks % BLOCK_TICKS:
        raise ValueError(f"chunk_ticks must be a multiple of {BLOCK_TICKS}, got {chunk_ticks}")
    gen = noise_generator(seed)
    buffer = np.empty((chunk_ticks, N_CHANNELS))
    for start in range(0, n_ticks, chunk_ticks):
        rows = min(chunk_ticks, n_ticks - start)
        for i in range(-(-rows // BLOCK_TICKS)):
            gen.standard_normal(out=buffer[i * BLOCK_TICKS : (i + 1) * BLOCK_TICKS])
        yield buffer[:rows]


def draw_ticks(seed: int, n_ticks: int) -> np.ndarray:
    """Standard normals for ticks 0 .. n_ticks - 1, shape (n_ticks, N_CHANNELS).

    Equal, row for row, to the rows :class:`NoiseBlocks` hands out one tick at a time.
    """
    gen = noise_generator(seed)
    n_blocks = -(-n_ticks // BLOCK_TICKS)
    out = np.empty((n_blocks * BLOCK_TICKS, N_CHANNELS))
    for i in range(n_blocks):
        gen.standard_normal(out=out[i * BLOCK_TICKS : (i + 1) * BLOCK_TICKS])
    return out[:n_ticks]


class NoiseBlocks:
    """Hands out one row of standard normals per tick, drawing a new block when one runs out."""

    __slots__ = ("_gen", "_block", "_row")

    def __init__(self, seed: int) -> None:
        self._gen = noise_generator(seed)
        self._block = np.empty((BLOCK_TICKS, N_CHANNELS))
        self._row = BLOCK_TICKS

    def next_row(self) -> tuple[np.ndarray, int]:
        """(block, row): the next tick's N_CHANNELS normals are ``block[row]``."""
        if self._row == BLOCK_TICKS:
            self._block = self._gen.standard_normal((BLOCK_TICKS, N_CHANNELS))
            self._row = 0
        row = self._row
        self._row += 1
        return self._block, row
