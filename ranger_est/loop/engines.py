"""Closed-loop balance with the estimator in the loop: plant, sensors, estimator, controller, actuator.

One trial follows the paper's procedure (Section 5):

1. **Calibration hold** (``robot_mode = cal_gyros``, :attr:`HandlingProcedure.calibration_s`):
   the operator holds the robot still near balance, at a pose ``theta_hold, phi_hold`` drawn per
   trial (the operator's balance error); the estimator zeroes its gyros; no torque.
2. **Balance mode** (``robot_mode = balance``): the estimator sets its reference angles as if the
   robot were balanced (the hold pose is then the initial estimate error), the control law is
   enabled, and the operator lets go: the robot is either fully released or "retained by its
   leash", a soft restoring torque ``-k theta - c theta_dot`` about the foot
   (:attr:`HandlingProcedure.release`).

Each control tick k (period ``1 / loop_rate_hz`` of the sensor suite's nominal constants):

* the true state at t_k becomes a truth record (:func:`ranger_est.model.balance_truth` fields,
  with the torque the mesh transmits at t_k);
* the sensor suite turns it, with the command record of the tick (the torque being applied, its
  PWM, the robot mode, and the actuator's mesh side so that the hip encoder reads the motor shaft
  the actuator simulates), into the raw frame of tick k;
* the estimator consumes the frame, the controller maps the estimate to the command c_k;
* the plant (:mod:`ranger_est.loop.actuator`: Eqs. 1-2 with saturation, backlash, rotor inertia,
  friction) is integrated over [t_k, t_k+1) by RK4 sub-steps with the torque held (zero-order
  hold) at the command of ``delay_ticks`` ticks earlier, a_k = c_{k - delay} (one tick of
  computation delay by default).

A trial falls when |theta| exceeds the fall angle (:class:`ranger_est.sim.BalanceCriterion`); it
balances when it has not fallen ``balance_s`` seconds after the release. Options: a per-trial
error of the true plant against the model (:class:`~.config.ModelError`), the hip encoder on the
joint instead of the motor shaft (:attr:`~.config.ClosedLoopConfig.hip_encoder`), the loop rate,
the delay (:mod:`.config`).
Results and the reasoning behind every default: ``docs/closed_loop.md``.

Three engines give the same numbers (tested):

``"plain"``
    The public pieces one call at a time: :func:`.actuator.advance`,
    :func:`ranger_est.model.balance_truth`, :meth:`SensorStream.step`, the estimator's ``step``.
``"fused"``
    Plant integration, truth record and sensor tick in one compiled call per tick (the sensor
    kernel inlined); the estimator and controller are still called from Python, so any registered
    estimator runs.
``"compiled"``
    The whole trial in one compiled loop (:mod:`.compiled`): plant, sensors, the compiled step
    the estimator publishes (:meth:`ranger_est.fusion.Estimator.kernel`) and the controller's
    (:meth:`~ranger_est.control.controllers.Controller.kernel`). ``"auto"`` (the default) picks
    it when the estimator publishes one.

The pieces: :mod:`.config` (what a trial is), :mod:`.plant` (actuator, truth, sensors per tick),
:mod:`.compiled` (the compiled engine), :mod:`.results` (the outcome); :mod:`.monte_carlo` runs
many trials on any executor.
"""

from __future__ import annotations

import math
import warnings

import numba
import numpy as np

from ..control.controllers import Controller
from ..control.designs import create as create_controller
from ..control.designs import spec as controller_spec
from ..fusion import registry as estimators
from ..fusion.base import STATE_NAMES, EstimatorContext, empty_estimates
from ..fusion.frontend import M_GYRO_INNER, M_GYRO_OUTER, M_HIP, FrontEnd
from .compiled import run_compiled
from .config import ClosedLoopConfig, TrialSeeds
from .plant import TrialPlant
from .results import TrialResult, trial_result

#: Names accepted by ``engine=``.
ENGINES = ("auto", "compiled", "fused", "plain")


def nominal_context(config: ClosedLoopConfig, estimator: str) -> EstimatorContext:
    """The context the estimator ``estimator`` is made with in a trial of ``config`` (the nominal
    robot and sensors, balance mode, its options)."""
    return EstimatorContext(robot=config.nominal_plant, sensors=config.sensors, mode="balance",
                            options=dict(config.estimator_options.get(estimator, {})),
                            calibration=config.calibration)


def run_trial(
    config: ClosedLoopConfig,
    estimator: str,
    controller: str,
    seed: int,
    trial: int = 0,
    *,
    engine: str = "auto",
    record: bool = False,
) -> TrialResult:
    """Run one closed-loop trial (module docstring).

    Parameters
    ----------
    config : ClosedLoopConfig
    estimator : str
        Registered estimator (:func:`ranger_est.fusion.available`). With the ``lqg``
        controller it still runs (its theta error is not reported: the controller's own Kalman
        filter's is).
    controller : str
        Registered controller (:func:`ranger_est.control.designs.available`).
    seed, trial : int
        The study seed and the trial index: trial ``i`` of seed ``s`` draws the same hold pose and
        sensor realization whatever the estimator and controller (common random numbers).
    engine : {"auto", "compiled", "fused", "plain"}
        Implementation (module docstring); all give the same result. ``"auto"``: compiled when
        the estimator publishes a compiled step (:meth:`~ranger_est.fusion.Estimator.kernel`),
        fused otherwise.
    record : bool
        Keep the per-tick series (:class:`TrialSeries`).

    Returns
    -------
    TrialResult
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
    controller_spec(controller)
    model = estimators.create(estimator, nominal_context(config, estimator))
    ctrl: Controller = create_controller(controller, config.nominal_robot, config.dt_s,
                                         config.measurement_noise())
    model.reset()
    ctrl.reset()
    step = model.kernel() if engine in ("auto", "compiled") else None
    if step is not None and ctrl.kernel() is None:
        step = None  # a controller without a compiled form runs in Python
    if engine == "compiled" and step is None:
        raise ValueError(f"the compiled engine needs an estimator and a controller that publish a "
                         f"compiled step (kernel()); {estimator!r} with {controller!r} does not: use "
                         "engine='fused'")
    auto = engine == "auto"
    if auto:
        engine = "compiled" if step is not None else "fused"
    seeds = TrialSeeds.draw(seed, trial, config.procedure)
    n_cal = config.calibration_ticks
    n_total = n_cal + config.balance_ticks
    plant = TrialPlant(config, seeds, n_total, engine)
    estimates = empty_estimates(n_total)
    command = np.zeros(n_total)
    if engine == "compiled":
        try:
            fall_tick = run_compiled(config, step, ctrl, plant, estimates, command, n_cal, n_total)
        except numba.core.errors.TypingError as exc:
            # The published step does not compile with this loop: nothing has run yet, so the
            # fused engine takes over with fresh objects.
            if not auto:
                raise
            _warn_fallback(estimator, exc)
            return run_trial(config, estimator, controller, seed, trial, engine="fused", record=record)
        if fall_tick == -2:
            raise RuntimeError(f"the {estimator!r} estimator's compiled step declined a tick; use "
                               "engine='fused'")
    else:
        fall_tick = _python_trial(config, model, ctrl, plant, estimates, command, n_cal, n_total)
    n = n_total if fall_tick < 0 else fall_tick + 1
    return trial_result(config, estimator, controller, trial, plant, estimates, command, n, n_cal,
                        fall_tick, record)


_FALLBACK_WARNED: set[str] = set()


_FALLBACK_WARNED: set[str] = set()


def _warn_fallback(estimator: str, exc: Exception) -> None:
    if estimator not in _FALLBACK_WARNED:
        _FALLBACK_WARNED.add(estimator)
        warnings.warn(f"the compiled closed loop cannot run the {estimator!r} estimator "
                      f"({type(exc).__name__}: {str(exc).splitlines()[0]}); using the fused engine",
                      RuntimeWarning, stacklevel=3)


def _python_trial(config, model, ctrl, plant, estimates, command, n_cal, n_total) -> int:
    """The trial loop in Python (fused and plain engines); returns the fall tick or -1."""
    applied = plant.applied
    frames, truth, X = plant.frames, plant.truth, plant.X
    needs_truth = bool(getattr(model, "needs_truth", False))
    front = FrontEnd(config.sensors) if ctrl.uses_measurements else None
    estimator_step, controller_step = model.step, ctrl.step
    delay = config.delay_ticks
    fall_angle = config.fall_angle_rad
    for k in range(n_total):
        balancing = k >= n_cal
        if k - delay >= n_cal:
            applied[k] = command[k - delay]
        plant.tick(k)
        if balancing and not abs(X[0]) <= fall_angle:
            return k
        frame = frames[k]
        est = estimator_step(frame, truth[k]) if needs_truth else estimator_step(frame)
        rec = est.record
        estimates[k] = rec
        if front is not None:
            z = front.step(frame)
            c_k = controller_step(None, applied[k], np.array([z[M_GYRO_OUTER], z[M_GYRO_INNER], z[M_HIP]]),
                                  balancing)
            if balancing:
                post = ctrl.posterior
                row = estimates[k]
                for i, name in enumerate(STATE_NAMES):
                    row[name] = post[i]
        elif balancing:
            x_hat = rec.item()[1:5]
            c_k = controller_step(x_hat, applied[k]) if math.isfinite(sum(x_hat)) else 0.0
        else:
            c_k = 0.0
        if balancing:
            command[k] = c_k
    plant.finish(n_total - 1)
    return -1
