"""Truth for the ``balance`` scenario (estimation only): the robot balancing under disturbances.

The nonlinear double pendulum of Eqs. 1-2 stands on its outer legs (outer foot pinned, inner legs
swinging) and is kept upright by the LQR acting on the *true* state: no sensor or estimator is in
the loop. The controller is sampled like the robot's: the torque T_k = clip(-K x_k, +-T_max) is
computed from the state at tick k and held for the tick (zero-order hold). Two disturbances act:

* a band-limited random torque tau(t) on the outer legs about the foot contact (ground and ankle
  compliance, a tug on the leash): an Ornstein-Uhlenbeck process, i.e. white noise through a
  first-order low-pass, stationary from t = 0;
* occasional pushes: a horizontal force F(t) at the hip, +x positive, a half-sine pulse, at
  Poisson-distributed times, each with a random sign and a magnitude between half and all of
  ``push_impulse_ns``.

Both enter Eq. 1 as the generalized force on theta, Q = tau - F l cos(theta) (the virtual work of
F is F d(x_hip) with x_hip = -l sin(theta)); they are held over each tick like the torque. The
state is integrated by RK4 at ``dt_s`` (the equations, RK4 step and law of :mod:`ranger_est.model`
and :mod:`ranger_est.control.laws`, compiled once and cached).

Which design: the paper's final design (:data:`PAPER_FINAL_DESIGN`: delta m2 = 0.2 kg at the swing
foot, centre-of-mass output, R = 0.3) is the controller Section 5 implemented on the robot, so it
is the default: the motion is what a balance estimator on the real robot would have had to track.
Its plant is ``design.plant(params)`` (the robot *with* the foot mass), and the truth records
(foot load) are computed for that plant. Pass ``design=DEFAULT_DESIGN`` for the unmodified robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from ..control.laws import saturate, state_feedback
from ..control.lqr import PAPER_FINAL_DESIGN, BalanceDesign
from ..errors import ParameterError
from ..jit import PLANT_OPTIONS, kernel
from ..model.dynamics import plant_accelerations, plant_coefficients
from ..model.integrators import (
    rk4_increment,
    rk4_position_increment,
    rk4_stage2,
    rk4_stage3,
    rk4_stage4,
)
from ..model.parameters import TABLE1_ROBOT, RobotParameters
from ..model.truth_record import balance_truth
from .batch import DEFAULT_CRITERION


@dataclass(frozen=True)
class BalanceDisturbance:
    """Disturbances of the balance scenario; the defaults are assumptions sized to the basin.

    The closed loop is fragile: the final design's basin along theta is theta* = 0.040 rad at
    5 N m (docs/control.md), and its slow oscillatory pair (-0.023 +- 3.71j 1/s) is a resonance of
    quality factor 3.71 / (2 x 0.023) = 80 near 0.6 Hz, which a random torque excites. The
    defaults give, over twenty seeded ten-minute runs, a peak |theta| of 0.025 rad, theta and phi
    standard deviations of 0.006 and 0.07 rad, and a peak hip torque of 1.1 N m: the loop never
    saturates, and 0.1 N m with 0.1 N s pushes (3x and 2x) still did not make it fall.

    Attributes
    ----------
    torque_std_nm : float
        Standard deviation of the random torque on the outer legs about the foot, N m
        (assumption: 0.03).
    torque_bandwidth_hz : float
        Corner frequency of its first-order low-pass, Hz (assumption: 1, above the closed loop's
        0.6 Hz oscillation so that it is excited).
    push_rate_hz : float
        Mean number of pushes per second (assumption: 0.05, one push every 20 s on average).
    push_impulse_ns : float
        Largest push impulse at the hip, N s (assumption: 0.05; an impulse J changes theta_dot by
        about -0.24 J rad/s per N s).
    push_duration_s : float
        Duration of a push's half-sine force pulse, s (assumption: 0.1).
    """

    torque_std_nm: float = 0.03
    torque_bandwidth_hz: float = 1.0
    push_rate_hz: float = 0.05
    push_impulse_ns: float = 0.05
    push_duration_s: float = 0.1

    def __post_init__(self) -> None:
        for name in ("torque_std_nm", "push_rate_hz", "push_impulse_ns"):
            value = getattr(self, name)
            if not (value >= 0.0) or not np.isfinite(value):
                raise ParameterError(f"BalanceDisturbance.{name} must be a finite number >= 0, got {value!r}")
        for name in ("torque_bandwidth_hz", "push_duration_s"):
            value = getattr(self, name)
            if not (value > 0.0) or not np.isfinite(value):
                raise ParameterError(f"BalanceDisturbance.{name} must be a positive number, got {value!r}")


#: The default disturbances.
DEFAULT_DISTURBANCE = BalanceDisturbance()
#: No disturbance at all (the robot stays at rest).
QUIET = BalanceDisturbance(torque_std_nm=0.0, push_rate_hz=0.0)


@dataclass(frozen=True)
class BalanceTrajectory:
    """The simulated balance motion, one row per tick, time-major.

    Attributes
    ----------
    t_s : (n,) array, s
    state : (n, 4) array
        [theta, theta_dot, phi, phi_dot] at each tick, rad and rad/s.
    state_dot : (n, 4) array
        Its derivative at the tick, with the tick's torque and disturbance.
    hip_torque_nm : (n,) array
        Applied (saturated) hip torque held over the tick, N m.
    disturbance_torque_nm : (n,) array
        Random torque tau on the outer legs, N m.
    push_force_n : (n,) array
        Horizontal push force at the hip, N (+x).
    generalized_force_nm : (n,) array
        Q = tau - F l cos(theta) on theta, N m.
    """

    t_s: np.ndarray
    state: np.ndarray
    state_dot: np.ndarray
    hip_torque_nm: np.ndarray
    disturbance_torque_nm: np.ndarray
    push_force_n: np.ndarray
    generalized_force_nm: np.ndarray


def disturbance_signals(
    n_ticks: int, dt_s: float, rng: np.random.Generator, disturbance: BalanceDisturbance
) -> tuple[np.ndarray, np.ndarray]:
    """Random torque tau_k (N m) and push force F_k (N) at the ticks t_k = k dt, shape (n,) each.

    tau is the exact discretization of an Ornstein-Uhlenbeck process with standard deviation
    ``torque_std_nm`` and corner ``torque_bandwidth_hz``, drawn from its stationary law at t = 0.
    """
    d = disturbance
    a = np.exp(-2.0 * np.pi * d.torque_bandwidth_hz * dt_s)
    w = rng.standard_normal(n_ticks)
    tau = np.empty(n_ticks)
    if n_ticks:
        tau[0] = d.torque_std_nm * w[0]
        # tau_k = a tau_{k-1} + sigma sqrt(1 - a^2) w_k keeps the variance at sigma^2.
        drive = d.torque_std_nm * np.sqrt(1.0 - a * a) * w[1:]
        tau[1:], _ = scipy.signal.lfilter([1.0], [1.0, -a], drive, zi=[a * tau[0]])
    starts, impulses = push_events(n_ticks * dt_s, rng, d)
    return tau, push_force(np.arange(n_ticks) * dt_s, starts, impulses, d.push_duration_s)


def push_events(
    seconds: float, rng: np.random.Generator, disturbance: BalanceDisturbance
) -> tuple[np.ndarray, np.ndarray]:
    """Push start times (s, sorted) and signed impulses (N s) over ``seconds``.

    A Poisson number of pushes (mean ``push_rate_hz * seconds``) at uniform times, each with a
    random sign and a magnitude uniform in [1/2, 1] x ``push_impulse_ns``.
    """
    d = disturbance
    n_push = rng.poisson(d.push_rate_hz * seconds)
    starts = np.sort(rng.uniform(0.0, seconds, n_push))
    impulses = rng.choice([-1.0, 1.0], n_push) * rng.uniform(0.5, 1.0, n_push) * d.push_impulse_ns
    return starts, impulses


def push_force(
    t_s: np.ndarray, starts: np.ndarray, impulses: np.ndarray, duration_s: float
) -> np.ndarray:
    """Horizontal hip force (N, +x) of half-sine pulses F(t) = pi J / (2 tau) sin(pi (t - t0) / tau)
    on [t0, t0 + tau], whose integral is the impulse J; overlapping pushes add."""
    t_s = np.asarray(t_s, dtype=float)
    force = np.zeros(t_s.size)
    first = np.searchsorted(t_s, starts, side="left")
    last = np.searchsorted(t_s, starts + duration_s, side="right")
    for t0, J, k0, k1 in zip(starts, impulses, first, last, strict=True):
        phase = np.pi * (t_s[k0:k1] - t0) / duration_s
        force[k0:k1] += np.pi * J / (2.0 * duration_s) * np.sin(phase)
    return force


@kernel(**PLANT_OPTIONS)
def _balance_kernel(x0, coeffs, gain, saturation, leg_length, tau, force, dt):
    n = tau.size
    state = np.empty((n, 4))
    state_dot = np.empty((n, 4))
    torque = np.empty(n)
    q_force = np.empty(n)
    c0, m22, lb, ga, gb = coeffs[0], coeffs[1], coeffs[2], coeffs[3], coeffs[4]
    a, ad, b, bd = x0[0], x0[1], x0[2], x0[3]
    h = 0.5 * dt
    for k in range(n):
        u = saturate(state_feedback(gain[0], gain[1], gain[2], gain[3], a, ad, b, bd), saturation)
        state[k, 0], state[k, 1], state[k, 2], state[k, 3] = a, ad, b, bd
        torque[k] = u
        # Generalized force on theta, held over the tick but evaluated at each stage's theta.
        q_force[k] = tau[k] - force[k] * leg_length * np.cos(a)
        a1, b1 = plant_accelerations(a, ad, b, bd, u, q_force[k], c0, m22, lb, ga, gb)
        state_dot[k, 0], state_dot[k, 1], state_dot[k, 2], state_dot[k, 3] = ad, a1, bd, b1
        a_2, ad_2 = rk4_stage2(a, ad, h, a1)
        b_2, bd_2 = rk4_stage2(b, bd, h, b1)
        q2 = tau[k] - force[k] * leg_length * np.cos(a_2)
        a2, b2 = plant_accelerations(a_2, ad_2, b_2, bd_2, u, q2, c0, m22, lb, ga, gb)
        a_3, ad_3 = rk4_stage3(a, ad, h, a1, a2)
        b_3, bd_3 = rk4_stage3(b, bd, h, b1, b2)
        q3 = tau[k] - force[k] * leg_length * np.cos(a_3)
        a3, b3 = plant_accelerations(a_3, ad_3, b_3, bd_3, u, q3, c0, m22, lb, ga, gb)
        a_4, ad_4 = rk4_stage4(a, ad, dt, h, a2, a3)
        b_4, bd_4 = rk4_stage4(b, bd, dt, h, b2, b3)
        q4 = tau[k] - force[k] * leg_length * np.cos(a_4)
        a4, b4 = plant_accelerations(a_4, ad_4, b_4, bd_4, u, q4, c0, m22, lb, ga, gb)
        a, ad, b, bd = (
            rk4_position_increment(a, ad, dt, a1, a2, a3, False),
            rk4_increment(ad, dt, a1, a2, a3, a4, False),
            rk4_position_increment(b, bd, dt, b1, b2, b3, False),
            rk4_increment(bd, dt, b1, b2, b3, b4, False),
        )
    return state, state_dot, torque, q_force


def simulate_balance(
    seconds: float,
    rng: np.random.Generator,
    *,
    dt_s: float = 0.001,
    design: BalanceDesign = PAPER_FINAL_DESIGN,
    params: RobotParameters = TABLE1_ROBOT,
    disturbance: BalanceDisturbance = DEFAULT_DISTURBANCE,
    x0=None,
) -> BalanceTrajectory:
    """Simulate the disturbed, truth-fed balance loop for ``seconds`` (see the module docstring).

    Parameters
    ----------
    seconds : float
        Duration, s; the trajectory has ``round(seconds / dt_s)`` ticks.
    rng : numpy.random.Generator
        Source of the disturbances (same seed, same bytes).
    dt_s : float
        Tick (controller sample and RK4 step), s; default 1 ms, the paper-era loop.
    design : BalanceDesign
        Controller and foot mass (default: the paper's final design).
    params : RobotParameters
        Robot before the design's foot mass is added (default: Table 1).
    disturbance : BalanceDisturbance
    x0 : (4,) array-like, optional
        Initial state (default: at rest upright).

    Raises
    ------
    ValueError
        If the robot falls (|theta| beyond the default fall angle, 0.5 rad).
    """
    if not (seconds > 0.0) or not np.isfinite(seconds):
        raise ValueError(f"seconds must be a positive duration, got {seconds!r}")
    if not (dt_s > 0.0) or not np.isfinite(dt_s):
        raise ValueError(f"dt_s must be a positive time step in seconds, got {dt_s!r}")
    n = max(1, int(round(seconds / dt_s)))
    x_init = np.zeros(4) if x0 is None else np.asarray(x0, dtype=float)
    if x_init.shape != (4,) or not np.all(np.isfinite(x_init)):
        raise ValueError(f"x0 must be 4 finite numbers [theta, theta_dot, phi, phi_dot], got {x0!r}")
    robot = design.plant(params)
    tau, force = disturbance_signals(n, dt_s, rng, disturbance)
    state, state_dot, torque, q = _balance_kernel(
        x_init, plant_coefficients(robot), np.array(design.gain(params), dtype=np.float64),
        float(design.saturation_nm), float(robot.l), tau, force, float(dt_s),
    )
    fallen = np.flatnonzero(~(np.abs(state[:, 0]) <= DEFAULT_CRITERION.fall_angle_rad))
    if fallen.size:
        raise ValueError(
            f"the robot fell at t = {fallen[0] * dt_s:.3f} s (|theta| > "
            f"{DEFAULT_CRITERION.fall_angle_rad} rad): the disturbance is too large for this design"
        )
    return BalanceTrajectory(np.arange(n) * dt_s, state, state_dot, torque, tau, force, q)


def generate_balance_truth(
    seconds: float,
    rng: np.random.Generator,
    *,
    dt_s: float = 0.001,
    design: BalanceDesign = PAPER_FINAL_DESIGN,
    params: RobotParameters = TABLE1_ROBOT,
    disturbance: BalanceDisturbance = DEFAULT_DISTURBANCE,
) -> np.ndarray:
    """Truth records (:data:`ranger_est.records.TRUTH_DTYPE`) of the ``balance`` scenario.

    The robot balances on its outer legs (``stance`` = 0, outer contact set, inner legs in the
    air) under the LQR on the true state and the disturbances of :class:`BalanceDisturbance`;
    see :func:`simulate_balance` for the parameters. Loads are those of ``design.plant(params)``.

    Returns
    -------
    numpy structured array, shape ``(round(seconds / dt_s),)``
    """
    traj = simulate_balance(seconds, rng, dt_s=dt_s, design=design, params=params,
                            disturbance=disturbance)
    return balance_truth(design.plant(params), traj.t_s, traj.state, traj.state_dot, traj.hip_torque_nm)
