"""Which states each sensor suite makes observable: observability Gramians of the EKF's models.

For a sensor suite (Z accelerometer alone or Z + X; gyros and hip encoder always), a process
model (kinematic or dynamic, :mod:`.ekf_models`) and with or without the double-stance row, the
EKF's discrete model is linearized at an operating point, ``x_{k+1} = F x_k``,
``y_k = H x_k + v_k`` with ``cov(v) = R``, and the noise-weighted observability Gramian over a
horizon of N ticks

    W = sum_{k=0}^{N-1} (F^k)^T H^T R^-1 H F^k

is the Fisher information the measurements carry about the initial state. The horizon is 1 s:
the upright pendulum's unstable mode grows as exp(3.3 t) (Table 1 robot with the final design's
foot mass), so over much longer horizons the Gramian's spread of eigenvalues exceeds what double
precision resolves and the rank test fails for numerical reasons. A state is
observable when its unit vector has no component in the null space of W; ``sqrt((W^-1)_ii)``
is the smallest standard deviation any unbiased estimator can reach from the horizon's data
(the Cramér-Rao bound, without process noise); and the condition number is that of W scaled by
the EKF's prior spreads (``D W D``, D = diag of the prior standard deviations), so that it
compares information with prior uncertainty in each state rather than mixing units.

The state set of each case is the part of the EKF state the case can speak to: the angles and
rates, both gyro biases, the offset of each accelerometer axis present, and the disturbance
torque with the dynamic model. The hip backlash and the gyro scale errors are left out: they are
observable only through time variation (a change of the torque's sign; motion), which a
linearization at one operating point cannot show.

Operating points: upright at rest for the balance cases; for the double-stance cases the
isosceles stance of the gyro calibration (phi = 0.35 rad, theta = -phi / 2, feet at their stops,
both arcs on the ground), where the general solver gives the double-stance row's slope. The
double-stance row is counted at every tick with its variance multiplied by the ticks per step,
so its information per second is that of one measurement per step.

:func:`steady_state_std` solves the discrete Riccati equation of the same linearization with the
EKF's process noise: the steady-state posterior standard deviations, the covariance analysis
behind the balance accuracy (docs/fusion.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..errors import ParameterError
from ..model.double_stance import solve_double_stance_resting
from ..model.parameters import RobotParameters
from . import ekf_memory
from . import ekf_models as models
from .ekf import PROCESS_MODELS, EKFParameters, pack_process_noise, pack_settings
from .frontend import nominal_constants

#: The calibration pose's hip angle, rad (``sim.rest.CALIBRATION_HIP_ANGLE_RAD``).
DOUBLE_STANCE_PHI_RAD = 0.35


@dataclass(frozen=True)
class SensorCase:
    """One row of the observability table.

    Attributes
    ----------
    accel_axes : str
        ``"none"``, ``"Z"`` or ``"ZX"``.
    process_model : str
        ``"kinematic"`` or ``"dynamic"``.
    double_stance : bool
        Whether the double-stance row is available.
    """

    accel_axes: str
    process_model: str
    double_stance: bool

    def __post_init__(self) -> None:
        if self.accel_axes not in ("none", "Z", "ZX"):
            raise ParameterError(f"accel_axes must be none, Z or ZX, got {self.accel_axes!r}")
        if self.process_model not in ("kinematic", "dynamic"):
            raise ParameterError(f"process_model must be kinematic or dynamic, got {self.process_model!r}")

    @property
    def label(self) -> str:
        accel = {"none": "no accelerometer", "Z": "Z accel", "ZX": "Z+X accel"}[self.accel_axes]
        return f"{accel}, {self.process_model}, {'double stance' if self.double_stance else 'no double stance'}"


#: The table of the issue: Z / Z+X, kinematic / dynamic, with / without double stance, plus the
#: gyros-and-encoder-only suite with each model.
STANDARD_CASES = tuple(
    SensorCase(a, m, d) for d in (False, True) for m in ("kinematic", "dynamic") for a in ("none", "Z", "ZX")
)


@dataclass(frozen=True)
class Observability:
    """Observability of one case.

    Attributes
    ----------
    case : SensorCase
    states : tuple of str
        Names of the analysed states (``ekf_models.STATE_NAMES``).
    observable : tuple of bool
        Per state.
    rank : int
        Rank of the Gramian (of ``len(states)``).
    condition_number : float
        Of the prior-scaled Gramian; inf when a state is unobservable.
    crlb_std : tuple of float
        ``sqrt((W^+)_ii)`` per state over the horizon (inf for unobservable states), state units.
    horizon_s : float
    """

    case: SensorCase
    states: tuple
    observable: tuple
    rank: int
    condition_number: float
    crlb_std: tuple
    horizon_s: float

    def is_observable(self, name: str) -> bool:
        return self.observable[self.states.index(name)]


def _state_indices(case: SensorCase) -> list[int]:
    idx = [models.X_THETA, models.X_THETA_DOT, models.X_PHI, models.X_PHI_DOT, models.X_BIAS_OUTER,
           models.X_BIAS_INNER]
    if case.accel_axes in ("Z", "ZX"):
        idx.append(models.X_ACCEL_Z)
    if case.accel_axes == "ZX":
        idx.append(models.X_ACCEL_X)
    if case.process_model == "dynamic":
        idx.append(models.X_TORQUE)
    return sorted(idx)


def _operating_point(case: SensorCase, params: EKFParameters) -> tuple[np.ndarray, float]:
    """State and double-stance slope at the case's operating point."""
    x = np.zeros(models.N_STATE)
    x[models.X_BACKLASH] = params.half_backlash_rad
    if not case.double_stance:
        return x, 0.0
    phi, eps = DOUBLE_STANCE_PHI_RAD, 1e-6
    sol = solve_double_stance_resting(params.geometry, np.array([phi - eps, phi, phi + eps]), 0.0, 0.0)
    x[models.X_THETA] = float(sol.theta_outer[1])
    x[models.X_PHI] = phi
    return x, float((sol.theta_outer[2] - sol.theta_outer[0]) / (2.0 * eps))


def linearization(case: SensorCase, robot: RobotParameters | None = None, sensors=None,
                  params: EKFParameters | None = None, step_period_s: float = 0.6):
    """(F, H, R, Q, prior_std, state indices) of a case: the EKF's model at its operating point.

    Rows: both gyros and the hip encoder (torque pressing the gears to +), the accelerometer
    axes of the case, and the double-stance row (variance times the ticks per step).
    """
    params = params or EKFParameters()
    robot = robot or RobotParameters()
    nominal = nominal_constants(sensors)
    kind = PROCESS_MODELS[case.process_model]
    cfg = pack_settings(params, nominal, kind)
    Rb = models.pack_robot(robot, nominal.accelerometer)
    N = pack_process_noise(params)
    dt = nominal.dt_s
    x, slope = _operating_point(case, params)
    F = np.zeros((models.N_STATE, models.N_STATE))
    xn = np.zeros(models.N_STATE)
    models.transition(x, 0.0, dt, kind, Rb, N, xn, F, np.zeros((4, models.N_DYNAMIC)))
    Q = np.zeros_like(F)
    models.process_noise(dt, kind, N, Q, N[models.Q_HIP_VAR])
    h = np.zeros(models.N_ROWS)
    Hall = np.zeros((models.N_ROWS, models.N_STATE))
    models.measure(x, 0.0, 1.0, slope, kind, True, Rb, h, Hall, np.zeros((4, models.N_DYNAMIC)))
    rows = [models.Y_GYRO_OUTER, models.Y_GYRO_INNER, models.Y_HIP]
    r = [cfg[ekf_memory.CFG_R_GYRO_OUTER], cfg[ekf_memory.CFG_R_GYRO_INNER], cfg[ekf_memory.CFG_R_HIP]]
    walking_extra = cfg[ekf_memory.CFG_R_ACCEL_WALK] if kind == models.KINEMATIC else 0.0
    if case.accel_axes in ("Z", "ZX"):
        rows.append(models.Y_ACCEL_Z)
        r.append(cfg[ekf_memory.CFG_R_ACCEL] + walking_extra)
    if case.accel_axes == "ZX":
        rows.append(models.Y_ACCEL_X)
        r.append(cfg[ekf_memory.CFG_R_ACCEL] + walking_extra)
    if case.double_stance:
        rows.append(models.Y_DOUBLE_STANCE)
        r.append(cfg[ekf_memory.CFG_R_DOUBLE_STANCE] * step_period_s / dt)
    prior = np.zeros(models.N_STATE)
    prior[models.X_THETA] = cfg[ekf_memory.CFG_SD_THETA]
    prior[models.X_THETA_DOT] = prior[models.X_PHI_DOT] = params.rate_std_rad_s
    prior[models.X_PHI] = params.phi_std_rad
    prior[models.X_BIAS_OUTER] = prior[models.X_BIAS_INNER] = params.gyro_bias_std_rad_s
    prior[models.X_ACCEL_Z] = prior[models.X_ACCEL_X] = params.accel_offset_std_m_s2
    prior[models.X_TORQUE] = params.disturbance_torque_std_nm
    prior[models.X_BACKLASH] = params.half_backlash_std_rad
    prior[models.X_SCALE_OUTER] = prior[models.X_SCALE_INNER] = params.gyro_scale_std
    idx = _state_indices(case)
    sel = np.ix_(idx, idx)
    return F[sel], Hall[np.ix_(rows, idx)], np.diag(r), Q[sel], prior[idx], idx


def gramian(F: np.ndarray, H: np.ndarray, R: np.ndarray, n_ticks: int) -> np.ndarray:
    """Noise-weighted observability Gramian ``sum_k (F^k)^T H^T R^-1 H F^k``, k < n_ticks.

    Summed by doubling (with ``W_n`` over n ticks, ``W_2n = W_n + (F^n)^T W_n F^n``), the
    remaining ticks one by one.
    """
    M = H.T @ np.linalg.solve(R, H)
    W = M.copy()
    Fn = F.copy()
    n = 1
    while 2 * n <= n_ticks:
        W = W + Fn.T @ W @ Fn
        Fn = Fn @ Fn
        n *= 2
    Fk = Fn
    for _ in range(n_ticks - n):
        W = W + Fk.T @ M @ Fk
        Fk = Fk @ F
    return 0.5 * (W + W.T)


def analyse(case: SensorCase, robot: RobotParameters | None = None, sensors=None,
            params: EKFParameters | None = None, horizon_s: float = 1.0,
            rel_tol: float = 1e-12) -> Observability:
    """Observability of one case over ``horizon_s`` (module docstring).

    A direction is unobservable where the prior-scaled Gramian's eigenvalue is below
    ``rel_tol`` times its largest; a state is observable when its unit vector lies (to 1e-6) in
    the span of the other eigenvectors.
    """
    F, H, R, _, prior, idx = linearization(case, robot, sensors, params)
    dt = nominal_constants(sensors).dt_s
    n_ticks = max(1, int(round(horizon_s / dt)))
    W = gramian(F, H, R, n_ticks)
    D = np.diag(prior)
    Wn = D @ W @ D
    evals, evecs = np.linalg.eigh(Wn)
    top = evals.max()
    null = evecs[:, evals < rel_tol * top]
    observable = tuple(bool(np.linalg.norm(null[i, :]) < 1e-6) for i in range(len(idx)))
    rank = int(np.sum(evals >= rel_tol * top))
    cond = float(top / evals.min()) if rank == len(idx) else math.inf
    # Cramér-Rao: (W^+)_ii through the scaled eigen-decomposition on the observable span.
    keep = evals >= rel_tol * top
    Wn_pinv = (evecs[:, keep] / evals[keep]) @ evecs[:, keep].T
    crlb = tuple(float(prior[i] * math.sqrt(Wn_pinv[i, i])) if observable[i] else math.inf
                 for i in range(len(idx)))
    return Observability(case, tuple(models.STATE_NAMES[i] for i in idx), observable, rank, cond, crlb,
                         float(horizon_s))


def steady_state_std(case: SensorCase, robot: RobotParameters | None = None, sensors=None,
                     params: EKFParameters | None = None) -> dict[str, float]:
    """Steady-state posterior standard deviations of the linearized EKF (discrete Riccati).

    Requires every analysed state to be observable (detectability); raises ValueError
    otherwise. Returns ``{state name: std}`` in state units.
    """
    F, H, R, Q, _, idx = linearization(case, robot, sensors, params)
    if not all(analyse(case, robot, sensors, params).observable):
        raise ValueError(f"{case.label}: not every state is observable, no steady state")
    P_prior = scipy.linalg.solve_discrete_are(F.T, H.T, Q, R)
    S = H @ P_prior @ H.T + R
    P_post = P_prior - P_prior @ H.T @ np.linalg.solve(S, H @ P_prior)
    return {models.STATE_NAMES[i]: float(math.sqrt(P_post[j, j])) for j, i in enumerate(idx)}


def table(cases=STANDARD_CASES, robot: RobotParameters | None = None, sensors=None,
          params: EKFParameters | None = None, horizon_s: float = 1.0) -> list[Observability]:
    """:func:`analyse` for each case."""
    return [analyse(c, robot, sensors, params, horizon_s) for c in cases]


def markdown_table(results: list[Observability]) -> str:
    """The results as a Markdown table: one row per case, a column per core state."""
    names = ("theta", "theta_dot", "phi", "phi_dot", "gyro_bias_outer", "gyro_bias_inner",
             "accel_offset_z", "accel_offset_x", "disturbance_torque")
    head = "| case | " + " | ".join(names) + " | rank | cond(D W D) | CRLB std of theta (rad) |"
    lines = [head, "|" + "---|" * (len(names) + 4)]
    for res in results:
        cells = []
        for name in names:
            cells.append(("yes" if res.is_observable(name) else "**no**") if name in res.states else "-")
        cond = "inf" if math.isinf(res.condition_number) else f"{res.condition_number:.2e}"
        crlb = res.crlb_std[res.states.index("theta")]
        crlb_s = "-" if math.isinf(crlb) else f"{crlb:.2e}"
        lines.append(f"| {res.case.label} | " + " | ".join(cells) +
                     f" | {res.rank}/{len(res.states)} | {cond} | {crlb_s} |")
    return "\n".join(lines)
