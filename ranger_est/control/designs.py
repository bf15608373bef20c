"""Balance controllers for the closed loop: the paper's LQR designs, an LQG design, a robust one.

Every controller maps, once per control tick, the state estimate x_hat = [theta, theta_dot, phi,
phi_dot] (model convention) and the torque being applied during this tick to the hip torque
command for the next tick (the loop has one tick of computation delay: the command computed at
tick k acts from tick k + 1). The LQG controller runs its own Kalman filter on measurements
instead of using x_hat. Control knows nothing about sensors: measurement noise enters as numbers
(:class:`MeasurementNoise`), filled in by whoever builds the loop.

Registered designs (:func:`available`, :func:`create`):

``standby``
    No torque: the paper's "balance standby" (Section 6, Figure B-9), the passive robot.
``lqr``
    The paper's final design as implemented on the robot (Section 4.5-5): centre-of-mass output,
    R = 0.3, delta m2 = 0.2 kg; T = -K x_hat, continuous-time gain, no delay compensation. Its slow
    pair is barely damped (-0.024 +- 3.71j 1/s), the "high damping gain" on theta_dot of Section 6
    being what damps it at all.
``lqr-relaxed``
    The same gain with the theta_dot entry relaxed by :data:`RELAXED_THETA_DOT_FACTOR` (Section 6:
    "the gain on the theta_dot term is relaxed"). Any relaxation beyond about 7 % makes the
    linearized loop itself unstable (an oscillation near 0.5 Hz that grows): "the robot oscillates
    unstably about the balanced state".
``lqr-theta``
    The paper's first design (Sections 3-4.3: theta output, R = 0.03), recomputed for the robot
    with the added foot mass.
``lqg``
    A steady-state Kalman filter on the linearized model discretized at the loop rate (states: the
    four of x plus the outer gyro's bias; measurements: the raw outer gyro rate and the
    backlash-corrected hip encoder; noise from :class:`MeasurementNoise`) plus the delay-aware
    discrete LQR of the final design's weights: the EKF's linear cousin.
``robust``
    Delay-aware discrete LQR with a torque-rate weight (frequency-shaped LQR): the model includes
    the tick of delay, and the cost adds rho * (dT/dt)^2, which puts a low-pass in the loop and
    trades high-frequency gain (the noise amplification Section 7 blames for the shaking) for
    phase. See :class:`RobustDesign` for why this design and its weight.
"""

from __future__ import annotations

import functools
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg
from numba.extending import register_jitable

from ..jit import kernel
from ..model.linear import linearize, linearized_mass_matrix
from ..model.parameters import RobotParameters
from . import laws
from .lqr import DEFAULT_DESIGN, PAPER_FINAL_DESIGN, BalanceDesign
from .outputs import state_weight

#: Factor applied to the theta_dot gain by ``lqr-relaxed`` (assumption: the paper gives none; any
#: factor below about 0.93 destabilizes the linearized loop, 0.8 makes the growth visible within
#: seconds: eigenvalues 0.19 +- 2.70j 1/s).
RELAXED_THETA_DOT_FACTOR = 0.8

# The laws of .laws, interpreted (on floats: the same rounding as compiled).
_state_feedback = laws.state_feedback.py_func
_delayed_state_feedback = laws.delayed_state_feedback.py_func
_saturate = laws.saturate.py_func

#: Kinds of :meth:`Controller.law`.
LAW_STANDBY, LAW_STATIC, LAW_DELAYED, LAW_LQG = range(4)

#: Measurements of the LQG Kalman filter, in order.
LQG_MEASUREMENTS = ("gyro_outer_rad_s", "gyro_inner_rad_s", "hip_encoder_rad")


# ---------------------------------------------------------------------------------------------
# discrete-time building blocks
# ---------------------------------------------------------------------------------------------


def zero_order_hold(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization with the input held over each tick: (Phi, Gamma).

    ``Phi = expm(A dt)``, ``Gamma = int_0^dt expm(A s) ds B``, from one matrix exponential of
    the augmented matrix [[A, B], [0, 0]] (Van Loan).

    Parameters
    ----------
    A : (n, n) array
    B : (n,) or (n, m) array
    dt_s : float, s

    Returns
    -------
    Phi : (n, n) array
    Gamma : same shape as ``B``
    """
    b = np.asarray(B, dtype=float)
    b2 = b.reshape(b.shape[0], -1)
    n, m = b2.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = b2
    E = scipy.linalg.expm(M * dt_s)
    return E[:n, :n], E[:n, n:].reshape(b.shape)


def delayed_lqr_gain(
    Phi: np.ndarray, Gamma: np.ndarray, Q: np.ndarray, R: float, rate_weight: float = 0.0
) -> np.ndarray:
    """Discrete LQR for the loop with one tick of computation delay and a torque-change weight.

    State z_k = [x_k, a_k]: a_k is the torque applied during tick k (computed at tick k - 1).
    Dynamics z_{k+1} = [Phi x_k + Gamma a_k, c_k], c_k the command computed at tick k. Stage cost
    ``x^T Q x + R c^2 + rate_weight (c - a)^2`` (the weights are per tick). Solved with the cross
    term of ``scipy.linalg.solve_discrete_are``.

    Returns
    -------
    K : (5,) array, the law c_k = -K z_k (the last entry multiplies a_k).
    """
    n = Phi.shape[0]
    F = np.zeros((n + 1, n + 1))
    F[:n, :n] = Phi
    F[:n, n] = Gamma
    G = np.zeros((n + 1, 1))
    G[n, 0] = 1.0
    Qz = np.zeros((n + 1, n + 1))
    Qz[:n, :n] = Q
    Qz[n, n] = rate_weight
    Rc = np.array([[R + rate_weight]])
    N = np.zeros((n + 1, 1))
    N[n, 0] = -rate_weight
    P = scipy.linalg.solve_discrete_are(F, G, Qz, Rc, s=N)
    K = np.linalg.solve(Rc + G.T @ P @ G, G.T @ P @ F + N.T)
    return K.ravel()


def delayed_closed_loop(Phi: np.ndarray, Gamma: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Closed-loop matrix of z_k = [x_k, a_k] under c_k = -K z_k (K of length n + 1)."""
    n = Phi.shape[0]
    F = np.zeros((n + 1, n + 1))
    F[:n, :n] = Phi
    F[:n, n] = Gamma
    F[n, :] = -np.asarray(K, dtype=float)
    return F


def steady_state_kalman_gain(
    F: np.ndarray, H: np.ndarray, W: np.ndarray, V: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Steady-state Kalman gain of x_{k+1} = F x_k + w, y_k = H x_k + v (current-estimate form).

    The prior covariance P solves the filter DARE ``P = F P F^T - F P H^T (H P H^T + V)^-1 H P
    F^T + W`` (``solve_discrete_are`` on the dual system); the gain is ``L = P H^T (H P H^T +
    V)^-1``, computed by a solve, not an inverse.

    Returns
    -------
    L : (n, p) array
    P : (n, n) array, the prior covariance
    """
    P = scipy.linalg.solve_discrete_are(F.T, H.T, W, V)
    S = H @ P @ H.T + V
    L = np.linalg.solve(S, H @ P).T  # S symmetric: (P H^T S^-1)^T = S^-1 H P
    return L, P


# ---------------------------------------------------------------------------------------------
# controllers
# ---------------------------------------------------------------------------------------------


class Controller(ABC):
    """A balance controller run once per tick.

    Attributes
    ----------
    name : str
        Registry name.
    saturation_nm : float
        The command is limited to +-this (the firmware's torque limit).
    uses_measurements : bool
        True for controllers that filter measurements themselves (LQG): the loop then passes the
        measurement vector of :data:`LQG_MEASUREMENTS` to :meth:`step`.
    """

    name: str = ""
    saturation_nm: float = 5.0
    uses_measurements: bool = False

    def reset(self) -> None:  # noqa: B027 - a stateless law has nothing to forget
        """Forget all state (a new trial)."""

    @abstractmethod
    def step(self, x_hat: np.ndarray, applied_nm: float, measurement: np.ndarray | None = None,
             balancing: bool = True) -> float:
        """The command for the next tick, N m.

        Parameters
        ----------
        x_hat : (4,) array
            State estimate [theta, theta_dot, phi, phi_dot] at this tick.
        applied_nm : float
            Torque commanded for (and applied during) this tick.
        measurement : (3,) array, optional
            Measurements of :data:`LQG_MEASUREMENTS` (only for ``uses_measurements``).
        balancing : bool
            False during the gyro-calibration hold (the command is then ignored by the loop).
        """

    def _limit(self, u: float) -> float:
        return _saturate(u, self.saturation_nm)

    def law(self) -> tuple[int, np.ndarray]:
        """(kind, gain) of a linear law for compiled loops: :data:`LAW_STANDBY` (no torque),
        :data:`LAW_STATIC` (c = -K[:4] x_hat), :data:`LAW_DELAYED` (c = -K [x_hat, a]) with K
        of length 5, or :data:`LAW_LQG` (the gain is the LQR part; the filter is the
        controller's own). The arithmetic is the same as :meth:`step`'s."""
        raise NotImplementedError(f"controller {self.name!r} has no compiled form")


class StateFeedback(Controller):
    """T = clip(-K x_hat): the paper's law (Eq. 9 with the sign of docs/model.md)."""

    def __init__(self, name: str, gain: np.ndarray, saturation_nm: float) -> None:
        self.name = name
        self.gain = np.asarray(gain, dtype=float).copy()
        self.saturation_nm = saturation_nm
        self._k = tuple(float(v) for v in self.gain)

    def step(self, x_hat, applied_nm, measurement=None, balancing=True) -> float:
        return self._limit(_state_feedback(*self._k, x_hat[0], x_hat[1], x_hat[2], x_hat[3]))

    def law(self) -> tuple[int, np.ndarray]:
        return LAW_STATIC, np.append(self.gain, 0.0)


class Standby(Controller):
    """No torque at all (the paper's balance standby, Section 6)."""

    name = "standby"

    def step(self, x_hat, applied_nm, measurement=None, balancing=True) -> float:
        return 0.0

    def law(self) -> tuple[int, np.ndarray]:
        return LAW_STANDBY, np.zeros(5)


class DelayedFeedback(Controller):
    """c_k = clip(-K [x_hat_k, a_k]): a discrete law that knows the torque already in flight."""

    def __init__(self, name: str, gain: np.ndarray, saturation_nm: float) -> None:
        self.name = name
        self.gain = np.asarray(gain, dtype=float).copy()
        self.saturation_nm = saturation_nm
        self._k = tuple(float(v) for v in self.gain)

    def step(self, x_hat, applied_nm, measurement=None, balancing=True) -> float:
        return self._limit(_delayed_state_feedback(*self._k, x_hat[0], x_hat[1], x_hat[2], x_hat[3],
                                                   applied_nm))

    def law(self) -> tuple[int, np.ndarray]:
        return LAW_DELAYED, self.gain.copy()


@dataclass(frozen=True)
class MeasurementNoise:
    """What a designer knows of the sensors, as numbers (for the LQG Kalman filter).

    Attributes
    ----------
    gyro_std_rad_s : (float, float)
        White noise of one raw sample of the outer and inner gyro, rad/s.
    gyro_bias_walk_rad_s_rts : (float, float)
        Bias random walk of each gyro, (rad/s)/sqrt(s).
    encoder_std_rad : float
        Hip encoder error after the backlash correction, rad. The correction assumes the gears
        pressed to the side of the applied torque; while the rotor crosses the dead band (10-30 ms
        after each torque reversal at balance torques) the reading is off by up to the full
        backlash. Default: 0.004 rad, about half the half-backlash (a sweep from 0.001 to 0.016
        in the closed loop: below 0.002 the filter follows the crossings and the torque chatters
        near 23 Hz; above 0.008 theta is held less well; docs/closed_loop.md).
    half_backlash_rad : float
        Half the hip gearbox backlash, rad, as the encoder calibration of C-3.1 measures it
        (default: 0.5 deg, the sensor suite's 1 deg backlash).
    torque_disturbance_density_nm2_s : float
        Spectral density of the unmodelled generalized torque on each joint (backlash crossings,
        friction, parameter error), (N m)^2 s (assumption of the designer: 1e-3, e.g. 0.3 N m
        missing for 10 ms at each torque reversal; the EKF assumes 2.9e-4 for the ground
        disturbance alone).
    """

    gyro_std_rad_s: tuple[float, float] = (0.016, 0.051)
    gyro_bias_walk_rad_s_rts: tuple[float, float] = (1.28e-3, 1.66e-3)
    encoder_std_rad: float = 0.004
    torque_disturbance_density_nm2_s: float = 1e-3
    half_backlash_rad: float = math.radians(0.5)

    def __post_init__(self) -> None:
        if len(self.gyro_std_rad_s) != 2 or len(self.gyro_bias_walk_rad_s_rts) != 2:
            raise ValueError("MeasurementNoise gyro figures are pairs (outer, inner)")
        positive = (*self.gyro_std_rad_s, self.encoder_std_rad, self.torque_disturbance_density_nm2_s)
        if not all(np.isfinite(v) and v > 0.0 for v in positive):
            raise ValueError(f"MeasurementNoise noise levels must be positive numbers, got {self!r}")
        if not (np.isfinite(self.half_backlash_rad) and self.half_backlash_rad >= 0.0):
            raise ValueError(f"MeasurementNoise.half_backlash_rad must be >= 0, got {self.half_backlash_rad!r}")
        if not all(np.isfinite(v) and v >= 0.0 for v in self.gyro_bias_walk_rad_s_rts):
            raise ValueError(f"MeasurementNoise bias walks must be numbers >= 0, got {self!r}")


class LQGController(Controller):
    """Steady-state Kalman filter on the linearized model plus the delay-aware discrete LQR.

    Filter state xi = [theta, theta_dot, phi, phi_dot, b_outer (, b_inner)] (gyro biases as random
    walks); measurements: the outer gyro theta_dot + b_outer, the hip encoder phi after the
    backlash correction (and, if the design uses it, the inner gyro theta_dot + phi_dot +
    b_inner). While the robot is held for calibration (``balancing=False``) the filter is not run:
    the controller averages the measurements (the rates are zero then, so the averages are the
    biases and the hip angle) and starts the filter from them, theta from 0 (the reference set at
    the hand-over, Section 5), when balancing begins.

    Parameters
    ----------
    name : str
    Phi, Gamma : arrays (4, 4), (4,)
        Discrete plant model.
    kalman_gain : (n_xi, n_y) array
    gain : (5,) array
        Delay-aware LQR gain of c_k = -K [x_hat_k, a_k].
    saturation_nm : float
    half_backlash_rad : float
        Half the hip backlash removed from the encoder on the side the torque presses to.
    rows : tuple of int
        Which entries of the :data:`LQG_MEASUREMENTS` vector the filter uses.
    """

    uses_measurements = True

    def __init__(self, name: str, Phi: np.ndarray, Gamma: np.ndarray, kalman_gain: np.ndarray,
                 gain: np.ndarray, saturation_nm: float, half_backlash_rad: float,
                 rows: tuple[int, ...]) -> None:
        self.name = name
        self.saturation_nm = saturation_nm
        self.half_backlash_rad = half_backlash_rad
        self.rows = rows
        self.L = np.array(kalman_gain, dtype=float, order="C")  # own writable C copy: one compiled signature
        n_xi = self.L.shape[0]
        self.F = np.eye(n_xi)
        self.F[:4, :4] = Phi
        self.G = np.zeros(n_xi)
        self.G[:4] = Gamma
        self.H = lqg_measurement_matrix(rows)
        self.gain = np.array(gain, dtype=float)
        # xi_post = (I - L H) xi_prior + L y; xi_prior(next) = F xi_post + G a.
        self._IKH = np.eye(n_xi) - self.L @ self.H
        self._rows = np.array(rows, dtype=np.int64)
        self.reset()

    def reset(self) -> None:
        self.prior = np.zeros(self.L.shape[0])
        self.posterior = np.zeros(self.L.shape[0])
        self.stats = np.zeros(LQG_STATS)
        self._y = np.zeros(len(LQG_MEASUREMENTS))

    def step(self, x_hat, applied_nm, measurement=None, balancing=True) -> float:
        if measurement is None:
            raise ValueError("the lqg controller needs the measurement vector")
        self._y[:] = measurement
        return _lqg_tick_compiled(*self.kernel_arguments(float(applied_nm), bool(balancing)))

    def kernel_arguments(self, applied_nm: float, balancing: bool) -> tuple:
        """The arguments of :func:`lqg_tick` for this tick (state arrays shared, not copied)."""
        return (self._y, applied_nm, balancing, self.half_backlash_rad, self._rows, self._IKH,
                self.L, self.F, self.G, self.gain, self.saturation_nm, self.prior, self.posterior,
                self.stats)

    def law(self) -> tuple[int, np.ndarray]:
        return LAW_LQG, self.gain.copy()


#: Length of the LQG controller's statistics array: samples, three sums, started flag.
LQG_STATS = 5


@register_jitable
def lqg_tick(y, applied, balancing, half_backlash, rows, IKH, L, F, G, gain, sat, prior, post,
             stats):
    """One tick of :class:`LQGController` (the compiled loop runs the same function).

    ``y`` (3,) is overwritten with the backlash-corrected measurements; ``prior``, ``post`` and
    ``stats`` are the controller's state, updated in place. Returns the command, N m.
    """
    # The encoder is on the motor side: remove the half backlash on the side the applied torque
    # presses the gears to (the firmware's CorrectedAngleEncoderHip, C-2.2.1).
    if applied > 0.0:
        y[2] -= half_backlash
    elif applied < 0.0:
        y[2] += half_backlash
    finite = math.isfinite(y[0]) and math.isfinite(y[1]) and math.isfinite(y[2])
    if not balancing:
        if finite:
            stats[0] += 1.0
            for i in range(3):
                stats[1 + i] += y[i]
        return 0.0
    n = prior.shape[0]
    if stats[4] == 0.0:
        # Start from the calibration averages: biases and hip angle; theta and rates zero.
        stats[4] = 1.0
        for i in range(n):
            prior[i] = 0.0
        if stats[0] > 0.0:
            prior[2] = stats[3] / stats[0]
            prior[4] = stats[1] / stats[0]
            if n > 5:
                prior[5] = stats[2] / stats[0]
    used = True
    for j in range(rows.shape[0]):
        if not math.isfinite(y[rows[j]]):
            used = False
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += IKH[i, j] * prior[j]
        if used:
            for j in range(rows.shape[0]):
                acc += L[i, j] * y[rows[j]]
        else:
            acc = prior[i]  # a missing reading: keep predicting
        post[i] = acc
    u = gain[4] * applied
    for i in range(4):
        u += gain[i] * post[i]
    u = min(max(-u, -sat), sat)
    for i in range(n):
        acc = G[i] * applied
        for j in range(n):
            acc += F[i, j] * post[j]
        prior[i] = acc
    return u


_lqg_tick_compiled = kernel(lqg_tick)


def lqg_measurement_matrix(rows: tuple[int, ...]) -> np.ndarray:
    """H of the LQG filter for the chosen :data:`LQG_MEASUREMENTS` rows.

    State [theta, theta_dot, phi, phi_dot, b_outer] plus b_inner when the inner gyro (row 1) is
    used.
    """
    inner = 1 in rows
    n_xi = 6 if inner else 5
    full = np.zeros((3, n_xi))
    full[0, [1, 4]] = 1.0
    if inner:
        full[1, [1, 3, 5]] = 1.0
    full[2, 2] = 1.0
    return full[list(rows)]


# ---------------------------------------------------------------------------------------------
# designs
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobustDesign:
    """Delay-aware discrete LQR with swing damping and a torque-rate weight (``robust``).

    Why this one. Section 7 diagnoses the robot's failure as sensor noise amplified by the damping
    gain, through lag (filtering), discrete time, delay and backlash, "rendering the controller
    completely ineffective", and calls the paper's LQR "not particularly suited to making the
    closed loop stable in the presence of uncertainties like sensor noise". Three properties of the
    paper's final design make it fragile, and this design changes exactly those, keeping its
    output (centre of mass), R and foot mass so that the comparison isolates them:

    * it ignores the tick of computation delay: here the LQR is solved for the sampled loop with
      the delay in the model (state [x_k, a_k]), so the phase the delay costs is paid for in the
      gains instead of being discovered on the robot;
    * its slow pair, the inner legs' pendulum swing (-0.024 +- 3.71j 1/s), is almost undamped,
      because the centre-of-mass cost hardly sees that mode: any lag or gain error in the loop
      (a 4 % gyro scale error is enough, docs/closed_loop.md) tips it unstable. A weight on
      phi_dot^2 damps it (-0.27 1/s with the default weight) at a 6 % larger theta gain;
    * its theta_dot gain passes the gyro noise straight to the motor at every frequency: the cost
      adds rho (dT/dt)^2, which makes the optimal law a first-order low-pass on top of state
      feedback, so the torque follows the noise less and reverses (crosses the backlash) less.

    H-infinity or loop-transfer recovery would need an uncertainty model we would have to invent;
    these weights have physical meanings (a damping, a torque bandwidth) whose effects are
    measured in the loop.

    Attributes
    ----------
    base : BalanceDesign
        Output, R, foot mass and torque limit (default: the paper's final design).
    torque_rate_weight : float
        rho, weight on (dT/dt)^2 in the continuous cost, in R's units times s^2 (assumption:
        2e-4 R, a torque bandwidth sqrt(R / rho) / (2 pi) = 11 Hz: far above the 0.6 Hz swing
        mode, below the band where the gyro noise dominates).
    swing_rate_weight : float
        Weight on phi_dot^2 added to Q = C^T C, (m/(rad/s))^2 like the output's (assumption:
        0.03, which puts the swing pair at -0.27 +- 3.70j 1/s, damping ratio 0.07).
    """

    base: BalanceDesign = PAPER_FINAL_DESIGN
    torque_rate_weight: float = 2e-4 * PAPER_FINAL_DESIGN.R
    swing_rate_weight: float = 0.03

    def __post_init__(self) -> None:
        for name in ("torque_rate_weight", "swing_rate_weight"):
            value = getattr(self, name)
            if not (value >= 0.0) or not np.isfinite(value):
                raise ValueError(f"RobustDesign.{name} must be >= 0, got {value!r}")

    def state_weight(self, robot: RobotParameters) -> np.ndarray:
        """Q of the continuous cost: the base output's C^T C plus the swing-rate weight on phi_dot."""
        Q = state_weight(robot, self.base.output).copy()
        Q[3, 3] += self.swing_rate_weight
        return Q

    def gain(self, params: RobotParameters, dt_s: float) -> np.ndarray:
        """Gain (5,) of c_k = -K [x_k, a_k] for the robot with the base design's foot mass."""
        robot = self.base.plant(params)
        A, B = linearize(robot)
        Phi, Gamma = zero_order_hold(A, B, dt_s)
        Q = self.state_weight(robot) * dt_s
        return delayed_lqr_gain(Phi, Gamma, Q, self.base.R * dt_s, self.torque_rate_weight / dt_s)


@dataclass(frozen=True)
class LQGDesign:
    """The ``lqg`` controller's design: the final design's weights, noise from the sensors.

    Attributes
    ----------
    base : BalanceDesign
        Output, R, foot mass, torque limit of the LQR part (default: the paper's final design).
    noise : MeasurementNoise
        Sensor noise the Kalman filter is designed for.
    use_inner_gyro : bool
        Whether the filter uses the inner gyro (default: no). The backlash-corrected encoder
        measures phi to a few counts; against it, the inner gyro's gain error (2 % per unit)
        is a state-proportional inconsistency, not white noise, and a linear filter that trusts
        the gyro turns it into feedback that destabilizes the barely damped swing mode (measured:
        docs/closed_loop.md). Without it phi_dot comes from the encoder through the model.
    """

    base: BalanceDesign = PAPER_FINAL_DESIGN
    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    use_inner_gyro: bool = False

    @property
    def rows(self) -> tuple[int, ...]:
        """The :data:`LQG_MEASUREMENTS` entries the filter uses."""
        return (0, 1, 2) if self.use_inner_gyro else (0, 2)

    def matrices(self, params: RobotParameters, dt_s: float):
        """(Phi, Gamma, K, L): discrete model, LQR gain (5,) and steady-state Kalman gain."""
        robot = self.base.plant(params)
        A, B = linearize(robot)
        Phi, Gamma = zero_order_hold(A, B, dt_s)
        Q = state_weight(robot, self.base.output) * dt_s
        K = delayed_lqr_gain(Phi, Gamma, Q, self.base.R * dt_s)
        # Generalized-force disturbances on theta and on phi: inputs M^-1 e_i into the rates.
        minv = np.linalg.inv(linearized_mass_matrix(robot))
        Bw = np.zeros((4, 2))
        Bw[[1, 3], :] = minv
        _, Gw = zero_order_hold(A, Bw, dt_s)
        nz = self.noise
        H = lqg_measurement_matrix(self.rows)
        n_xi = H.shape[1]
        W = np.zeros((n_xi, n_xi))
        # White torque of density q held over a tick has variance q / dt: W = Gw (q / dt) Gw^T.
        W[:4, :4] = (nz.torque_disturbance_density_nm2_s / dt_s) * (Gw @ Gw.T)
        W[4, 4] = nz.gyro_bias_walk_rad_s_rts[0] ** 2 * dt_s
        if n_xi > 5:
            W[5, 5] = nz.gyro_bias_walk_rad_s_rts[1] ** 2 * dt_s
        F = np.eye(n_xi)
        F[:4, :4] = Phi
        variances = np.array([nz.gyro_std_rad_s[0] ** 2, nz.gyro_std_rad_s[1] ** 2, nz.encoder_std_rad**2])
        V = np.diag(variances[list(self.rows)])
        L, _ = steady_state_kalman_gain(F, H, W, V)
        return Phi, Gamma, K, L


def relaxed_gain(design: BalanceDesign, params: RobotParameters,
                 factor: float = RELAXED_THETA_DOT_FACTOR) -> np.ndarray:
    """The design's LQR gain with the theta_dot entry multiplied by ``factor`` (Section 6)."""
    K = design.gain(params).copy()
    K[1] *= factor
    return K


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller: ``make(params, dt_s, noise) -> Controller`` and a summary."""

    name: str
    make: Callable[[RobotParameters, float, MeasurementNoise], Controller]
    summary: str
    design: BalanceDesign


THETA_DESIGN = replace(DEFAULT_DESIGN, foot_mass_kg=PAPER_FINAL_DESIGN.foot_mass_kg)
"""The paper's first design (theta output, R = 0.03) for the robot with the added foot mass."""


@functools.lru_cache(maxsize=64)
def _gain(design: BalanceDesign, params: RobotParameters) -> np.ndarray:
    """A design's LQR gain, computed once per (design, robot) in a process (trials reuse it)."""
    K = design.gain(params)
    K.flags.writeable = False
    return K


@functools.lru_cache(maxsize=64)
def _robust_gain(design: RobustDesign, params: RobotParameters, dt_s: float) -> np.ndarray:
    K = design.gain(params, dt_s)
    K.flags.writeable = False
    return K


@functools.lru_cache(maxsize=64)
def _lqg_matrices(design: LQGDesign, params: RobotParameters, dt_s: float) -> tuple:
    matrices = design.matrices(params, dt_s)
    for m in matrices:
        m.flags.writeable = False
    return matrices


def _lqg(params: RobotParameters, dt_s: float, noise: MeasurementNoise) -> Controller:
    design = LQGDesign(noise=noise)
    Phi, Gamma, K, L = _lqg_matrices(design, params, dt_s)
    return LQGController("lqg", Phi, Gamma, L, K, design.base.saturation_nm, noise.half_backlash_rad,
                         design.rows)


_REGISTRY: dict[str, ControllerSpec] = {
    spec.name: spec
    for spec in (
        ControllerSpec(
            "standby", lambda p, dt, nz: Standby(),
            "no torque: the passive robot (Section 6 balance standby)", PAPER_FINAL_DESIGN,
        ),
        ControllerSpec(
            "lqr",
            lambda p, dt, nz: StateFeedback("lqr", _gain(PAPER_FINAL_DESIGN, p), PAPER_FINAL_DESIGN.saturation_nm),
            "paper's final LQR (com output, R = 0.3, dm2 = 0.2 kg), as run on the robot",
            PAPER_FINAL_DESIGN,
        ),
        ControllerSpec(
            "lqr-relaxed",
            lambda p, dt, nz: StateFeedback(
                "lqr-relaxed", _gain(PAPER_FINAL_DESIGN, p) * np.array([1.0, RELAXED_THETA_DOT_FACTOR, 1.0, 1.0]),
                PAPER_FINAL_DESIGN.saturation_nm),
            f"the final LQR with the theta_dot gain x {RELAXED_THETA_DOT_FACTOR} (Section 6)",
            PAPER_FINAL_DESIGN,
        ),
        ControllerSpec(
            "lqr-theta",
            lambda p, dt, nz: StateFeedback("lqr-theta", _gain(THETA_DESIGN, p), THETA_DESIGN.saturation_nm),
            "paper's first LQR (theta output, R = 0.03) for the robot with dm2 = 0.2 kg",
            THETA_DESIGN,
        ),
        ControllerSpec(
            "lqg", _lqg,
            "steady-state Kalman filter (outer gyro + corrected hip encoder) + delay-aware LQR",
            PAPER_FINAL_DESIGN,
        ),
        ControllerSpec(
            "robust",
            lambda p, dt, nz: DelayedFeedback("robust", _robust_gain(RobustDesign(), p, dt),
                                              PAPER_FINAL_DESIGN.saturation_nm),
            "delay-aware discrete LQR, torque-rate and swing-damping weights (final design's output, R)",
            PAPER_FINAL_DESIGN,
        ),
    )
}


def available() -> dict[str, str]:
    """Registered controller names and summaries, in registration order."""
    return {name: spec.summary for name, spec in _REGISTRY.items()}


def spec(name: str) -> ControllerSpec:
    """The registered controller ``name``; unknown names list the known ones."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; registered: {', '.join(_REGISTRY)}") from None


def create(name: str, params: RobotParameters, dt_s: float,
           noise: MeasurementNoise | None = None) -> Controller:
    """Build controller ``name`` for the nominal robot ``params`` (before the design's foot mass)."""
    return spec(name).make(params, dt_s, noise or MeasurementNoise())
