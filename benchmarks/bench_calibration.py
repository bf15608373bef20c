"""Calibration from a log against the simulated truth over seeded walking logs (issue 13).

For each seed: generate the walking scenario, ``calibrate`` it (timed), compare each identified
parameter with the suite's truth of the same quantity (``datasets.calibration_truth``) as the
normalized error (estimate - truth) / sigma, and replay the EKF over the log with the nominal
priors and with the calibration (theta RMS against the truth). Prints one JSON document:
per-parameter normalized errors, their mean and standard deviation over the seeds (about 0 and
1 when sigma is honest), the two RMS figures per seed, and the calibrate times.

    python benchmarks/bench_calibration.py --seeds 10 --seconds 600      # docs/fusion.md figures

Through ``benchmarks/run.py`` (``BENCHMARKS``): the speed of ``calibrate`` on one walking log, in
log seconds per wall second, against the filtered EKF replay of the same frames measured in the
same run (calibration smooths the EKF over the log and fits the rest, so it costs a few replays).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
from timing import best_of, load_average

from ranger_est import strict_json
from ranger_est.datasets.calibration_truth import true_calibration
from ranger_est.datasets.replay import estimator_context
from ranger_est.datasets.scenarios import generate
from ranger_est.fusion.calibration import calibrate
from ranger_est.fusion.ekf import ExtendedKalmanEstimator
from ranger_est.model.truth_record import model_state


def _theta_rms(context, dataset, start: int) -> float:
    estimates = ExtendedKalmanEstimator(context).run(dataset.frames)
    theta_true = model_state(dataset.truth)[:, 0]
    error = estimates.records["theta"][start:] - theta_true[start:]
    return float(np.sqrt(np.mean(error**2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="walking")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--seconds", type=float, default=600.0)
    args = parser.parse_args()
    z: dict[str, list[float]] = {}
    runs = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        dataset = generate(args.scenario, seed, args.seconds)
        context = estimator_context(dataset.metadata)
        started = time.perf_counter()
        cal = calibrate(dataset.frames, context)
        seconds = time.perf_counter() - started
        truth = true_calibration(dataset, cal.release_tick)
        start = cal.release_tick or 0
        rms_nominal = _theta_rms(context, dataset, start)
        rms_calibrated = _theta_rms(replace(context, calibration=cal), dataset, start)
        errors = {n: (v.value - truth[n]) / v.sigma for n, v in cal.values.items() if v.identified and v.sigma > 0}
        for n, e in errors.items():
            z.setdefault(n, []).append(e)
        runs.append({"seed": seed, "calibrate_s": seconds, "theta_rms_nominal_rad": rms_nominal,
                     "theta_rms_calibrated_rad": rms_calibrated, "normalized_errors": errors,
                     "sigmas": {n: v.sigma for n, v in cal.values.items() if v.identified}})
    summary = {n: {"mean": float(np.mean(v)), "std": float(np.std(v, ddof=1)) if len(v) > 1 else None,
                   "max_abs": float(np.max(np.abs(v))), "n": len(v)} for n, v in z.items()}
    print(strict_json.dumps({"scenario": args.scenario, "seconds": args.seconds, "seeds": args.seeds,
                             "normalized_errors": summary, "runs": runs}))


def bench_calibrate_speed(quick: bool) -> list[dict]:
    seconds = 30.0 if quick else 120.0
    dataset = generate("walking", 1, seconds)
    context = estimator_context(dataset.metadata)
    ExtendedKalmanEstimator(context).run(dataset.frames[:100])  # compile before timing
    replay_s, _ = best_of(lambda: ExtendedKalmanEstimator(context).run(dataset.frames), 1 if quick else 2)
    calibrate_s, _ = best_of(lambda: calibrate(dataset.frames, context), 1)
    return [{
        "name": f"calibrate, walking log of {seconds:g} s",
        "unit": "log-s/s",
        "ours": seconds / calibrate_s,
        "peer": seconds / replay_s,
        "peer_name": "filtered EKF replay (ExtendedKalmanEstimator.run), same frames",
        "notes": f"calibrate {calibrate_s:.1f} s, replay {replay_s:.2f} s wall, load {load_average():.1f}",
    }]


BENCHMARKS = [bench_calibrate_speed]


if __name__ == "__main__":
    main()
