"""Named scenarios: deterministic datasets (truth through the sensor suite into raw frames).

``generate(name, seed, seconds)`` returns a :class:`~ranger_est.datasets.dataset.Dataset` whose
ticks run from t = 0 to t = ``seconds`` inclusive at the sensor loop period (so a 10 s scenario
has a tick at 10 s, where ``replay`` scores |theta error| at 10 s). The same name, seed and
duration give the same bytes: the seed is split (``numpy.random.SeedSequence.spawn``) into one
stream for the truth generator and one for the sensor suite. The dataset's metadata records the
scenario, seed, duration, true robot and sensor parameters, the generator's parameters and the
library version; frames carry the firmware's robot mode (``records.ROBOT_MODES``).

=========== ===================================================== ==================
name        truth                                                 robot mode
=========== ===================================================== ==================
balance     :func:`ranger_est.sim.hold.held_then_balancing`       cal_gyros, balance
rest        :func:`ranger_est.sim.rest.rest_truth`                cal_gyros
encoder-    :func:`ranger_est.sim.encoder_calibration.            standby, cal_encoders
calibration encoder_calibration_truth` (with its commands)        (per tick)
walking     :func:`ranger_est.sim.hold.held_then_walking`         cal_gyros, walk
balance-    :func:`ranger_est.loop.run_trial`: sensors, cal_gyros, balance
closed-loop estimator and controller in the loop (:data:`CLOSED_LOOP_PAIR`)
=========== ===================================================== ==================

``balance`` and ``walking`` begin with the operator's hold (:mod:`ranger_est.sim.hold`): the robot
is kept still for :data:`HOLD_S` seconds in ``cal_gyros`` so that an estimator can zero its gyros,
then released (balance: from a small random lean, the operator's imprecision, :data:`HOLD_LEAN_STD_RAD`)
or brought up to walking speed. ``seconds`` is the whole log, hold included; a log too short for
the full hold and ramp (under 4 x :data:`HOLD_S`) shortens each to a quarter of its length.
"""

from __future__ import annotations

import numbers
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from .. import __version__
from ..control.lqr import PAPER_FINAL_DESIGN
from ..errors import ParameterError
from ..model.parameters import RobotParameters
from ..records import ROBOT_MODES
from ..sensors import SensorSuite, SensorSuiteParameters
from ..sim.balance_truth import DEFAULT_DISTURBANCE
from ..sim.encoder_calibration import EncoderCalibrationParameters, encoder_calibration_truth
from ..sim.gait import GaitParameters
from ..sim.hold import DEFAULT_HOLD_S, DEFAULT_RAMP_S, held_then_balancing, held_then_walking
from ..sim.rest import CALIBRATION_HIP_ANGLE_RAD, rest_truth
from .dataset import Dataset
from .metadata import LogMetadata
from .overrides import ScenarioParameters
from .overrides import resolve as resolve_overrides

#: The operator's hold at the start of ``balance`` and ``walking``, s (gyro calibration).
HOLD_S = DEFAULT_HOLD_S
#: Standard deviation of the held lean [theta, phi] at the start of ``balance``, rad. Assumption:
#: an operator holds the passive robot to within about 0.3 degree of balance in theta; the inner
#: legs, held by hand as well, to about 1 degree of parallel.
HOLD_LEAN_STD_RAD = (0.005, 0.02)


def _none_if_nan(value: float) -> float | None:
    """A float for the metadata record, with NaN ("did not happen") as null so it round-trips."""
    return None if value != value else float(value)


def _hold_and_ramp_s(seconds: float) -> tuple[float, float]:
    """Hold and walking ramp for a log of ``seconds``: the defaults, or a quarter of it each."""
    return min(HOLD_S, 0.25 * seconds), min(DEFAULT_RAMP_S, 0.25 * seconds)


def _robot_mode_after_hold(n_ticks: int, dt_s: float, hold_s: float, mode: str) -> np.ndarray:
    """``cal_gyros`` for the first ``hold_s`` seconds, then ``mode``."""
    out = np.full(n_ticks, float(ROBOT_MODES[mode]))
    out[: int(round(hold_s / dt_s))] = ROBOT_MODES["cal_gyros"]
    return out


@dataclass(frozen=True)
class Scenario:
    """A registered scenario: ``make(seed, seconds, params) -> Dataset`` and a one-line summary
    (``params``: :class:`~ranger_est.datasets.overrides.ScenarioParameters`)."""

    name: str
    make: Callable[[int, float, ScenarioParameters], Dataset]
    summary: str


def _streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    truth_seq, sensor_seq = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(truth_seq), np.random.default_rng(sensor_seq)


def _dataset(
    name: str,
    seed: int,
    seconds: float,
    truth: np.ndarray,
    sensors: SensorSuiteParameters,
    sensor_rng: np.random.Generator,
    *,
    robot: RobotParameters,
    nominal_robot: RobotParameters,
    overrides: dict,
    mode: str,
    robot_mode: str | np.ndarray,
    scenario_parameters: dict,
    commands: np.ndarray | None = None,
) -> Dataset:
    frames = SensorSuite(sensors).frames(truth, sensor_rng, commands)
    frames["robot_mode"] = ROBOT_MODES[robot_mode] if isinstance(robot_mode, str) else robot_mode
    metadata = LogMetadata(
        source="scenario",
        scenario=name,
        seed=seed,
        seconds=seconds,
        mode=mode,
        tick_period_ms=1000.0 * sensors.nominal.dt_s,
        robot=robot,
        sensors=sensors,
        nominal_robot=nominal_robot,
        scenario_parameters=scenario_parameters,
        library_version=__version__,
        notes=_override_notes(overrides),
    )
    return Dataset(truth, frames, metadata)


def _override_notes(overrides: dict) -> dict:
    """The metadata notes recording ``dataset generate --set`` overrides (none: no note)."""
    return {"parameter_overrides": dict(overrides)} if overrides else {}


def _balance(seed: int, seconds: float, params: ScenarioParameters) -> Dataset:
    sensors = params.sensors
    dt = sensors.nominal.dt_s
    truth_rng, sensor_rng = _streams(seed)
    lean = truth_rng.normal(0.0, HOLD_LEAN_STD_RAD)
    x0 = np.array([lean[0], 0.0, lean[1], 0.0])
    hold_s, _ = _hold_and_ramp_s(seconds)
    design = PAPER_FINAL_DESIGN
    truth = held_then_balancing(seconds + dt, truth_rng, x0=x0, hold_s=hold_s, dt_s=dt, design=design,
                                params=params.robot)
    return _dataset(
        "balance", seed, seconds, truth, sensors, sensor_rng,
        robot=design.plant(params.robot), nominal_robot=design.plant(params.nominal_robot),
        overrides=params.overrides, mode="balance",
        robot_mode=_robot_mode_after_hold(len(truth), dt, hold_s, "balance"),
        scenario_parameters={"design": design, "disturbance": DEFAULT_DISTURBANCE,
                             "hold_s": hold_s, "held_state": [float(v) for v in x0]},
    )


def _rest(seed: int, seconds: float, params: ScenarioParameters) -> Dataset:
    sensors = params.sensors
    dt = sensors.nominal.dt_s
    _, sensor_rng = _streams(seed)
    truth = rest_truth(seconds + dt, dt_s=dt, params=params.robot)
    return _dataset(
        "rest", seed, seconds, truth, sensors, sensor_rng,
        robot=params.robot, nominal_robot=params.nominal_robot, overrides=params.overrides,
        mode="walking", robot_mode="cal_gyros",
        scenario_parameters={"hip_angle_rad": CALIBRATION_HIP_ANGLE_RAD},
    )


def _encoder_calibration(seed: int, seconds: float, params: ScenarioParameters) -> Dataset:
    sensors = params.sensors
    dt = sensors.nominal.dt_s
    _, sensor_rng = _streams(seed)
    routine = EncoderCalibrationParameters(robot=params.robot)
    run = encoder_calibration_truth(seconds + dt, dt_s=dt, params=routine)
    return _dataset(
        "encoder-calibration", seed, seconds, run.truth, sensors, sensor_rng,
        robot=params.robot, nominal_robot=params.nominal_robot, overrides=params.overrides,
        mode="walking", robot_mode=run.commands["robot_mode"],
        scenario_parameters={"routine": routine}, commands=run.commands,
    )


def _walking(seed: int, seconds: float, params: ScenarioParameters) -> Dataset:
    sensors = params.sensors
    dt = sensors.nominal.dt_s
    truth_rng, sensor_rng = _streams(seed)
    gait = GaitParameters(robot=params.robot)
    hold_s, ramp_s = _hold_and_ramp_s(seconds)
    truth = held_then_walking(seconds + dt, truth_rng, hold_s=hold_s, ramp_s=ramp_s, dt_s=dt,
                              gait=gait)
    return _dataset(
        "walking", seed, seconds, truth, sensors, sensor_rng,
        robot=params.robot, nominal_robot=params.nominal_robot, overrides=params.overrides,
        mode="walking",
        robot_mode=_robot_mode_after_hold(len(truth), dt, hold_s, "walk"),
        scenario_parameters={"gait": gait, "hold_s": hold_s, "ramp_s": ramp_s},
    )


#: Estimator and controller in the loop of ``balance-closed-loop``: the LQG controller, which runs
#: its own Kalman filter on the raw measurements (the estimator named here runs beside it and is
#: not logged). Its trials balanced in every seeded test (docs/closed_loop.md).
CLOSED_LOOP_PAIR = ("truth", "lqg")


def _balance_closed_loop(seed: int, seconds: float, params: ScenarioParameters) -> Dataset:
    """The closed loop of :mod:`ranger_est.loop`: hold, balance mode, full release.

    The frames are what the robot logs with the controller acting on its own sensors, so
    estimators replayed on them see the torques and backlash crossings of a real balance attempt.
    The log ends at the fall, if the robot falls.
    """
    from ..loop.actuator import ActuatorParameters
    from ..loop.config import ClosedLoopConfig, HandlingProcedure
    from ..loop.engines import run_trial

    dt = params.sensors.nominal.dt_s
    hold_s, _ = _hold_and_ramp_s(seconds)
    n_hold = int(round(hold_s / dt))
    n_total = int(round(seconds / dt)) + 1
    config = ClosedLoopConfig(robot=params.robot, nominal_robot=params.nominal_robot,
                              sensors=params.sensors,
                              actuator=ActuatorParameters.for_sensors(params.sensors),
                              procedure=HandlingProcedure(calibration_s=n_hold * dt),
                              balance_s=max(1, n_total - n_hold) * dt)
    estimator, controller = CLOSED_LOOP_PAIR
    result = run_trial(config, estimator, controller, seed, 0, record=True)
    series = result.series
    metadata = LogMetadata(
        source="scenario",
        scenario="balance-closed-loop",
        seed=seed,
        seconds=seconds,
        mode="balance",
        tick_period_ms=1000.0 * dt,
        robot=config.plant,
        sensors=config.sensors,
        nominal_robot=config.nominal_plant,
        scenario_parameters={"controller": controller, "config": config, "balanced": result.balanced,
                             "fall_time_s": _none_if_nan(result.fall_time_s)},
        library_version=__version__,
        notes=_override_notes(params.overrides),
    )
    return Dataset(series.truth, series.frames, metadata)


_SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("walking", _walking, "held still, then a flat-ground walk of both leg pairs (sim.gait)"),
        Scenario("rest", _rest, "held still in the gyro-calibration pose (sim.rest)"),
        Scenario(
            "encoder-calibration",
            _encoder_calibration,
            "C-3.1 routine: four 500 ms phases of hip PWM and ankle torque (sim.encoder_calibration)",
        ),
        Scenario("balance", _balance, "held still, then LQR balance on the true state, disturbances and pushes"),
        Scenario("balance-closed-loop", _balance_closed_loop,
                 "held still, then balance with sensors, LQG controller and hip backlash in the loop"),
    )
}


def available() -> dict[str, str]:
    """Scenario names and one-line summaries, in registration order."""
    return {name: s.summary for name, s in _SCENARIOS.items()}


def generate(name: str, seed: int, seconds: float, *, overrides: Mapping[str, object] | None = None) -> Dataset:
    """Generate scenario ``name`` for ``seconds`` of robot time from ``seed`` (see module docs).

    ``overrides`` maps parameter paths to values (``{"robot.m_b": 2.6,
    "sensors.hardware.gyro_outer.noise_density_rad_s_rthz": 1e-3}``, strings accepted):
    :mod:`.overrides`. They are recorded in the metadata notes (``parameter_overrides``) besides
    the parameters themselves.
    """
    try:
        scenario = _SCENARIOS[name]
    except (KeyError, TypeError):
        known = ", ".join(_SCENARIOS) or "none"
        raise ValueError(f"unknown scenario {name!r}; registered: {known}") from None
    seconds = check_duration(seconds)
    try:
        index = -1 if isinstance(seed, bool) else operator.index(seed)  # numpy integers too
    except TypeError:
        index = -1
    if index < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed!r}")
    seed = index
    return scenario.make(seed, seconds, resolve_overrides(overrides))


#: Longest scenario generated, s: a generator holds the whole run in memory, about 0.5 MB per
#: second of robot time at the 1 ms sensor loop (measured with tracemalloc), so an hour takes
#: about 2 GB.
MAX_SECONDS = 3600.0


def check_duration(seconds) -> float:
    """``seconds`` as a float in (0, :data:`MAX_SECONDS`], or :class:`ParameterError` naming it."""
    if isinstance(seconds, bool) or not isinstance(seconds, numbers.Real) or not 0.0 < seconds <= MAX_SECONDS:
        raise ParameterError(
            f"seconds must be a positive duration of at most {MAX_SECONDS:g} s (a scenario is "
            f"generated in memory, about 0.5 MB per second), got {seconds!r}"
        )
    return float(seconds)
