"""Channel tables of the lab's telemetry: which channel id carries which reading.

Three sources, in the order an import prefers them (:func:`ranger_est.datasets.ranger_daq.import_daq`):

1. a table the user names (``--channel-table``): the lab's CSV (:func:`read_channel_table`);
2. the file's own table: later telemetry files open with ``ID_NAME<TAB>id<TAB>`` lines before
   the readings (``ID_UI_ANG_RATE_X	145	``), the later firmware's ids
   (:class:`InFileTable` collects them while the file is read);
3. the built-in ids of the 2015 firmware (:data:`BUILTIN_CHANNELS`).

Every table maps id -> :class:`ChannelDef`; a name used by two ids is an error (its readings
could not be told apart).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass

from ..errors import LogError


@dataclass(frozen=True)
class ChannelDef:
    """One channel of a table (the lab's CSV columns; an in-file table knows id and name only)."""

    id: int
    name: str
    default: str
    source: str
    destination: str
    comment: str


def _is_name(text: str) -> bool:
    return bool(text) and all(c.isalnum() or c == "_" for c in text)


def _check_unique_names(table: dict[int, ChannelDef], where: str) -> None:
    seen: dict[str, int] = {}
    for cid, c in sorted(table.items()):
        if c.name in seen:
            raise LogError(f"{where}: channel name {c.name} is used by ids {seen[c.name]} and {cid}")
        seen[c.name] = cid


def read_channel_table(path: str | os.PathLike) -> dict[int, ChannelDef]:
    """Parse the lab's channel table CSV; ids are positions among the non-comment lines.

    ``#`` lines are comments; every other non-empty line defines one channel (columns: name,
    default value, source board, destination board(s), comment), the first being id 0.
    """
    table: dict[int, ChannelDef] = {}
    try:
        f = open(path, newline="", encoding="utf-8-sig")
    except FileNotFoundError:
        raise LogError(f"{path}: no such channel table") from None
    with f:
        try:
            for line_no, row in enumerate(csv.reader(f), start=1):
                if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
                    continue
                name = row[0].strip()
                if not _is_name(name):
                    raise LogError(f"{path}:{line_no}: {row[0]!r} is not a channel name")
                cells = [c.strip() for c in row[1:5]] + [""] * (4 - len(row[1:5]))
                table[len(table)] = ChannelDef(len(table), name, *cells)
        except (csv.Error, UnicodeDecodeError) as exc:
            raise LogError(f"{path}: not a channel table CSV ({exc})") from None
    if not table:
        raise LogError(f"{path}: the channel table defines no channel")
    _check_unique_names(table, os.fspath(path))
    return table


#: Where :data:`BUILTIN_CHANNELS` comes from.
BUILTIN_TABLE_SOURCE = "ranger-can-table-2015-09-27.csv, the Ruina lab's channel table"

#: Channel id -> name in the 2015 firmware (:data:`BUILTIN_TABLE_SOURCE`; ids are positions
#: among its non-comment lines): every channel the import maps, the timestamp, the IMU's other
#: channels and the robot's own estimator outputs (``EST_*``, kept as extra channels).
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
    179: "EST_STATE_TH0",
    180: "EST_STATE_TH1",
    181: "EST_STATE_PHI0",
    182: "EST_STATE_PHI1",
    183: "EST_STATE_DTH0",
    184: "EST_STATE_DTH1",
    185: "EST_STATE_DPHI0",
    186: "EST_STATE_DPHI1",
    188: "EST_STATE_TH0_GYRO",
    189: "EST_STATE_TH0_IMU",
    192: "EST_LAST_STEP_LENGTH",
    193: "EST_LAST_STEP_ANGLE",
}


def builtin_channel_table() -> dict[int, ChannelDef]:
    """:data:`BUILTIN_CHANNELS` as a channel table (only id and name are known)."""
    return {i: ChannelDef(i, name, "", "", "", "") for i, name in BUILTIN_CHANNELS.items()}


#: Prefix of a channel-table line inside a telemetry file.
IN_FILE_PREFIX = "ID_"


class InFileTable:
    """The ``ID_NAME<TAB>id<TAB>`` lines at the top of a telemetry file, collected line by line."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = path
        self.table: dict[int, ChannelDef] = {}
        self.lines = 0

    @staticmethod
    def is_table_line(parts: list[str]) -> bool:
        """Whether the tab-separated fields of a line are a table line (first starts with ID_)."""
        return parts[0].startswith(IN_FILE_PREFIX)

    def add(self, parts: list[str], line_no: int) -> None:
        """Add one table line (fields of the line); names the line when it is malformed."""
        fields = [p.strip() for p in parts]
        while fields and fields[-1] == "":
            fields.pop()
        name = fields[0][len(IN_FILE_PREFIX):]
        if len(fields) != 2 or not _is_name(name):
            raise LogError(f"{self.path}:{line_no}: a channel-table line must be 'ID_NAME<TAB>id<TAB>', "
                           f"found {parts!r}")
        try:
            cid = int(fields[1])
        except ValueError:
            raise LogError(f"{self.path}:{line_no}: channel id {fields[1]!r} of {name} is not an integer") from None
        if cid < 0:
            raise LogError(f"{self.path}:{line_no}: negative channel id {cid} for {name}")
        if cid in self.table:
            raise LogError(f"{self.path}:{line_no}: channel id {cid} is defined twice "
                           f"({self.table[cid].name} and {name})")
        for other in self.table.values():
            if other.name == name:
                raise LogError(f"{self.path}:{line_no}: channel name {name} is used by ids {other.id} and {cid}")
        self.table[cid] = ChannelDef(cid, name, "", "", "", "")
        self.lines += 1
