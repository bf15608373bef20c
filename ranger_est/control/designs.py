"""The registry of balance controllers for the closed loop: the paper's LQR designs, an LQG
design, a robust one.

The controller classes are in :mod:`.controllers` (the interface, state feedback) and
:mod:`.lqg` (the LQG controller and its design), the robust design in :mod:`.robust`, the
discrete-time building blocks in :mod:`.discrete`; the compiled loops run them through
:mod:`.compiled`. Control knows nothing about sensors: measurement noise enters as numbers
(:class:`~.lqg.MeasurementNoise`), filled in by whoever builds the loop.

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
    backlash-corrected hip encoder; noise from :class:`~.lqg.MeasurementNoise`) plus the delay-aware
    discrete LQR of the final design's weights: the EKF's linear cousin.
``robust``
    Delay-aware discrete LQR with a torque-rate weight (frequency-shaped LQR): the model includes
    the tick of delay, and the cost adds rho * (dT/dt)^2, which puts a low-pass in the loop and
    trades high-frequency gain (the noise amplification Section 7 blames for the shaking) for
    phase. See :class:`~.robust.RobustDesign` for why this design and its weight.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ..model.parameters import RobotParameters
from .controllers import Controller, DelayedFeedback, Standby, StateFeedback
from .lqg import LQGController, LQGDesign, MeasurementNoise
from .lqr import DEFAULT_DESIGN, PAPER_FINAL_DESIGN, BalanceDesign
from .robust import RobustDesign

#: Factor applied to the theta_dot gain by ``lqr-relaxed`` (assumption: the paper gives none; any
#: factor below about 0.93 destabilizes the linearized loop, 0.8 makes the growth visible within
#: seconds: eigenvalues 0.19 +- 2.70j 1/s).
RELAXED_THETA_DOT_FACTOR = 0.8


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
