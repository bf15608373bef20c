"""The compiled engine: a whole closed-loop trial in one compiled loop.

Tick for tick the operations of the Python engine (:mod:`.engines`) with the fused plant tick
(:func:`.plant.plant_sense`), the estimator's own compiled step and the controller's compiled
command:

* the estimator publishes its step through :meth:`ranger_est.fusion.Estimator.kernel`
  (:class:`~ranger_est.fusion.CompiledStep`: a jittable ``step(frames, truth, k, estimates,
  state)`` and its state arrays). :func:`trial_loop` makes one loop per step function: numba
  compiles the step into it as a constant (as fast as a call written into the loop by hand), and
  :func:`ranger_est.jit.kernel` caches each on disk under the step's name, stamped with the
  step's module: a new estimator runs at full speed here without edits;
* the controller publishes its law through :meth:`ranger_est.control.controllers.Controller.kernel`
  and :func:`ranger_est.control.compiled.command` evaluates it (one loop serves every controller).

The pieces every loop shares (:func:`begin_tick`: plant, truth and sensors; :func:`control`;
:func:`finish`) and each estimator's step (:func:`step_kernel`) are compiled functions of their
own, each cached on disk: a loop links them (LLVM still inlines across them where it pays), so
a process compiles the plant once for every estimator, a loop whose pieces another process
compiled only loads them, and an estimator's step compiles without the plant
(:func:`compile_step`) — in parallel with it on a pool (:mod:`.monte_carlo`). Before, the shared
pieces were compiled into every loop of every process (about 15 of a first loop's 21 CPU s).

A loop returns the fall tick, -1 (balanced) or -2 (the estimator's step declined a tick; the
built-in estimators take every tick compiled, the EKF's double-stance row included).
"""

from __future__ import annotations

import functools

import numba
import numpy as np

from ..control.compiled import command as controller_command
from ..fusion.frontend import (
    M_GYRO_INNER,
    M_GYRO_OUTER,
    M_HIP,
    N_MEASUREMENTS,
    FrontEnd,
    convert_tick,
)
from ..jit import kernel
from . import actuator as act
from .plant import plant_sense


@kernel
def begin_tick(k, n_cal, delay, fall_angle, command, plant):
    """Apply the delayed command, integrate to tick k and sense it; True when the robot fell."""
    (X, P, dt, substeps, applied, modes, transmitted, gap, geometry, pwm, truth, commands, frames,
     noise, hidden, kf, ki, fc, sf, si, fz) = plant
    if k - delay >= n_cal:
        applied[k] = command[k - delay]
    plant_sense(k, X, P, dt, substeps, n_cal, applied, modes, transmitted, gap, geometry, pwm,
                truth, commands, frames, noise, hidden, kf, ki, fc, sf, si, fz)
    return k >= n_cal and not abs(X[0]) <= fall_angle


@kernel
def control(k, balancing, controller, estimates, front, command, plant):
    """The controller's command at tick k, from the estimate (or, for a controller that filters
    the measurements itself, from this tick's measurements)."""
    applied, frames = plant[4], plant[12]
    law, gain, state, uses_measurements = controller
    front_C, front_U, front_z, y = front
    if uses_measurements:
        convert_tick(frames[k], front_C, front_U, front_z)
        y[0] = front_z[M_GYRO_OUTER]
        y[1] = front_z[M_GYRO_INNER]
        y[2] = front_z[M_HIP]
    c_k = controller_command(law, gain, state, estimates[k], y, applied[k], balancing)
    if balancing:
        command[k] = c_k


@kernel
def finish(n_total, plant):
    """Integrate the last tick of a trial that did not fall."""
    X, P, dt, substeps, applied, transmitted = plant[0], plant[1], plant[2], plant[3], plant[4], plant[6]
    transmitted[n_total - 1] = act.advance(X, applied[n_total - 1], P, dt, substeps)


@functools.cache
def step_kernel(step):
    """The estimator step ``step`` (a :class:`~ranger_est.fusion.CompiledStep`'s function) as a
    compiled function of its own, cached on disk under the step's name (made once per step and
    process)."""

    @kernel
    def estimator_step(frames, truth, k, estimates, state):
        return step(frames, truth, k, estimates, state)

    return estimator_step


def compile_step(step, n_ticks: int = 1) -> None:
    """Compile (or load from the disk cache) :func:`step_kernel` of the published
    :class:`~ranger_est.fusion.CompiledStep` ``step`` for the argument types a trial loop calls
    it with, without running it and without compiling the plant."""
    from ..fusion.base import empty_estimates
    from ..records import TRUTH_DTYPE, empty_frames

    args = (empty_frames(n_ticks), np.zeros(n_ticks, dtype=TRUTH_DTYPE), 0, empty_estimates(n_ticks), step.state)
    step_kernel(step.step).compile(tuple(numba.typeof(a) for a in args))


@functools.cache
def trial_loop(step):
    """The compiled trial loop of the estimator step ``step`` (made once per step and process,
    cached on disk across processes)."""
    estimator_step = step_kernel(step)

    @kernel
    def loop(n_cal, n_total, delay, fall_angle, plant, estimates, state, controller, front, command):
        truth, frames = plant[10], plant[12]
        for k in range(n_total):
            if begin_tick(k, n_cal, delay, fall_angle, command, plant):
                return k
            if not estimator_step(frames, truth, k, estimates, state):
                return -2
            control(k, k >= n_cal, controller, estimates, front, command, plant)
        finish(n_total, plant)
        return -1

    return loop


def run_compiled(config, step, ctrl, plant, estimates, command, n_cal, n_total) -> int:
    """Run a trial in the compiled loop of the estimator's :class:`~ranger_est.fusion.CompiledStep`
    ``step`` with the controller ``ctrl``; their state arrays are handed over as they are (so the
    objects end where the Python loop leaves them). Returns the fall tick, -1 or -2."""
    law, gain, state = ctrl.kernel()
    controller = (law, np.asarray(gain, dtype=float), state, bool(ctrl.uses_measurements))
    fe = FrontEnd(config.sensors)
    front = (fe.constants, fe.unwrap_state, np.zeros(N_MEASUREMENTS), np.zeros(3))
    loop = trial_loop(step.step)
    return int(loop(n_cal, n_total, config.delay_ticks, float(config.fall_angle_rad),
                    plant.kernel_arguments, estimates, step.state, controller, front, command))
