"""Batch engine: many closed-loop nonlinear balance trials at once (paper, Section 4.2).

Every trial integrates the double pendulum of Eqs. 1-2 (:mod:`ranger_est.model.dynamics`) under
the saturated LQR law

    T = clip(-K (x + delta), -T_max, T_max),

with its own gain K (so a whole sweep over R runs in one batch), its own constant measurement
offset delta (Section 4.4.3: the controller sees x + delta instead of x), its own plant (so a sweep
over the foot mass delta m2 of Section 4.5 runs in one batch too) and its own torque limit. The
law is evaluated continuously, at every stage of the integrator, as in the ODE-based simulation of
the paper; the torque is not held between steps.

Integration is classical fixed-step RK4 at ``dt_s``. The equations (:func:`ranger_est.model.dynamics.plant_accelerations`),
the RK4 step (:mod:`ranger_est.model.integrators`) and the law (:mod:`ranger_est.control.laws`)
are the package's single sources, inlined here. After every step each trial is checked for a
fall (``|theta| > fall_angle_rad``, or a non-finite state) and a fallen trial stops at once. A
trial that has not fallen after ``horizon_s`` is *balanced* (:class:`BalanceCriterion`).

Two interchangeable implementations, tested equal to each other and to ``solve_ivp``:

``engine="numba"``
    Compiled with numba (:func:`ranger_est.jit.kernel`: the first call in a fresh environment
    compiles for a few seconds, later processes load the cached machine code). Trials are dealt round-robin to one
    worker per thread (``prange``); each worker advances ``_LANES`` trials side by side so the
    compiler vectorizes the RK4 stages across them, and refills a lane with the next trial as soon
    as its trial falls or reaches the horizon. Sine and cosine use a branch-free fdlibm-style
    kernel (:func:`ranger_est.model.trig.sincos`, within 1 ulp of libm) so the lane loop vectorizes.
``engine="numpy"``
    Plain numpy, vectorized over the trials still running (fallen trials are dropped from the
    arrays), with ``numpy.sin``/``numpy.cos``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from ..control.laws import saturate, state_feedback
from ..errors import ParameterError
from ..jit import PLANT_OPTIONS, inline, kernel
from ..model.dynamics import (
    generalized_forces,
    mass_matrix_terms,
    plant_accelerations,
    plant_coefficients,
    solve_mass_reciprocal,
)
from ..model.integrators import (
    rk4_increment,
    rk4_position_increment,
    rk4_stage2,
    rk4_stage3,
    rk4_stage4,
)
from ..model.parameters import RobotParameters

#: Names accepted by ``engine=``.
ENGINES = ("numba", "numpy")


@dataclass(frozen=True)
class BalanceCriterion:
    """What "balanced" means; the paper does not define it (Section 4.4.2 leaves it implicit).

    A trial is balanced when the stance-leg angle stays within ``fall_angle_rad`` of vertical for
    ``horizon_s`` seconds.

    Attributes
    ----------
    fall_angle_rad : float
        Fall threshold on |theta|, rad. Assumption: 0.5 rad (29 deg). The closed loop's basin
        along theta is a few hundredths of a radian (Section 4.4.2), so a trajectory that reaches
        0.5 rad is far outside it and never comes back; the later Ranger firmware declared a fall
        at 45 deg (hardware facts), which gives the same verdicts.
    horizon_s : float
        Observation time, s. Assumption: 30 s, about 20 periods of the slowest closed-loop
        oscillation of the default design (3.9 rad/s) and long enough for a slow drift away from
        upright under a measurement offset to show.
    """

    fall_angle_rad: float = 0.5
    horizon_s: float = 30.0

    def __post_init__(self) -> None:
        if not (0.0 < self.fall_angle_rad < np.pi) or not np.isfinite(self.fall_angle_rad):
            raise ParameterError(
                f"BalanceCriterion.fall_angle_rad must lie in (0, pi) rad, got {self.fall_angle_rad!r}"
            )
        if not (self.horizon_s > 0.0) or not np.isfinite(self.horizon_s):
            raise ParameterError(f"BalanceCriterion.horizon_s must be positive, got {self.horizon_s!r}")

    def n_steps(self, dt_s: float) -> int:
        """Number of integration steps of ``dt_s`` that cover the horizon (at least one)."""
        if not (dt_s > 0.0) or not np.isfinite(dt_s):
            raise ParameterError(f"dt_s must be a positive time step in seconds, got {dt_s!r}")
        return max(1, int(round(self.horizon_s / dt_s)))


@dataclass(frozen=True)
class BatchResult:
    """Outcome of a batch of trials; every array has one entry per trial, shape ``(n,)``.

    Attributes
    ----------
    fall_time_s : (n,) float array
        Time at the end of the step in which |theta| first exceeded the fall angle, s (0 for a
        trial that starts beyond it); NaN for a trial that balanced.
    final_state : (n, 4) float array
        State [theta, theta_dot, phi, phi_dot] at the end of the horizon, or right after the fall.
    peak_torque_nm : (n,) float array
        Largest |commanded| (unsaturated) torque over the samples t = 0, dt, ... up to the end, N m.
    saturation_nm : (n,) float array
        Each trial's torque limit, N m.
    """

    fall_time_s: np.ndarray
    final_state: np.ndarray
    peak_torque_nm: np.ndarray
    saturation_nm: np.ndarray

    @property
    def balanced(self) -> np.ndarray:
        """(n,) bool: the trial did not fall within the horizon."""
        return np.isnan(self.fall_time_s)

    @property
    def saturated(self) -> np.ndarray:
        """(n,) bool: the commanded torque exceeded the limit at some sample."""
        return self.peak_torque_nm > self.saturation_nm


#: The default balance criterion (|theta| < 0.5 rad for 30 s).
DEFAULT_CRITERION = BalanceCriterion()
# ---------------------------------------------------------------------------------------------
# numba kernels
# ---------------------------------------------------------------------------------------------

#: Trials advanced side by side per worker (a multiple of the SIMD width, so no scalar tail).
_LANES = 16
# Layout of the per-lane parameter block P (rows) and state block S (rows) of a worker.
_P_ROWS = 15  # 5 plant coefficients, 4 gains, 4 offsets, saturation, alive flag
_S_ROWS = 5  # theta, theta_dot, phi, phi_dot, commanded torque at the start of the step


@inline
def _closed_loop_accel(th, thd, ph, phd, c0, m22, lb, ga, gb, k0, k1, k2, k3, o0, o1, o2, o3, sat):
    """Commanded torque and (theta_ddot, phi_ddot) under the saturated LQR law.

    ``k*`` are the gains and ``o*`` the measurement offsets.
    """
    u = state_feedback(k0, k1, k2, k3, th + o0, thd + o1, ph + o2, phd + o3)
    theta_ddot, phi_ddot = plant_accelerations(th, thd, ph, phd, saturate(u, sat), 0.0,
                                               c0, m22, lb, ga, gb)
    return u, theta_ddot, phi_ddot


@kernel(**PLANT_OPTIONS)
def _rk4_lanes(S, P, dt):
    """One RK4 step of every lane whose alive flag P[14] is set; S[4] gets the step-start torque.

    The parameters are read into scalars first: with the loop body free of array reads between
    stages, LLVM vectorizes it across lanes.
    """
    h = 0.5 * dt
    for l in range(_LANES):
        c0, m22, lb, ga, gb = P[0, l], P[1, l], P[2, l], P[3, l], P[4, l]
        k0, k1, k2, k3 = P[5, l], P[6, l], P[7, l], P[8, l]
        o0, o1, o2, o3 = P[9, l], P[10, l], P[11, l], P[12, l]
        sat = P[13, l]
        a, ad, b, bd = S[0, l], S[1, l], S[2, l], S[3, l]
        u, a1, b1 = _closed_loop_accel(
            a, ad, b, bd, c0, m22, lb, ga, gb, k0, k1, k2, k3, o0, o1, o2, o3, sat
        )
        a_2, ad_2 = rk4_stage2(a, ad, h, a1)
        b_2, bd_2 = rk4_stage2(b, bd, h, b1)
        _, a2, b2 = _closed_loop_accel(
            a_2, ad_2, b_2, bd_2, c0, m22, lb, ga, gb, k0, k1, k2, k3, o0, o1, o2, o3, sat,
        )
        a_3, ad_3 = rk4_stage3(a, ad, h, a1, a2)
        b_3, bd_3 = rk4_stage3(b, bd, h, b1, b2)
        _, a3, b3 = _closed_loop_accel(
            a_3, ad_3, b_3, bd_3, c0, m22, lb, ga, gb, k0, k1, k2, k3, o0, o1, o2, o3, sat,
        )
        a_4, ad_4 = rk4_stage4(a, ad, dt, h, a2, a3)
        b_4, bd_4 = rk4_stage4(b, bd, dt, h, b2, b3)
        _, a4, b4 = _closed_loop_accel(
            a_4, ad_4, b_4, bd_4, c0, m22, lb, ga, gb, k0, k1, k2, k3, o0, o1, o2, o3, sat,
        )
        live = P[14, l] > 0.0
        S[0, l] = rk4_position_increment(a, ad, dt, a1, a2, a3, True) if live else a
        S[2, l] = rk4_position_increment(b, bd, dt, b1, b2, b3, True) if live else b
        S[1, l] = rk4_increment(ad, dt, a1, a2, a3, a4, True) if live else ad
        S[3, l] = rk4_increment(bd, dt, b1, b2, b3, b4, True) if live else bd
        S[4, l] = u


@kernel(**PLANT_OPTIONS)
def _load_lane(S, P, l, i, x0, coeffs, gains, offsets, saturation):
    for q in range(4):
        S[q, l] = x0[i, q]
        P[5 + q, l] = gains[i, q]
        P[9 + q, l] = offsets[i, q]
    for q in range(5):
        P[q, l] = coeffs[i, q]
    P[13, l] = saturation[i]
    P[14, l] = 1.0


@kernel(**PLANT_OPTIONS)
def _commanded_torque(x, P, l):
    return state_feedback(P[5, l], P[6, l], P[7, l], P[8, l], x[0] + P[9, l], x[1] + P[10, l],
                          x[2] + P[11, l], x[3] + P[12, l])


@kernel(**PLANT_OPTIONS)
def _worker(w, n_workers, x0, coeffs, gains, offsets, saturation, dt, n_steps, fall_angle,
            final, fall_step, peak):
    """Run trials w, w + n_workers, ... through ``_LANES`` refillable lanes."""
    n = x0.shape[0]
    S = np.zeros((_S_ROWS, _LANES))
    P = np.zeros((_P_ROWS, _LANES))
    P[0, :] = 1.0  # harmless finite plant in idle lanes
    P[1, :] = 0.5
    trial = np.full(_LANES, -1, dtype=np.int64)
    step = np.zeros(_LANES, dtype=np.int64)
    next_trial = w
    n_live = 0
    for l in range(_LANES):
        if next_trial < n:
            _load_lane(S, P, l, next_trial, x0, coeffs, gains, offsets, saturation)
            trial[l] = next_trial
            next_trial += n_workers
            n_live += 1
    while n_live > 0:
        _rk4_lanes(S, P, dt)
        for l in range(_LANES):
            i = trial[l]
            if i < 0:
                continue
            u = abs(S[4, l])
            if u > peak[i]:
                peak[i] = u
            step[l] += 1
            fell = not (abs(S[0, l]) <= fall_angle)
            if fell or step[l] >= n_steps:
                for q in range(4):
                    final[i, q] = S[q, l]
                if fell:
                    fall_step[i] = step[l]
                else:
                    u_end = abs(_commanded_torque(final[i], P, l))
                    if u_end > peak[i]:
                        peak[i] = u_end
                step[l] = 0
                if next_trial < n:
                    _load_lane(S, P, l, next_trial, x0, coeffs, gains, offsets, saturation)
                    trial[l] = next_trial
                    next_trial += n_workers
                else:
                    trial[l] = -1
                    P[14, l] = 0.0
                    n_live -= 1


@kernel(parallel=True, **PLANT_OPTIONS)
def _run_numba(x0, coeffs, gains, offsets, saturation, dt, n_steps, fall_angle, n_workers):
    n = x0.shape[0]
    final = np.empty((n, 4))
    fall_step = np.full(n, -1, dtype=np.int64)
    peak = np.zeros(n)
    for w in numba.prange(n_workers):
        # int64(w): a prange index may be unsigned, and unsigned + signed is float64 in numba.
        _worker(np.int64(w), n_workers, x0, coeffs, gains, offsets, saturation, dt, n_steps, fall_angle,
                final, fall_step, peak)
    return final, fall_step, peak


# ---------------------------------------------------------------------------------------------
# numpy path
# ---------------------------------------------------------------------------------------------


def _closed_loop_accel_numpy(x, coeffs, gains, offsets, saturation):
    """Vectorized twin of :func:`_closed_loop_accel`: x (m, 4) -> u, theta_ddot, phi_ddot (m,),
    the same equations with ``numpy.sin``/``numpy.cos``."""
    th, thd, ph, phd = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
    y = x + offsets
    u = state_feedback.py_func(*gains.T, *y.T)
    s_ph, c_ph = np.sin(ph), np.cos(ph)
    s_th = np.sin(th)
    s_thph = s_th * c_ph + np.cos(th) * s_ph
    c0, m22, lb, ga, gb = coeffs.T
    m11, m12 = mass_matrix_terms.py_func(c_ph, c0, m22, lb)
    r1, r2 = generalized_forces.py_func(s_th, s_ph, s_thph, thd, phd,
                                        np.clip(u, -saturation, saturation), 0.0, lb, ga, gb, False)
    return (u, *solve_mass_reciprocal.py_func(m11, m12, m22, r1, r2))


def _run_numpy(x0, coeffs, gains, offsets, saturation, dt, n_steps, fall_angle):
    n = x0.shape[0]
    final = np.empty((n, 4))
    fall_step = np.full(n, -1, dtype=np.int64)
    peak = np.zeros(n)
    idx = np.arange(n)
    x = x0.copy()
    c, k, o, s = coeffs, gains, offsets, saturation
    h = 0.5 * dt

    def accel(y):
        return _closed_loop_accel_numpy(y, c, k, o, s)

    stage2, stage3, stage4 = rk4_stage2.py_func, rk4_stage3.py_func, rk4_stage4.py_func
    position, rate = rk4_position_increment.py_func, rk4_increment.py_func
    for step in range(1, n_steps + 1):
        u, a1, b1 = accel(x)
        np.maximum(peak[idx], np.abs(u), out=u)
        peak[idx] = u
        th, thd, ph, phd = x.T
        _, a2, b2 = accel(np.stack([*stage2(th, thd, h, a1), *stage2(ph, phd, h, b1)], 1))
        _, a3, b3 = accel(np.stack([*stage3(th, thd, h, a1, a2), *stage3(ph, phd, h, b1, b2)], 1))
        _, a4, b4 = accel(np.stack([*stage4(th, thd, dt, h, a2, a3), *stage4(ph, phd, dt, h, b2, b3)], 1))
        x = np.stack(
            [
                position(th, thd, dt, a1, a2, a3, True),
                rate(thd, dt, a1, a2, a3, a4, True),
                position(ph, phd, dt, b1, b2, b3, True),
                rate(phd, dt, b1, b2, b3, b4, True),
            ],
            1,
        )
        fell = ~(np.abs(x[:, 0]) <= fall_angle)
        if fell.any():
            final[idx[fell]] = x[fell]
            fall_step[idx[fell]] = step
            keep = ~fell
            idx, x, c, k, o, s = idx[keep], x[keep], c[keep], k[keep], o[keep], s[keep]
            if idx.size == 0:
                break
    if idx.size:
        final[idx] = x
        u_end, _, _ = accel(x)
        peak[idx] = np.maximum(peak[idx], np.abs(u_end))
    return final, fall_step, peak


# ---------------------------------------------------------------------------------------------
# public entry point
# ---------------------------------------------------------------------------------------------


def _per_trial(name: str, value, n: int, width: int | None) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    shape = (n,) if width is None else (n, width)
    try:
        arr = np.broadcast_to(arr, shape)
    except ValueError:
        raise ValueError(f"{name} has shape {arr.shape}; expected {shape} or broadcastable to it") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains non-finite values")
    # A fresh writable C-ordered copy: one array type, so numba compiles one signature only.
    return np.array(arr, dtype=np.float64, order="C")


def simulate_batch(
    x0: np.ndarray,
    gains: np.ndarray,
    *,
    plants: RobotParameters | Sequence[RobotParameters] | None = None,
    offsets: np.ndarray | None = None,
    saturation_nm: float | np.ndarray = 5.0,
    dt_s: float = 1e-3,
    criterion: BalanceCriterion = DEFAULT_CRITERION,
    engine: str = "numba",
) -> BatchResult:
    """Simulate ``n`` closed-loop nonlinear balance trials (fixed-step RK4, early exit on a fall).

    Parameters
    ----------
    x0 : (n, 4) array
        Initial states [theta, theta_dot, phi, phi_dot], rad and rad/s (model convention).
    gains : (n, 4) or (4,) array
        LQR gains K of the law T = -K (x + delta), N m/rad and N m s/rad.
    plants : RobotParameters or sequence of n of them, optional
        The robot of each trial (default: Table 1). Pass ``design.plant(params)`` for a design
        with added foot mass.
    offsets : (n, 4) or (4,) array, optional
        Constant measurement offsets delta added to the state the controller sees (default 0).
    saturation_nm : float or (n,) array
        Hip torque limit, N m (default: Section 4.2's 5 N m).
    dt_s : float
        RK4 step, s (default 1 ms).
    criterion : BalanceCriterion
        Fall angle and horizon.
    engine : {"numba", "numpy"}
        Implementation; both give the same numbers (see the module docstring).

    Returns
    -------
    BatchResult
    """
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
    x0 = np.asarray(x0, dtype=float)
    if x0.ndim != 2 or x0.shape[1] != 4:
        raise ValueError(f"x0 must have shape (n, 4) [theta, theta_dot, phi, phi_dot], got {x0.shape}")
    n = x0.shape[0]
    x0 = _per_trial("x0", x0, n, 4)
    gains = _per_trial("gains", gains, n, 4)
    offsets = _per_trial("offsets", 0.0 if offsets is None else offsets, n, 4)
    saturation = _per_trial("saturation_nm", saturation_nm, n, None)
    if np.any(saturation <= 0.0):
        raise ValueError("saturation_nm must be positive")
    if plants is None or isinstance(plants, RobotParameters):
        coeffs = np.broadcast_to(plant_coefficients(plants or RobotParameters()), (n, 5))
    else:
        if len(plants) != n:
            raise ValueError(f"plants has {len(plants)} entries for {n} trials")
        coeffs = np.array([plant_coefficients(p) for p in plants]).reshape(n, 5)
    coeffs = np.array(coeffs, dtype=np.float64, order="C")
    n_steps = criterion.n_steps(dt_s)
    if n == 0:
        empty = np.empty(0)
        return BatchResult(empty, np.empty((0, 4)), empty, saturation)
    if engine == "numba":
        n_workers = max(1, min(numba.get_num_threads(), -(-n // _LANES)))
        final, fall_step, peak = _run_numba(
            x0, coeffs, gains, offsets, saturation, float(dt_s), int(n_steps),
            float(criterion.fall_angle_rad), int(n_workers),
        )
    else:
        final, fall_step, peak = _run_numpy(
            x0, coeffs, gains, offsets, saturation, float(dt_s), n_steps,
            float(criterion.fall_angle_rad),
        )
    # A trial that starts beyond the fall angle fell at t = 0 (the kernels test after each step).
    fallen = ~(np.abs(x0[:, 0]) <= criterion.fall_angle_rad)
    if fallen.any():
        fall_step[fallen] = 0
        final[fallen] = x0[fallen]
        peak[fallen] = np.abs(np.einsum("ij,ij->i", gains[fallen], x0[fallen] + offsets[fallen]))
    fall_time = np.where(fall_step >= 0, fall_step * float(dt_s), np.nan)
    return BatchResult(fall_time, final, peak, saturation)
