"""The complementary filter: batch and streaming throughput, and (``--accuracy``) the figures of
``docs/fusion.md``.

Throughput (``BENCHMARKS``, via ``benchmarks/run.py``):

* Batch: :meth:`ComplementaryFilter.run` over the frames of a ``walking`` scenario (tiled to a
  long array), ticks/s, best of three. Target: >= 1 million ticks/s.
* Streaming: :meth:`ComplementaryFilter.step` one frame at a time (the closed loop's call),
  ticks/s and microseconds per tick. Target: <= 20 us per tick.

The peer of both is the same filter as a plain Python per-tick loop: the kernel's ``tick``
interpreted (:meth:`ComplementaryFilter.step_interpreted`), on the first frames of the same data.

Accuracy (``python benchmarks/bench_complementary.py --accuracy``): the ``walking`` dataset for
ten minutes against the legacy estimator (and the EKF where registered), RMS of the stance and
swing leg angles and of both absolute leg angles; the ``balance`` dataset for ten minutes, mean
|delta theta| over seeds at 10 s and at 600 s, beside the EKF and the legacy estimator; and the
Z-only filter with no absolute reference (calibrated at rest first), the honest limit.
Deterministic (seeded); takes several minutes.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from timing import estimator_rows, interpreted_ticks_per_s

from ranger_est.control.lqr import PAPER_FINAL_DESIGN
from ranger_est.datasets import scenarios
from ranger_est.datasets.replay import estimator_context
from ranger_est.fusion import available, create
from ranger_est.fusion.base import EstimatorContext
from ranger_est.fusion.complementary import ComplementaryFilter, ComplementaryParameters
from ranger_est.fusion.legacy import LegacyEstimator
from ranger_est.model.parameters import RobotParameters
from ranger_est.model.truth_record import balance_truth
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import SensorSuite, SensorSuiteParameters
from ranger_est.sim.balance_truth import generate_balance_truth

_SEED = 5
DT = 0.001


def _frames(quick: bool) -> np.ndarray:
    return scenarios.generate("walking", seed=_SEED, seconds=10.0 if quick else 60.0).frames


def bench_complementary(quick: bool) -> list[dict]:
    frames = _frames(quick)
    return estimator_rows(
        "complementary", ComplementaryFilter(), frames, quick=quick,
        n_step=len(frames) if quick else 4 * len(frames) // 6,
        peer_ticks_per_s=interpreted_ticks_per_s(ComplementaryFilter().step_interpreted, frames, 500 if quick else 3000),
        peer_name="same filter, plain Python per-tick loop",
        batch_target=">= 1e6 ticks/s", step_target_us=20.0, tile=10 if quick else 20,
    )


BENCHMARKS = [bench_complementary]


# ---------------------------------------------------------------------------------------------
# Accuracy figures of docs/fusion.md
# ---------------------------------------------------------------------------------------------


def _joined(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    out = np.concatenate([first, second])
    out["t_s"] = np.arange(len(out)) * DT
    return out


def _rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def walking_figures(seconds: float, seeds, estimators) -> list[dict]:
    """RMS leg-angle errors over the ``walking`` dataset (hold, ramp, walk), per estimator."""
    rows = []
    for seed in seeds:
        ds = scenarios.generate("walking", seed, seconds)
        truth = ds.truth
        context = estimator_context(ds.metadata)
        inner = truth["stance"] == 1
        stance = np.where(inner, truth["theta_inner"], truth["theta_outer"])
        swing = np.where(inner, truth["theta_outer"], truth["theta_inner"])
        walk = slice(int(round(scenarios.HOLD_S / DT)), None)  # from the end of the calibration hold
        for name in estimators:
            e = create(name, context).run(ds.frames)
            outer = (e["theta"] - truth["theta_outer"])[walk]
            leg_inner = (e["theta"] + e["phi"] - truth["theta_inner"])[walk]
            minutes = [_rms(outer[k:k + 60000]) for k in range(0, len(outer) - 59999, 60000)]
            agree = e["stance"][walk] == truth["stance"][walk]
            rows.append({
                "seed": seed, "estimator": name,
                "stance_rms_rad": _rms((e["stance_leg_angle"] - stance)[walk]),
                "swing_rms_rad": _rms((e["swing_leg_angle"] - swing)[walk]),
                "stance_rms_agreeing_labels_rad": _rms((e["stance_leg_angle"] - stance)[walk][agree]),
                "swing_rms_agreeing_labels_rad": _rms((e["swing_leg_angle"] - swing)[walk][agree]),
                "outer_rms_rad": _rms(outer), "inner_rms_rad": _rms(leg_inner),
                "outer_rms_first_minute_rad": minutes[0], "outer_rms_last_minute_rad": minutes[-1],
                "label_mismatch": float(np.mean(~agree)),
            })
    return rows


def balance_figures(seconds: float, seeds, estimators) -> dict:
    """Mean over seeds of |delta theta| at 10 s and at the end, on the ``balance`` dataset."""
    marks = {name: [] for name in estimators}
    for seed in seeds:
        ds = scenarios.generate("balance", seed, seconds)
        context = estimator_context(ds.metadata)
        for name, options in estimators.items():
            base = name.split(" ")[0]
            est = create(base, EstimatorContext(context.robot, context.sensors, context.mode, options))
            err = np.abs(est.run(ds.frames)["theta"] - ds.truth["theta_outer"])
            marks[name].append((err[10000], err[-1], float(np.mean(err[10000:]))))
    return {name: np.mean(np.array(v), axis=0).tolist() for name, v in marks.items()}


def unreferenced_balance(seconds: float, seeds) -> dict:
    """Z-only, no pendulum, calibrated at rest: |delta theta| at 10 s and at the end, with legacy."""
    robot = PAPER_FINAL_DESIGN.plant(RobotParameters())
    rows = {"complementary (no reference)": [], "legacy": []}
    for seed in seeds:
        rng = np.random.default_rng(seed)
        n = 1500
        rest = balance_truth(robot, np.arange(n) * DT, np.zeros((n, 4)), np.zeros((n, 4)), np.zeros(n))
        truth = _joined(rest, generate_balance_truth(seconds, rng, dt_s=DT))
        run = SensorSuite().simulate(truth, rng)
        run.frames["robot_mode"] = ROBOT_MODES["balance"]
        run.frames["robot_mode"][:n] = ROBOT_MODES["cal_gyros"]
        cf = ComplementaryFilter(SensorSuiteParameters(), ComplementaryParameters(use_pendulum=False), robot,
                                 mode="balance")
        for name, est in (("complementary (no reference)", cf), ("legacy", LegacyEstimator(mode="balance"))):
            err = np.abs(est.run(run.frames)["theta"] - truth["theta_outer"])[n:]
            rows[name].append((err[10000], err[-1]))
    return {name: np.mean(np.array(v), axis=0).tolist() for name, v in rows.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="complementary filter accuracy figures (docs/fusion.md)")
    parser.add_argument("--accuracy", action="store_true", help="compute the accuracy figures")
    parser.add_argument("--seconds", type=float, default=600.0, help="duration of each trial, s")
    parser.add_argument("--walking-seeds", default="1,2", help="comma-separated seeds")
    parser.add_argument("--balance-seeds", default="0,1,2,3,4,5,6,7,8,9", help="comma-separated seeds")
    args = parser.parse_args(argv)
    if not args.accuracy:
        for row in bench_complementary(quick=True):
            print(row)
        return 0
    walking_seeds = [int(s) for s in args.walking_seeds.split(",")]
    balance_seeds = [int(s) for s in args.balance_seeds.split(",")]
    fused = ["complementary", "legacy"] + (["ekf"] if "ekf" in available() else [])
    print(f"walking dataset, {args.seconds:.0f} s, seeds {walking_seeds}")
    for row in walking_figures(args.seconds, walking_seeds, fused):
        print("  " + ", ".join(f"{k} {v:.5f}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()))
    estimators = {"complementary": {}, "complementary (pendulum off)": {"use_pendulum": False},
                  "legacy": {}}
    if "ekf" in available():
        estimators["ekf"] = {}
    print(f"balance dataset, {args.seconds:.0f} s, seeds {balance_seeds}: mean |dtheta| at 10 s, at end, "
          "mean after 10 s")
    for name, v in balance_figures(args.seconds, balance_seeds, estimators).items():
        print(f"  {name:<45} {v[0]:.5f}  {v[1]:.5f}  {v[2]:.5f}")
    print("balance, Z only, no absolute reference, calibrated at rest: mean |dtheta| at 10 s, at end")
    for name, v in unreferenced_balance(args.seconds, balance_seeds).items():
        print(f"  {name:<45} {v[0]:.5f}  {v[1]:.5f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
