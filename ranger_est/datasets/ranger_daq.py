"""Import of the lab's telemetry text (the later Ranger's data-acquisition logs).

Format (hardware facts, "Telemetry format"): one reading per line, tab-separated ``channel id``,
``value``, ``millisecond timestamp``; ``#`` lines and blank lines are skipped. Later files open
with their own channel table, ``ID_NAME<TAB>id<TAB>`` lines before the first reading. The ids are
named by, in this order: the table the caller gives (the lab's CSV), the file's own table, or the
2015 firmware's built-in ids (:mod:`.daq_tables`); the report and the log's metadata say which.

**Time order.** Channels are sampled asynchronously and the lines of different channels are not
in time order. The readings are sorted by timestamp, stably: readings with the same timestamp
keep their file order (the tie rule). Each timestamp that carries a reading of a mapped channel
becomes one frame, so the frames are strictly increasing in ``t_ms`` and replay drops none.
Nothing with a valid time is dropped; a second reading of the same field at the same
millisecond replaces the first (file order; counted as ``superseded_readings``). A timestamp
must be an integer number of milliseconds (``1000`` or ``1000.0``) within the MCAP clock's
range; anything else is an error naming the line.

**Frames.** A frame field that no reading filled at that timestamp is NaN: nothing is held or
interpolated (the two feet of a pair are the exception: their sum uses the partner's most recent
reading). A frame's ``fresh`` mask has the bits of exactly the fields a reading filled at its
timestamp (:data:`ranger_est.records.FRESH_BITS`; a pair's sum is new when either foot was read). A logged 0 of a mapped channel stands for an idle channel and is not a reading
(``idle_zeros``), nor is a NaN (``nan_values``); an infinite value is kept (``dataset info``
counts it, ``replay`` treats it as absent). Every channel without a frame field is kept, value as logged, on
``/ranger/extra/NAME`` (an id missing from the table keeps its number as its name).

**Units and hardware.** The later robot logged physical values (radians, rad/s, amperes); frames
hold the paper-era robot's raw units, so mapped values are converted with the *nominal* sensor
constants of the chosen hardware profile (:mod:`ranger_est.sensors.profiles`, default
``ranger-2015``): an estimator that converts with the same constants recovers the logged values
(up to the counter's wrap), and the ankle angles are counted from the retracted stop (the
profile's ankle zeros subtracted). The profile's name, robot and sensor constants are stored in
the log's metadata (``notes.hardware``, ``nominal_robot``, ``nominal_sensors``), and readings
implausible for it are counted per field (:mod:`.plausibility`). :data:`MAPPING` lists every
mapped field; ``docs/datasets.md`` repeats it.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from ..errors import LogError
from ..records import FRAME_FIELDS, FRESH_BITS, empty_frames
from ..sensors.profiles import HardwareProfile, hardware_profile
from .daq_tables import (
    BUILTIN_CHANNELS,
    BUILTIN_TABLE_SOURCE,
    ChannelDef,
    InFileTable,
    builtin_channel_table,
    read_channel_table,
)
from .log_writer import LogWriter
from .metadata import LogMetadata
from .plausibility import PlausibilityCounter

__all__ = [
    "BUILTIN_CHANNELS",
    "BUILTIN_TABLE_SOURCE",
    "DEFAULT_HARDWARE",
    "MAPPING",
    "ChannelDef",
    "DaqConversion",
    "import_daq",
    "read_channel_table",
]

#: Hardware profile of an import that names none: the lab's telemetry is the later robot's.
DEFAULT_HARDWARE = "ranger-2015"

#: Largest |t_ms| a log can carry: MCAP log times are unsigned 64-bit nanoseconds.
MAX_T_MS = (2**63 - 1) // 1_000_000

#: Most extra channels one log can hold (MCAP channel ids are 16-bit; a few are the frames').
MAX_EXTRA_CHANNELS = 65_000


@dataclass(frozen=True)
class DaqConversion:
    """Constants of the mapping from the later robot's physical values to frame fields.

    Attributes
    ----------
    motor_torque_constant_nm_a : float
        Motor torque constant, N m/A (hardware facts, "Actuators": 0.018); joint torque =
        current x torque constant x gear ratio (hip 66, ankles 34, facts).
    """

    motor_torque_constant_nm_a: float = 0.018


#: Frame field <- channel(s), and the conversion (documented assumptions about the later robot).
MAPPING: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("t_ms", (), "the line's millisecond timestamp"),
    ("gyro_outer_adc", ("UI_ANG_RATE_X",),
     "IMU rate about the hip axis = outer legs' absolute rate (facts), rad/s -> nominal gyro codes"),
    ("hip_counts", ("MCH_ANGLE",),
     "hip angle, rad (assumed phi: inner relative to outer, CCW +) -> nominal hip counts, 16-bit wrap"),
    ("hip_rate_counts_s", ("MCH_ANG_RATE",), "hip rate, rad/s -> nominal hip counts/s"),
    ("ankle_outer_counts", ("MCFO_RIGHT_ANKLE_ANGLE",),
     "outer ankle angle, rad, minus the profile's outer ankle zero (psi from the retracted stop) "
     "-> nominal ankle counts"),
    ("ankle_outer_rate_counts_s", ("MCFO_RIGHT_ANKLE_RATE",), "outer ankle rate -> counts/s"),
    ("ankle_inner_counts", ("MCFI_MID_ANKLE_ANGLE",),
     "inner ankle angle, rad, minus the profile's inner ankle zero -> nominal counts"),
    ("ankle_inner_rate_counts_s", ("MCFI_ANKLE_RATE",), "inner ankle rate -> counts/s"),
    ("contact_outer_raw", ("MCFO_LEFT_HEEL_SENSE", "MCFO_RIGHT_HEEL_SENSE"),
     "sum of the outer pair's heel sensors (facts: summed before thresholding), sensor units"),
    ("contact_inner_raw", ("MCFI_LEFT_HEEL_SENSE", "MCFI_RIGHT_HEEL_SENSE"),
     "sum of the inner pair's heel sensors, sensor units"),
    ("contact_outer", ("EST_CONTACT_OUTER",),
     "firmware's filtered outer sum > nominal threshold (850, facts) -> 1, else 0"),
    ("contact_inner", ("EST_CONTACT_INNER",), "firmware's filtered inner sum > threshold -> 1/0"),
    ("hip_torque_cmd_nm", ("MCH_COMMAND_CURRENT",), "commanded current, A x 0.018 N m/A x 66"),
    ("ankle_outer_torque_cmd_nm", ("MCFO_COMMAND_CURRENT",), "commanded current, A x 0.018 x 34"),
    ("ankle_inner_torque_cmd_nm", ("MCFI_COMMAND_CURRENT",), "commanded current, A x 0.018 x 34"),
)

_PAIRS = {"contact_outer_raw", "contact_inner_raw"}


def _converters(profile: HardwareProfile, conv: DaqConversion) -> dict[str, object]:
    n = profile.nominal
    hip, ankle = n.hip_encoder, n.ankle_encoder

    def counts(enc, zero_rad: float = 0.0):
        # Inverse of sensors.encoder.counts_to_rad, rounded to a count, with the counter's wrap;
        # a non-finite value stays non-finite (info counts it; replay treats it as absent).
        half, full = 1 << (enc.counter_bits - 1), 1 << enc.counter_bits

        def convert(rad: float) -> float:
            if not math.isfinite(rad):
                return enc.count_sign * rad
            raw = round(enc.initial_counts + enc.count_sign * enc.counts_per_rad * (rad - zero_rad))
            return float((raw + half) % full - half)

        return convert

    def rate(enc):
        return lambda rad_s: enc.count_sign * enc.counts_per_rad * rad_s

    def torque(gear):
        return lambda amps: amps * conv.motor_torque_constant_nm_a * gear

    def contact(value):
        return 1.0 if value > n.contact.threshold_raw else 0.0

    return {
        # Inverse of sensors.gyro.gyro_codes_to_rate_rad_s with the nominal zero code (unrounded).
        "gyro_outer_adc": lambda r: n.gyro.zero_code + n.gyro.mounting_sign * n.gyro.codes_per_rad_s * r,
        "hip_counts": counts(hip),
        "hip_rate_counts_s": rate(hip),
        "ankle_outer_counts": counts(ankle, profile.ankle_zero_outer_rad),
        "ankle_outer_rate_counts_s": rate(ankle),
        "ankle_inner_counts": counts(ankle, profile.ankle_zero_inner_rad),
        "ankle_inner_rate_counts_s": rate(ankle),
        "contact_outer": contact,
        "contact_inner": contact,
        "hip_torque_cmd_nm": torque(hip.gear_ratio),
        "ankle_outer_torque_cmd_nm": torque(ankle.gear_ratio),
        "ankle_inner_torque_cmd_nm": torque(ankle.gear_ratio),
    }


@dataclass
class _Telemetry:
    """A telemetry file read into memory: its own table and the readings in file order."""

    in_file: InFileTable
    line_no: np.ndarray  # (n,) int64
    channel: np.ndarray  # (n,) int64
    value: np.ndarray  # (n,) float64
    t_ms: np.ndarray  # (n,) int64


def _parse_t_ms(text: str, path, line_no: int) -> int:
    try:
        t = float(text)
    except ValueError:
        raise LogError(f"{path}:{line_no}: timestamp {text!r} is not a number of ms") from None
    if not math.isfinite(t) or t != math.floor(t) or abs(t) > MAX_T_MS:
        raise LogError(
            f"{path}:{line_no}: timestamp {text!r} is not a whole number of ms within +-{MAX_T_MS}"
        )
    return int(t)


def _read_telemetry(path: str | os.PathLike) -> _Telemetry:
    """Read every line; names the first bad line."""
    in_file = InFileTable(path)
    lines: list[int] = []
    channels: list[int] = []
    values: list[float] = []
    times: list[int] = []
    try:
        f = open(path, encoding="utf-8-sig")
    except FileNotFoundError:
        raise LogError(f"{path}: no such telemetry file") from None
    with f:
        try:
            for line_no, line in enumerate(f, start=1):
                text = line.strip()
                if not text or text.startswith("#"):
                    continue
                parts = line.rstrip("\r\n").split("\t")
                if InFileTable.is_table_line(parts):
                    if lines:
                        raise LogError(f"{path}:{line_no}: a channel-table line after the first reading "
                                       f"(line {lines[0]}); the table must come first")
                    in_file.add(parts, line_no)
                    continue
                parts = text.split("\t")
                if len(parts) != 3:
                    raise LogError(
                        f"{path}:{line_no}: expected 3 tab-separated fields (channel id, value, "
                        f"ms timestamp), found {len(parts)}"
                    )
                try:
                    channel = int(parts[0])
                    value = float(parts[1])
                except ValueError:
                    raise LogError(f"{path}:{line_no}: {text!r} is not 'id<TAB>value<TAB>ms'") from None
                if channel < 0:
                    raise LogError(f"{path}:{line_no}: negative channel id {channel}")
                times.append(_parse_t_ms(parts[2], path, line_no))
                lines.append(line_no)
                channels.append(channel)
                values.append(value)
        except UnicodeDecodeError as exc:
            raise LogError(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    return _Telemetry(
        in_file,
        np.array(lines, dtype=np.int64),
        np.array(channels, dtype=np.int64),
        np.array(values, dtype=np.float64),
        np.array(times, dtype=np.int64),
    )


def _choose_table(channel_table, data: _Telemetry) -> tuple[dict[int, ChannelDef], str, bool]:
    """(table, its description, whether every mapped channel must be in it)."""
    if channel_table is not None:
        return read_channel_table(channel_table), os.fspath(channel_table), True
    if data.in_file.table:
        return data.in_file.table, f"in-file: {data.in_file.lines} ID_ lines of the telemetry file", False
    return builtin_channel_table(), f"built-in: {BUILTIN_TABLE_SOURCE}", True


def import_daq(
    text_path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    channel_table: str | os.PathLike | None = None,
    hardware: str = DEFAULT_HARDWARE,
    force: bool = False,
    conversion: DaqConversion | None = None,
) -> dict:
    """Convert a telemetry text log to an MCAP log of frames plus extra channels.

    Parameters
    ----------
    text_path : path
        The telemetry text (``id<TAB>value<TAB>ms`` lines, optionally after ``ID_NAME<TAB>id``
        table lines).
    out : path
        The MCAP log to write (atomically; an existing file only with ``force``).
    channel_table : path, optional
        The lab's channel table CSV that names the ids. Default: the file's own table when it
        has one, else the built-in ids of the 2015 firmware (:data:`BUILTIN_CHANNELS`).
    hardware : str
        Hardware profile (:data:`ranger_est.sensors.profiles.PROFILES`); default
        :data:`DEFAULT_HARDWARE`.

    Returns
    -------
    dict
        ``ticks`` (frames written), ``readings``, ``idle_zeros`` (zero readings of mapped
        channels, not used), ``nan_values`` (NaN readings of mapped channels: no reading), ``superseded_readings`` (a field read twice in one ms: the earlier
        line replaced), ``lines_out_of_order`` (readings earlier than a preceding line's
        timestamp, put in order), ``mapped_channels`` (name -> frame field),
        ``unmapped_fields`` (frame fields whose channel the table lacks), ``extra_channels``
        (name -> readings), ``empty_frame_fields`` (frame fields no reading filled),
        ``unknown_ids`` (ids missing from the table, kept under their number),
        ``channel_table`` (the table's path, ``"in-file: ..."`` or ``"built-in: "`` +
        :data:`BUILTIN_TABLE_SOURCE`), ``in_file_table_ignored`` (table lines of the file not
        used because a table was given), ``hardware`` (the profile's name) and
        ``implausible_readings`` (per frame field, :meth:`PlausibilityCounter.summary`); the
        table and the profile are in the log's metadata notes too.
    """
    conv = conversion or DaqConversion()
    profile = hardware_profile(hardware)
    data = _read_telemetry(text_path)
    table, table_source, strict = _choose_table(channel_table, data)
    by_name = {c.name: c.id for c in table.values()}
    field_of: dict[int, str] = {}
    unmapped: list[str] = []
    for field_name, channels, _ in MAPPING:
        for name in channels:
            if name in by_name:
                field_of[by_name[name]] = field_name
            elif strict:
                raise LogError(f"{table_source}: the channel table lacks {name}, which maps to {field_name}")
            elif field_name not in unmapped:
                unmapped.append(field_name)
    converters = _converters(profile, conv)

    def name_of(cid: int) -> str:
        return table[cid].name if cid in table else str(cid)

    used_ids, used_counts = np.unique(data.channel, return_counts=True)
    used = dict(zip(used_ids.tolist(), used_counts.tolist(), strict=True))
    extra = sorted(name_of(c) for c in used if c not in field_of)
    if len(extra) > MAX_EXTRA_CHANNELS:
        raise LogError(f"{text_path}: {len(extra)} channels without a frame field; a log holds at most "
                       f"{MAX_EXTRA_CHANNELS}")
    unknown = sorted(c for c in used if c not in table)
    # Stable sort: equal timestamps keep their file order (the tie rule).
    order = np.argsort(data.t_ms, kind="stable")
    running_max = np.maximum.accumulate(data.t_ms) if len(data.t_ms) else data.t_ms
    out_of_order = int(np.count_nonzero(data.t_ms[1:] < running_max[:-1])) if len(data.t_ms) else 0
    metadata = LogMetadata(
        source="ranger-daq",
        mode="walking",
        tick_period_ms=1000.0 / profile.nominal.loop_rate_hz,
        nominal_robot=profile.robot,
        nominal_sensors=profile.sensors,
        notes={
            "imported_from": os.fspath(text_path),
            "channel_table": table_source,
            "hardware": profile.name,
            "mapping": {f: list(c) for f, c, _ in MAPPING if c},
            "motor_torque_constant_nm_a": conv.motor_torque_constant_nm_a,
        },
    )
    plausibility = PlausibilityCounter(profile)
    counts = {"ticks": 0, "idle_zeros": 0, "nan_values": 0, "superseded": 0}
    filled: set[str] = set()
    with LogWriter(out, metadata, extra_channels=extra, force=force) as log:
        _write_frames(log, data, order, field_of, converters, name_of, plausibility, filled, counts)
    if counts["ticks"]:
        filled.update(("t_ms", "fresh"))
    mapped = {table[c].name: f for c, f in sorted(field_of.items())}
    return {
        "ticks": counts["ticks"],
        "readings": int(len(data.t_ms)),
        "idle_zeros": counts["idle_zeros"],
        "nan_values": counts["nan_values"],
        "superseded_readings": counts["superseded"],
        "lines_out_of_order": out_of_order,
        "mapped_channels": mapped,
        "unmapped_fields": unmapped,
        "extra_channels": {name_of(c): k for c, k in sorted(used.items()) if c not in field_of},
        "empty_frame_fields": [f.name for f in FRAME_FIELDS if f.name not in filled],
        "unknown_ids": unknown,
        "channel_table": table_source,
        "in_file_table_ignored": data.in_file.lines if channel_table is not None else 0,
        "hardware": profile.name,
        "implausible_readings": plausibility.summary(),
    }


def _write_frames(log, data, order, field_of, converters, name_of, plausibility, filled, counts) -> None:
    """Group the time-sorted readings into frames (one per timestamp) and write them."""
    partners = {f: [c for c, g in field_of.items() if g == f] for f in _PAIRS}
    block = empty_frames(1024)
    n = 0
    current_t: int | None = None
    frame_fields: set[str] = set()
    pair_last: dict[int, float] = {}

    def flush(frames):
        log.write_ticks(frames)
        plausibility.add(frames)
        counts["ticks"] += len(frames)

    channel, value, t_all = data.channel, data.value, data.t_ms
    for k in order.tolist():
        cid, v, t = int(channel[k]), float(value[k]), int(t_all[k])
        if cid not in field_of:
            log.write_extra(name_of(cid), t, v)
            continue
        if v == 0.0:
            counts["idle_zeros"] += 1
            continue
        if math.isnan(v):
            counts["nan_values"] += 1
            continue
        if t != current_t:
            if frame_fields:
                n += 1
                if n == len(block):
                    flush(block)
                    block, n = empty_frames(1024), 0
            current_t, frame_fields = t, set()
            block[n] = empty_frames(1)[0]
            block["t_ms"][n] = t
            block["fresh"][n] = 0
        field_name = field_of[cid]
        if field_name in _PAIRS:
            pair_last[cid] = v
            if not all(c in pair_last for c in partners[field_name]):
                continue
            converted = math.fsum(pair_last[c] for c in partners[field_name])
        else:
            converted = converters[field_name](v)
        if field_name in frame_fields and field_name not in _PAIRS:
            counts["superseded"] += 1
        block[field_name][n] = converted
        block["fresh"][n] |= FRESH_BITS[field_name]
        filled.add(field_name)
        frame_fields.add(field_name)
    if frame_fields:
        n += 1
    if n:
        flush(block[:n])
