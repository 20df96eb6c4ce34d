"""Dynamic feasibility of trajectories (fj_control.core.feasibility): closed forms, the
interpolated reference between points, time scaling, and never a crash on bad input."""
import dataclasses
import math

import numpy as np
import pytest

from fj_control.experiments import grid as ex
from fj_control.core.feasibility import (FeasibilityLimits, check_feasibility, evaluate,
                                         required_torque, time_scaled)
from fj_control.core.params import RobotConfig
from fj_control.core.trajectory import TrajectoryPoints, TrajectorySampler

T = 1e-3


@pytest.fixture(scope='module')
def axis1(robot):
    """A one-joint robot: axis 1 of the package's config."""
    return RobotConfig(joints=(robot.joints[0],), controller=robot.controller)


@pytest.fixture(scope='module')
def limits1(axis1):
    return FeasibilityLimits.from_robot(axis1)


def rest(n=1, position=0.0):
    return (np.full(n, position), np.zeros(n), np.zeros(n))


def ramp(speed, duration, n=1):
    """Constant velocity from 0, dense quintic points every period (p, v, a)."""
    t = np.arange(1, int(round(duration / T)) + 1) * T
    p = (speed * t)[:, None] * np.ones(n)
    return TrajectoryPoints(t, p, np.full_like(p, speed), np.zeros_like(p))


def test_the_sec41_step_is_accepted_and_sits_on_its_acceleration_limit(axis1, limits1):
    """The shipped 10 deg move is planned at max_acceleration: peak ratio 1 to 1e-9."""
    joint = axis1.joints[0]
    ref = ex.axis_reference(joint, T, ex.DEFAULT_JERK)
    k = np.arange(math.ceil(ref.duration / T - 1e-9) + 1)
    points = TrajectoryPoints(ref.t[k], ref.position[k, None], ref.velocity[k, None],
                              ref.acceleration[k, None])
    result = check_feasibility(points, rest(), limits1)
    assert result.accepted and result.reason == '' and result.scale == 1.0
    peaks = {v.quantity: v for v in result.peaks}
    assert peaks['acceleration'].ratio == pytest.approx(1.0, abs=1e-9)
    assert peaks['velocity'].value == pytest.approx(-0.8737, abs=1e-4)


def test_velocity_of_a_ramp_is_exact_and_ten_percent_over_is_rejected(limits1):
    v_lim = limits1.velocity[0]
    peaks, reason = evaluate(ramp(0.5 * v_lim, 0.05), rest(), limits1)
    assert reason == ''
    assert peaks['velocity'].value == pytest.approx(0.5 * v_lim, rel=1e-12)
    result = check_feasibility(ramp(1.1 * v_lim, 0.05), rest(), limits1)
    assert not result.accepted
    assert 'axis1' in result.reason and 'velocity' in result.reason and 't=' in result.reason


def test_torque_of_a_constant_acceleration_is_the_rigid_closed_form(robot):
    """p = a t^2/2 with no damping or friction: tau = (r J_m + J_L,max / r) a at every tick."""
    joint = dataclasses.replace(robot.joints[0], motor_damping=0.0, link_damping=0.0,
                                coulomb_friction=0.0, max_jerk=1e9, max_acceleration=1e9)
    limits = FeasibilityLimits.from_robot(RobotConfig(joints=(joint,)))
    a = 2.0
    t = np.arange(1, 101) * T
    points = TrajectoryPoints(t, (0.5 * a * t ** 2)[:, None], (a * t)[:, None],
                              np.full((100, 1), a))
    start = (np.zeros(1), np.zeros(1), np.full(1, a))
    peaks, _ = evaluate(points, start, limits)
    j_max = joint.link_inertia * joint.inertia_range[1]
    expected = (joint.gear_ratio * joint.motor_inertia + j_max / joint.gear_ratio) * a
    assert peaks['torque'].value == pytest.approx(expected, rel=1e-9)


def test_required_torque_elastic_term_closed_form(limits1):
    """Only a snap: tau = r J_m J_L snap / K."""
    one = np.ones((1, 1))
    tau = required_torque(0 * one, 0 * one, 0 * one, 1000.0 * one, limits1.inertia_high, limits1)
    r, jm, k = limits1.gear_ratio[0], limits1.motor_inertia[0], limits1.stiffness[0]
    assert tau[0, 0] == pytest.approx(r * jm * limits1.inertia_high[0] * 1000.0 / k, rel=1e-12)


def test_spline_overshoot_between_points_inside_the_limits_is_rejected(robot):
    """Positions only: the clamped spline through points inside [-0.5, 0.5] overshoots."""
    joint = dataclasses.replace(robot.joints[0], position_limits=(-0.5, 0.5), max_velocity=100.0,
                                max_acceleration=1e4, max_jerk=1e7, torque_limit=1e6)
    limits = FeasibilityLimits.from_robot(RobotConfig(joints=(joint,)))
    times = np.array([0.2, 0.4, 0.6, 0.8])
    positions = np.array([[0.49], [-0.49], [0.49], [0.0]])
    points = TrajectoryPoints(times, positions)
    dense = TrajectorySampler(points, 0.0, np.zeros(1)).sample_many(np.arange(800) * T)[0]
    assert np.abs(positions).max() < 0.5 < np.abs(dense).max()      # the premise
    result = check_feasibility(points, rest(), limits)
    assert not result.accepted and 'position' in result.reason and 'axis1' in result.reason
    # scaling cannot fix a path shape
    scaled = check_feasibility(points, rest(), limits, policy='scale')
    assert not scaled.accepted and 'time scaling cannot fix it' in scaled.reason


@pytest.mark.parametrize('times, position', [
    ([1e-9], 0.1),           # a 1 ns step
    ([0.01], 0.1),           # a 10 ms move
])
def test_short_moves_are_rejected(limits1, times, position):
    points = TrajectoryPoints(np.array(times), np.array([[position]]))
    result = check_feasibility(points, rest(), limits1)
    assert not result.accepted and 'axis1' in result.reason


def test_a_point_zero_at_t0_away_from_the_start_is_a_step_and_never_scaled(limits1):
    points = TrajectoryPoints(np.array([0.0, 1.0]), np.array([[0.1], [0.1]]))
    for policy in ('reject', 'scale'):
        result = check_feasibility(points, rest(), limits1, policy=policy)
        assert not result.accepted and result.reason.startswith('at the start')


def test_huge_velocities_at_the_points_are_rejected_not_overflowed(limits1):
    t = np.array([0.5, 1.0])
    p = np.array([[0.1], [0.2]])
    for value in (1e300, -1e300, 1e150):
        points = TrajectoryPoints(t, p, np.full((2, 1), value), np.full((2, 1), value))
        result = check_feasibility(points, rest(), limits1)
        assert not result.accepted and result.reason


def test_scale_policy_slows_a_fast_ramp_until_it_is_feasible(limits1):
    v_lim = limits1.velocity[0]
    # a smooth rest-to-rest quintic move 1.5 x faster than the velocity limit allows
    duration = 0.6
    t = np.arange(1, int(duration / T) + 1) * T
    x = t / duration
    distance = 1.5 * v_lim * duration / 1.875          # peak velocity of 10x^3-15x^4+6x^5
    s = 10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5
    ds = (30 * x ** 2 - 60 * x ** 3 + 30 * x ** 4) / duration
    dds = (60 * x - 180 * x ** 2 + 120 * x ** 3) / duration ** 2
    points = TrajectoryPoints(t, distance * s[:, None], distance * ds[:, None],
                              distance * dds[:, None])
    assert not check_feasibility(points, rest(), limits1).accepted
    result = check_feasibility(points, rest(), limits1, policy='scale')
    assert result.accepted and result.scale >= 1.5 - 1e-6
    assert result.points.times[-1] == pytest.approx(duration * result.scale)
    again, _ = evaluate(result.points, rest(), limits1)
    assert all(v.ratio <= 1 + 1e-6 for v in again.values())
    # the scaled points are the same path: positions unchanged
    np.testing.assert_array_equal(result.points.positions, points.positions)


def test_time_scaled_divides_derivatives_by_powers():
    points = TrajectoryPoints(np.array([1.0, 2.0]), np.ones((2, 1)), np.full((2, 1), 4.0),
                              np.full((2, 1), 8.0))
    slow = time_scaled(points, 2.0)
    np.testing.assert_array_equal(slow.times, [2.0, 4.0])
    np.testing.assert_array_equal(slow.velocities, [[2.0], [2.0]])
    np.testing.assert_array_equal(slow.accelerations, [[2.0], [2.0]])


def test_too_long_a_trajectory_is_refused_before_sampling(axis1):
    limits = FeasibilityLimits.from_robot(axis1, max_duration=10.0)
    points = TrajectoryPoints(np.array([1e6]), np.zeros((1, 1)))
    result = check_feasibility(points, rest(), limits)
    assert not result.accepted and 'longer than the limit 10 s' in result.reason


def test_wrong_joint_count_and_policy_are_reasons_not_exceptions(limits1):
    points = TrajectoryPoints(np.array([1.0]), np.zeros((1, 2)))
    assert 'joints' in check_feasibility(points, rest(), limits1).reason
    good = TrajectoryPoints(np.array([1.0]), np.zeros((1, 1)))
    assert 'policy' in check_feasibility(good, rest(), limits1, policy='maybe').reason


def test_random_and_extreme_points_never_raise(limits1):
    """200 random trajectories with extreme values: a reason or accepted points, never raise."""
    rng = np.random.default_rng(7)
    extremes = np.array([0.0, 1e-300, -1e-300, 1e300, -1e300, np.nan, np.inf, 1.0, -1.0])
    for _ in range(200):
        m = int(rng.integers(1, 6))
        times = np.sort(rng.uniform(0.0, 2.0, m))
        if rng.random() < 0.3:
            times = times * rng.choice([1e-9, 20.0])
        p = rng.normal(0.0, 2.0, (m, 1))
        v = rng.choice(extremes, (m, 1)) if rng.random() < 0.5 else None
        a = rng.choice(extremes, (m, 1)) if v is not None and rng.random() < 0.5 else None
        points = TrajectoryPoints(times, p, v, a)
        for policy in ('reject', 'scale'):
            result = check_feasibility(points, rest(), limits1, policy=policy)
            assert isinstance(result.reason, str)
            assert result.accepted == (result.reason == '')
            if result.accepted:
                peaks, reason = evaluate(result.points, rest(), limits1)
                assert reason == '' and all(x.ratio <= 1 + 1e-6 for x in peaks.values())
