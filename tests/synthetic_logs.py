"""Synthetic frames and truth for the dataset and replay tests (built from ranger_est.records)."""

import numpy as np

from ranger_est.datasets.dataset import Dataset
from ranger_est.datasets.metadata import LogMetadata
from ranger_est.model import RobotParameters
from ranger_est.records import FRAME_FIELDS, empty_frames, empty_truth


def make_dataset(n: int, *, dt_ms: int = 2, seed: int = 0, truth: bool = True) -> Dataset:
    """``n`` ticks: truth a smooth sway of both legs, frames seeded noise in most fields.

    ``accel_x_*`` stay NaN (hardware absent), as in the default sensor suite.
    """
    rng = np.random.default_rng(seed)
    t_s = np.arange(n) * dt_ms / 1000.0
    w = 2 * np.pi * 0.5
    tr = empty_truth(n)
    tr["t_s"] = t_s
    tr["theta_outer"] = 0.05 * np.sin(w * t_s)
    tr["theta_outer_dot"] = 0.05 * w * np.cos(w * t_s)
    tr["theta_outer_ddot"] = -0.05 * w**2 * np.sin(w * t_s)
    tr["theta_inner"] = 0.08 * np.cos(w * t_s)
    tr["theta_inner_dot"] = -0.08 * w * np.sin(w * t_s)
    tr["theta_inner_ddot"] = -0.08 * w**2 * np.cos(w * t_s)
    tr["hip_x"] = -np.sin(tr["theta_outer"])
    tr["hip_y"] = np.cos(tr["theta_outer"])
    tr["load_outer_n"] = 54.0 + rng.normal(size=n)
    tr["contact_outer"] = 1
    tr["hip_torque_nm"] = rng.normal(size=n) * 0.3
    fr = empty_frames(n)
    fr["t_ms"] = np.arange(n) * dt_ms
    for f in FRAME_FIELDS[1:]:
        if not f.name.startswith("accel_x"):
            fr[f.name] = np.round(2048 + 30 * rng.normal(size=n), 3)
    fr["contact_outer"] = 1.0
    meta = LogMetadata(
        source="scenario",
        scenario="synthetic",
        seed=seed,
        seconds=n * dt_ms / 1000.0,
        tick_period_ms=float(dt_ms),
        robot=RobotParameters(),
    )
    return Dataset(tr if truth else None, fr, meta)
