"""The standard datasets of the benchmark: every registered scenario, and the derived ones.

A derived dataset (:data:`DERIVED_DATASETS`) is a registered scenario whose operator mode
timeline is rewritten, e.g. ``rest-standby``: the paper's Table 3/4 conditions (gyro
calibration at rest, then balance standby, where the estimator integrates).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from ..datasets import scenarios
from ..datasets.dataset import Dataset
from ..records import ROBOT_MODES


@dataclass(frozen=True)
class DerivedDataset:
    """A dataset the report derives from a registered scenario by the operator's mode timeline.

    The frames and truth are the scenario's own; only ``robot_mode`` (the firmware state an
    operator sets with the buttons, not a sensor reading) is rewritten: ``cal_gyros`` for the
    first ``calibration_s`` seconds, ``standby`` after.

    Attributes
    ----------
    scenario : str
        The registered scenario generated.
    calibration_s : float
        Length of the gyro calibration, s.
    summary : str
    """

    scenario: str
    calibration_s: float
    summary: str

    def generate(self, seed: int, seconds: float, *, overrides: Mapping[str, object] | None = None) -> Dataset:
        """``seconds`` of integration after the calibration (ticks from 0 to calibration + seconds);
        ``overrides``: robot and sensor parameters (:func:`ranger_est.datasets.scenarios.generate`)."""
        scenarios.check_duration(seconds)
        data = scenarios.generate(self.scenario, seed, seconds + self.calibration_s, overrides=overrides)
        frames = data.frames.copy()
        t_s = frame_times_s(frames)
        frames["robot_mode"] = np.where(
            t_s < self.calibration_s - 1e-9, ROBOT_MODES["cal_gyros"], ROBOT_MODES["standby"]
        )
        notes = dict(data.metadata.notes, derived_by="ranger_est.reports.standard_datasets",
                     robot_mode=f"cal_gyros for {self.calibration_s:g} s, then standby")
        return Dataset(data.truth, frames, replace(data.metadata, notes=notes))


#: The paper's Table 3 and 4 conditions: the robot at rest, gyro calibration, then balance
#: standby, where the estimator integrates (Section 5). 2 s of calibration is the closed loop's
#: ``HandlingProcedure.calibration_s`` default (assumption).
DERIVED_DATASETS = {
    "rest-standby": DerivedDataset(
        "rest", 2.0, "rest, gyro calibration for 2 s, then standby (the paper's Table 3/4 conditions)"
    ),
}


def frame_times_s(frames: np.ndarray) -> np.ndarray:
    """Time of each frame since the first one, s, shape (n,) (from the robot clock ``t_ms``)."""
    t_ms = frames["t_ms"].astype(np.int64)
    return (t_ms - t_ms[0]) / 1000.0 if len(t_ms) else np.zeros(0)


def available_datasets() -> dict[str, str]:
    """Standard datasets: every registered scenario, each derived one after its scenario."""
    out = {}
    for name, summary in scenarios.available().items():
        out[name] = summary
        out.update({d: v.summary for d, v in DERIVED_DATASETS.items() if v.scenario == name})
    return out


def generate_dataset(name: str, seed: int, seconds: float, *,
                     overrides: Mapping[str, object] | None = None) -> Dataset:
    """A standard dataset: a registered scenario or a :data:`DERIVED_DATASETS` entry.

    ``overrides`` maps robot and sensor parameter paths to values, e.g. ``{"robot.m_b": 2.6}``
    (:mod:`ranger_est.datasets.overrides`); they are recorded in the log's metadata.
    """
    if name in DERIVED_DATASETS:
        return DERIVED_DATASETS[name].generate(seed, seconds, overrides=overrides)
    return scenarios.generate(name, seed, seconds, overrides=overrides)


def resolve_datasets(names: Iterable[str] = ()) -> list[str]:
    """Dataset names to report (given ones checked, or all of :func:`available_datasets`)."""
    known = available_datasets()
    names = list(names) or list(known)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"unknown dataset(s) {', '.join(unknown)}; registered: {', '.join(known)}")
    return names

