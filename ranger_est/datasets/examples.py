"""Example input files for the README and for trying the importers: made here, not shipped.

* :func:`write_example_telemetry` writes a lab telemetry text log (the format
  :mod:`.ranger_daq` reads: ``id<TAB>value<TAB>ms`` lines, ids of the 2015 firmware) of a
  simulated walk: the ``walking`` scenario's raw frames converted back into the later robot's
  physical values with the nominal sensor constants, each channel logged at its own period, zeros
  where a channel is idle.
* :func:`write_example_damaged` writes an MCAP log of a scenario cut short, as a write killed
  mid-file leaves it (no summary, no footer, the last chunk incomplete), for
  ``ranger-est dataset import FILE --format mcap --salvage``.

``ranger-est dataset example telemetry|damaged --out FILE`` runs them. The same arguments give the
same bytes.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np

from ..sensors.encoder import counts_to_rad, rate_counts_to_rad_s, unwrap_counts
from ..sensors.filters import DigitalFilter
from ..sensors.gyro import gyro_codes_to_rate_rad_s
from ..sensors.parameters import NominalConstants
from ..sensors.profiles import hardware_profile
from .atomic import atomic_output
from .dataset import write_dataset
from .ranger_daq import BUILTIN_CHANNELS, DEFAULT_HARDWARE, DaqConversion
from .scenarios import generate

#: Channel -> logging period, ms (assumption: the later robot's DAQ sampled the IMU and the hip
#: every 2 ms, the feet every 4 ms, the firmware's contact estimate every 10 ms, the timestamp
#: every 100 ms; the hardware facts say only "asynchronously and sparsely").
PERIOD_MS = {
    "TIMESTAMP": 100,
    "UI_ANG_RATE_X": 2,
    "MCH_ANGLE": 2,
    "MCH_ANG_RATE": 2,
    "MCH_COMMAND_CURRENT": 2,
    "MCFO_RIGHT_ANKLE_ANGLE": 4,
    "MCFO_RIGHT_ANKLE_RATE": 4,
    "MCFI_MID_ANKLE_ANGLE": 4,
    "MCFI_ANKLE_RATE": 4,
    "MCFO_COMMAND_CURRENT": 4,
    "MCFI_COMMAND_CURRENT": 4,
    "MCFO_LEFT_HEEL_SENSE": 4,
    "MCFO_RIGHT_HEEL_SENSE": 4,
    "MCFI_LEFT_HEEL_SENSE": 4,
    "MCFI_RIGHT_HEEL_SENSE": 4,
    "EST_CONTACT_OUTER": 10,
    "EST_CONTACT_INNER": 10,
}


def telemetry_values(frames: np.ndarray, conversion: DaqConversion | None = None) -> dict[str, np.ndarray]:
    """The later robot's logged value of each channel of :data:`PERIOD_MS` at every frame.

    The inverse of :mod:`.ranger_daq`'s mapping, with the nominal constants the frames were
    made with (the scenario's: the paper's robot): rad, rad/s from the gyro codes and encoder
    counts, the ankle angles as the later firmware reads them (plus the ankle zeros of the
    import's default profile, :data:`.ranger_daq.DEFAULT_HARDWARE`, so that the import gives the
    frames back), amperes from the commanded torques; each heel pair's
    sum split evenly between its two sensors (assumption); the firmware's filtered contact sum is
    the pair sum through the nominal firmware filter (``nominal.filters``, as the sensor suite
    filters it before its threshold). ``TIMESTAMP`` logs ``t_ms``.

    Parameters
    ----------
    frames : ndarray of records.FRAME_DTYPE, (n,)

    Returns
    -------
    dict channel name -> float array (n,)
    """
    conv = conversion or DaqConversion()
    n = NominalConstants()
    profile = hardware_profile(DEFAULT_HARDWARE)
    hip, ankle = n.hip_encoder, n.ankle_encoder
    k_t = conv.motor_torque_constant_nm_a

    def angle(field, enc):
        return counts_to_rad(unwrap_counts(frames[field], enc.counter_bits), enc)

    f = n.filters
    contact_filter = DigitalFilter.butterworth(f.order, f.contact_cutoff_hz, n.loop_rate_hz)
    outer_half = 0.5 * frames["contact_outer_raw"]
    inner_half = 0.5 * frames["contact_inner_raw"]
    return {
        "TIMESTAMP": frames["t_ms"].astype(float),
        "UI_ANG_RATE_X": gyro_codes_to_rate_rad_s(frames["gyro_outer_adc"], n.gyro),
        "MCH_ANGLE": angle("hip_counts", hip),
        "MCH_ANG_RATE": rate_counts_to_rad_s(frames["hip_rate_counts_s"], hip),
        "MCH_COMMAND_CURRENT": frames["hip_torque_cmd_nm"] / (k_t * hip.gear_ratio),
        "MCFO_RIGHT_ANKLE_ANGLE": angle("ankle_outer_counts", ankle) + profile.ankle_zero_outer_rad,
        "MCFO_RIGHT_ANKLE_RATE": rate_counts_to_rad_s(frames["ankle_outer_rate_counts_s"], ankle),
        "MCFI_MID_ANKLE_ANGLE": angle("ankle_inner_counts", ankle) + profile.ankle_zero_inner_rad,
        "MCFI_ANKLE_RATE": rate_counts_to_rad_s(frames["ankle_inner_rate_counts_s"], ankle),
        "MCFO_COMMAND_CURRENT": frames["ankle_outer_torque_cmd_nm"] / (k_t * ankle.gear_ratio),
        "MCFI_COMMAND_CURRENT": frames["ankle_inner_torque_cmd_nm"] / (k_t * ankle.gear_ratio),
        "MCFO_LEFT_HEEL_SENSE": outer_half,
        "MCFO_RIGHT_HEEL_SENSE": frames["contact_outer_raw"] - outer_half,
        "MCFI_LEFT_HEEL_SENSE": inner_half,
        "MCFI_RIGHT_HEEL_SENSE": frames["contact_inner_raw"] - inner_half,
        "EST_CONTACT_OUTER": contact_filter.apply(frames["contact_outer_raw"]),
        "EST_CONTACT_INNER": contact_filter.apply(frames["contact_inner_raw"]),
    }


def write_example_telemetry(path: str | os.PathLike, *, seed: int = 1, seconds: float = 10.0,
                            force: bool = False) -> dict:
    """Write a telemetry text log of the ``walking`` scenario (module docstring).

    Channel ``c`` is logged at the frames whose ``t_ms`` is a multiple of ``PERIOD_MS[c]``, in
    time order, channels in id order within a millisecond; a NaN reading is left out, values are
    written with ``repr`` (shortest round trip).

    Returns
    -------
    dict
        ``out``, ``scenario``, ``seed``, ``seconds``, ``lines``, ``channels`` (name -> id).
    """
    dataset = generate("walking", seed=seed, seconds=seconds)
    values = telemetry_values(dataset.frames)
    ids = {name: cid for cid, name in BUILTIN_CHANNELS.items()}
    order = sorted(PERIOD_MS, key=ids.__getitem__)
    t_ms = dataset.frames["t_ms"].astype(np.int64)
    lines = 0
    with atomic_output(path, force=force, text=True) as f:
        for k, t in enumerate(t_ms):
            for name in order:
                value = float(values[name][k])
                if t % PERIOD_MS[name] or math.isnan(value):
                    continue
                f.write(f"{ids[name]}\t{value!r}\t{int(t)}\n")
                lines += 1
    return {"out": os.fspath(path), "scenario": "walking", "seed": seed, "seconds": seconds,
            "lines": lines, "channels": {name: ids[name] for name in order}}


def write_example_damaged(path: str | os.PathLike, *, seed: int = 1, seconds: float = 10.0,
                          keep_fraction: float = 0.9, force: bool = False) -> dict:
    """Write the ``balance`` scenario's MCAP log cut after ``keep_fraction`` of its bytes.

    Returns
    -------
    dict
        ``out``, ``scenario``, ``seed``, ``seconds``, ``ticks`` (of the whole log),
        ``bytes_written`` and ``bytes_cut``.
    """
    if not (0.0 < keep_fraction < 1.0):
        raise ValueError(f"keep_fraction must lie in (0, 1), got {keep_fraction!r}")
    dataset = generate("balance", seed=seed, seconds=seconds)
    with tempfile.TemporaryDirectory() as tmp:
        whole = Path(tmp) / "whole.mcap"
        write_dataset(whole, dataset)
        data = whole.read_bytes()
    keep = int(len(data) * keep_fraction)
    with atomic_output(path, force=force) as f:
        f.write(data[:keep])
    return {"out": os.fspath(path), "scenario": "balance", "seed": seed, "seconds": seconds,
            "ticks": len(dataset), "bytes_written": keep, "bytes_cut": len(data) - keep}
