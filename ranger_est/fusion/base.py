"""One interface for every estimator: streaming ``step(frame)`` and batch ``run(frames)``.

An estimate is in the model convention (paper, Section 2): theta is the outer (stance, in balance)
leg angle from vertical, CCW positive; phi is the inner leg relative to the outer, CCW positive;
rates in rad/s. During walking the absolute stance and swing leg angles are reported as well, in
the same CCW-from-vertical convention. ``step`` and ``run`` must give identical numbers: ``run``
may be a vectorized or compiled fast path, and the tests hold it to the plain ``step`` loop.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..model.parameters import RobotParameters
from ..sensors.parameters import SensorSuiteParameters
from ..sensors.profiles import DEFAULT_PROFILE
from .calibration_record import Calibration

#: Names of the four model-convention state components, in state order.
STATE_NAMES = ("theta", "theta_dot", "phi", "phi_dot")

#: Per-tick estimate fields stored in :class:`Estimates`, with their units.
ESTIMATE_FIELDS: tuple[tuple[str, str, str], ...] = (
    ("t_ms", "i8", "ms"),
    ("theta", "f8", "rad"),
    ("theta_dot", "f8", "rad/s"),
    ("phi", "f8", "rad"),
    ("phi_dot", "f8", "rad/s"),
    ("stance_leg_angle", "f8", "rad"),
    ("swing_leg_angle", "f8", "rad"),
    ("stance", "u1", "0 outer, 1 inner"),
    ("gyro_bias_outer_rad_s", "f8", "rad/s"),
    ("gyro_bias_inner_rad_s", "f8", "rad/s"),
    ("gated", "u1", "measurements rejected by gating this tick"),
    ("input_missing", "u1", "bool: a reading was NaN or absent this tick"),
    ("reset_applied", "u1", "bool: an absolute-angle reset happened this tick"),
    ("no_ground_reference", "u1", "bool: no foot loaded, nothing refers the angles to the ground"),
)
ESTIMATE_DTYPE = np.dtype([(name, dt) for name, dt, _ in ESTIMATE_FIELDS])

#: Measurement rows whose innovations an estimator may report (the EKF's rows,
#: ``ekf_models.MEASUREMENT_ROWS``), with the unit suffix of the innovation and of its variance.
INNOVATION_ROWS: tuple[tuple[str, str, str], ...] = (
    ("gyro_outer", "rad_s", "rad2_s2"),
    ("gyro_inner", "rad_s", "rad2_s2"),
    ("hip_encoder", "rad", "rad2"),
    ("accel_z", "m_s2", "m2_s4"),
    ("accel_x", "m_s2", "m2_s4"),
    ("double_stance", "rad", "rad2"),
)

#: Per-tick innovations (optional, beside the estimate record; NaN for a row not used this tick,
#: gated or missing): per row of :data:`INNOVATION_ROWS` the innovation ``z - h(x_prior)`` and
#: its variance ``H P_prior H^T + r`` on the prior, then ``nis``, the normalised innovation
#: squared ``nu^T S^-1 nu`` of the rows used jointly (chi-square with as many degrees of freedom
#: as rows used, for a consistent filter).
INNOVATION_FIELDS: tuple[tuple[str, str, str], ...] = tuple(
    field
    for row, unit, var_unit in INNOVATION_ROWS
    for field in ((f"innov_{row}_{unit}", "f8", unit.replace("_", "/", 1)),
                  (f"innov_var_{row}_{var_unit}", "f8", var_unit.replace("_", "/", 1)))
) + (("nis", "f8", "dimensionless"),)
INNOVATION_DTYPE = np.dtype([(name, dt) for name, dt, _ in INNOVATION_FIELDS])


@dataclass(frozen=True)
class Estimate:
    """The estimate after one tick.

    Attributes
    ----------
    record : numpy.void
        One record of :data:`ESTIMATE_DTYPE` (angles rad, rates rad/s, model convention).
    covariance : ndarray, shape (4, 4), or None
        Covariance of [theta, theta_dot, phi, phi_dot] where the estimator has one.
    innovation : numpy.void or None
        One record of :data:`INNOVATION_DTYPE` where the estimator reports innovations.
    """

    record: np.void
    covariance: np.ndarray | None = None
    innovation: np.void | None = None

    def __getitem__(self, name: str):
        return self.record[name]

    @property
    def state(self) -> np.ndarray:
        """[theta, theta_dot, phi, phi_dot], shape (4,)."""
        return np.array([self.record[n] for n in STATE_NAMES])


@dataclass(frozen=True)
class Estimates:
    """Estimates over a run, time-major.

    Attributes
    ----------
    records : ndarray of :data:`ESTIMATE_DTYPE`, shape (n_ticks,)
    covariance : ndarray, shape (n_ticks, 4, 4), or None
    innovations : ndarray of :data:`INNOVATION_DTYPE`, shape (n_ticks,), or None
    """

    records: np.ndarray
    covariance: np.ndarray | None = None
    innovations: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.records)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.records[name]

    @property
    def states(self) -> np.ndarray:
        """[theta, theta_dot, phi, phi_dot] per tick, shape (n_ticks, 4)."""
        return np.stack([self.records[n] for n in STATE_NAMES], axis=-1)

    @classmethod
    def from_steps(cls, steps: list[Estimate]) -> Estimates:
        """Stack a list of per-tick estimates (the plain path that ``run`` must equal)."""
        records = np.array([s.record for s in steps], dtype=ESTIMATE_DTYPE)
        covs = [s.covariance for s in steps]
        cov = np.stack(covs) if steps and all(c is not None for c in covs) else None
        innov = [s.innovation for s in steps]
        if steps and all(v is not None for v in innov):
            return cls(records, cov, np.array(innov, dtype=INNOVATION_DTYPE))
        return cls(records, cov)


def empty_estimates(n_ticks: int) -> np.ndarray:
    """Estimate records with every float NaN and every flag zero."""
    out = np.zeros(n_ticks, dtype=ESTIMATE_DTYPE)
    for name, dt, _ in ESTIMATE_FIELDS:
        if dt == "f8":
            out[name] = np.nan
    return out


class CompiledStep(NamedTuple):
    """An estimator's per-tick step in the form compiled code calls it (:meth:`Estimator.kernel`).

    Attributes
    ----------
    step : function
        ``step(frames, truth, k, estimates, state) -> bool``, a function numba can compile
        (registered with :func:`numba.extending.register_jitable`, or a numba dispatcher). It
        consumes ``frames[k]`` (records of FRAME_DTYPE; ``truth[k]`` too if the estimator
        ``needs_truth``), writes ``estimates[k]`` (ESTIMATE_DTYPE) as :meth:`Estimator.step`
        would return it, updates ``state`` in place, and returns False when it cannot take this
        tick compiled (the caller then runs the trial with :meth:`Estimator.step` instead).
    state : tuple
        The estimator's mutable state and constants (arrays and numbers), shared with the object,
        so that after a compiled run the object is where the ``step`` loop would have left it.
    """

    step: Callable
    state: tuple


class Estimator(ABC):
    """Base class of every estimator.

    Subclasses set :attr:`name`, implement :meth:`reset` and :meth:`step`, and may override
    :meth:`run` with a fast path that equals the ``step`` loop, and :meth:`kernel` to publish a
    compiled per-tick step (the closed loop then runs the whole trial compiled).
    """

    #: Registry name, e.g. ``"legacy"``.
    name: str = ""

    #: True when a tick's estimate depends on that tick's input only, so ``run`` over
    #: consecutive blocks equals the ``step`` loop; ``replay`` then calls ``run`` per block.
    stateless: bool = False

    #: True for an estimator that reads the truth (an oracle, a test double): ``step(frame,
    #: truth_record)`` and ``run(frames, truth)``. Replay, bench and the closed loop then pass the
    #: truth, and skip or refuse it on a log without truth; no other estimator ever sees truth.
    needs_truth: bool = False

    @abstractmethod
    def reset(self) -> None:
        """Forget all state; the next ``step`` starts a new run."""

    @abstractmethod
    def step(self, frame: np.void) -> Estimate:
        """Consume one raw frame (a record of :data:`ranger_est.records.FRAME_DTYPE`)."""

    def run(self, frames: np.ndarray) -> Estimates:
        """Reset, then consume a whole frame array; equals calling :meth:`step` on each frame."""
        self.reset()
        return Estimates.from_steps([self.step(f) for f in frames])

    def smoothing_layout(self):
        """How the state this estimator records for smoothing maps to its estimate
        (:class:`ranger_est.fusion.smoother.SmoothingLayout`), or None (default): the estimator
        keeps no such record and cannot be smoothed."""
        return None

    def record_transitions(self, recorder) -> None:
        """Write every following tick's prior, posterior and transition Jacobian into
        ``recorder`` (a :class:`ranger_est.fusion.smoother.TransitionRecorder`: row
        ``recorder.count`` of ``recorder.chunk``, then ``recorder.advance()``); None stops.
        Only an estimator with a :meth:`smoothing_layout` implements it (``docs/extending.md``)."""
        raise NotImplementedError(f"the {self.name or type(self).__name__!r} estimator records nothing to smooth")

    def kernel(self) -> CompiledStep | None:
        """The compiled form of :meth:`step` on this object's current state, or None (default).

        Called after :meth:`reset`; the compiled step must give the records :meth:`step` gives
        (the closed loop's compiled engine is tested equal to its Python engine).
        """
        return None


@dataclass(frozen=True)
class EstimatorContext:
    """What an estimator factory may know about the robot it runs on.

    Attributes
    ----------
    robot : RobotParameters
        Nominal model parameters (the estimator's, which may differ from the plant's).
    sensors : SensorSuiteParameters
        Nominal sensor-suite parameters: an estimator reads only ``sensors.nominal``, the
        conversion constants it believes, not necessarily the true ones.
    mode : str
        ``"balance"`` (outer legs on the ground, Table 2 mapping) or ``"walking"``.
    options : dict
        Estimator-specific keyword options (validated by the estimator's parameter record).
    calibration : Calibration or None
        A calibration from a log (:mod:`ranger_est.fusion.calibration_record`) the estimator
        starts from where it has the parameters (the EKF: its sensor-state priors, backlash and
        ankle compliance); None: the nominal values.
    hardware : str
        Name of the hardware profile the log comes from
        (:data:`ranger_est.sensors.profiles.PROFILES`); ``robot`` and ``sensors`` hold its
        nominal parameters unless the log recorded its own. Default: the paper's robot.
    """

    robot: RobotParameters
    sensors: SensorSuiteParameters
    mode: str = "balance"
    options: dict = field(default_factory=dict)
    hardware: str = DEFAULT_PROFILE
    calibration: Calibration | None = None
