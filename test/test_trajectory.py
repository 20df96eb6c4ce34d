"""Trajectory sampling: hand-derived values on, between and outside the points."""
import ast
import re
from pathlib import Path

import numpy as np
import pytest
from numpy.polynomial import polynomial as P
from scipy.interpolate import CubicSpline

from fj_control.core import trajectory
from fj_control.core.trajectory import (CUBIC, QUINTIC, SPLINE, TrajectoryError,
                                        TrajectoryPoints, TrajectorySampler, validate_points)

TOL = 1e-9


def close(actual, expected):
    np.testing.assert_allclose(actual, expected, rtol=0, atol=TOL)


def rest_to_rest(T=2.0, t0=10.0):
    """One quintic segment 0 -> 1 (joint 2: 0 -> -3) from rest to rest over T."""
    points = TrajectoryPoints(times=[T], positions=[[1.0, -3.0]],
                              velocities=[[0.0, 0.0]], accelerations=[[0.0, 0.0]])
    return TrajectorySampler(points, t0, [0.0, 0.0])


def three_modes():
    """The same three-point path with each field set, from a moving start state."""
    times = [0.5, 1.2, 2.0]
    pos = [[0.3, -0.1], [0.8, 0.4], [0.2, 1.0]]
    vel = [[0.5, 0.2], [-0.4, 0.9], [0.1, -0.3]]
    acc = [[1.0, -2.0], [0.0, 0.5], [-1.5, 0.2]]
    start = dict(start_position=[0.1, 0.0], start_velocity=[0.7, -0.5],
                 start_acceleration=[0.3, 0.4])
    return {
        SPLINE: TrajectorySampler(TrajectoryPoints(times, pos), 3.0, **start),
        CUBIC: TrajectorySampler(TrajectoryPoints(times, pos, vel), 3.0, **start),
        QUINTIC: TrajectorySampler(TrajectoryPoints(times, pos, vel, acc), 3.0, **start),
    }


def segment_end(sampler, k):
    """Position, velocity, acceleration at the end of segment k, from its coefficients."""
    starts = sampler.segment_start_times
    h = (starts[k + 1] if k + 1 < len(starts) else sampler.end_time) - starts[k]
    c = sampler.coefficients[k]
    return (P.polyval(h, c), P.polyval(h, P.polyder(c)), P.polyval(h, P.polyder(c, 2)))


# --- between points: closed forms ------------------------------------------------------------

def test_quintic_rest_to_rest_at_half_and_quarter():
    T, t0 = 2.0, 10.0
    s = rest_to_rest(T, t0)
    assert s.interpolation == QUINTIC
    # p = 10 s^3 - 15 s^4 + 6 s^5; at s = 1/2: 0.5, p' = 1.875 / T, p'' = 0.
    p, v, a = s.sample(t0 + 0.5 * T)
    close(p, [0.5, -1.5])
    close(v, [1.875 / T, -3 * 1.875 / T])
    close(a, [0.0, 0.0])
    # s = 1/4: p = 106/1024, p' = (30/16 - 60/64 + 30/256)/T, p'' = (15 - 11.25 + 1.875)/T^2.
    p, v, a = s.sample(t0 + 0.25 * T)
    close(p[0], 106 / 1024)
    close(v[0], 1.0546875 / T)
    close(a[0], 5.625 / T ** 2)
    close(s.coefficients[0, 3:, 0], [10 / T ** 3, -15 / T ** 4, 6 / T ** 5])


def test_cubic_hermite_midpoint_closed_form():
    # From (p0, v0) to (p1, v1) over h: p(h/2) = (p0 + p1)/2 + h (v0 - v1)/8,
    # v(h/2) = 1.5 (p1 - p0)/h - (v0 + v1)/4, a(h/2) = (v1 - v0)/h.
    p0, v0, p1, v1, h, t0 = 0.2, 0.6, 1.4, -0.3, 0.8, 5.0
    points = TrajectoryPoints(times=[h], positions=[[p1]], velocities=[[v1]])
    s = TrajectorySampler(points, t0, [p0], [v0])
    assert s.interpolation == CUBIC
    p, v, a = s.sample(t0 + h / 2)
    close(p, [(p0 + p1) / 2 + h * (v0 - v1) / 8])
    close(v, [1.5 * (p1 - p0) / h - (v0 + v1) / 4])
    close(a, [(v1 - v0) / h])


def test_spline_positions_only_hand_solved():
    # Knots (0, 0), (1, 1), (2, 2), end slopes 0: m0 + 4 m1 + m2 = 3 (1 + 1) -> m1 = 1.5.
    # Segment 0 midpoint (Hermite form): 0.5 + 1 * (0 - 1.5)/8 = 0.3125.
    points = TrajectoryPoints(times=[1.0, 2.0], positions=[[1.0], [2.0]])
    s = TrajectorySampler(points, 0.0, [0.0])
    assert s.interpolation == SPLINE
    close(s.sample(1.0)[1], [1.5])
    close(s.sample(0.5)[0], [0.3125])
    close(s.sample(1.5)[0], [1.6875])            # symmetric: 1.5 + 1 * (1.5 - 0)/8


def test_spline_matches_scipy_clamped_spline():
    times = np.array([0.3, 0.7, 1.6, 2.0, 3.1])
    pos = np.array([[0.5, 0.1], [0.2, 0.4], [1.0, -0.2], [0.9, 0.0], [0.4, 0.3]])
    p_start, v_start = np.array([0.0, 0.2]), np.array([0.8, -0.4])
    s = TrajectorySampler(TrajectoryPoints(times, pos), 7.0, p_start, v_start)
    oracle = CubicSpline(np.r_[0.0, times], np.vstack([p_start, pos]),
                         bc_type=((1, v_start), (1, np.zeros(2))))
    ts = np.linspace(0.0, 3.1, 157, endpoint=False)
    p, v, a = s.sample_many(7.0 + ts)
    close(p, oracle(ts))
    close(v, oracle(ts, 1))
    close(a, oracle(ts, 2))


# --- on a point, before the start, after the end ---------------------------------------------

@pytest.mark.parametrize('mode', [SPLINE, CUBIC, QUINTIC])
def test_on_points_exact(mode):
    s = three_modes()[mode]
    pts = s.points
    for k in range(len(pts.times) - 1):             # the last point is the hold (below)
        p, v, a = s.sample(s.start_time + pts.times[k])
        np.testing.assert_array_equal(p, pts.positions[k])
        if mode != SPLINE:
            np.testing.assert_array_equal(v, pts.velocities[k])
        if mode == QUINTIC:
            close(a, pts.accelerations[k])


def test_future_start_time_holds_start_position():
    s = rest_to_rest(T=2.0, t0=10.0)
    moving = TrajectorySampler(s.points, 10.0, [0.4, -0.2], [1.0, 2.0], [3.0, 4.0])
    for t in (0.0, 9.0, 10.0 - 1e-6):
        p, v, a = moving.sample(t)
        np.testing.assert_array_equal(p, [0.4, -0.2])
        np.testing.assert_array_equal(v, [0.0, 0.0])
        np.testing.assert_array_equal(a, [0.0, 0.0])
    assert not moving.is_done(9.0)
    p, v, a = moving.sample(10.0)                    # at start_time: the start state
    np.testing.assert_array_equal(p, [0.4, -0.2])
    close(v, [1.0, 2.0])
    close(a, [3.0, 4.0])


@pytest.mark.parametrize('mode', [SPLINE, CUBIC, QUINTIC])
def test_after_end_holds_last_position(mode):
    s = three_modes()[mode]
    assert s.end_time == 3.0 + 2.0
    assert not s.is_done(4.999) and s.is_done(5.0) and s.is_done(50.0)
    for t in (5.0, 5.001, 100.0):
        p, v, a = s.sample(t)
        np.testing.assert_array_equal(p, [0.2, 1.0])
        np.testing.assert_array_equal(v, [0.0, 0.0])
        np.testing.assert_array_equal(a, [0.0, 0.0])


def test_first_point_at_zero_is_taken_immediately():
    points = TrajectoryPoints(times=[0.0, 1.0], positions=[[2.0], [3.0]],
                              velocities=[[0.0], [0.0]])
    s = TrajectorySampler(points, 4.0, [-5.0], [7.0])
    assert s.coefficients.shape == (1, 6, 1)         # segment 0 is empty
    np.testing.assert_array_equal(s.sample(4.0)[0], [2.0])
    close(s.sample(4.5)[0], [2.5])                   # Hermite midpoint, v0 = v1 = 0
    np.testing.assert_array_equal(s.sample(3.9)[0], [-5.0])


def test_single_point_at_zero_has_no_segments():
    s = TrajectorySampler(TrajectoryPoints([0.0], [[1.0, 2.0]]), 1.0, [0.0, 0.0])
    assert s.coefficients.shape == (0, 6, 2)
    assert s.end_time == 1.0 and s.is_done(1.0)
    np.testing.assert_array_equal(s.sample(1.0)[0], [1.0, 2.0])
    np.testing.assert_array_equal(s.sample(0.5)[0], [0.0, 0.0])
    p, v, a = s.sample_many([0.5, 1.0, 2.0])
    np.testing.assert_array_equal(p, [[0.0, 0.0], [1.0, 2.0], [1.0, 2.0]])


# --- continuity -------------------------------------------------------------------------------

@pytest.mark.parametrize('mode', [SPLINE, CUBIC, QUINTIC])
def test_continuity_at_segment_boundaries(mode):
    s = three_modes()[mode]
    starts = s.segment_start_times
    for k in range(len(starts) - 1):
        p_end, v_end, a_end = segment_end(s, k)
        p, v, a = s.sample(starts[k + 1])
        close(p_end, p)
        close(v_end, v)
        if mode != CUBIC:                            # cubic Hermite is C1 only
            close(a_end, a)
    p_end, v_end, a_end = segment_end(s, len(starts) - 1)
    close(p_end, s.points.positions[-1])
    if mode == SPLINE:
        close(v_end, [0.0, 0.0])                     # clamped: at rest into the hold
    else:
        close(v_end, s.points.velocities[-1])
    if mode == QUINTIC:
        close(a_end, s.points.accelerations[-1])


@pytest.mark.parametrize('mode', [SPLINE, CUBIC, QUINTIC])
def test_start_state_continuity(mode):
    s = three_modes()[mode]
    p, v, a = s.sample(3.0)
    np.testing.assert_array_equal(p, [0.1, 0.0])
    close(v, [0.7, -0.5])
    if mode == QUINTIC:
        close(a, [0.3, 0.4])
    p_eps, _, _ = s.sample(3.0 + 1e-6)               # and the slope agrees just after
    np.testing.assert_allclose((p_eps - p) / 1e-6, [0.7, -0.5], atol=1e-5)


def test_sample_many_equals_sample():
    for s in three_modes().values():
        ts = np.r_[2.0, 3.0, np.linspace(3.0, 5.0, 41), 5.0, 6.0, 3.5, 4.2]
        many = s.sample_many(ts)
        for i, t in enumerate(ts):
            for got, want in zip((m[i] for m in many), s.sample(t)):
                close(got, want)


# --- validation -------------------------------------------------------------------------------

def test_valid_points_pass():
    assert validate_points(TrajectoryPoints([0.0, 1.0], [[0.0], [1.0]])) == ''


@pytest.mark.parametrize('points, reason', [
    (TrajectoryPoints([], np.empty((0, 2))), 'no points'),
    (TrajectoryPoints([1.0], np.empty((1, 0))), 'no points'),
    (TrajectoryPoints([1.0, 2.0], [1.0, 2.0]), 'positions must be'),
    (TrajectoryPoints([1.0, 2.0, 3.0], [[0.0], [1.0]]), 'times must have shape'),
    (TrajectoryPoints([1.0, 2.0], [[0.0], [1.0]], velocities=[[0.0, 0.0], [1.0, 1.0]]),
     'velocities must have shape'),
    (TrajectoryPoints([1.0], [[0.0]], velocities=[[0.0]], accelerations=[0.0]),
     'accelerations must have shape'),
    (TrajectoryPoints([1.0], [[0.0]], accelerations=[[0.0]]), 'without velocities'),
    (TrajectoryPoints([1.0, 2.0], [[0.0], [np.nan]]), 'positions not finite .* point 1'),
    (TrajectoryPoints([1.0, np.inf], [[0.0], [1.0]]), 'times not finite'),
    (TrajectoryPoints([1.0], [[0.0]], velocities=[[np.nan]]), 'velocities not finite'),
    (TrajectoryPoints([-0.5, 1.0], [[0.0], [1.0]]), 'must be >= 0'),
    (TrajectoryPoints([1.0, 1.0], [[0.0], [1.0]]), 'strictly increasing.* point 1'),
    (TrajectoryPoints([1.0, 2.0, 1.5], [[0.0], [1.0], [2.0]]), 'strictly increasing.* point 2'),
])
def test_invalid_points_rejected(points, reason):
    error = validate_points(points)
    assert error
    assert re.search(reason, error), error
    with pytest.raises(TrajectoryError, match=reason):
        TrajectorySampler(points, 0.0, np.zeros(max(points.positions.shape[-1], 1)))


def test_bad_start_state_rejected():
    points = TrajectoryPoints([1.0], [[0.0, 1.0]])
    with pytest.raises(TrajectoryError, match=r'start_position must have shape \(2,\)'):
        TrajectorySampler(points, 0.0, [0.0])
    with pytest.raises(TrajectoryError, match='start_velocity not finite'):
        TrajectorySampler(points, 0.0, [0.0, 0.0], [np.nan, 0.0])
    with pytest.raises(TrajectoryError, match='start_time must be finite'):
        TrajectorySampler(points, np.inf, [0.0, 0.0])


def test_points_are_read_only_copies():
    pos = np.array([[0.0], [1.0]])
    points = TrajectoryPoints([0.0, 1.0], pos)
    pos[0, 0] = 9.0
    assert points.positions[0, 0] == 0.0
    with pytest.raises(ValueError):
        points.positions[0, 0] = 1.0


def test_module_imports_no_ros():
    tree = ast.parse(Path(trajectory.__file__).read_text())
    names = {alias.name.split('.')[0] for node in ast.walk(tree)
             if isinstance(node, ast.Import) for alias in node.names}
    names |= {node.module.split('.')[0] for node in ast.walk(tree)
              if isinstance(node, ast.ImportFrom) and node.module}
    assert not names & {'rclpy', 'trajectory_msgs', 'sensor_msgs', 'builtin_interfaces'}
