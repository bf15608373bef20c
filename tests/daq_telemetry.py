"""Seeded synthetic telemetry in the lab's DAQ text format, with the real files' features.

No real telemetry ships with the project; issue 12 describes the lab's files, and these
generators reproduce what matters about them:

* :func:`rest_telemetry`: the 2015 robot standing idle with its feet unloaded (heel pair sums
  about 700, off the ground), about 22 s, 284 channel ids (0-282 of the 2015 table and 283,
  which the table lacks), each channel read about every 185 ms at its own phase, readings
  stamped on CAN packets about 16 ms apart (many channels share a timestamp), written round by
  round in channel order so lines are not in time order across channels; the outer gyro
  (UI_ANG_RATE_X) with an uncalibrated offset of -0.0106 rad/s, the firmware's ankle zero (the
  inner ankle reads 1.647 rad), the robot's own estimate EST_STATE_TH0 holding -0.034 rad, idle
  channels logging 0.
* :func:`walking_snapshot_telemetry`: a later firmware's file with its own channel table at the
  top (``ID_NAME<TAB>id<TAB>`` lines; two channels inserted before EST_STATE_TH0, which becomes
  id 181), a snapshot of every channel about once a second while walking, and the heel-strike
  times of the gait (the answer a step count must give).

Run as a script to write the files: ``python tests/daq_telemetry.py OUTDIR [--seed K]``.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Ids of the 2015 firmware (ranger-can-table-2015-09-27.csv) used here.
ID = {
    "MCH_ANGLE": 14, "MCH_COMMAND_CURRENT": 18, "MCH_ANG_RATE": 21, "MCFO_RIGHT_ANKLE_ANGLE": 37,
    "MCFO_COMMAND_CURRENT": 45, "MCFO_LEFT_HEEL_SENSE": 49, "MCFO_RIGHT_HEEL_SENSE": 50,
    "MCFO_RIGHT_ANKLE_RATE": 59, "MCFI_MID_ANKLE_ANGLE": 65, "MCFI_COMMAND_CURRENT": 73,
    "MCFI_LEFT_HEEL_SENSE": 77, "MCFI_RIGHT_HEEL_SENSE": 78, "MCFI_ANKLE_RATE": 87,
    "UI_ROLL": 142, "UI_PITCH": 143, "UI_ANG_RATE_X": 145, "UI_ANG_RATE_Y": 146,
    "UI_ANG_RATE_Z": 147, "EST_CONTACT_OUTER": 177, "EST_CONTACT_INNER": 178, "EST_STATE_TH0": 179,
}

#: The rest log's constants (issue 12's measurements of the real file).
GYRO_OFFSET_RAD_S = -0.0106
GYRO_NOISE_RAD_S = 0.0051  # |noise| 60 / 90 % bounds 0.0043 / 0.0084 rad/s for white Gaussian noise
INNER_ANKLE_READING_RAD = 1.647
OUTER_ANKLE_READING_RAD = 1.612
ROBOT_THETA_RAD = -0.034
HIP_RAD = 0.021
UNKNOWN_ID = 283


@dataclass(frozen=True)
class Telemetry:
    """A generated file's readings (in the order written) and what the generator knows.

    Attributes
    ----------
    lines : list of (id, value, t_ms)
        The readings in file order.
    header : list of str
        Channel-table lines written before the readings (empty: none).
    heel_strikes_s : ndarray
        Times of the gait's heel-strikes, s (walking only).
    gyro_readings_rad_s : ndarray
        The UI_ANG_RATE_X values written, in time order (rest only).
    """

    lines: list[tuple[int, float, int]]
    header: list[str]
    heel_strikes_s: np.ndarray
    gyro_readings_rad_s: np.ndarray

    def write(self, path: Path) -> Path:
        text = "".join(f"{h}\n" for h in self.header)
        text += "".join(f"{c}\t{_value_text(v)}\t{t}\n" for c, v, t in self.lines)
        Path(path).write_text(text, encoding="utf-8")
        return Path(path)


def _value_text(value: float) -> str:
    return "0" if value == 0.0 else repr(float(value))


def _rest_value(cid: int, rng: np.random.Generator) -> float:
    """One reading of channel ``cid`` of the robot at rest, feet unloaded."""
    if cid == ID["UI_ANG_RATE_X"]:
        return GYRO_OFFSET_RAD_S + GYRO_NOISE_RAD_S * rng.standard_normal()
    if cid in (ID["UI_ANG_RATE_Y"], ID["UI_ANG_RATE_Z"]):
        return 0.004 * rng.standard_normal()
    if cid == ID["MCH_ANGLE"]:
        return HIP_RAD + 2e-4 * rng.standard_normal()
    if cid in (ID["MCH_ANG_RATE"], ID["MCFO_RIGHT_ANKLE_RATE"], ID["MCFI_ANKLE_RATE"]):
        return 0.002 * rng.standard_normal()
    if cid == ID["MCFO_RIGHT_ANKLE_ANGLE"]:
        return OUTER_ANKLE_READING_RAD + 1e-4 * rng.standard_normal()
    if cid == ID["MCFI_MID_ANKLE_ANGLE"]:
        return INNER_ANKLE_READING_RAD + 1e-4 * rng.standard_normal()
    if cid in (ID["MCFO_LEFT_HEEL_SENSE"], ID["MCFO_RIGHT_HEEL_SENSE"], ID["MCFI_LEFT_HEEL_SENSE"],
               ID["MCFI_RIGHT_HEEL_SENSE"]):
        return float(round(350 + 15 * rng.standard_normal()))
    if cid in (ID["EST_CONTACT_OUTER"], ID["EST_CONTACT_INNER"]):
        return 700.0 + 5 * rng.standard_normal()
    if cid == ID["EST_STATE_TH0"]:
        return ROBOT_THETA_RAD
    if cid in (ID["UI_ROLL"], ID["UI_PITCH"]):
        return 0.01 + 1e-4 * rng.standard_normal()
    if cid == UNKNOWN_ID:
        return 1.0
    return 0.0  # idle channels (commands at rest included) log zeros


def rest_telemetry(seed: int = 0, seconds: float = 22.0, *, period_ms: float = 185.0,
                   packet_ms: float = 16.0, heel_glitch: bool = False) -> Telemetry:
    """The idle 2015 robot, feet unloaded (module docstring).

    Parameters
    ----------
    seed : int
    seconds : float
        Length of the log, s.
    period_ms : float
        Mean interval between two readings of one channel, ms (the real file: about 185).
    packet_ms : float
        Spacing of the timestamps readings are stamped with, ms (the real file's 1,400 frames in
        22 s).
    heel_glitch : bool
        Put one reading of 65535 (a saturated 16-bit value) on MCFO_LEFT_HEEL_SENSE, which makes
        the outer pair sum implausible.
    """
    rng = np.random.default_rng(seed)
    packets = np.arange(0.0, seconds * 1000.0, packet_ms) + rng.uniform(-1.0, 1.0, size=int(
        math.ceil(seconds * 1000.0 / packet_ms)))
    packets = np.round(packets).astype(np.int64) + 1000  # the clock does not start at 0
    ids = list(range(UNKNOWN_ID + 1))
    phase = {c: rng.uniform(0.0, period_ms) for c in ids}
    rounds = int(seconds * 1000.0 / period_ms)
    lines: list[tuple[int, float, int]] = []
    gyro: list[tuple[int, float]] = []
    for r in range(rounds):
        for c in ids:  # one round, written in channel order: times go back and forth
            t_read = r * period_ms + phase[c] + rng.uniform(-4.0, 4.0)
            k = int(np.clip(round(t_read / packet_ms), 0, len(packets) - 1))
            value = _rest_value(c, rng)
            if heel_glitch and c == ID["MCFO_LEFT_HEEL_SENSE"] and r == rounds // 2:
                value = 65535.0
            lines.append((c, value, int(packets[k])))
            if c == ID["UI_ANG_RATE_X"]:
                gyro.append((int(packets[k]), value))
    gyro.sort(key=lambda p: p[0])
    return Telemetry(lines, [], np.zeros(0), np.array([v for _, v in gyro]))


# ---------------------------------------------------------------------------------------------
# walking snapshots of a later firmware

#: Channels of the later firmware's file, in table order: the 2015 names, with two channels
#: inserted before EST_STATE_TH0 (so it is id 181 there, 179 in the 2015 table).
LATER_CHANNELS: tuple[tuple[str, int], ...] = (
    ("MCH_ANGLE", 14), ("MCH_COMMAND_CURRENT", 18), ("MCH_ANG_RATE", 21),
    ("MCFO_RIGHT_ANKLE_ANGLE", 37), ("MCFO_COMMAND_CURRENT", 45), ("MCFO_LEFT_HEEL_SENSE", 49),
    ("MCFO_RIGHT_HEEL_SENSE", 50), ("MCFO_RIGHT_ANKLE_RATE", 59), ("MCFI_MID_ANKLE_ANGLE", 65),
    ("MCFI_COMMAND_CURRENT", 73), ("MCFI_LEFT_HEEL_SENSE", 77), ("MCFI_RIGHT_HEEL_SENSE", 78),
    ("MCFI_ANKLE_RATE", 87), ("UI_ROLL", 142), ("UI_PITCH", 143), ("UI_ANG_RATE_X", 145),
    ("UI_ANG_RATE_Y", 146), ("UI_ANG_RATE_Z", 147), ("EST_CONTACT_OUTER", 177),
    ("EST_CONTACT_INNER", 178), ("EST_STEP_COUNT", 179), ("EST_STEP_TIME", 180),
    ("EST_STATE_TH0", 181), ("EST_STATE_TH1", 182),
)

#: The walking snapshot log's gait: a step every STEP_S, double stance DOUBLE_S, first strike
#: (outer legs) at FIRST_STRIKE_S. Every stance (STEP_S + DOUBLE_S) and swing
#: (STEP_S - DOUBLE_S) lasts longer than the longest snapshot interval, so each is read at least
#: once and a count from the contacts is exact.
STEP_S = 1.3
DOUBLE_S = 0.1
FIRST_STRIKE_S = 1.0


def _stance(t_s: float, leg: int) -> bool:
    """Whether leg 0 (outer) or 1 (inner) is loaded at ``t_s``."""
    since = (t_s - FIRST_STRIKE_S - leg * STEP_S) % (2 * STEP_S)
    return since < STEP_S + DOUBLE_S


def walking_snapshot_telemetry(seed: int = 0, seconds: float = 30.0, *, snapshot_ms: float = 1000.0
                               ) -> Telemetry:
    """Snapshots of every channel about once a second while walking (module docstring)."""
    rng = np.random.default_rng(seed)
    header = [f"ID_{name}\t{cid}\t" for name, cid in LATER_CHANNELS]
    n_snap = int((seconds * 1000.0 - 1000.0) / snapshot_ms) + 1
    times = 500.0 + snapshot_ms * np.arange(n_snap) + rng.uniform(-30.0, 30.0, n_snap)
    w = math.pi / STEP_S
    lines = []
    for t_ms in np.round(times).astype(np.int64):
        t = t_ms / 1000.0
        theta = 0.2 * math.sin(w * (t - FIRST_STRIKE_S))
        values = {
            "MCH_ANGLE": -2 * theta, "MCH_ANG_RATE": -2 * 0.2 * w * math.cos(w * (t - FIRST_STRIKE_S)),
            "UI_ANG_RATE_X": 0.2 * w * math.cos(w * (t - FIRST_STRIKE_S)) + 0.005 * rng.standard_normal(),
            "UI_ANG_RATE_Y": 0.01 * rng.standard_normal(), "UI_ANG_RATE_Z": 0.01 * rng.standard_normal(),
            "UI_ROLL": 0.01, "UI_PITCH": theta, "EST_STATE_TH0": theta, "EST_STATE_TH1": -theta,
            "MCFO_RIGHT_ANKLE_ANGLE": 1.60 + 0.1 * (1 + math.sin(w * t)),
            "MCFI_MID_ANKLE_ANGLE": 1.63 + 0.1 * (1 + math.cos(w * t)),
            "MCFO_RIGHT_ANKLE_RATE": 0.1 * w * math.cos(w * t), "MCFI_ANKLE_RATE": -0.1 * w * math.sin(w * t),
            "MCH_COMMAND_CURRENT": 0.5 * math.sin(w * t), "MCFO_COMMAND_CURRENT": 0.2,
            "MCFI_COMMAND_CURRENT": 0.2, "EST_STEP_COUNT": 0.0, "EST_STEP_TIME": STEP_S,
        }
        for leg, prefix in ((0, "MCFO"), (1, "MCFI")):
            loaded = _stance(t, leg)
            total = (7000.0 if loaded else 700.0) + 40 * rng.standard_normal()
            values[f"{prefix}_LEFT_HEEL_SENSE"] = float(round(total / 2))
            values[f"{prefix}_RIGHT_HEEL_SENSE"] = float(round(total / 2))
            values["EST_CONTACT_OUTER" if leg == 0 else "EST_CONTACT_INNER"] = total
        for name, cid in LATER_CHANNELS:  # one snapshot, channel order, a few ms apart
            lines.append((cid, values[name], int(t_ms) + int(rng.integers(0, 3))))
    strikes = FIRST_STRIKE_S + STEP_S * np.arange(int(seconds / STEP_S) + 1)
    first, last = lines[0][2] / 1000.0, lines[-1][2] / 1000.0
    return Telemetry(lines, header, strikes[(strikes > first) & (strikes <= last)], np.zeros(0))


def main() -> None:
    parser = argparse.ArgumentParser(description="write the synthetic DAQ telemetry files")
    parser.add_argument("outdir", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    args.outdir.mkdir(parents=True, exist_ok=True)
    for name, log in (("rest-2015.txt", rest_telemetry(args.seed)),
                      ("walking-snapshots.txt", walking_snapshot_telemetry(args.seed))):
        print(log.write(args.outdir / name))


if __name__ == "__main__":
    main()
