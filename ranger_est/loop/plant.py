"""The plant side of a closed-loop trial: actuator and pendulum, truth record, sensors.

Each tick k: the plant (:mod:`.actuator`) is integrated over the previous tick with the torque
held, the true state becomes a truth record (:func:`ranger_est.model.truth_record.write_balance_truth`,
with the torque the mesh transmits), and the sensor suite turns it, with the command record of
the tick (the torque being applied, its PWM, the robot mode, and the actuator's mesh side, so
that the hip encoder reads the motor shaft the actuator simulates), into the raw frame of tick k.
"""

from __future__ import annotations

import numpy as np
from numba.extending import register_jitable

from ..jit import kernel
from ..model.truth_record import balance_truth, truth_geometry, write_balance_truth
from ..records import TRUTH_DTYPE, empty_frames
from ..sensors import kernel as sensor_kernel
from ..sensors import packed as sensor_packed
from ..sensors.random_stream import draw_ticks
from ..sensors.suite import SensorSuite, empty_commands, hip_pwm_from_torque
from . import actuator as act
from .config import MESH_FIELD, MODE_BALANCE, MODE_CAL_GYROS, ClosedLoopConfig, TrialSeeds


class TrialPlant:
    """Plant state, truth records, command records and raw frames of a trial, for every engine.

    ``tick(k)`` integrates tick k - 1 and senses tick k: in Python (``"plain"``: the public pieces
    one call at a time) or as one compiled call (:func:`plant_sense`). :attr:`kernel_arguments`
    is the same work's state for a compiled loop.
    """

    def __init__(self, config: ClosedLoopConfig, seeds: TrialSeeds, n_ticks: int, engine: str) -> None:
        self.config = config
        self.engine = engine
        self.plant = plant = config.trial_plant(seeds)
        proc = config.procedure
        leash = proc.release == "leash"
        self.P = act.pack_parameters(
            plant, config.actuator,
            leash_stiffness_nm_rad=proc.leash_stiffness_nm_rad if leash else 0.0,
            leash_damping_nm_s_rad=proc.leash_damping_nm_s_rad if leash else 0.0,
        )
        self.P[act.P_HELD] = 1.0
        suite = SensorSuite(config.sensors)
        realization = suite.realize(np.random.default_rng(seeds.sensor_seed))
        # The actuator's mesh starts where the sensor realization put the hip gears.
        gap0 = float(realization.backlash_start_rad[0])
        self.X = act.initial_state([seeds.hold_theta_rad, 0.0, seeds.hold_phi_rad, 0.0], gap0)
        self.dt = config.dt_s
        self.substeps = config.substeps
        self.release_tick = config.calibration_ticks
        self.drive = config.sensors.nominal.hip_drive
        # The encoder reads phi plus the mesh side on the motor shaft, phi itself on the joint.
        self.mesh_scale = 1.0 if config.hip_encoder == "motor" else 0.0
        self.truth = np.zeros(n_ticks, dtype=TRUTH_DTYPE)
        self.frames = empty_frames(n_ticks)
        self.commands = empty_commands(n_ticks, external_backlash=True)
        self.modes = np.where(np.arange(n_ticks) < self.release_tick, MODE_CAL_GYROS, MODE_BALANCE)
        self.applied = np.zeros(n_ticks)
        self.transmitted = np.zeros(n_ticks)
        self.gap = np.zeros(n_ticks)
        if engine == "plain":
            self.stream = suite.stream(realization)
        else:
            # The sensor kernel's packed constants and mutable state, as one plain tuple.
            self.kernel_arrays = (tuple(sensor_packed.pack_constants(config.sensors, realization))
                                  + tuple(sensor_packed.initial_state(config.sensors, realization)))
            self.noise = draw_ticks(realization.noise_seed, n_ticks)
            self.hidden = np.zeros((1, len(sensor_packed.HIDDEN_NAMES)))
            self.geometry = truth_geometry(plant)
            self.pwm = (float(self.drive.pwm_per_nm), float(self.drive.pwm_limit), self.mesh_scale)

    def tick(self, k: int) -> None:
        """Integrate tick k - 1 (if any), then write truth, command and frame of tick k.

        ``self.applied[k]`` must hold the torque applied during tick k.
        """
        if self.engine == "fused":
            _tick_fused(k, self.X, self.P, self.dt, self.substeps, self.release_tick, self.applied,
                        self.modes, self.transmitted, self.gap, self.geometry, self.pwm, self.truth,
                        self.commands, self.frames, self.noise, self.hidden, self.kernel_arrays)
            return
        if k > 0:
            self.transmitted[k - 1] = act.advance(self.X, self.applied[k - 1], self.P, self.dt,
                                                  self.substeps)
        if k == self.release_tick:
            self.P[act.P_HELD] = 0.0
        X, applied = self.X, float(self.applied[k])
        self.gap[k] = X[act.GAP]
        a_th, a_ph, hip = act.snapshot(X, applied, self.P)
        truth = balance_truth(self.plant, np.array([k * self.dt]), X[None, :4],
                              np.array([[X[1], a_th, X[3], a_ph]]), np.array([hip]))
        cmd = empty_commands(1, external_backlash=True)
        cmd["hip_torque_cmd_nm"] = applied
        cmd["hip_pwm"] = hip_pwm_from_torque(applied, self.drive)
        cmd["robot_mode"] = self.modes[k]
        cmd[MESH_FIELD] = X[act.GAP] * self.mesh_scale
        self.truth[k] = truth[0]
        self.commands[k] = cmd[0]
        self.frames[k] = self.stream.step(truth[0], cmd[0])

    @property
    def kernel_arguments(self) -> tuple:
        """The arguments of :func:`plant_sense` after ``k`` as one tuple (compiled loops)."""
        kf, ki, fc, sf, si, fz = self.kernel_arrays
        return (self.X, self.P, self.dt, self.substeps, self.applied, self.modes, self.transmitted,
                self.gap, self.geometry, self.pwm, self.truth, self.commands, self.frames, self.noise,
                self.hidden, kf, ki, fc, sf, si, fz)

    def finish(self, k: int) -> None:
        """Integrate the last tick k (the trial ended without a fall)."""
        self.transmitted[k] = act.advance(self.X, self.applied[k], self.P, self.dt, self.substeps)


@register_jitable
def plant_sense(k, X, P, dt, substeps, release_tick, applied, modes, transmitted, gap, geometry,
                 pwm, truth, commands, frames, noise, hidden, kf, ki, fc, sf, si, fz):
    """Integrate tick k - 1 (if any), then write truth, command and frame of tick k."""
    if k > 0:
        transmitted[k - 1] = act.advance(X, applied[k - 1], P, dt, substeps)
    if k == release_tick:
        P[act.P_HELD] = 0.0
    a_k = applied[k]
    gap[k] = X[act.GAP]
    a_th, a_ph, hip = act.snapshot(X, a_k, P)
    write_balance_truth(truth, k, k * dt, X[0], X[1], a_th, X[2], X[3], a_ph, hip, geometry)
    cm = commands[k]
    cm["hip_torque_cmd_nm"] = a_k
    pwm_per_nm, pwm_limit, mesh_scale = pwm
    cm["hip_pwm"] = min(max(np.floor(a_k * pwm_per_nm + 0.5), -pwm_limit), pwm_limit)
    cm["robot_mode"] = modes[k]
    cm["hip_backlash_rad"] = X[act.GAP] * mesh_scale
    sensor_kernel.tick(truth, k, commands, k, 0, noise, k, frames, k, hidden, 0, kf, ki, fc, sf, si, fz)


@kernel
def _tick_fused(k, X, P, dt, substeps, release_tick, applied, modes, transmitted, gap, geometry,
                pwm, truth, commands, frames, noise, hidden, kernel_arrays):
    """One compiled call per tick (fused engine): :func:`plant_sense`."""
    kf, ki, fc, sf, si, fz = kernel_arrays
    plant_sense(k, X, P, dt, substeps, release_tick, applied, modes, transmitted, gap, geometry,
                 pwm, truth, commands, frames, noise, hidden, kf, ki, fc, sf, si, fz)
