"""Closed-loop balance with the EKF in the loop, against the same loop from off-the-shelf parts (issue 7).

* Trial-seconds simulated per wall second (one core) of the closed loop of
  :mod:`ranger_est.loop` with the EKF in the loop and the paper's LQR, the library's
  compiled engine (plant, sensor suite, EKF kernel and law in one numba loop), against the same
  loop assembled from public pieces the usual way (peer): ``scipy.integrate.solve_ivp`` (DOP853)
  integrating Eqs. 1-2 over each 1 ms tick with the torque held, the truth record of
  ``model.balance_truth``, the sensor suite's streaming ``step``, and the EKF on its filterpy
  backend (``filterpy.kalman.ExtendedKalmanFilter`` predict/update each tick). Both use the
  saturation-only actuator, so that solve_ivp integrates the same equations.
* The projection the issue asks for: 1,000 trials of 30 s (after a 2 s calibration hold) with the
  default loop (backlash, rotor inertia) on 2 cores, from the compiled engine's rate measured on
  that loop. Target: under 10 minutes.

Compile (or cache load) happens before the timed runs.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
from scipy.integrate import solve_ivp

from ranger_est.control.designs import create as create_controller
from ranger_est.fusion import registry
from ranger_est.fusion.base import EstimatorContext
from ranger_est.loop.actuator import ActuatorParameters
from ranger_est.loop.config import ClosedLoopConfig, HandlingProcedure, TrialSeeds
from ranger_est.loop.engines import run_trial
from ranger_est.model import state_derivative
from ranger_est.model.truth_record import balance_truth
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors import SensorSuite
from ranger_est.sensors.suite import empty_commands, hip_pwm_from_torque

IDEAL = ClosedLoopConfig(actuator=ActuatorParameters.ideal(), hip_encoder="joint",
                         procedure=HandlingProcedure(calibration_s=0.5))


def _peer_trial(config: ClosedLoopConfig, seed: int) -> int:
    """The closed loop from public pieces, one Python call each per tick; returns ticks run."""
    dt = config.dt_s
    plant = config.plant
    seeds = TrialSeeds.draw(seed, 0, config.procedure)
    stream = SensorSuite(config.sensors).stream(np.random.default_rng(seeds.sensor_seed))
    context = EstimatorContext(robot=config.nominal_plant, sensors=config.sensors, mode="balance",
                               options={"backend": "filterpy"})
    ekf = registry.create("ekf", context)
    controller = create_controller("lqr", config.nominal_robot, dt)
    x = np.array([seeds.hold_theta_rad, 0.0, seeds.hold_phi_rad, 0.0])
    n_cal, n = config.calibration_ticks, config.calibration_ticks + config.balance_ticks
    command, applied = 0.0, 0.0
    for k in range(n):
        balancing = k >= n_cal
        x_dot = state_derivative(plant, x, applied) if balancing else np.zeros(4)
        truth = balance_truth(plant, np.array([k * dt]), x[None], x_dot[None], np.array([applied]))
        cmd = empty_commands(1)
        cmd["hip_torque_cmd_nm"] = applied
        cmd["hip_pwm"] = hip_pwm_from_torque(applied, config.sensors.nominal.hip_drive)
        cmd["robot_mode"] = ROBOT_MODES["balance" if balancing else "cal_gyros"]
        frame = stream.step(truth[0], cmd[0])
        estimate = ekf.step(frame)
        if balancing:
            if abs(x[0]) > config.fall_angle_rad:
                return k + 1
            command = controller.step(estimate.state, applied)
            sol = solve_ivp(lambda t, y, T=applied: state_derivative(plant, y, T), (0.0, dt), x,
                            method="DOP853", rtol=1e-9, atol=1e-12)
            x = sol.y[:, -1]
            applied = command
    return n


def _ours(config: ClosedLoopConfig, seed: int, trials: int) -> tuple[float, float]:
    """(trial-seconds per wall second, wall seconds) of the compiled engine on ``trials`` trials."""
    run_trial(replace(config, balance_s=0.01), "ekf", "lqr", seed)  # compile or load the cache
    t0 = time.perf_counter()
    simulated = 0.0
    for trial in range(trials):
        result = run_trial(config, "ekf", "lqr", seed, trial)
        simulated += config.procedure.calibration_s + result.balance_ticks * config.dt_s
    wall = time.perf_counter() - t0
    return simulated / wall, wall


def closed_loop_with_ekf(quick: bool) -> list[dict]:
    """Closed-loop trial-seconds per wall second, EKF in the loop, compiled vs solve_ivp + filterpy."""
    ours_s, peer_s = (4.0, 0.4) if quick else (30.0, 3.0)
    ours_rate, _ = _ours(replace(IDEAL, balance_s=ours_s), 1, 1 if quick else 3)
    peer_config = replace(IDEAL, balance_s=peer_s, procedure=HandlingProcedure(calibration_s=0.2))
    t0 = time.perf_counter()
    ticks = _peer_trial(peer_config, 1)
    peer_rate = ticks * peer_config.dt_s / (time.perf_counter() - t0)
    # Projection on the default loop (backlash, rotor inertia): 1000 trials x (2 s hold + 30 s).
    default = replace(ClosedLoopConfig(), balance_s=4.0 if quick else 30.0)
    default_rate, _ = _ours(default, 2, 1 if quick else 3)
    projected_min = 1000 * (default.procedure.calibration_s + 30.0) / (2.0 * default_rate) / 60.0
    return [{
        "name": "closed loop, EKF + LQR, trial-s per wall-s",
        "unit": "trial-s/s",
        "ours": ours_rate,
        "peer": peer_rate,
        "peer_name": "solve_ivp per tick + filterpy EKF + streaming sensors",
        "notes": (f"default loop (backlash, rotor): {default_rate:.1f} trial-s/s per core; 1000 x 30 s "
                  f"on 2 cores projected {projected_min:.1f} min (target < 10 min)"
                  + ("" if math.isfinite(projected_min) and projected_min < 10.0 else " MISSED")),
    }]


BENCHMARKS = [closed_loop_with_ekf]
