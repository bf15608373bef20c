"""The RTS smoother of the EKF (``replay --smooth``): its cost against the filtered replay, and
its accuracy and consistency against the filter's over seeded standard datasets.

* Speed: ``replay LOG --estimators ekf`` against ``replay LOG --estimators ekf --smooth`` of the
  same 10 min ``balance`` log (20 s with ``--quick``), wall clock and process CPU time, each run
  once after a warm-up on a short log; target: smoothed / filtered <= 2.
* Accuracy: per dataset (``balance``, ``walking``; ``rest`` on request) and seed, the filtered
  and smoothed EKF of the batch path (:func:`ranger_est.fusion.smoothing.smooth_run`, equal to
  replay's, tested): θ RMS over the whole log and after the calibration hold, the NEES of
  [θ, θ̇, φ, φ̇] after the hold (its mean, and the fraction of ticks inside the two-sided 95 %
  χ²(4) band), and the filter's NIS over the log as replay scores it
  (:class:`ranger_est.datasets.consistency.ConsistencyScore`: the fraction of ticks with an
  update whose NIS is inside its 95 % χ² band, the mean per degree of freedom). Targets: smoothed
  θ RMS <= 0.75 x filtered; NIS in band on >= 90 % of the ticks. 10 seeds x 600 s each
  (``python benchmarks/bench_smoother.py --only accuracy --seeds 10 --seconds 600``); 1 seed x
  60 s with ``--quick``. The script uses only the public API, so the same file measures an older
  checkout (``PYTHONPATH=OLD python benchmarks/bench_smoother.py ...``).

    python benchmarks/bench_smoother.py [--quick] [--seeds N] [--seconds S] [--only speed|accuracy]
                                        [--datasets balance,walking,rest]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ranger_est.datasets import scenarios
from ranger_est.datasets.consistency import ConsistencyScore
from ranger_est.datasets.dataset import write_dataset
from ranger_est.datasets.replay import estimator_context, replay
from ranger_est.fusion import registry
from ranger_est.fusion.smoothing import smooth_run
from ranger_est.model.truth_record import model_state
from ranger_est.records import ROBOT_MODES
from ranger_est.reports.metrics import nees, nees_band

_SEED = 21
_STATE = ("theta", "theta_dot", "phi", "phi_dot")


def _timed(fn) -> tuple[float, float]:
    start, start_cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - start, time.process_time() - start_cpu


def bench_smoothing_speed(quick: bool) -> list[dict]:
    seconds = 20.0 if quick else 600.0
    with tempfile.TemporaryDirectory() as tmp:
        log, warm, out = Path(tmp) / "log.mcap", Path(tmp) / "warm.mcap", Path(tmp) / "out.mcap"
        write_dataset(warm, scenarios.generate("balance", seed=_SEED, seconds=2.0))
        replay(warm, ["ekf"], out, force=True, smooth=True)  # load the compiled kernels
        dataset = scenarios.generate("balance", seed=_SEED, seconds=seconds)
        write_dataset(log, dataset)
        ticks = len(dataset)
        del dataset
        filtered = _timed(lambda: replay(log, ["ekf"], out, force=True))
        smoothed = _timed(lambda: replay(log, ["ekf"], out, force=True, smooth=True))
    return [
        {
            "name": f"replay --smooth vs replay, ekf, {seconds:g} s balance log",
            "unit": "ticks/s",
            "ours": ticks / smoothed[0],
            "peer": ticks / filtered[0],
            "peer_name": "the filtered replay of the same log",
            "notes": (f"target peer/ours <= 2; wall {smoothed[0]:.1f} s vs {filtered[0]:.1f} s "
                      f"(ratio {smoothed[0] / filtered[0]:.2f}), CPU {smoothed[1]:.1f} s vs "
                      f"{filtered[1]:.1f} s (ratio {smoothed[1] / filtered[1]:.2f})"),
        }
    ]


def accuracy_of(name: str, seed: int, seconds: float) -> dict:
    """Filtered against smoothed EKF of one generated dataset (module docstring)."""
    data = scenarios.generate(name, seed=seed, seconds=seconds)
    estimator = registry.create("ekf", estimator_context(data.metadata))
    filtered, smoothed = smooth_run(estimator, data.frames)
    x = model_state(data.truth)
    hold = data.frames["robot_mode"] == ROBOT_MODES["cal_gyros"]
    after = np.arange(len(x)) >= (np.flatnonzero(hold)[-1] + 1 if hold.any() else 0)
    lo, hi = nees_band(4)
    row = {"dataset": name, "seed": seed, "seconds": seconds, "hold_ticks": int(np.count_nonzero(~after))}
    for label, est in (("filtered", filtered), ("smoothed", smoothed)):
        state = np.stack([est[n] for n in _STATE], axis=-1)
        err = state - x
        e2 = nees(err[after], est.covariance[after]) if after.any() else np.full(0, np.nan)
        row[label] = {
            "rmse_theta_rad": float(np.sqrt(np.mean(err[:, 0] ** 2))),
            "rmse_theta_after_hold_rad": float(np.sqrt(np.mean(err[after, 0] ** 2))) if after.any() else None,
            "mean_nees": float(np.mean(e2)) if len(e2) else None,
            "nees_in_band_fraction": float(np.mean((e2 >= lo) & (e2 <= hi))) if len(e2) else None,
        }
    score = ConsistencyScore()
    score.add_block(filtered["gated"], filtered.innovations)
    consistency = score.summary()
    row["filtered"]["nis_in_band_fraction"] = consistency["nis_in_band_fraction"]
    row["filtered"]["mean_nis_per_dof"] = consistency["mean_nis_per_dof"]
    row["ratio_rmse_theta"] = row["smoothed"]["rmse_theta_rad"] / row["filtered"]["rmse_theta_rad"]
    row["ratio_rmse_theta_after_hold"] = (row["smoothed"]["rmse_theta_after_hold_rad"]
                                          / row["filtered"]["rmse_theta_after_hold_rad"] if after.any() else None)
    return row


def accuracy_study(seeds: int, seconds: float) -> list[dict]:
    """:func:`accuracy_of` for both standard datasets over ``seeds`` seeds from 1."""
    return [accuracy_of(name, seed, seconds) for name in ("balance", "walking") for seed in range(1, seeds + 1)]


def bench_smoothing_accuracy(quick: bool) -> list[dict]:
    seeds, seconds = (1, 60.0) if quick else (10, 600.0)
    rows = accuracy_study(seeds, seconds)
    out = []
    for name in ("balance", "walking"):
        mine = [r for r in rows if r["dataset"] == name]
        ratios = [r["ratio_rmse_theta"] for r in mine]
        out.append({
            "name": f"smoothed / filtered EKF theta RMS, {name}, {seeds} x {seconds:g} s",
            "unit": "1/ratio",
            "ours": 1.0 / max(ratios),
            "peer": 1.0 / 0.75,
            "peer_name": "target ratio 0.75",
            "notes": (f"worst ratio {max(ratios):.3f}, mean {np.mean(ratios):.3f}; after the hold: worst "
                      f"{max(r['ratio_rmse_theta_after_hold'] for r in mine):.3f}"),
        })
    return out


BENCHMARKS = [bench_smoothing_speed, bench_smoothing_accuracy]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seeds", type=int, default=None, help="accuracy: seeds per dataset")
    parser.add_argument("--seconds", type=float, default=None, help="accuracy: seconds per dataset")
    parser.add_argument("--only", choices=("speed", "accuracy"), default=None)
    parser.add_argument("--datasets", default="balance,walking",
                        help="accuracy: comma-separated scenarios (balance, walking, rest)")
    args = parser.parse_args(argv)
    datasets = [d.strip() for d in args.datasets.split(",") if d.strip()]
    if args.only != "accuracy":
        for row in bench_smoothing_speed(args.quick):
            print(row["name"] + ": " + row["notes"])
    if args.only != "speed":
        seeds = args.seeds or (1 if args.quick else 10)
        seconds = args.seconds or (60.0 if args.quick else 600.0)
        rows = []
        for name in datasets:
            for seed in range(1, seeds + 1):
                rows.append(accuracy_of(name, seed, seconds))
                print(json.dumps(rows[-1]), flush=True)
        for name in datasets:
            mine = [r for r in rows if r["dataset"] == name]
            ratios = [r["ratio_rmse_theta"] for r in mine]
            nis = [r["filtered"]["nis_in_band_fraction"] for r in mine]
            print(f"{name}: smoothed/filtered theta RMS worst {max(ratios):.3f} mean {np.mean(ratios):.3f}; "
                  f"NIS in band {min(nis):.3f}-{max(nis):.3f} over {len(ratios)} seeds x {seconds:g} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
