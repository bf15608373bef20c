"""``ranger-est balance``: closed-loop balance with an estimator in the loop, seeded Monte Carlo.

    ranger-est balance --estimator ekf --controller robust --trials 20 --json
    ranger-est balance --estimator ekf --controller robust --friction hardware --model-error 0.1,0.01
    ranger-est balance --compare --out results/balance       # the main job: the nominal robot and the robot as it is
    ranger-est balance --compare --full --out results/full   # the full study: every controller, 60 s trials
    ranger-est balance --compare --estimators ekf,truth --controllers robust --friction hardware --out DIR
    ranger-est balance --estimator ekf --trials 200 --scheduler tcp://HOST:8786   # on a Dask cluster
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import time
from collections.abc import Iterator
from concurrent.futures import Executor
from dataclasses import replace

from ..control.designs import available as controllers_available
from ..fusion.registry import available as estimators_available
from ..loop.config import (
    FRICTION_SETTINGS,
    RELEASES,
    ClosedLoopConfig,
    HandlingProcedure,
    ModelError,
)
from ..loop.monte_carlo import compare_studies, run_study, summarize
from ..sensors.profiles import DEFAULT_PROFILE
from .common import add_calibration_option, add_plugin_option, print_json, read_calibration_option

#: Estimators ``--compare`` runs when they are registered.
COMPARE_ESTIMATORS = ("truth", "legacy", "complementary", "ekf")
#: The default study's controllers: the paper's final design and the robust one, the two that
#: tell the paper's story (docs/closed_loop.md, "The main job's size"), with its trial length, s,
#: and trials per pair (16: a Wilson 95 % interval of at most +-20 %, README).
COMPARE_CONTROLLERS = ("lqr", "robust")
COMPARE_SECONDS = 30.0
COMPARE_TRIALS = 16
#: ``--compare --full``: every controller, 60 s trials (the default study before this change, CHANGELOG).
FULL_CONTROLLERS = ("standby", "lqr", "lqr-relaxed", "lqr-theta", "lqg", "robust")
FULL_SECONDS = 60.0
#: Trial length of a single study, s.
SINGLE_SECONDS = 60.0
#: The main job's second table, the robot as it is: the estimators that use the robot's sensors
#: and the oracle, with the paper's controller and the robust one (fewer pairs than the nominal
#: table, to keep the main job's time: docs/closed_loop.md).
ROBOT_ESTIMATORS = ("truth", "complementary", "ekf")
ROBOT_CONTROLLERS = ("lqr", "robust")


def register(subparsers) -> None:
    """Add the ``balance`` command."""
    p = subparsers.add_parser(
        "balance",
        help="closed-loop balance trials with an estimator in the loop (Monte Carlo)",
        description=(
            "Simulate the paper's procedure (hold for gyro calibration, balance mode, release) with "
            "the nonlinear plant, hip actuator (saturation, backlash), sensor suite, estimator and "
            "controller in the loop, over seeded trials. Estimators: " + ", ".join(estimators_available())
            + ". Controllers: " + ", ".join(controllers_available()) + "."
        ),
    )
    p.add_argument("--estimator", help="estimator in the loop (required unless --compare)")
    p.add_argument("--controller", default="lqr", help="controller (default: lqr, the paper's final design)")
    p.add_argument("--compare", action="store_true",
                   help="estimators x controllers on the same trials; writes tables, figures, a log "
                        f"(default: {', '.join(COMPARE_CONTROLLERS)}, {COMPARE_SECONDS:g} s trials)")
    p.add_argument("--full", action="store_true",
                   help=f"--compare: the full study, every controller ({', '.join(FULL_CONTROLLERS)}) and "
                        f"{FULL_SECONDS:g} s trials; --controllers, --seconds, --trials still override")
    p.add_argument("--out", help="output directory of --compare")
    p.add_argument("--force", action="store_true", help="overwrite existing --compare outputs")
    p.add_argument("--trials", type=int, default=None,
                   help=f"trials per pair (default: 20; --compare: {COMPARE_TRIALS})")
    p.add_argument("--seconds", type=float, default=None,
                   help="time a trial must stay up after the release to count as balanced, s (default "
                        f"{SINGLE_SECONDS:g}; --compare: {COMPARE_SECONDS:g}; --compare --full: {FULL_SECONDS:g})")
    p.add_argument("--seed", type=int, default=0, help="study seed (default 0)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: the cores available; 1 runs in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the trials on a Dask cluster: the scheduler's address, e.g. "
                        "tcp://10.0.0.5:8786 (needs dask.distributed; workers need ranger_est)")
    p.add_argument("--scheduler-timeout", type=float, default=30.0, metavar="SECONDS",
                   help="how long to try to reach --scheduler, s (default 30)")
    p.add_argument("--release", choices=RELEASES, default="full",
                   help="fully released, or retained by the leash (default: full)")
    p.add_argument("--hip-encoder", choices=("motor", "joint"), default="motor",
                   help="hip encoder on the motor shaft (the robot) or on the joint (hardware change)")
    p.add_argument("--x-axis", action="store_true",
                   help="add the accelerometer's second (X) axis (hardware change)")
    p.add_argument("--friction", choices=FRICTION_SETTINGS, default="off",
                   help="hip drive friction: off (the paper's model) or hardware (the hardware facts: "
                        "0.66 N m Coulomb plus 10 %% of the torque)")
    p.add_argument("--model-error", default=None, metavar="MASS_FRACTION,COM_OFFSET_M",
                   help="per-trial error of the true robot against the model: masses within "
                        "+-MASS_FRACTION, centres of mass within +-COM_OFFSET_M, e.g. 0.1,0.01")
    p.add_argument("--estimators", default=None, metavar="A,B",
                   help="--compare: only these estimators (default: " + ",".join(COMPARE_ESTIMATORS) + ")")
    p.add_argument("--controllers", default=None, metavar="X,Y",
                   help="--compare: only these controllers (default: " + ",".join(COMPARE_CONTROLLERS)
                        + "; --full: " + ",".join(FULL_CONTROLLERS) + ")")
    p.add_argument("--no-robot-table", action="store_true",
                   help="--compare: skip the second table, the robot as it is (run when neither "
                        "--friction nor --model-error is given)")
    p.add_argument("--estimator-options", default=None, metavar="JSON",
                   help='options of the estimator in the loop, e.g. \'{"hip_encoder_noise_counts": 90}\'')
    p.add_argument("--json", action="store_true", help="print one JSON document")
    add_calibration_option(p)
    add_plugin_option(p)
    p.set_defaults(handler=_balance)


def _config(args: argparse.Namespace, seconds: float) -> ClosedLoopConfig:
    if not (seconds > 0.0) or not math.isfinite(seconds):
        raise ValueError(f"--seconds must be a positive duration, got {seconds!r}")
    if args.seed < 0:
        raise ValueError(f"--seed must be a non-negative integer, got {args.seed}")
    config = ClosedLoopConfig(balance_s=seconds, procedure=HandlingProcedure(release=args.release),
                              hip_encoder=args.hip_encoder, model_error=_model_error(args.model_error))
    if args.x_axis:
        config = config.with_sensors(config.sensors.with_x_axis())
    config = config.with_friction(args.friction)
    if args.estimator_options is not None:
        try:
            options = json.loads(args.estimator_options)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--estimator-options is not valid JSON ({exc})") from None
        if not isinstance(options, dict):
            raise ValueError("--estimator-options must be a JSON object of option names and values")
        if args.compare or not args.estimator:
            raise ValueError("--estimator-options applies to the one --estimator, not to --compare")
        config = replace(config, estimator_options={args.estimator: options})
    calibration = read_calibration_option(args)
    if calibration is not None:
        if calibration.calibration.hardware != DEFAULT_PROFILE:
            raise ValueError(f"{args.calibration}: hardware: the calibration is for "
                             f"{calibration.calibration.hardware!r}; the simulated robot is {DEFAULT_PROFILE!r}")
        # Each trial is another power-on: only the robot's constants carry over.
        config = replace(config, calibration=calibration.calibration.of_the_robot())
        args.calibration_used = calibration.provenance()
    return config


def _model_error(text: str | None) -> ModelError:
    """``--model-error MASS_FRACTION,COM_OFFSET_M``."""
    if text is None:
        return ModelError()
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        mass, com = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"--model-error takes MASS_FRACTION,COM_OFFSET_M (e.g. 0.1,0.01), got {text!r}") from None
    if not (math.isfinite(mass) and math.isfinite(com)):
        raise ValueError(f"--model-error takes finite numbers, got {text!r}")
    try:
        return ModelError(mass, com)
    except ValueError as exc:  # ParameterError: name the flag
        raise ValueError(f"--model-error: {exc}") from None


def _names(text: str | None, default, flag: str) -> list[str]:
    """A comma-separated name list, or the default; names once each."""
    if text is None:
        return list(default)
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise ValueError(f"{flag} takes comma-separated names, got {text!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"{flag} names a value twice: {text!r}")
    return names


def _check_names(estimators, controllers) -> None:
    known_e, known_c = estimators_available(), controllers_available()
    for name in estimators:
        if name not in known_e:
            raise ValueError(f"unknown estimator {name!r}; registered: {', '.join(known_e)}")
    for name in controllers:
        if name not in known_c:
            raise ValueError(f"unknown controller {name!r}; registered: {', '.join(known_c)}")


@contextlib.contextmanager
def _executor(args: argparse.Namespace) -> Iterator[Executor | None]:
    """The Dask cluster's executor for ``--scheduler`` (a ``distributed.Client`` connected for
    the command's duration), else None (the library's default process pool)."""
    if args.scheduler is None:
        yield None
        return
    if args.workers is not None:
        raise ValueError("--scheduler and --workers exclude each other (the cluster has its workers)")
    if not (args.scheduler_timeout > 0.0):
        raise ValueError(f"--scheduler-timeout must be a positive duration, got {args.scheduler_timeout!r}")
    try:
        import distributed
    except ImportError:
        raise ValueError("--scheduler needs dask.distributed: pip install 'dask[distributed]'") from None
    try:
        client = distributed.Client(args.scheduler, timeout=args.scheduler_timeout)
    except OSError:
        raise ValueError(f"cannot reach the Dask scheduler at {args.scheduler} within "
                         f"{args.scheduler_timeout:g} s") from None
    with client:
        yield client.get_executor()


def _balance(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be a positive integer, got {args.workers}")
    with _executor(args) as executor:
        if args.compare:
            return _compare(args, executor)
        return _single(args, executor)


def _single(args: argparse.Namespace, executor: Executor | None) -> int:
    if not args.estimator:
        raise ValueError("give --estimator NAME (or --compare --out DIR)")
    for flag, value in (("--estimators", args.estimators), ("--controllers", args.controllers),
                        ("--no-robot-table", args.no_robot_table or None), ("--full", args.full or None)):
        if value is not None:
            raise ValueError(f"{flag} applies to --compare; a single study takes --estimator and --controller")
    trials = 20 if args.trials is None else args.trials
    if trials < 1:
        raise ValueError(f"--trials must be a positive integer, got {trials}")
    _check_names([args.estimator], [args.controller])
    config = _config(args, SINGLE_SECONDS if args.seconds is None else args.seconds)
    pair = (args.estimator, args.controller)
    start = time.perf_counter()
    results = run_study(config, [pair], args.seed, trials, executor=executor, workers=args.workers,
                        progress=args.progress)[pair]
    summary = summarize(results).as_json()
    if args.json:
        from ..reports.closed_loop import study_settings

        print_json({"settings": study_settings(config, args.seed, trials),
                    "calibration": getattr(args, "calibration_used", None), **summary})
        return 0
    print(f"{trials} trials of {args.estimator} + {args.controller}, {config.balance_s:g} s after "
          f"the release ({args.release} release), seed {args.seed}, {time.perf_counter() - start:.1f} s")
    lo, hi = summary["balanced_ci95"]
    median = summary["median_time_to_fall_s"]
    print(f"  balanced            {100 * summary['balanced_fraction']:.0f} % (95 % CI {100 * lo:.0f}-{100 * hi:.0f} %)")
    print(f"  median time to fall {'-' if median is None else f'{median:.2f} s'}")
    print(f"  torque RMS          {summary['torque_rms_nm']:.3f} N m "
          f"(above 5 Hz: {summary['torque_hf_rms_nm']:.3f} N m, peak {summary['torque_hf_peak_hz']:.1f} Hz)")
    print(f"  theta error RMS     {summary['theta_error_rms_rad']:.4f} rad")
    print(f"  hip swing RMS       {summary['hip_swing_rms_rad']:.3f} rad")
    if summary["nonfinite_estimates"]:
        print(f"  non-finite estimates {summary['nonfinite_estimates']} ticks in "
              f"{summary['trials_with_nonfinite']} trials (no torque commanded on those ticks)")
    return 0


def _compare(args: argparse.Namespace, executor: Executor | None) -> int:
    if not args.out:
        raise ValueError("--compare needs --out DIR")
    if args.estimator:
        raise ValueError("--compare runs every estimator; drop --estimator")
    trials = COMPARE_TRIALS if args.trials is None else args.trials
    if trials < 1:
        raise ValueError(f"--trials must be a positive integer, got {trials}")
    registered = estimators_available()
    wanted = _names(args.estimators, COMPARE_ESTIMATORS, "--estimators")
    controllers = _names(args.controllers, FULL_CONTROLLERS if args.full else COMPARE_CONTROLLERS, "--controllers")
    if args.estimators is not None:
        _check_names(wanted, controllers)
    else:
        _check_names([], controllers)
    estimators = [e for e in wanted if e in registered]
    missing = [e for e in wanted if e not in registered]
    from ..reports.closed_loop import (
        check_comparison_outputs,
        main_job_json,
        main_job_markdown,
        write_comparison_figures,
        write_comparison_tables,
    )

    check_comparison_outputs(args.out, args.force)

    seconds = (FULL_SECONDS if args.full else COMPARE_SECONDS) if args.seconds is None else args.seconds
    config = _config(args, seconds)
    start = time.perf_counter()
    studies = [(config, estimators, controllers)]
    nominal = args.friction == "off" and args.model_error is None
    robot_estimators = [e for e in ROBOT_ESTIMATORS if e in estimators]
    robot_controllers = [c for c in ROBOT_CONTROLLERS if c in controllers]
    if nominal and not args.no_robot_table and robot_estimators and robot_controllers:
        studies.append((config.robot_as_it_is(), robot_estimators, robot_controllers))
    written: dict[str, str] = {}

    def figures(index, done) -> None:  # the first table's figures while the second one runs
        if index == 0:
            written.update(write_comparison_figures(args.out, done, force=args.force))

    # Both tables on one pool: each kernel compiled once (ranger_est.loop.schedule).
    comparison, *rest = compare_studies(studies, args.seed, trials, executor=executor, workers=args.workers,
                                        progress=args.progress, on_comparison=figures)
    robot = rest[0] if rest else None
    note = "" if args.full else (f"The full study (every controller, {FULL_SECONDS:g} s trials): "
                                 "`ranger-est balance --compare --full --out DIR`.")
    written.update(write_comparison_tables(args.out, comparison, robot=robot, force=args.force, note=note))
    doc = main_job_json(comparison, robot)
    doc.pop("config")
    if robot is not None:
        doc["robot_as_it_is"].pop("config")
    doc["missing_estimators"] = missing
    doc["calibration"] = getattr(args, "calibration_used", None)
    doc["files"] = written
    if args.json:
        print_json(doc)
        return 0
    print(main_job_markdown(comparison, robot, note), end="")
    if missing:
        print(f"not registered (left out): {', '.join(missing)}")
    print(f"wrote {', '.join(sorted(written))} to {args.out} in {time.perf_counter() - start:.0f} s")
    return 0
