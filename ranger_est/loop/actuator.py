"""The hip actuator in the torque path: saturation, gearbox backlash, rotor inertia, friction.

The balance law asks for a hip torque; what reaches the inner legs is shaped by the hip drive
(paper, Section 4.2: the 5 N m limit; Section 7: "time delay caused by backlash in the hip
gearbox"; hardware facts: motor friction, reflected rotor inertia, gear ratio 66).

Coordinates (joint radians, model convention): ``phi`` is the inner leg relative to the outer; the
motor shaft, mounted on the outer legs, sits at ``phi + gap`` referred through the gear, where
``gap`` (the mesh side) lies in ``[-h, +h]``, ``h`` half the backlash. The hip encoder is on the motor
shaft, so it reads ``phi + gap`` (:mod:`ranger_est.sensors.encoder`); the closed loop hands ``gap``
to the sensor suite so that the two agree.

Motor torque at the joint ``T_m = clip(command, +-saturation)`` (ideal current control). Motor
friction, referred to the joint, opposes the shaft's rate relative to the outer legs,
``omega_m = phi_dot + gap_dot``:

    T_f = -(T_c + mu |T_m|) tanh(omega_m / omega_s)

(Coulomb ``T_c`` plus the current-dependent part ``mu |T_m|``; ``tanh`` regularizes the sign at
``omega_s``, so the integrator sees a smooth but steep law.)

With reflected rotor inertia ``J > 0`` the mesh is a hybrid system:

* **engaged** (``gap = +-h``, pushing): motor and inner legs move together; the hip torque
  equation (Eq. 2) gets ``J`` added to ``M22`` and the torque ``T_m + T_f``. The torque the mesh
  transmits is ``T_mesh = T_m + T_f - J phi_ddot``; when it would change sign (the mesh would have
  to pull), the gears separate.
* **crossing** (``|gap| < h``): the mesh transmits nothing. The legs swing freely (Eqs. 1-2 with
  ``T = 0``) and the motor accelerates on its own, ``J (phi_ddot + gap_ddot) = T_m + T_f``. When the
  gap closes the gears collide plastically: the angular momenta conjugate to ``theta`` and to the
  joint (legs plus rotor) are conserved and the rotor leaves the collision at the leg's rate.

With ``J = 0`` the motor is massless: it sits on the side its torque pushes to, and is dragged by
the leg when the torque is zero (the play operator of the sensor model); backlash then transmits
the torque without delay and only the encoder sees it.

The plant state array is ``X = [theta, theta_dot, phi, phi_dot, gap, gap_dot, mesh]`` with
``mesh`` in {-1, 0, +1} (engaged side, 0 while crossing). :func:`advance` integrates it over one
control tick with RK4 sub-steps, the mode fixed within a sub-step and switched between them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable

from ..errors import ParameterError
from ..jit import PLANT_OPTIONS, inline, kernel
from ..model.dynamics import mass_matrix_terms, plant_accelerations, plant_coefficients
from ..model.integrators import (
    rk4_increment,
    rk4_position_increment,
    rk4_stage2,
    rk4_stage3,
    rk4_stage4,
)
from ..model.parameters import RobotParameters
from ..model.trig import sincos

#: Hip gear ratio, motor turns per joint turn (hardware facts).
HIP_GEAR_RATIO = 66.0
#: Motor rotor inertia, kg m^2 (hardware facts: 1.6e-6).
MOTOR_ROTOR_INERTIA_KG_M2 = 1.6e-6
#: Motor Coulomb friction at the motor shaft, N m (hardware facts: about 0.01).
MOTOR_COULOMB_FRICTION_NM = 0.01
#: Current-dependent friction as a fraction of the motor torque (hardware facts: about 0.1).
MOTOR_CURRENT_FRICTION_RATIO = 0.1

# Layout of the state array X and of the packed parameters.
TH, THD, PH, PHD, GAP, GAP_RATE, MESH = range(7)
N_STATE = 7
(P_SAT, P_HALF, P_INERTIA, P_COULOMB, P_RATIO, P_SMOOTH, P_LEASH_K, P_LEASH_C, P_HELD,
 P_C0, P_M22, P_LB, P_GA, P_GB) = range(14)
N_PARAMS = 14


@dataclass(frozen=True)
class ActuatorParameters:
    """The hip drive between the commanded torque and the inner legs.

    Attributes
    ----------
    saturation_nm : float
        Motor torque limit at the joint, N m (paper, Section 4.2: about 5 N m).
    backlash_rad : float
        Full gearbox backlash referred to the joint, rad. Must equal the sensor suite's
        ``hardware.hip_encoder.backlash_rad`` (the same gears; :meth:`for_sensors` copies it).
        Default: 1 deg, the sensor suite's assumption.
    rotor_inertia_kg_m2 : float
        Rotor inertia reflected to the joint, kg m^2 (hardware facts: 1.6e-6 x 66^2 = 0.0070;
        0 switches it off, and with it the backlash crossing time).
    coulomb_friction_nm : float
        Coulomb friction at the joint, N m (option, off: 0; hardware facts: 0.01 x 66 = 0.66).
    current_friction_ratio : float
        Friction proportional to |motor torque| (option, off: 0; hardware facts: 0.1).
    friction_smoothing_rad_s : float
        Shaft rate at which the friction reaches tanh(1) = 76 % of its sliding value, rad/s
        (assumption: 0.01 rad/s, 0.6 deg/s at the joint; small against the balance motion's rates,
        large enough for 0.1 ms RK4 sub-steps to stay stable against it).
    """

    saturation_nm: float = 5.0
    backlash_rad: float = math.radians(1.0)
    rotor_inertia_kg_m2: float = MOTOR_ROTOR_INERTIA_KG_M2 * HIP_GEAR_RATIO**2
    coulomb_friction_nm: float = 0.0
    current_friction_ratio: float = 0.0
    friction_smoothing_rad_s: float = 0.01

    def __post_init__(self) -> None:
        for name in ("saturation_nm", "friction_smoothing_rad_s"):
            value = getattr(self, name)
            if not (value > 0.0) or not math.isfinite(value):
                raise ParameterError(f"ActuatorParameters.{name} must be a positive number, got {value!r}")
        for name in ("backlash_rad", "rotor_inertia_kg_m2", "coulomb_friction_nm", "current_friction_ratio"):
            value = getattr(self, name)
            if not (value >= 0.0) or not math.isfinite(value):
                raise ParameterError(f"ActuatorParameters.{name} must be a finite number >= 0, got {value!r}")
        if self.current_friction_ratio >= 1.0:
            raise ParameterError(
                f"ActuatorParameters.current_friction_ratio must be below 1, got {self.current_friction_ratio!r}"
            )

    @classmethod
    def for_sensors(cls, sensors, **overrides) -> ActuatorParameters:
        """Parameters whose backlash is the sensor suite's hip-encoder backlash (one gearbox)."""
        return cls(backlash_rad=sensors.hardware.hip_encoder.backlash_rad, **overrides)

    @classmethod
    def with_hardware_friction(cls, **overrides) -> ActuatorParameters:
        """The hardware facts' motor friction switched on (Coulomb 0.66 N m, 10 % of torque)."""
        values = dict(
            coulomb_friction_nm=MOTOR_COULOMB_FRICTION_NM * HIP_GEAR_RATIO,
            current_friction_ratio=MOTOR_CURRENT_FRICTION_RATIO,
        )
        values.update(overrides)
        return cls(**values)

    @classmethod
    def ideal(cls, saturation_nm: float = 5.0) -> ActuatorParameters:
        """Saturation only: no backlash, no rotor inertia, no friction (the paper's Section 4)."""
        return cls(saturation_nm=saturation_nm, backlash_rad=0.0, rotor_inertia_kg_m2=0.0)


# Log metadata names the record by its public path (see ranger_est.loop.config).
ActuatorParameters.__module__ = "ranger_est.loop"


def pack_parameters(
    robot: RobotParameters,
    actuator: ActuatorParameters,
    *,
    leash_stiffness_nm_rad: float = 0.0,
    leash_damping_nm_s_rad: float = 0.0,
) -> np.ndarray:
    """Packed parameter vector of the kernels, shape (N_PARAMS,).

    ``robot`` is the true plant (with any foot mass already added). The leash acts on theta as the
    restoring torque ``-k theta - c theta_dot`` about the foot. ``P_HELD`` starts at 0 (released).
    """
    p = np.zeros(N_PARAMS)
    a = actuator
    p[P_SAT] = a.saturation_nm
    p[P_HALF] = 0.5 * a.backlash_rad
    p[P_INERTIA] = a.rotor_inertia_kg_m2
    p[P_COULOMB] = a.coulomb_friction_nm
    p[P_RATIO] = a.current_friction_ratio
    p[P_SMOOTH] = a.friction_smoothing_rad_s
    p[P_LEASH_K] = leash_stiffness_nm_rad
    p[P_LEASH_C] = leash_damping_nm_s_rad
    p[P_C0:P_C0 + 5] = plant_coefficients(robot)
    return p


def initial_state(x0, gap_rad: float) -> np.ndarray:
    """Plant state array from a leg state ``x0`` (4,) and a mesh side ``gap_rad`` (at rest).

    The mesh is taken engaged when the gap sits at either end of the backlash, crossing otherwise.
    """
    X = np.zeros(N_STATE)
    X[:4] = np.asarray(x0, dtype=float)
    X[GAP] = gap_rad
    return X


# ---------------------------------------------------------------------------------------------
# kernels (compiled; ``.py_func`` runs them interpreted)
# ---------------------------------------------------------------------------------------------


@inline
def _friction(rate, motor_torque, P):
    level = P[P_COULOMB] + P[P_RATIO] * abs(motor_torque)
    if level == 0.0:
        return 0.0
    return -level * math.tanh(rate / P[P_SMOOTH])


@inline
def _mass_terms(ph, P):
    """(M11, M12, det M) of the legs at phi (Eqs. 1-2)."""
    _, c_ph = sincos(ph)
    m11, m12 = mass_matrix_terms(c_ph, P[P_C0], P[P_M22], P[P_LB])
    return m11, m12, m11 * P[P_M22] - m12 * m12


@register_jitable(**PLANT_OPTIONS)
def derivatives(th, thd, ph, phd, gap, gap_rate, mesh, motor_torque, P):
    """Time derivatives of the plant state and the torque the mesh transmits.

    A compiled function of its own (with the plant kernels' options, its only callers), not
    inlined into each of its five call sites: numba's IR inlining copied it, and everything it
    inlines, at each site, about two thirds of the compile time of a closed-loop trial's kernels
    (``benchmarks/bench_first_run.py``); LLVM still inlines the machine code where it pays.

    Parameters
    ----------
    th, thd, ph, phd, gap, gap_rate : float
        State (rad, rad/s).
    mesh : float
        -1 / +1 engaged on that side, 0 crossing the dead band.
    motor_torque : float
        Saturated motor torque at the joint, N m.
    P : (N_PARAMS,) array
        :func:`pack_parameters`.

    Returns
    -------
    (theta_ddot, phi_ddot, gap_ddot, hip_torque_nm) : floats
        Accelerations (rad/s^2) and the torque on the inner legs, N m.
    """
    q_theta = -P[P_LEASH_K] * th - P[P_LEASH_C] * thd
    J = P[P_INERTIA]
    c0, m22, lb, ga, gb = P[P_C0], P[P_M22], P[P_LB], P[P_GA], P[P_GB]
    if J == 0.0:
        hip = motor_torque + _friction(phd, motor_torque, P)
        a_th, a_ph = plant_accelerations(th, thd, ph, phd, hip, q_theta, c0, m22, lb, ga, gb)
        return a_th, a_ph, 0.0, hip
    if mesh == 0.0:
        a_th, a_ph = plant_accelerations(th, thd, ph, phd, 0.0, q_theta, c0, m22, lb, ga, gb)
        drive = motor_torque + _friction(phd + gap_rate, motor_torque, P)
        return a_th, a_ph, drive / J - a_ph, 0.0
    drive = motor_torque + _friction(phd, motor_torque, P)
    a_th, a_ph = plant_accelerations(th, thd, ph, phd, drive, q_theta, c0, m22, lb, ga, gb)
    # Rotor inertia J on the joint coordinate: (M + J e2 e2^T) q_ddot = M a. Sherman-Morrison with
    # M^-1 e2 = [-M12, M11] / det gives q_ddot = a - J a_phi / (1 + J M11 / det) M^-1 e2.
    m11, m12, det = _mass_terms(ph, P)
    s = J * a_ph / (det + J * m11)
    a_th += s * m12
    a_ph -= s * m11
    return a_th, a_ph, 0.0, drive - J * a_ph


@inline
def _rk4(X, mesh, torque, P, h, a1, b1, c1):
    """One RK4 step of the six continuous states with the mesh mode held; (a1, b1, c1) are the
    accelerations at the start (the first stage, already evaluated by the caller)."""
    th, thd, ph, phd, g, gd = X[TH], X[THD], X[PH], X[PHD], X[GAP], X[GAP_RATE]
    hh = 0.5 * h
    th2, thd2 = rk4_stage2(th, thd, hh, a1)
    ph2, phd2 = rk4_stage2(ph, phd, hh, b1)
    g2, gd2 = rk4_stage2(g, gd, hh, c1)
    a2, b2, c2, _ = derivatives(th2, thd2, ph2, phd2, g2, gd2, mesh, torque, P)
    th3, thd3 = rk4_stage3(th, thd, hh, a1, a2)
    ph3, phd3 = rk4_stage3(ph, phd, hh, b1, b2)
    g3, gd3 = rk4_stage3(g, gd, hh, c1, c2)
    a3, b3, c3, _ = derivatives(th3, thd3, ph3, phd3, g3, gd3, mesh, torque, P)
    th4, thd4 = rk4_stage4(th, thd, h, hh, a2, a3)
    ph4, phd4 = rk4_stage4(ph, phd, h, hh, b2, b3)
    g4, gd4 = rk4_stage4(g, gd, h, hh, c2, c3)
    a4, b4, c4, _ = derivatives(th4, thd4, ph4, phd4, g4, gd4, mesh, torque, P)
    X[TH] = rk4_position_increment(th, thd, h, a1, a2, a3, True)
    X[PH] = rk4_position_increment(ph, phd, h, b1, b2, b3, True)
    X[GAP] = rk4_position_increment(g, gd, h, c1, c2, c3, True)
    X[THD] = rk4_increment(thd, h, a1, a2, a3, a4, True)
    X[PHD] = rk4_increment(phd, h, b1, b2, b3, b4, True)
    X[GAP_RATE] = rk4_increment(gd, h, c1, c2, c3, c4, True)


@kernel(**PLANT_OPTIONS)
def _collide(X, side, P):
    """Plastic collision of the gears at ``gap = side * h``: momenta conserved, rotor at leg rate."""
    J = P[P_INERTIA]
    m11, m12, _ = _mass_terms(X[PH], P)
    m22 = P[P_M22]
    thd, phd, rotor = X[THD], X[PHD], X[PHD] + X[GAP_RATE]
    p1 = m11 * thd + m12 * phd
    p2 = m12 * thd + m22 * phd + J * rotor
    det = m11 * (m22 + J) - m12 * m12
    X[THD] = ((m22 + J) * p1 - m12 * p2) / det
    X[PHD] = (m11 * p2 - m12 * p1) / det
    X[GAP] = side * P[P_HALF]
    X[GAP_RATE] = 0.0
    X[MESH] = side


@inline
def _start(X, torque, P):
    """Mesh mode of the next sub-step and the derivatives at its start.

    An engaged mesh separates when the torque it would have to transmit changes sign (it would
    have to pull). Without backlash (and with a rotor) the mesh is permanently engaged; with a
    massless motor the mode is 0 (the derivatives do not depend on it). Returns (mesh,
    theta_ddot, phi_ddot, gap_ddot, transmitted torque).
    """
    if P[P_INERTIA] == 0.0:
        mesh = 0.0
    elif P[P_HALF] == 0.0:
        mesh = 1.0
    else:
        mesh = X[MESH]
    a, b, c, hip = derivatives(X[TH], X[THD], X[PH], X[PHD], X[GAP], X[GAP_RATE], mesh, torque, P)
    if mesh != 0.0 and P[P_HALF] != 0.0 and mesh * hip < 0.0:
        mesh = 0.0
        a, b, c, hip = derivatives(X[TH], X[THD], X[PH], X[PHD], X[GAP], X[GAP_RATE], mesh, torque, P)
    return mesh, a, b, c, hip


@kernel(**PLANT_OPTIONS)
def _substep(X, torque, P, h):
    """Advance the plant by one sub-step ``h`` under the saturated motor torque ``torque``.

    Returns the torque transmitted to the inner legs at the start of the sub-step, N m.
    """
    half = P[P_HALF]
    mesh, a1, b1, c1, hip = _start(X, torque, P)
    if P[P_INERTIA] == 0.0:
        # Massless motor: pressed to the side its torque pushes to, dragged by the leg otherwise.
        ph_before = X[PH]
        _rk4(X, 0.0, torque, P, h, a1, b1, 0.0)
        if torque > 0.0:
            X[GAP] = half
        elif torque < 0.0:
            X[GAP] = -half
        else:
            X[GAP] = min(max(X[GAP] - (X[PH] - ph_before), -half), half)
        X[GAP_RATE] = 0.0
        X[MESH] = 0.0 if abs(X[GAP]) < half else math.copysign(1.0, X[GAP])
        return hip
    X[MESH] = mesh
    _rk4(X, mesh, torque, P, h, a1, b1, c1)
    if mesh == 0.0 and abs(X[GAP]) >= half:
        _collide(X, math.copysign(1.0, X[GAP]), P)
    return hip


@kernel(**PLANT_OPTIONS)
def advance(X, command_nm, P, dt, substeps):
    """Integrate the plant over one control tick with the command held (zero-order hold).

    Parameters
    ----------
    X : (N_STATE,) array
        Plant state, updated in place. Left untouched while ``P[P_HELD]`` is set (the operator
        holds the robot still).
    command_nm : float
        Commanded hip torque, N m (saturated here at ``P[P_SAT]``).
    P : (N_PARAMS,) array
    dt : float
        Tick, s.
    substeps : int
        RK4 sub-steps per tick.

    Returns
    -------
    float
        Mean torque transmitted to the inner legs over the tick (sub-step start samples), N m.
    """
    if P[P_HELD] != 0.0:
        return 0.0
    torque = min(max(command_nm, -P[P_SAT]), P[P_SAT])
    h = dt / substeps
    total = 0.0
    for _ in range(substeps):
        total += _substep(X, torque, P, h)
    return total / substeps


@kernel(**PLANT_OPTIONS)
def snapshot(X, torque, P):
    """(theta_ddot, phi_ddot, hip_torque_nm) of the state ``X`` under the motor command ``torque``.

    The accelerations and transmitted torque at this instant, in the mode the next sub-step
    uses. While the robot is held they are zero.
    """
    if P[P_HELD] != 0.0:
        return 0.0, 0.0, 0.0
    torque = min(max(torque, -P[P_SAT]), P[P_SAT])
    _, a_th, a_ph, _, hip = _start(X, torque, P)
    return a_th, a_ph, hip
