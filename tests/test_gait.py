"""Walking truth (sim.gait): exact derivatives, geometric consistency, C-2 against the truth."""

import numpy as np
import pytest

from ranger_est.errors import ParameterError
from ranger_est.model.double_stance import eq_c2, swing_angle_from_double_stance
from ranger_est.model.feet import SoleContact, hip_to_contact, hip_to_lowest_point
from ranger_est.records import TRUTH_DTYPE
from ranger_est.sim.gait import (
    GaitParameters,
    Jet,
    plan_steps,
    truth_at_times,
    walking_truth,
)

GAIT = GaitParameters()
HEEL_GAIT = GaitParameters(heel_landing_probability=1.0)
GEO = GAIT.geometry


@pytest.fixture(scope="module")
def walk():
    return walking_truth(12.0, 7, gait=GaitParameters(heel_landing_probability=0.5))


def _legs(truth, name):
    return truth[f"theta_{name}"], truth[f"psi_{name}"]


def test_jet_arithmetic_matches_calculus():
    t = Jet(np.array([0.3, 1.1]), 1.0, 0.0)
    y = np.arccos(0.5 * np.sin(t)) * np.sqrt(2.0 + t) / (1.0 + t * t) + np.arctan2(np.cos(t), 1.5 + t)

    def f(x):
        return np.arccos(0.5 * np.sin(x)) * np.sqrt(2.0 + x) / (1.0 + x * x) + np.arctan2(np.cos(x), 1.5 + x)

    h = 1e-4
    x = np.array([0.3, 1.1])
    np.testing.assert_allclose(y.v, f(x), rtol=1e-15)
    np.testing.assert_allclose(y.d, (f(x + h) - f(x - h)) / (2 * h), rtol=1e-7)
    np.testing.assert_allclose(y.dd, (f(x + h) - 2 * f(x) + f(x - h)) / h**2, rtol=1e-5)


def test_shape_and_fields(walk):
    assert walk.dtype == TRUTH_DTYPE
    assert walk.shape == (12000,)
    np.testing.assert_array_equal(walk["t_s"], np.arange(12000) * 1e-3)
    for name in TRUTH_DTYPE.names:
        assert np.all(np.isfinite(walk[name].astype(float))), name


def test_deterministic_and_prefix_stable():
    a = walking_truth(4.0, 11)
    b = walking_truth(4.0, np.random.default_rng(11))
    assert a.tobytes() == b.tobytes()
    longer = walking_truth(8.0, 11)
    assert longer[:4000].tobytes() == a.tobytes()
    assert walking_truth(4.0, 12).tobytes() != a.tobytes()


def test_rates_and_accelerations_are_the_exact_derivatives():
    gait = GaitParameters(heel_landing_probability=0.5)
    steps = plan_steps(6.0, 3, gait)
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.01, 5.99, 3000))
    h = 1e-5
    mid, plus, minus = (truth_at_times(steps, t + d, gait=gait) for d in (0.0, h, -h))
    for name in ("theta_outer", "theta_inner", "hip_x", "hip_y", "psi_outer", "psi_inner"):
        rate = (plus[name] - minus[name]) / (2 * h)
        err = np.abs(rate - mid[f"{name}_dot"])
        # Central differences of a C2 curve: O(h^2) everywhere (no jumps of the rate).
        assert err.max() < 1e-5, name
        assert np.median(err) < 1e-8, name
        if f"{name}_ddot" in mid.dtype.names:
            acc = (plus[f"{name}_dot"] - minus[f"{name}_dot"]) / (2 * h)
            err = np.abs(acc - mid[f"{name}_ddot"])
            # O(h^2) except where a jerk jump (a join of two C2 pieces, or a heel corner's
            # hand-over) falls inside [t - h, t + h]: those few samples are O(h * jump).
            assert np.percentile(err, 99) < 1e-5, name
            assert np.median(err) < 1e-7, name


def test_grid_finite_differences_agree(walk):
    dt = 1e-3
    for name in ("theta_outer", "theta_inner", "hip_x", "hip_y"):
        rate = np.gradient(walk[name], dt)[1:-1]
        assert np.abs(rate - walk[f"{name}_dot"][1:-1]).max() < 2e-4, name
        acc = np.gradient(walk[f"{name}_dot"], dt)[1:-1]
        assert np.percentile(np.abs(acc - walk[f"{name}_ddot"][1:-1]), 99) < 2e-2, name


def test_contact_points_are_on_the_ground(walk):
    both = (walk["contact_outer"] == 1) & (walk["contact_inner"] == 1)
    assert 0.05 < both.mean() < 0.2  # double stance: T_ds / period = 0.1
    for name in ("outer", "inner"):
        theta, psi = _legs(walk, name)
        _, y_low, part = hip_to_lowest_point(GEO, theta, psi)
        height = walk["hip_y"] + y_low
        on = walk[f"contact_{name}"] == 1
        assert np.abs(height[on]).max() < 1e-12, name
        assert height[~on].min() > -1e-12, name  # the swing foot never dips below the ground
        # The contact flags say which part touches.
        heel = walk[f"heel_contact_{name}"] == 1
        assert np.all(part[on & heel] == SoleContact.HEEL)
        assert np.all(part[on & ~heel] == SoleContact.ARC)
        assert heel.sum() > 100  # the heel variant occurs in this walk
        # Mid-swing the foot is clear of the ground.
        assert np.percentile(height[~on], 90) > 1e-3


def test_stance_foot_rolls_without_slipping(walk):
    for name in ("outer", "inner"):
        theta, psi = _legs(walk, name)
        on = (walk[f"contact_{name}"] == 1) & (walk[f"heel_contact_{name}"] == 0)
        th_d, ps_d = walk[f"theta_{name}_dot"], walk[f"psi_{name}_dot"]
        f, f_d = theta - psi, th_d - ps_d
        # Virtual centre x = hip_x + l2 sin(theta) - l1 sin(f); rolling: its rate is -R f_dot.
        ox_dot = walk["hip_x_dot"] + GEO.l2 * np.cos(theta) * th_d - GEO.l1 * np.cos(f) * f_d
        np.testing.assert_allclose(ox_dot[on], -GEO.sole_radius_m * f_d[on], atol=1e-12)
        # A foot on its heel corner pivots: the corner does not move.
        heel = (walk[f"contact_{name}"] == 1) & (walk[f"heel_contact_{name}"] == 1)
        px = walk["hip_x"] + hip_to_contact(GEO, theta, psi, SoleContact.HEEL)[0]
        starts = np.nonzero(np.diff(heel.astype(int)) == 1)[0] + 1
        ends = np.nonzero(np.diff(heel.astype(int)) == -1)[0] + 1
        for s, e in zip(starts, ends, strict=False):
            assert np.ptp(px[s:e]) < 1e-12
        # The foot rolls forward only (attitude decreasing) while on the ground.
        assert np.all(f_d[walk[f"contact_{name}"] == 1] < 0.0)


def test_ankles_respect_the_stop_and_flip_up_in_swing(walk):
    for name in ("outer", "inner"):
        psi = walk[f"psi_{name}"]
        assert psi.min() >= 0.0
        swing = walk[f"contact_{name}"] == 0
        assert np.mean(psi[swing] == 0.0) > 0.3  # retracted to the stop for much of the swing
        assert psi[~swing].min() > 0.0


def test_stance_is_the_front_leg_and_switches_at_heel_strike(walk):
    both = (walk["contact_outer"] == 1) & (walk["contact_inner"] == 1)
    front_is_inner = walk["theta_inner"] > walk["theta_outer"]
    np.testing.assert_array_equal(walk["stance"][both] == 1, front_is_inner[both])
    for name, code in (("outer", 0), ("inner", 1)):
        strikes = np.nonzero(np.diff(walk[f"contact_{name}"].astype(int)) == 1)[0] + 1
        assert len(strikes) >= 8
        assert np.all(walk["stance"][strikes] == code)
        assert np.all(walk["stance"][strikes - 1] != code)


@pytest.mark.parametrize("stance_at_start", [0, 1])
def test_first_heel_strike_and_starting_stance(stance_at_start):
    gait = GaitParameters(stance_at_start=stance_at_start, first_heel_strike_s=0.25)
    truth = walking_truth(1.0, 0, gait=gait)
    assert np.all(truth["stance"][:250] == stance_at_start)
    assert truth[f"contact_{('outer', 'inner')[1 - stance_at_start]}"][249:251].tolist() == [0, 1]
    assert truth["stance"][250] == 1 - stance_at_start


def test_heel_strikes_follow_the_plan():
    gait = GaitParameters()
    steps = plan_steps(20.0, 5, gait)
    truth = walking_truth(20.0, 5, gait=gait)
    planned = np.array([s.t_heel_strike_s for s in steps if 0.0 < s.t_heel_strike_s < 19.999])
    contact_sum = truth["contact_outer"].astype(int) + truth["contact_inner"].astype(int)
    strikes = truth["t_s"][np.nonzero(np.diff(contact_sum) == 1)[0] + 1]
    np.testing.assert_allclose(strikes, np.ceil(planned / 1e-3 - 1e-9) * 1e-3, atol=1e-9)
    # Touchdown spacing equals the drawn step lengths; their statistics match the parameters.
    xs = np.array([s.touchdown_x_m for s in steps])
    np.testing.assert_allclose(np.diff(xs), [s.length_m for s in steps[:-1]], atol=1e-12)
    lengths = np.array([s.length_m for s in steps])
    periods = np.array([s.period_s for s in steps])
    n = len(steps)
    assert abs(lengths.mean() - gait.step_length_m) < 6 * gait.step_length_sd_m / np.sqrt(n)
    assert abs(periods.mean() - gait.step_period_s) < 6 * gait.step_period_sd_s / np.sqrt(n)
    assert lengths.std() == pytest.approx(gait.step_length_sd_m, rel=0.5)
    # Mean walking speed is step length over period.
    speed = np.diff(truth["hip_x"][[0, -1]])[0] / 20.0
    assert speed == pytest.approx(gait.step_length_m / gait.step_period_s, rel=0.05)


def test_loads_carry_the_weight(walk):
    from ranger_est.model.parameters import RobotParameters

    p = RobotParameters()
    d_outer = p.l - p.a
    # Vertical acceleration of the centre of mass, from the truth's own rates and accelerations.
    y_dd = walk["hip_y_ddot"].copy()
    for name, m, d in (("outer", p.m_a, d_outer), ("inner", p.m_b, p.b)):
        th, th_d, th_dd = walk[f"theta_{name}"], walk[f"theta_{name}_dot"], walk[f"theta_{name}_ddot"]
        y_dd += m * d * (np.sin(th) * th_dd + np.cos(th) * th_d**2) / p.total_mass
    total = walk["load_outer_n"] + walk["load_inner_n"]
    np.testing.assert_allclose(total, p.total_mass * (p.g + y_dd), rtol=1e-12)
    for name in ("outer", "inner"):
        assert np.all(walk[f"load_{name}_n"][walk[f"contact_{name}"] == 0] == 0.0)
        assert np.all(walk[f"load_{name}_n"] >= 0.0)
    # In double stance the front foot takes over: its share rises from 0 to 1.
    both = (walk["contact_outer"] == 1) & (walk["contact_inner"] == 1)
    share = np.where(walk["stance"] == 1, walk["load_inner_n"], walk["load_outer_n"]) / total
    starts = np.nonzero(np.diff(both.astype(int)) == 1)[0] + 1
    for s in starts[:-1]:
        seg = share[s : s + 60]
        assert seg[0] < 0.01 and seg[-1] > 0.99 and np.all(np.diff(seg) >= 0)


def _double_stance_frames(truth):
    both = (truth["contact_outer"] == 1) & (truth["contact_inner"] == 1)
    inner_front = truth["stance"][both] == 1
    th_o, th_i = truth["theta_outer"][both], truth["theta_inner"][both]
    ps_o, ps_i = truth["psi_outer"][both], truth["psi_inner"][both]
    back = np.where(inner_front, th_o, th_i)
    front = np.where(inner_front, th_i, th_o)
    psi_back = np.where(inner_front, ps_o, ps_i)
    psi_front = np.where(inner_front, ps_i, ps_o)
    heel = np.where(inner_front, truth["heel_contact_inner"][both], truth["heel_contact_outer"][both]) == 1
    return back, front, psi_back, psi_front, heel, th_i - th_o, inner_front


def test_eq_c2_equals_the_true_swing_leg_angle_on_the_arcs():
    truth = walking_truth(10.0, 2, gait=GAIT)
    back, front, psi_back, psi_front, heel, _, _ = _double_stance_frames(truth)
    assert len(back) > 800 and not heel.any()
    c2 = eq_c2(psi_back, front - back, psi_front, GEO.l1, GEO.l2)
    assert np.abs(c2 - (-back)).max() < 1e-9


def test_heel_corner_breaks_eq_c2_and_the_general_solver_does_not():
    truth = walking_truth(10.0, 2, gait=HEEL_GAIT)
    back, front, psi_back, psi_front, heel, phi, inner_front = _double_stance_frames(truth)
    assert heel.sum() > 200
    c2 = eq_c2(psi_back, front - back, psi_front, GEO.l1, GEO.l2)
    error = np.abs(c2 - (-back))
    # The error is the heel corner's depth below the arc's circle over the centre distance.
    delta = (front - psi_front)[heel] + GEO.heel_angle_rad
    depth = GEO.sole_radius_m * (1.0 - np.cos(delta))
    assert np.all(error[heel] > 0.5 * depth / 0.4)
    assert np.all(error[heel] < 1.5 * depth / 0.25)
    assert error[heel].max() > 1e-4
    parts_stance = np.where(heel, SoleContact.HEEL, SoleContact.ARC)
    general = swing_angle_from_double_stance(GEO, phi, psi_back, psi_front, inner_front, SoleContact.ARC, parts_stance)
    assert np.abs(general - (-back)).max() < 1e-9


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(step_length_m=-0.1), "step_length_m"),
        (dict(heel_landing_probability=1.5), "heel_landing_probability"),
        (dict(step_period_s=0.3), "shortest swing"),
        (dict(touchdown_sole_angle_rad=-0.5), "touchdown_sole_angle_rad"),
    ],
)
def test_bad_parameters_are_named(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        GaitParameters(**kwargs)


def test_impossible_gaits_are_refused():
    with pytest.raises(ParameterError, match="retracted stop"):
        walking_truth(2.0, 1, gait=GaitParameters(heel_landing_probability=1.0, heel_overshoot_rad=0.1))
    with pytest.raises(ParameterError, match="sole"):
        walking_truth(2.0, 1, gait=GaitParameters(stance_ankle_rad=0.35))
    steps = plan_steps(2.0, 1)
    with pytest.raises(ParameterError, match="span"):
        truth_at_times(steps, [-5.0])


def test_logs_name_the_gait_record_by_its_public_path():
    # Log metadata stores ``module.Class``; the name written before the package split stays.
    from ranger_est.datasets.metadata import from_jsonable, to_jsonable

    stored = to_jsonable(HEEL_GAIT)
    assert stored["__dataclass__"] == "ranger_est.sim.gait.GaitParameters"
    assert from_jsonable(stored, (GaitParameters,)) == HEEL_GAIT
