"""The ``lqg`` controller: a steady-state Kalman filter on the linearized model plus the
delay-aware discrete LQR of the final design's weights (the EKF's linear cousin).

Control knows nothing about sensors: measurement noise enters as numbers
(:class:`MeasurementNoise`), filled in by whoever builds the loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba.extending import register_jitable

from ..errors import ParameterError
from ..jit import kernel
from ..model.linear import linearize, linearized_mass_matrix
from ..model.parameters import RobotParameters
from .controllers import LAW_LQG, LQG_MEASUREMENTS, LQG_STATS, Controller, ControllerKernel
from .discrete import delayed_lqr_gain, steady_state_kalman_gain, zero_order_hold
from .lqr import PAPER_FINAL_DESIGN, BalanceDesign
from .outputs import state_weight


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
            raise ParameterError("MeasurementNoise gyro figures are pairs (outer, inner)")
        positive = (*self.gyro_std_rad_s, self.encoder_std_rad, self.torque_disturbance_density_nm2_s)
        if not all(np.isfinite(v) and v > 0.0 for v in positive):
            raise ParameterError(f"MeasurementNoise noise levels must be positive numbers, got {self!r}")
        if not (np.isfinite(self.half_backlash_rad) and self.half_backlash_rad >= 0.0):
            raise ParameterError(f"MeasurementNoise.half_backlash_rad must be >= 0, got {self.half_backlash_rad!r}")
        if not all(np.isfinite(v) and v >= 0.0 for v in self.gyro_bias_walk_rad_s_rts):
            raise ParameterError(f"MeasurementNoise bias walks must be numbers >= 0, got {self!r}")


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

    def kernel(self) -> ControllerKernel:
        """The filter's constants and state arrays as they are (a compiled run updates them)."""
        return ControllerKernel(LAW_LQG, self.gain.copy(),
                                (self.half_backlash_rad, self._rows, self._IKH, self.L, self.F, self.G,
                                 float(self.saturation_nm), self.prior, self.posterior, self.stats))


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
