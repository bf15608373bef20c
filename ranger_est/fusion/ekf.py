"""Extended Kalman filter on the raw frames: gyros, hip encoder, accelerometer, double stance.

The filter fixes the failure of the paper's estimator (Section 7, C-4: gyro integration with no
absolute reference drifts) by estimating the gyro biases and by taking absolute information
from three places:

* **the pendulum dynamics** (balance): with the commanded hip torque known, Eq. 2 (the inner
  leg's row, which no ground disturbance enters) ties the absolute inner-leg angle theta + phi to
  the measured accelerations, and the encoder gives phi, so theta is observable from the
  encoder and the gyros through gravity, without the accelerometer;
* **the accelerometer**, through its full specific-force model (gravity, centripetal and
  tangential terms at its mounting point) — along Z it sees tilt only at second order, along
  the optional X axis at first order;
* **the double-stance kinematics** (walking): the general solver of
  :mod:`ranger_est.model.double_stance` (heel and toe corners included, each foot resting on its
  lowest part) gives the outer leg angle from the hip and ankle encoders, once per double stance
  and every ``double_stance_repeat_s`` while the robot stands on both feet (in any mode; held
  still in a gyro calibration, once per hold).

State, models and equations: :mod:`.ekf_models`; per-tick logic and the compiled path:
:mod:`.ekf_kernel`; design, tuning and measured figures: ``docs/fusion.md``.

Two backends run the same models and the same tick logic: ``"compiled"`` (numba, the default)
and ``"filterpy"`` (``filterpy.kalman.ExtendedKalmanFilter.predict``/``update`` each tick, the
reference). They agree to 1e-9 (tested).
"""

from __future__ import annotations

import math

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from ..jit import kernel
from ..model.parameters import RobotParameters
from ..records import FRAME_DTYPE
from . import ekf_hip_torque as hip
from . import ekf_hold as hold
from . import ekf_kernel as kern
from . import ekf_memory as mem
from . import ekf_models as models
from . import ekf_stance as stance
from . import ekf_update as upd
from . import frontend as fe
from .base import (
    ESTIMATE_DTYPE,
    ESTIMATE_FIELDS,
    INNOVATION_DTYPE,
    CompiledStep,
    Estimate,
    Estimates,
    Estimator,
    EstimatorContext,
)
from .ekf_innovations import write_innovations
from .ekf_parameters import (
    PROCESS_MODELS,
    EKFParameters,
    pack_process_noise,
    pack_settings,
)
from .registry import register
from .rest import N_REST, rest_reset
from .smoother import SmoothingLayout, TransitionRecorder, empty_records

#: Estimate records and covariances allocated at a time by ``step``.
_OUTPUT_BLOCK = 4096


def _innovation_block() -> np.ndarray:
    """Innovation rows of ``step`` (``_OUTPUT_BLOCK`` x INNOVATION_FIELDS, floats viewed as records)."""
    return np.empty((_OUTPUT_BLOCK, mem.N_OUT - mem.O_INNOVATIONS))

# The tick pieces compiled one by one for the filterpy path (same code as the fused kernel).
_update_stance = kernel(stance.update_stance)
_tick_begin = kernel(kern.tick_begin)
_restart_motion = kernel(kern.restart_motion)
_at_rest = kernel(hold.at_rest)
_initialize = kernel(kern.initialize)
_measurements = kernel(kern.measurements)
_gate = kernel(kern.gate)
_write_innovations = kernel(write_innovations)
_write_estimate = kernel(kern.write_estimate)
_transition = kernel(models.transition)
_double_stance_event = kernel(stance.double_stance_event)
_double_stance_input = kernel(kern.double_stance_input)
_double_stance_row = kernel(upd.double_stance_row)
_hold_rows = kernel(kern.hold_rows)
_hold_measurements = kernel(hold.hold_measurements)
_apply_gyro_calibration = kernel(hold.apply_gyro_calibration)
_process_noise = kernel(models.process_noise)
_hip_torque_variance = kernel(hip.hip_torque_variance)
_restart_hip_adaptation = kernel(hip.restart_hip_adaptation)
_adapt_hip_torque = kernel(hip.adapt_hip_torque)
_backlash_crossing = kernel(hip.backlash_crossing)


class ModelEKF(ExtendedKalmanFilter):
    """filterpy's ExtendedKalmanFilter with our process model as ``predict_x``.

    ``predict(u=(torque_nm, dt_s))`` sets ``F`` to the Jacobian of the discrete model at the
    posterior and ``x`` to the prior; filterpy then forms ``P = F P F^T + Q``. State is 1-D.
    """

    def __init__(self, kind: int, robot_constants: np.ndarray, process_noise: np.ndarray) -> None:
        super().__init__(dim_x=models.N_STATE, dim_z=models.N_ROWS)
        self.x = np.zeros(models.N_STATE)
        self._kind = kind
        self._robot = robot_constants
        self._noise = process_noise
        self._work_A = np.empty((4, models.N_DYNAMIC))

    def predict_x(self, u=0):
        torque_nm, dt_s = u
        x_next = np.empty(models.N_STATE)
        _transition(self.x, torque_nm, dt_s, self._kind, self._robot, self._noise, x_next, self.F,
                    self._work_A)
        self.x = x_next


class ExtendedKalmanEstimator(Estimator):
    """The EKF behind the common estimator interface (module docstring).

    Parameters
    ----------
    context : EstimatorContext
        ``robot`` (the estimator's nominal model, including any foot mass of the balance design),
        ``sensors`` (only the nominal constants are read) and ``mode``.
    params : EKFParameters, optional
        Default: ``EKFParameters.from_options(context.options)``.
    """

    name = "ekf"

    def __init__(self, context: EstimatorContext, params: EKFParameters | None = None) -> None:
        self.params = params or EKFParameters.from_options(dict(context.options))
        if context.calibration is not None and self.params.calibration is None:
            self.params = self.params.with_calibration(context.calibration)
        self.robot = context.robot or RobotParameters()
        # One buffer for the mutable filter memory (one argument for the compiled calls); the
        # names below are views of it.
        self.memory = np.zeros(mem.MEMORY_SIZE)
        (self.x, self.P, self.scalars, cal_state, self._out, _, self.ds_ticks, unwrap_state,
         _) = mem.memory_views(self.memory)
        self.frontend = fe.FrontEnd(context.sensors, unwrap_state)
        self.calibration = fe.GyroCalibration(cal_state)
        nominal = self.frontend.nominal
        model = self.params.process_model
        if model == "auto":
            model = "dynamic" if context.mode == "balance" else "kinematic"
        self.process_model = model
        self.kind = PROCESS_MODELS[model]
        self.settings = pack_settings(self.params, nominal, self.kind)
        self.robot_constants = models.pack_robot(self.robot, nominal.accelerometer)
        self.noise = pack_process_noise(self.params)
        self.settle_ticks = int(self.settings[mem.CFG_SETTLE_TICKS])
        self.repeat_ticks = int(self.settings[mem.CFG_REPEAT_TICKS])
        self.consts = np.concatenate([self.settings, self.robot_constants, self.noise, self.frontend.constants])
        self._active = np.zeros(models.N_ROWS, dtype=np.bool_)
        self._records = np.empty(_OUTPUT_BLOCK, dtype=ESTIMATE_DTYPE)
        self._covs = np.empty((_OUTPUT_BLOCK, 4, 4))
        self._innovations = _innovation_block()
        self._next = 0
        self._work_A = np.empty((4, models.N_DYNAMIC))
        self._filterpy: ModelEKF | None = None
        self._no_record = empty_records(0, models.N_STATE, models.N_DYNAMIC)
        self._recorder: TransitionRecorder | None = None
        self.reset()

    @classmethod
    def from_context(cls, context: EstimatorContext) -> ExtendedKalmanEstimator:
        """Registry factory."""
        return cls(context)

    def smoothing_layout(self) -> SmoothingLayout:
        """The full state (:data:`.ekf_models.STATE_NAMES`) with the dynamic block as the
        transition's non-identity part; the gyro bias fields are the calibration offsets plus
        the residual bias states."""
        return SmoothingLayout(models.N_STATE, models.N_DYNAMIC, (
            ("theta", models.X_THETA), ("theta_dot", models.X_THETA_DOT), ("phi", models.X_PHI),
            ("phi_dot", models.X_PHI_DOT), ("gyro_bias_outer_rad_s", models.X_BIAS_OUTER),
            ("gyro_bias_inner_rad_s", models.X_BIAS_INNER)))

    def record_transitions(self, recorder: TransitionRecorder | None) -> None:
        """Write each following tick's prior, posterior and transition block into ``recorder``
        (:mod:`.smoother`), in both backends; None stops. Without a recorder the compiled tick
        only tests the length of empty arrays."""
        if recorder is not None and (recorder.n, recorder.m) != (models.N_STATE, models.N_DYNAMIC):
            raise ValueError(f"the EKF records {models.N_STATE} states with a {models.N_DYNAMIC}-state "
                             f"transition block; the recorder holds {recorder.n} and {recorder.m}")
        self._recorder = recorder

    def _record_target(self):
        """(record arrays, row) the next tick writes to; empty arrays when not recording."""
        if self._recorder is None:
            return self._no_record, 0
        return self._recorder.chunk, self._recorder.count

    def input_fields(self) -> tuple[str, ...]:
        """Frame fields measured from (:mod:`.inputs`): gyros, hip, contacts, the accelerometer."""
        fields = ["gyro_outer_adc", "gyro_inner_adc", "hip_counts", "contact_outer", "contact_inner"]
        if self.params.use_accel_z:
            fields.append("accel_z_adc")
        if self.params.use_accel_x and self.frontend.nominal.accelerometer.x_axis_enabled:
            fields.append("accel_x_adc")
        return tuple(fields)

    def reset(self) -> None:
        self.frontend.reset()
        self.memory[:] = 0.0
        self.scalars[mem.S_T_PREV] = math.nan
        self.scalars[mem.S_TORQUE_PREV] = math.nan
        self.scalars[mem.S_DS_Z] = math.nan
        self.scalars[mem.S_DS_SLOPE] = math.nan
        rest_reset(self.scalars[mem.S_REST:mem.S_REST + N_REST])
        if self.params.backend == "filterpy":
            self._filterpy = ModelEKF(self.kind, self.robot_constants, self.noise)

    # ---------------------------------------------------------------------------------------
    def double_stance_measurement(self, z: np.ndarray, ankle_outer_torque_nm: float,
                                  ankle_inner_torque_nm: float) -> tuple[float, float]:
        """(z_ds, slope) of the double-stance row from a measurement vector ``z``
        (``frontend.M_*``) and the commanded ankle torques, N·m, or NaNs when the solver has no
        clean answer: :func:`.ekf_update.double_stance_row`, compiled (the code the fused ticks
        run)."""
        return _double_stance_row(z, float(ankle_outer_torque_nm), float(ankle_inner_torque_nm), self.settings)

    def _filterpy_tick(self, z, t_ms, ds_z, ds_slope, out, cov) -> None:
        """The reference tick: our pieces around filterpy's predict and update (and the
        smoother's record of filterpy's prior, posterior and F, when recording)."""
        kf = self._filterpy
        rec, ri = self._record_target()
        recording = len(rec.link) > 0
        nd = models.N_DYNAMIC
        S, G, cfg = self.scalars, self.calibration.state, self.settings
        _update_stance(S, z[fe.M_CONTACT_OUTER], z[fe.M_CONTACT_INNER], z[fe.M_HIP])
        action, dt, torque_prev = _tick_begin(z, G, S, cfg)
        ds_z, ds_slope = _double_stance_input(z, ds_z, ds_slope, S, action)
        y = np.empty(models.N_ROWS)
        h = np.empty(models.N_ROWS)
        H = np.empty((models.N_ROWS, models.N_STATE))
        r = np.empty(models.N_ROWS)
        active = np.zeros(models.N_ROWS, dtype=np.bool_)
        column = np.empty(models.N_STATE)
        held = action in (kern.HOLD, kern.HOLD_START)
        if action in (kern.INITIALIZE, kern.HOLD_START):
            _restart_hip_adaptation(S, cfg, self.noise)
            _initialize(z, G, cfg, self.noise, kf.x, kf.P)
            link, F = False, np.eye(nd)
        elif action == kern.RESTART:
            _restart_hip_adaptation(S, cfg, self.noise)
            _restart_motion(z, G, cfg, self.noise, kf.x, kf.P, dt, np.empty(models.N_STATE),
                            np.empty((models.N_STATE, models.N_STATE)), np.empty((models.N_STATE, models.N_STATE)))
            link, F = False, np.eye(nd)
        elif action == kern.HOLD:
            # Held still (hold.hold_predict): the kinematic transition, the model-error density.
            kf._kind = models.KINEMATIC
            _process_noise(dt, models.DYNAMIC, self.noise, kf.Q, self.noise[models.Q_HIP_VAR])
            kf.predict(u=(0.0, dt))
            kf._kind = self.kind
            link, F = True, kf.F[:nd, :nd]
        else:
            n_steps = kern.substeps(dt, cfg)
            _process_noise(dt / n_steps, self.kind, self.noise, kf.Q, _hip_torque_variance(S, cfg, self.noise))
            for _ in range(n_steps):
                kf.predict(u=(torque_prev, dt / n_steps))
            # A gap predicted in sub-steps does not link to the previous tick.
            link, F = n_steps == 1, kf.F[:nd, :nd]
        if recording:
            rec.link[ri], rec.F[ri], rec.x_prior[ri], rec.P_prior[ri] = link, F, kf.x, kf.P
        if action == kern.RELEASE:
            _apply_gyro_calibration(kf.x, kf.P, G, cfg, column)
        missing = _measurements(z, ds_z, ds_slope, kf.x, G, cfg, self.robot_constants, y, h, H, r, active,
                                self._work_A, _backlash_crossing(S, cfg))
        if held:
            _hold_rows(active, S[mem.S_HOLD_DS] > 0.0)
            missing = False
        n_gated = _gate(kf.P, H, r, y, h, active, cfg[mem.CFG_GATE])
        if held and active[models.Y_DOUBLE_STANCE]:
            S[mem.S_HOLD_DS] = 1.0
        _write_innovations(out, kf.P, H, r, y, h, active, np.empty((models.N_ROWS, models.N_ROWS)),
                           np.empty(models.N_ROWS))
        self._filterpy_update(y, h, H, r, active)
        if held:
            _hold_measurements(kf.x, kf.P, cfg, column)
        else:
            if action != kern.RESTART:
                _adapt_hip_torque(S, cfg, kf.x, dt)
            _at_rest(z, S, cfg, kf.x, kf.P, column)
        if recording:
            rec.x_post[ri], rec.P_post[ri] = kf.x, kf.P
        self.x[:] = kf.x
        self.P[:] = kf.P
        _write_estimate(out, t_ms, kf.x, kf.P, cov, S, G, n_gated, missing,
                        action in (kern.INITIALIZE, kern.RESTART))

    def _filterpy_update(self, y, h, H, r, active) -> None:
        """filterpy's joint update with the accepted rows (none: no update)."""
        if active.any():
            H_sel, h_sel = H[active], h[active]
            self._filterpy.update(y[active], HJacobian=lambda _x: H_sel, Hx=lambda _x: h_sel,
                                  R=np.diag(r[active]))

    # ---------------------------------------------------------------------------------------
    def _double_stance_at(self, frames: np.ndarray, k: int, z: np.ndarray) -> tuple[float, float]:
        return self.double_stance_measurement(
            z, float(frames["ankle_outer_torque_cmd_nm"][k]), float(frames["ankle_inner_torque_cmd_nm"][k]))

    def step(self, frame: np.void) -> Estimate:
        frames = np.asarray(frame).reshape(1)
        if frames.dtype != FRAME_DTYPE:
            frames = fe._as_frames(frames)
        # Estimates are views into blocks that are never rewritten (a full block is replaced).
        if self._next == _OUTPUT_BLOCK:
            self._records = np.empty(_OUTPUT_BLOCK, dtype=ESTIMATE_DTYPE)
            self._covs = np.empty((_OUTPUT_BLOCK, 4, 4))
            self._innovations = _innovation_block()
            self._next = 0
        i = self._next
        self._next += 1
        records, covs = self._records, self._covs
        if self._filterpy is None:
            rec, ri = self._record_target()
            kern.step_one(frames, self.memory, self.consts, self._active, covs, records, i, rec, ri)
        else:
            z = self.frontend.step(frames)
            event = self.settle_ticks > 0 and _double_stance_event(self.ds_ticks, z, self.settle_ticks,
                                                                   float(self.repeat_ticks))
            ds_z, ds_slope = self._double_stance_at(frames, 0, z) if event else (math.nan, math.nan)
            self._filterpy_tick(z, float(frames["t_ms"][0]), ds_z, ds_slope, self._out, covs[i])
            records[i] = (*self._out[:mem.N_RECORD].tolist(), 0)  # no_ground_reference: not told
        if self._recorder is not None:
            self._recorder.advance()
        innovations = self._innovations
        innovations[i] = self._out[mem.O_INNOVATIONS:]
        return Estimate(records[i], covs[i], innovations.view(INNOVATION_DTYPE)[i, 0])

    def kernel(self) -> CompiledStep | None:
        """The per-tick kernel with this object's state (:func:`.ekf_kernel.loop_step`); None for
        the filterpy backend."""
        if self._filterpy is not None:
            return None
        return CompiledStep(kern.loop_step, (self.memory, self.consts, self._active, np.empty((1, 4, 4)),
                                             self._no_record))

    def run(self, frames: np.ndarray) -> Estimates:
        self.reset()
        frames = fe._as_frames(frames)
        n = len(frames)
        Z = np.empty((n, fe.N_MEASUREMENTS))
        events = np.empty(n, dtype=np.bool_)
        ds_z = np.empty(n)
        ds_slope = np.empty(n)
        kern.front_batch(frames, self.memory, self.consts, Z, events, ds_z, ds_slope)
        t_ms = frames["t_ms"].astype(float)
        out = np.empty((n, mem.N_OUT))
        cov = np.empty((n, 4, 4))
        recorder = self._recorder
        if self._filterpy is None and recorder is None:
            kern.run_batch(Z, t_ms, ds_z, ds_slope, self.memory, self.consts, self._active, cov, out,
                           self._no_record, 0)
        elif self._filterpy is None:
            # Chunk by chunk of the recorder: the filter memory carries the run across calls.
            a = 0
            while a < n:
                b = min(n, a + recorder.chunk_ticks - recorder.count)
                kern.run_batch(Z[a:b], t_ms[a:b], ds_z[a:b], ds_slope[a:b], self.memory, self.consts,
                               self._active, cov[a:b], out[a:b], recorder.chunk, recorder.count)
                recorder.advance(b - a)
                a = b
        else:
            for k in range(n):
                self._filterpy_tick(Z[k], t_ms[k], ds_z[k], ds_slope[k], out[k], cov[k])
                if recorder is not None:
                    recorder.advance()
        records = np.zeros(n, dtype=ESTIMATE_DTYPE)  # no_ground_reference: 0, not told
        for i, (name, _, _) in enumerate(ESTIMATE_FIELDS[:mem.N_RECORD]):
            records[name] = out[:, i]
        innovations = np.ascontiguousarray(out[:, mem.O_INNOVATIONS:]).view(INNOVATION_DTYPE).reshape(n)
        return Estimates(records, cov, innovations)

    @property
    def state_covariance(self) -> np.ndarray:
        """The full (12, 12) covariance of the last tick (``ekf_models.STATE_NAMES`` order)."""
        return self.P.copy()

    @property
    def state(self) -> np.ndarray:
        """The full (12,) state of the last tick."""
        return self.x.copy()


register("ekf", ExtendedKalmanEstimator.from_context,
         "extended Kalman filter: gyro biases, backlash, accelerometer, dynamics/double stance")
