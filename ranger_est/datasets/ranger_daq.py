"""Import of the lab's telemetry text (the later Ranger's data-acquisition logs).

Format (hardware facts, "Telemetry format"): one reading per line, tab-separated
``channel id``, ``value``, ``millisecond timestamp``. Channel names come from the lab's channel
table CSV: ``#`` lines are comments, every other non-empty line defines one channel, and a
channel's id is its position among those lines counting from 0 (columns: name, default value,
source board, destination board(s), comment). Without a table the import uses
:data:`BUILTIN_CHANNELS`, the ids of the 2015 firmware (:data:`BUILTIN_TABLE_SOURCE`) for the
channels it maps and the IMU's other channels; a user's table is read by
:func:`read_channel_table`.

Readings are grouped by timestamp (consecutive lines with the same timestamp): each timestamp
that carries a reading of a mapped channel becomes one frame. A frame field that no reading
filled at that timestamp is NaN — nothing is held or interpolated (the two feet of a pair are
the exception: their sum uses the partner's most recent reading). Channels are sampled
asynchronously and sparsely and a logged 0 stands for an idle channel, so zeros of mapped
channels are not readings. Every channel without a frame field is kept, value as logged, on
``/ranger/extra/NAME`` (an id missing from the table keeps its number as its name).

The later robot logged physical values (radians, rad/s, amperes); frames hold the paper-era
robot's raw units, so mapped values are converted with the *nominal* sensor constants
(:class:`ranger_est.sensors.parameters.NominalConstants`) — an estimator that converts with the
same constants recovers the logged values exactly (up to the counter's wrap). The table
:data:`MAPPING` lists every mapped field; ``docs/datasets.md`` repeats it.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass

from ..errors import LogError
from ..records import FRAME_FIELDS, empty_frames
from ..sensors.parameters import NominalConstants, SensorSuiteParameters
from .mcap_log import LogWriter
from .metadata import LogMetadata


@dataclass(frozen=True)
class ChannelDef:
    """One line of the channel table."""

    id: int
    name: str
    default: str
    source: str
    destination: str
    comment: str


def read_channel_table(path: str | os.PathLike) -> dict[int, ChannelDef]:
    """Parse the lab's channel table; ids are positions among the non-comment lines."""
    table: dict[int, ChannelDef] = {}
    try:
        f = open(path, newline="", encoding="utf-8")
    except FileNotFoundError:
        raise LogError(f"{path}: no such channel table") from None
    with f:
        for line_no, row in enumerate(csv.reader(f), start=1):
            if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
                continue
            name = row[0].strip()
            if not name or not all(c.isalnum() or c == "_" for c in name):
                raise LogError(f"{path}:{line_no}: {row[0]!r} is not a channel name")
            cells = [c.strip() for c in row[1:5]] + [""] * (4 - len(row[1:5]))
            table[len(table)] = ChannelDef(len(table), name, *cells)
    if not table:
        raise LogError(f"{path}: the channel table defines no channel")
    return table


#: Where :data:`BUILTIN_CHANNELS` comes from.
BUILTIN_TABLE_SOURCE = "ranger-can-table-2015-09-27.csv, the Ruina lab's channel table"

#: Channel id -> name in the 2015 firmware (:data:`BUILTIN_TABLE_SOURCE`; ids are positions
#: among its non-comment lines): every channel :data:`MAPPING` reads, plus the timestamp and the
#: IMU's channels without a frame field (kept as extra channels under these names).
BUILTIN_CHANNELS: dict[int, str] = {
    0: "TIMESTAMP",
    14: "MCH_ANGLE",
    18: "MCH_COMMAND_CURRENT",
    21: "MCH_ANG_RATE",
    37: "MCFO_RIGHT_ANKLE_ANGLE",
    45: "MCFO_COMMAND_CURRENT",
    49: "MCFO_LEFT_HEEL_SENSE",
    50: "MCFO_RIGHT_HEEL_SENSE",
    59: "MCFO_RIGHT_ANKLE_RATE",
    65: "MCFI_MID_ANKLE_ANGLE",
    73: "MCFI_COMMAND_CURRENT",
    77: "MCFI_LEFT_HEEL_SENSE",
    78: "MCFI_RIGHT_HEEL_SENSE",
    87: "MCFI_ANKLE_RATE",
    142: "UI_ROLL",
    143: "UI_PITCH",
    145: "UI_ANG_RATE_X",
    146: "UI_ANG_RATE_Y",
    147: "UI_ANG_RATE_Z",
    177: "EST_CONTACT_OUTER",
    178: "EST_CONTACT_INNER",
}


def builtin_channel_table() -> dict[int, ChannelDef]:
    """:data:`BUILTIN_CHANNELS` as a channel table (only id and name are known: the other
    columns are empty)."""
    return {i: ChannelDef(i, name, "", "", "", "") for i, name in BUILTIN_CHANNELS.items()}


@dataclass(frozen=True)
class DaqConversion:
    """Constants of the mapping from the later robot's physical values to frame fields.

    Attributes
    ----------
    nominal : NominalConstants
        Sensor constants used to turn rad, rad/s into counts and ADC codes (defaults of
        :mod:`ranger_est.sensors`).
    motor_torque_constant_nm_a : float
        Motor torque constant, N m/A (hardware facts, "Actuators": 0.018); joint torque =
        current x torque constant x gear ratio (hip 66, ankles 34, facts).
    """

    nominal: NominalConstants = NominalConstants()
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
     "outer ankle angle, rad (assumed psi: 0 at the retracted stop) -> nominal ankle counts"),
    ("ankle_outer_rate_counts_s", ("MCFO_RIGHT_ANKLE_RATE",), "outer ankle rate -> counts/s"),
    ("ankle_inner_counts", ("MCFI_MID_ANKLE_ANGLE",), "inner ankle angle, rad -> nominal counts"),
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


def _converters(conv: DaqConversion) -> dict[str, object]:
    n = conv.nominal
    hip, ankle = n.hip_encoder, n.ankle_encoder

    def counts(enc):
        # Inverse of sensors.encoder.counts_to_rad, rounded to a count, with the counter's wrap.
        half, full = 1 << (enc.counter_bits - 1), 1 << enc.counter_bits

        def convert(rad: float) -> float:
            raw = round(enc.initial_counts + enc.count_sign * enc.counts_per_rad * rad)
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
        "ankle_outer_counts": counts(ankle),
        "ankle_outer_rate_counts_s": rate(ankle),
        "ankle_inner_counts": counts(ankle),
        "ankle_inner_rate_counts_s": rate(ankle),
        "contact_outer": contact,
        "contact_inner": contact,
        "hip_torque_cmd_nm": torque(hip.gear_ratio),
        "ankle_outer_torque_cmd_nm": torque(ankle.gear_ratio),
        "ankle_inner_torque_cmd_nm": torque(ankle.gear_ratio),
    }


def _readings(path: str | os.PathLike) -> Iterator[tuple[int, int, float, int]]:
    """(line number, channel id, value, t_ms) of each reading; names the bad line."""
    try:
        f = open(path, encoding="utf-8")
    except FileNotFoundError:
        raise LogError(f"{path}: no such telemetry file") from None
    with f:
        for line_no, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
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
                t_ms = int(float(parts[2]))
            except ValueError:
                raise LogError(f"{path}:{line_no}: {text!r} is not 'id<TAB>value<TAB>ms'") from None
            if channel < 0:
                raise LogError(f"{path}:{line_no}: negative channel id {channel}")
            yield line_no, channel, value, t_ms


def import_daq(
    text_path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    channel_table: str | os.PathLike | None = None,
    force: bool = False,
    conversion: DaqConversion | None = None,
) -> dict:
    """Convert a telemetry text log to an MCAP log of frames plus extra channels.

    Parameters
    ----------
    text_path : path
        The telemetry text (``id<TAB>value<TAB>ms`` lines).
    out : path
        The MCAP log to write (atomically; an existing file only with ``force``).
    channel_table : path, optional
        The lab's channel table CSV that names the ids. Default: the built-in ids of the 2015
        firmware (:data:`BUILTIN_CHANNELS`).

    Returns
    -------
    dict
        ``ticks`` (frames written), ``readings``, ``idle_zeros`` (zero readings of mapped
        channels, not used), ``mapped_channels`` (name -> frame field), ``extra_channels``
        (name -> readings), ``empty_frame_fields`` (frame fields no reading filled),
        ``unknown_ids`` (ids missing from the table, kept under their number) and
        ``channel_table`` (the table's path, or ``"built-in: "`` + :data:`BUILTIN_TABLE_SOURCE`;
        also in the log's metadata notes).
    """
    conv = conversion or DaqConversion()
    if channel_table is None:
        table, table_path = builtin_channel_table(), f"built-in: {BUILTIN_TABLE_SOURCE}"
    else:
        table, table_path = read_channel_table(channel_table), os.fspath(channel_table)
    by_name = {c.name: c.id for c in table.values()}
    field_of: dict[int, str] = {}
    for field_name, channels, _ in MAPPING:
        for name in channels:
            if name not in by_name:
                raise LogError(f"{table_path}: the channel table lacks {name}, which maps to {field_name}")
            field_of[by_name[name]] = field_name
    converters = _converters(conv)
    # Pass 1: which channels occur (the extra topics must be declared before writing).
    used: dict[int, int] = {}
    readings = 0
    for _, channel, _, _ in _readings(text_path):
        used[channel] = used.get(channel, 0) + 1
        readings += 1

    def name_of(cid: int) -> str:
        return table[cid].name if cid in table else str(cid)

    extra = sorted(name_of(c) for c in used if c not in field_of)
    unknown = sorted(c for c in used if c not in table)
    metadata = LogMetadata(
        source="ranger-daq",
        mode="walking",
        nominal_sensors=SensorSuiteParameters.ideal(conv.nominal),
        notes={
            "imported_from": os.fspath(text_path),
            "channel_table": table_path,
            "mapping": {f: list(c) for f, c, _ in MAPPING if c},
            "motor_torque_constant_nm_a": conv.motor_torque_constant_nm_a,
        },
    )
    filled: set[str] = set()
    idle_zeros = 0
    ticks = 0
    with LogWriter(out, metadata, extra_channels=extra, force=force) as log:
        block = empty_frames(1024)
        n = 0
        current_t: int | None = None
        frame_has_reading = False
        pair_last: dict[int, float] = {}
        for _, channel, value, t_ms in _readings(text_path):
            if channel not in field_of:
                log.write_extra(name_of(channel), t_ms, value)
                continue
            if value == 0.0:
                idle_zeros += 1
                continue
            if t_ms != current_t:
                if frame_has_reading:
                    n += 1
                    if n == len(block):
                        log.write_ticks(block)
                        ticks += n
                        block, n = empty_frames(1024), 0
                current_t, frame_has_reading = t_ms, False
                block[n] = empty_frames(1)[0]
                block["t_ms"][n] = t_ms
            field_name = field_of[channel]
            if field_name in _PAIRS:
                pair_last[channel] = value
                partners = [c for c, f in field_of.items() if f == field_name]
                if not all(c in pair_last for c in partners):
                    continue
                converted = math.fsum(pair_last[c] for c in partners)
            else:
                converted = converters[field_name](value)
            block[field_name][n] = converted
            filled.add(field_name)
            frame_has_reading = True
        if frame_has_reading:
            n += 1
        if n:
            log.write_ticks(block[:n])
            ticks += n
    if ticks:
        filled.add("t_ms")
    mapped = {table[c].name: f for c, f in sorted(field_of.items())}
    return {
        "ticks": ticks,
        "readings": readings,
        "idle_zeros": idle_zeros,
        "mapped_channels": mapped,
        "extra_channels": {name_of(c): k for c, k in sorted(used.items()) if c not in field_of},
        "empty_frame_fields": [f.name for f in FRAME_FIELDS if f.name not in filled],
        "unknown_ids": unknown,
        "channel_table": table_path,
    }

