"""The sensor suite: truth records (plus commands) to raw frames, batch or one tick at a time.

A *realization* is one power-on of the simulated robot: its per-trial constants (turn-on
offsets, gain errors, encoder edge errors and phases, initial backlash side) and the seed of
its per-tick noise, all drawn from the caller's generator in a fixed order at construction.
Both modes start from the same realization and draw per-tick noise in fixed blocks
(:mod:`ranger_est.sensors.random_stream`), so for the same generator state

    SensorSuite(p).frames(truth, rng)  ==  [SensorSuite(p).stream(rng).step(r) for r in truth]

byte for byte (tested). One truth record is one loop tick; ``truth["t_s"]`` must advance by
``1 / loop_rate_hz``.

Commands (:data:`COMMAND_DTYPE`) are what the controller asked of the motors this tick: hip
PWM and torque, ankle torques, the firmware mode. They set the backlash side and are copied
into the frames. When none are given they are taken from the applied torques in the truth
(:func:`commands_from_truth`). A closed loop whose actuator model simulates the hip gearbox
itself passes the resulting mesh side in the extra field :data:`EXTERNAL_BACKLASH_FIELD`
(dtype :data:`COMMAND_DTYPE_WITH_BACKLASH`); the hip encoder then reads phi + that offset
instead of the suite's own backlash model (the field never reaches the frames).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..records import FRAME_DTYPE, FRAME_FIELDS, Field
from . import kernel, packed
from .parameters import (
    HardwareImperfections,
    HipDriveNominal,
    NominalConstants,
    SensorSuiteParameters,
)
from .random_stream import NoiseBlocks, noise_chunks

COMMAND_FIELDS: tuple[Field, ...] = (
    Field("hip_pwm", "f8", "PWM counts", "commanded hip PWM (PWMDesiredHip), signed"),
    Field("hip_torque_cmd_nm", "f8", "N m", "commanded hip torque on the inner legs, CCW +"),
    Field("ankle_outer_torque_cmd_nm", "f8", "N m", "commanded outer ankle torque (TorqueOuter)"),
    Field("ankle_inner_torque_cmd_nm", "f8", "N m", "commanded inner ankle torque (TorqueInner)"),
    Field("robot_mode", "f8", "enum", "firmware RobotMode (records.ROBOT_MODES); NaN if unknown"),
)
COMMAND_DTYPE = np.dtype([(f.name, f.dtype) for f in COMMAND_FIELDS])

#: Optional extra command field (f8, rad): the true hip motor-side angle minus phi from an
#: external actuator model of the gearbox (within +-backlash/2). Command records whose dtype has
#: it replace the suite's hip backlash model by it (NaN in a record: the suite's model again);
#: COMMAND_DTYPE itself lacks it, so zero-filled commands never switch the model off.
EXTERNAL_BACKLASH_FIELD = kernel.EXTERNAL_BACKLASH_FIELD
COMMAND_DTYPE_WITH_BACKLASH = np.dtype(COMMAND_DTYPE.descr + [(EXTERNAL_BACKLASH_FIELD, "f8")])

#: Truth fields the sensor models read.
TRUTH_FIELDS_READ = (
    "t_s", "theta_outer", "theta_inner", "theta_outer_dot", "theta_inner_dot", "theta_outer_ddot",
    "psi_outer", "psi_inner", "hip_x_ddot", "hip_y_ddot", "load_outer_n", "load_inner_n",
    "heel_contact_outer", "heel_contact_inner", "hip_torque_nm", "ankle_outer_torque_nm",
    "ankle_inner_torque_nm",
)
_UNWRITTEN_FRAME_FIELDS = tuple(f.name for f in FRAME_FIELDS if f.name not in packed.WRITTEN_FRAME_FIELDS)


def hip_pwm_from_torque(torque_nm, drive: HipDriveNominal):
    """Hip PWM command for a hip torque: floor(torque * pwm_per_nm + 1/2), limited (array)."""
    limit = float(drive.pwm_limit)
    return np.clip(np.floor(np.asarray(torque_nm, dtype=float) * drive.pwm_per_nm + 0.5), -limit, limit)


def empty_commands(n_ticks: int, *, external_backlash: bool = False) -> np.ndarray:
    """Command records with zero torques and PWM and the firmware mode unknown (NaN).

    With ``external_backlash`` the records also carry :data:`EXTERNAL_BACKLASH_FIELD`, NaN
    until an actuator model fills it.
    """
    out = np.zeros(n_ticks, dtype=COMMAND_DTYPE_WITH_BACKLASH if external_backlash else COMMAND_DTYPE)
    out["robot_mode"] = np.nan
    if external_backlash:
        out[EXTERNAL_BACKLASH_FIELD] = np.nan
    return out


def commands_from_truth(truth: np.ndarray, nominal: NominalConstants | None = None, *,
                        robot_mode=np.nan) -> np.ndarray:
    """Commands equal to the applied torques of the truth, hip PWM by :func:`hip_pwm_from_torque`.

    This is what the suite assumes when it is given no commands (with ``robot_mode`` NaN).

    Parameters
    ----------
    truth : ndarray of TRUTH_DTYPE
    nominal : NominalConstants, optional
        For the hip drive mapping.
    robot_mode : float or (n,) array
        Firmware mode per tick (``records.ROBOT_MODES``); NaN when unknown.
    """
    nominal = nominal or NominalConstants()
    out = empty_commands(len(truth))
    out["hip_torque_cmd_nm"] = truth["hip_torque_nm"]
    out["ankle_outer_torque_cmd_nm"] = truth["ankle_outer_torque_nm"]
    out["ankle_inner_torque_cmd_nm"] = truth["ankle_inner_torque_nm"]
    out["hip_pwm"] = hip_pwm_from_torque(truth["hip_torque_nm"], nominal.hip_drive)
    out["robot_mode"] = robot_mode
    return out


@dataclass(frozen=True)
class SensorRealization:
    """The per-trial constants of one simulated power-on, and the seed of its per-tick noise.

    Offsets and rates are in the model convention, in the measured quantity's units (rad/s for
    the gyros, m/s^2 for the accelerometer axes). Encoder quantities are per joint, in the order
    hip, outer ankle, inner ankle.
    """

    gyro_outer_offset_rad_s: float
    gyro_inner_offset_rad_s: float
    gyro_outer_gain_error: float
    gyro_inner_gain_error: float
    accel_z_offset_m_s2: float
    accel_x_offset_m_s2: float
    accel_z_gain_error: float
    accel_x_gain_error: float
    encoder_edges_counts: tuple[tuple[float, float, float, float], ...]
    encoder_phase_counts: tuple[float, float, float]
    backlash_start_rad: tuple[float, float, float]
    noise_seed: int

    #: Standard normals and uniforms drawn per realization (fixed, whatever the parameters).
    N_NORMALS = 20
    N_UNIFORMS = 6

    @classmethod
    def draw(cls, hardware: HardwareImperfections, rng) -> SensorRealization:
        """Draw the constants from ``rng`` (a Generator or a seed) in a fixed order.

        Always consumes :attr:`N_NORMALS` standard normals, :attr:`N_UNIFORMS` uniforms and one
        integer, whatever the parameters, so a trial's draws do not shift when one imperfection
        is switched off.
        """
        rng = np.random.default_rng(rng)
        z = rng.standard_normal(cls.N_NORMALS).tolist()
        u = rng.random(cls.N_UNIFORMS).tolist()
        seed = int(rng.integers(0, 2**63 - 1))
        h = hardware
        encoders = (h.hip_encoder, h.ankle_outer_encoder, h.ankle_inner_encoder)
        edges = tuple(
            tuple(min(max(enc.edge_error_std_counts * z[8 + 4 * j + i], -0.45), 0.45) for i in range(4))
            for j, enc in enumerate(encoders)
        )
        return cls(
            gyro_outer_offset_rad_s=h.gyro_outer.turn_on_offset_std_rad_s * z[0],
            gyro_inner_offset_rad_s=h.gyro_inner.turn_on_offset_std_rad_s * z[1],
            gyro_outer_gain_error=h.gyro_outer.gain_error_std * z[2],
            gyro_inner_gain_error=h.gyro_inner.gain_error_std * z[3],
            accel_z_offset_m_s2=h.accelerometer.turn_on_offset_std_m_s2 * z[4],
            accel_x_offset_m_s2=h.accelerometer.turn_on_offset_std_m_s2 * z[5],
            accel_z_gain_error=h.accelerometer.gain_error_std * z[6],
            accel_x_gain_error=h.accelerometer.gain_error_std * z[7],
            encoder_edges_counts=edges,
            encoder_phase_counts=(u[0], u[1], u[2]),
            backlash_start_rad=tuple((u[3 + j] - 0.5) * enc.backlash_rad for j, enc in enumerate(encoders)),
            noise_seed=seed,
        )


@dataclass(frozen=True)
class SensorRun:
    """Output of :meth:`SensorSuite.simulate`: the frames and the hidden truth behind them.

    Attributes
    ----------
    frames : ndarray of FRAME_DTYPE, (n,)
    realization : SensorRealization
    hidden : dict of str -> (n,) array
        ``gyro_bias_outer_rad_s``, ``gyro_bias_inner_rad_s`` (true bias incl. turn-on offset,
        model convention), ``out_of_plane_rate_rad_s``, ``accel_z_bias_m_s2``,
        ``accel_x_bias_m_s2``, and ``<joint>_motor_rad`` (motor-side angle in joint radians)
        for joint in hip, ankle_outer, ankle_inner. For tests and for judging bias estimates;
        never an estimator input.
    """

    frames: np.ndarray
    realization: SensorRealization
    hidden: dict = field(default_factory=dict)


def _check_truth_names(names) -> None:
    missing = [n for n in TRUTH_FIELDS_READ if n not in names]
    if missing:
        raise ValueError(f"truth records lack the field(s) {', '.join(missing)} (see records.TRUTH_FIELDS)")


def _check_time_step(dt_seen: float, dt_s: float, where: str) -> None:
    if abs(dt_seen - dt_s) > 1e-6 * dt_s:
        raise ValueError(
            f"truth advances by {dt_seen:.9g} s {where} but the sensor loop runs every "
            f"{dt_s:.9g} s (one truth record per loop tick; set NominalConstants.loop_rate_hz)"
        )


def _as_commands(commands, n: int) -> np.ndarray:
    """Commands as a contiguous COMMAND_DTYPE array (plus the external backlash field if the
    input has it); absent fields are NaN."""
    commands = np.asarray(commands)
    if commands.dtype.names is None:
        raise ValueError("commands must be a structured array of sensors.COMMAND_DTYPE")
    if commands.shape != (n,):
        raise ValueError(f"{n} truth records but commands of shape {commands.shape}")
    names = commands.dtype.names
    target = COMMAND_DTYPE_WITH_BACKLASH if EXTERNAL_BACKLASH_FIELD in names else COMMAND_DTYPE
    if commands.dtype == target and commands.flags.c_contiguous:
        return commands
    out = np.full(n, np.nan, dtype=target)
    for name in target.names:
        if name in names:
            out[name] = commands[name]
    return out


class SensorSuite:
    """Turns truth into raw frames with a given set of :class:`SensorSuiteParameters`.

    Parameters
    ----------
    params : SensorSuiteParameters, optional
        Default: the paper-calibrated defaults.

    Examples
    --------
    >>> suite = SensorSuite()
    >>> frames = suite.frames(truth, np.random.default_rng(7))          # batch
    >>> stream = suite.stream(np.random.default_rng(7))                 # closed loop
    >>> same = [stream.step(record) for record in truth]                # == frames
    """

    def __init__(self, params: SensorSuiteParameters | None = None) -> None:
        if params is not None and not isinstance(params, SensorSuiteParameters):
            raise ParameterError(f"SensorSuite: params must be a SensorSuiteParameters, got {params!r}")
        self.params = params or SensorSuiteParameters()

    def realize(self, rng) -> SensorRealization:
        """Draw one power-on's constants (see :meth:`SensorRealization.draw`)."""
        return SensorRealization.draw(self.params.hardware, rng)

    def _realization(self, rng) -> SensorRealization:
        return rng if isinstance(rng, SensorRealization) else self.realize(rng)

    def frames(self, truth: np.ndarray, rng, commands: np.ndarray | None = None) -> np.ndarray:
        """Raw frames for a whole truth trajectory (batch mode); see :meth:`simulate`."""
        return self._run(truth, rng, commands, keep_hidden=False).frames

    def stream(self, rng, *, compiled: bool = True) -> SensorStream:
        """A streaming suite for the closed loop, consuming ``rng`` exactly as :meth:`frames`.

        ``compiled=False`` runs the same per-tick model interpreted (the plain reference).
        """
        return SensorStream(self.params, self._realization(rng), compiled=compiled)

    def simulate(self, truth: np.ndarray, rng, commands: np.ndarray | None = None) -> SensorRun:
        """Batch mode: frames plus the hidden sensor truth.

        Parameters
        ----------
        truth : ndarray of TRUTH_DTYPE, (n,)
            One record per loop tick; ``t_s`` advancing by ``1 / loop_rate_hz``.
        rng : numpy.random.Generator, int seed, or SensorRealization
            Source of the realization (a realization is used as is).
        commands : ndarray of COMMAND_DTYPE, (n,), optional
            Default: the truth's applied torques (:func:`commands_from_truth`).

        Returns
        -------
        SensorRun
        """
        return self._run(truth, rng, commands, keep_hidden=True)

    def _run(self, truth, rng, commands, *, keep_hidden: bool) -> SensorRun:
        truth = np.asarray(truth)
        if truth.dtype.names is None or truth.ndim != 1:
            raise ValueError("truth must be a one-dimensional structured array of records.TRUTH_DTYPE")
        _check_truth_names(truth.dtype.names)
        n = len(truth)
        realization = self._realization(rng)
        dt_s = self.params.nominal.dt_s
        if n >= 2:
            steps = np.diff(np.asarray(truth["t_s"], dtype=float))
            worst = int(np.argmax(np.abs(steps - dt_s)))
            _check_time_step(float(steps[worst]), dt_s, f"at record {worst + 1}")
        if commands is None:
            command_array, from_truth = np.full(1, np.nan, dtype=COMMAND_DTYPE), 1
        else:
            command_array, from_truth = _as_commands(commands, n), 0
        frames = np.empty(n, dtype=FRAME_DTYPE)
        hidden = np.empty((n if keep_hidden else 1, len(packed.HIDDEN_NAMES)))
        constants = packed.pack_constants(self.params, realization)
        state = packed.initial_state(self.params, realization)
        truth = np.ascontiguousarray(truth)
        start = 0
        # Noise is drawn chunk by chunk, each chunk consumed while it is still in cache.
        for noise in noise_chunks(realization.noise_seed, n):
            stop = start + len(noise)
            kernel.run_batch(truth[start:stop], command_array if from_truth else command_array[start:stop],
                             from_truth, noise, frames[start:stop],
                             hidden[start:stop] if keep_hidden else hidden, int(keep_hidden),
                             *constants, *state)
            start = stop
        for name in _UNWRITTEN_FRAME_FIELDS:
            frames[name] = np.nan
        hidden_series = {name: hidden[:, i] for i, name in enumerate(packed.HIDDEN_NAMES)} if keep_hidden else {}
        return SensorRun(frames, realization, hidden_series)


class SensorStream:
    """Streaming mode: one truth record (and command) in, one frame record out.

    Built by :meth:`SensorSuite.stream`. ``step`` on the records of a trajectory gives, record
    for record, the frames :meth:`SensorSuite.frames` gives for the whole trajectory from the
    same generator state.

    Attributes
    ----------
    realization : SensorRealization
    hidden : dict of str -> float
        The hidden truth of the last tick (:attr:`SensorRun.hidden`, one value per name).
    """

    def __init__(self, params: SensorSuiteParameters, realization: SensorRealization, *,
                 compiled: bool = True) -> None:
        self.params = params
        self.realization = realization
        self._K = packed.pack_constants(params, realization)
        self._S = packed.initial_state(params, realization)
        self._noise = NoiseBlocks(realization.noise_seed)
        self._kernel = kernel.run_batch if compiled else kernel.run_batch.py_func
        self._hidden = np.zeros((1, len(packed.HIDDEN_NAMES)))
        self._no_commands = np.full(1, np.nan, dtype=COMMAND_DTYPE)
        self._dt_s = params.nominal.dt_s
        self._t_prev: float | None = None
        self.ticks = 0

    @property
    def hidden(self) -> dict:
        return {name: float(self._hidden[0, i]) for i, name in enumerate(packed.HIDDEN_NAMES)}

    def step(self, truth: np.void, command: np.void | None = None) -> np.void:
        """The raw frame of one tick.

        Parameters
        ----------
        truth : record of TRUTH_DTYPE
            The true state at this tick (``t_s`` one loop period after the previous one).
        command : record of COMMAND_DTYPE, optional
            Default: the truth's applied torques (:func:`commands_from_truth`).

        Returns
        -------
        frame : numpy.void of FRAME_DTYPE
        """
        record = np.asarray(truth).reshape(1)
        if self.ticks == 0:
            if record.dtype.names is None:
                raise ValueError("truth must be a record of records.TRUTH_DTYPE")
            _check_truth_names(record.dtype.names)
        t_s = float(record["t_s"][0])
        if self._t_prev is not None:
            _check_time_step(t_s - self._t_prev, self._dt_s, f"at streamed tick {self.ticks}")
        self._t_prev = t_s
        if command is None:
            commands, from_truth = self._no_commands, 1
        else:
            commands, from_truth = _as_commands(np.asarray(command).reshape(1), 1), 0
        out = np.empty(1, dtype=FRAME_DTYPE)
        noise, row = self._noise.next_row()
        self._kernel(record, commands, from_truth, noise[row: row + 1], out, self._hidden, 1, *self._K, *self._S)
        for name in _UNWRITTEN_FRAME_FIELDS:
            out[name] = math.nan
        self.ticks += 1
        return out[0]
