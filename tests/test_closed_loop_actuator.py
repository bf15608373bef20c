"""Hip actuator: saturation, backlash crossing, rotor inertia, plastic gear collision, friction."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ranger_est.errors import ParameterError
from ranger_est.loop import actuator as act
from ranger_est.loop.actuator import ActuatorParameters
from ranger_est.model import RobotParameters, mass_matrix, state_derivative, total_energy

ROBOT = RobotParameters().with_foot_mass(0.2)


def _packed(actuator, **kw):
    return act.pack_parameters(ROBOT, actuator, **kw)


def test_ideal_actuator_tick_equals_solve_ivp_with_the_torque_held():
    """No backlash, no rotor: one tick of sub-stepped RK4 is Eqs. 1-2 with T held (DOP853)."""
    P = _packed(ActuatorParameters.ideal())
    x0 = np.array([0.03, -0.1, 0.2, 0.5])
    X = act.initial_state(x0, 0.0)
    torque = 1.7
    for _ in range(20):
        act.advance(X, torque, P, 1e-3, 10)
    ref = solve_ivp(lambda t, x: state_derivative(ROBOT, x, torque), (0.0, 0.02), x0,
                    method="DOP853", rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(X[:4], ref.y[:, -1], rtol=0, atol=1e-11)


def test_command_is_saturated_at_the_limit():
    P = _packed(ActuatorParameters.ideal(saturation_nm=5.0))
    X = act.initial_state(np.zeros(4), 0.0)
    mean = act.advance(X, 40.0, P, 1e-3, 10)
    assert mean == pytest.approx(5.0, abs=1e-12)


def test_engaged_rotor_inertia_equals_direct_solve_of_augmented_mass_matrix():
    J = 0.007
    P = _packed(ActuatorParameters(backlash_rad=0.0, rotor_inertia_kg_m2=J))
    x = np.array([0.05, 0.3, -0.4, 1.1])
    T = 0.8
    a_th, a_ph, _, hip = act.derivatives(*x, 0.0, 0.0, 1.0, T, P)
    M = mass_matrix(ROBOT, x[2]) + np.diag([0.0, J])
    # Right-hand side of M q_ddot = f: the no-rotor accelerations times M.
    f = mass_matrix(ROBOT, x[2]) @ state_derivative(ROBOT, x, T)[[1, 3]]
    expected = np.linalg.solve(M, f)
    np.testing.assert_allclose([a_th, a_ph], expected, rtol=1e-12)
    assert hip == pytest.approx(T - J * a_ph, rel=1e-12)


def test_energy_with_rotor_is_conserved_without_torque_or_backlash():
    J = 0.007
    P = _packed(ActuatorParameters(backlash_rad=0.0, rotor_inertia_kg_m2=J))
    X = act.initial_state([0.1, 0.0, -0.3, 0.0], 0.0)

    def energy(X):
        return float(total_energy(ROBOT, X[:4]) + 0.5 * J * X[3] ** 2)

    e0 = energy(X)
    for _ in range(2000):
        act.advance(X, 0.0, P, 1e-3, 10)
    assert abs(energy(X) - e0) < 1e-9 * abs(e0)


def test_no_torque_reaches_the_legs_while_the_gears_cross_the_dead_band():
    """At rest upright, engaged on -h, a +T command: free flight of the rotor across 2h.

    The legs feel nothing (upright is an equilibrium without torque) until the gap closes after
    t = sqrt(2 (2h) J / T); the collision then hands the rotor's momentum to the legs.
    """
    backlash, J, T = math.radians(1.0), 0.007, 0.5
    P = _packed(ActuatorParameters(backlash_rad=backlash, rotor_inertia_kg_m2=J))
    X = act.initial_state(np.zeros(4), -0.5 * backlash)
    X[act.MESH] = -1.0
    dt, t_cross = 1e-3, math.sqrt(2.0 * backlash * J / T)
    transmitted, t = [], []
    for k in range(40):
        transmitted.append(act.advance(X, T, P, dt, 10))
        t.append((k + 1) * dt)
        if (k + 1) * dt < t_cross - 1e-3:
            assert X[act.MESH] == 0.0
            np.testing.assert_array_equal(X[:4], 0.0)
    transmitted, t = np.array(transmitted), np.array(t)
    assert np.all(transmitted[t < t_cross - 1e-3] == 0.0)
    assert X[act.MESH] == 1.0 and X[act.GAP] == pytest.approx(0.5 * backlash)
    # Engaged afterwards: the torque reaching the legs is T minus what accelerates the rotor.
    assert transmitted[-1] == pytest.approx(T, rel=0.05)
    # The crossing time resolved to a sub-step.
    first = t[np.flatnonzero(transmitted > 0.0)[0]]
    assert abs(first - t_cross) <= dt + 1e-4


def test_gear_collision_conserves_both_momenta():
    J = 0.007
    P = _packed(ActuatorParameters(backlash_rad=0.02, rotor_inertia_kg_m2=J))
    X = act.initial_state([0.02, 0.1, 0.1, -0.2], 0.01)
    X[act.GAP_RATE] = 0.9
    M = mass_matrix(ROBOT, X[2])
    p_before = np.array([M[0] @ X[[1, 3]], M[1] @ X[[1, 3]] + J * (X[3] + X[act.GAP_RATE])])
    act._collide(X, 1.0, P)
    M = mass_matrix(ROBOT, X[2])
    p_after = np.array([M[0] @ X[[1, 3]], M[1] @ X[[1, 3]] + J * X[3]])
    np.testing.assert_allclose(p_after, p_before, rtol=1e-13)
    assert X[act.GAP_RATE] == 0.0 and X[act.MESH] == 1.0


def test_separation_when_the_mesh_would_pull():
    """Engaged on +h with the command reversed: the gears separate on the next sub-step."""
    P = _packed(ActuatorParameters(backlash_rad=0.02, rotor_inertia_kg_m2=0.007))
    X = act.initial_state(np.zeros(4), 0.01)
    X[act.MESH] = 1.0
    act.advance(X, -1.0, P, 1e-4, 1)
    assert X[act.MESH] == 0.0 and X[act.GAP] < 0.01


def test_massless_motor_is_a_play_operator():
    """J = 0: pressed to the side of the torque; dragged by the leg with zero torque."""
    h = 0.01
    P = _packed(ActuatorParameters(backlash_rad=2 * h, rotor_inertia_kg_m2=0.0))
    X = act.initial_state([0.0, 0.0, 0.0, 0.5], 0.0)
    act.advance(X, 0.0, P, 1e-3, 10)
    assert X[act.GAP] == pytest.approx(-X[2], rel=1e-12)  # motor still, joint moved
    for _ in range(30):
        act.advance(X, 0.0, P, 1e-3, 10)
    assert X[act.GAP] == pytest.approx(-h)  # dragged at the edge
    act.advance(X, 0.3, P, 1e-3, 10)
    assert X[act.GAP] == h


def test_sliding_friction_is_coulomb_plus_current_dependent():
    a = ActuatorParameters.with_hardware_friction(backlash_rad=0.0)
    assert a.coulomb_friction_nm == pytest.approx(0.66)
    assert a.current_friction_ratio == pytest.approx(0.1)
    P = _packed(a)
    T, rate = 2.0, 1.0  # rate >> smoothing: tanh = 1 to 1e-15
    *_, hip_fast = act.derivatives(0.0, 0.0, 0.0, rate, 0.0, 0.0, 1.0, T, P)
    J = a.rotor_inertia_kg_m2
    a_th, a_ph, _, hip = act.derivatives(0.0, 0.0, 0.0, rate, 0.0, 0.0, 1.0, T, P)
    drive = T - (0.66 + 0.1 * T)
    assert hip + J * a_ph == pytest.approx(drive, rel=1e-12)


def test_hold_freezes_the_plant():
    P = _packed(ActuatorParameters())
    P[act.P_HELD] = 1.0
    X = act.initial_state([0.01, 0.0, 0.02, 0.0], 0.003)
    before = X.copy()
    assert act.advance(X, 3.0, P, 1e-3, 10) == 0.0
    np.testing.assert_array_equal(X, before)


def test_leash_torque_restores_theta():
    P = _packed(ActuatorParameters.ideal(), leash_stiffness_nm_rad=30.0, leash_damping_nm_s_rad=5.0)
    P0 = _packed(ActuatorParameters.ideal())
    x = (0.05, 0.1, 0.0, 0.0)
    a_leash = act.derivatives(*x, 0.0, 0.0, 1.0, 0.0, P)[:2]
    a_free = act.derivatives(*x, 0.0, 0.0, 1.0, 0.0, P0)[:2]
    M = mass_matrix(ROBOT, 0.0)
    # Generalized force -k theta - c theta_dot on theta: M (a_leash - a_free) = [Q, 0].
    np.testing.assert_allclose(M @ (np.array(a_leash) - np.array(a_free)), [-30 * 0.05 - 5 * 0.1, 0.0],
                               atol=1e-12)


@pytest.mark.parametrize("name", ["saturation_nm", "friction_smoothing_rad_s"])
def test_bad_parameters_are_rejected(name):
    with pytest.raises(ParameterError, match=name):
        ActuatorParameters(**{name: 0.0})
    with pytest.raises(ParameterError, match="backlash_rad"):
        ActuatorParameters(backlash_rad=-1.0)
