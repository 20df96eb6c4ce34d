"""Point-to-point references against their closed forms."""
import ast
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from fj_control.core import reference as reference_module
from fj_control.core.reference import (Reference, bang_bang, jerk_limited, sample, smooth_step,
                                       smooth_step_duration)

T = 1e-3
V1 = math.radians(110.0)   # axis 1 velocity limit
A1 = 5.0                   # axis 1 acceleration limit
D10 = math.radians(10.0)


def integrate(ref: Reference, series: np.ndarray, initial: float) -> np.ndarray:
    return initial + cumulative_trapezoid(series, ref.t, initial=0.0)


def test_triangle_matches_closed_form():
    ref = bang_bang(0.0, -D10, V1, A1, T)
    assert ref.duration == pytest.approx(math.sqrt(4 * D10 / A1), rel=1e-12)
    assert ref.duration == pytest.approx(0.374, abs=5e-4)
    peak = math.sqrt(D10 * A1)
    assert math.degrees(peak) == pytest.approx(53.5, abs=0.05)
    assert sample(ref, ref.duration / 2).velocity == pytest.approx(-peak, rel=1e-12)
    assert np.max(np.abs(ref.velocity)) <= peak * (1 + 1e-12)
    assert np.max(np.abs(ref.velocity)) == pytest.approx(peak, abs=A1 * T)
    assert ref.position[0] == 0.0 and ref.position[-1] == -D10


def test_trapezoid_when_velocity_limit_binds():
    distance = math.radians(90.0)
    assert math.sqrt(distance * A1) > V1
    ref = bang_bang(0.2, 0.2 + distance, V1, A1, T)
    assert ref.duration == pytest.approx(distance / V1 + V1 / A1, rel=1e-12)
    assert np.max(np.abs(ref.velocity)) == pytest.approx(V1, rel=1e-12)
    cruise = (ref.t > V1 / A1 + T) & (ref.t < ref.duration - V1 / A1 - T)
    assert np.all(ref.velocity[cruise] == pytest.approx(V1, rel=1e-12))
    assert np.all(ref.acceleration[cruise] == 0.0)


@pytest.mark.parametrize('distance', [D10, -D10, math.radians(90.0), -math.radians(90.0)])
def test_bang_bang_integrals_are_consistent(distance):
    ref = bang_bang(0.1, 0.1 + distance, V1, A1, T)
    # Trapezoidal integration is exact on linear pieces; each of the <= 3
    # switches inside a sample interval costs at most a T^2 / 8 in position
    # and a T in velocity.
    assert np.max(np.abs(integrate(ref, ref.velocity, 0.1) - ref.position)) <= 3 * A1 * T ** 2
    assert np.max(np.abs(integrate(ref, ref.acceleration, 0.0) - ref.velocity)) <= 3 * A1 * T
    assert np.max(np.abs(ref.acceleration)) == A1
    assert np.all(ref.jerk == 0.0)


def test_negative_move_mirrors_positive():
    up = bang_bang(0.0, D10, V1, A1, T)
    down = bang_bang(0.0, -D10, V1, A1, T)
    np.testing.assert_allclose(down.position, -up.position, rtol=0, atol=1e-15)
    np.testing.assert_allclose(down.velocity, -up.velocity, rtol=0, atol=1e-15)


def test_hold_samples_after_the_end():
    ref = bang_bang(0.0, D10, V1, A1, T, hold=0.25)
    assert len(ref.t) == math.ceil(ref.duration / T) + 250 + 1
    np.testing.assert_allclose(np.diff(ref.t), T, rtol=1e-9)
    after = ref.t >= ref.duration
    assert np.count_nonzero(after) == 251
    assert np.all(ref.position[after] == D10)
    assert np.all(ref.velocity[after] == 0.0) and np.all(ref.acceleration[after] == 0.0)
    assert ref.period == pytest.approx(T) and ref.start == 0.0 and ref.goal == D10


def test_zero_move_is_at_rest():
    for ref in (bang_bang(0.3, 0.3, V1, A1, T, hold=0.0),
                jerk_limited(0.3, 0.3, V1, A1, 100.0, T, hold=0.0)):
        assert ref.duration == 0.0 and len(ref.t) == 2
        assert np.all(ref.position == 0.3) and np.all(ref.velocity == 0.0)


def test_sample_boundary_cases():
    ref = bang_bang(0.0, -D10, V1, A1, T)
    before = sample(ref, -0.5)
    assert before == (0.0, 0.0, 0.0, 0.0)
    after = sample(ref, ref.t[-1] + 10.0)
    assert after == (-D10, 0.0, 0.0, 0.0)
    on_samples = sample(ref, ref.t)
    for got, stored in zip(on_samples, (ref.position, ref.velocity, ref.acceleration, ref.jerk)):
        np.testing.assert_array_equal(got, stored)
    # between samples the analytic form: p(t) = -a t^2 / 2 while accelerating
    assert sample(ref, 0.0105).position == pytest.approx(-0.5 * A1 * 0.0105 ** 2, rel=1e-12)
    assert sample(ref, np.array([[0.0105]])).position.shape == (1, 1)


def test_sample_interpolates_without_evaluator():
    ref = dataclasses.replace(bang_bang(0.0, D10, V1, A1, T), evaluator=None)
    mid = 0.5 * (ref.t[10] + ref.t[11])
    assert sample(ref, mid).position == pytest.approx(0.5 * (ref.position[10] + ref.position[11]))
    np.testing.assert_array_equal(sample(ref, ref.t).velocity, ref.velocity)
    assert sample(ref, -1.0) == (0.0, 0.0, 0.0, 0.0)
    assert sample(ref, 99.0) == (D10, 0.0, 0.0, 0.0)


def test_jerk_limited_matches_s_curve_closed_form():
    # a reached, v not: phases t_j = a/j of jerk, t_a of constant a; the
    # velocity peak a (t_j + t_a) times half the duration is the distance.
    jerk = 100.0
    ref = jerk_limited(0.0, -D10, V1, A1, jerk, T)
    t_j = A1 / jerk
    t_a = (-3 * t_j + math.sqrt(t_j ** 2 + 4 * D10 / A1)) / 2
    assert A1 * (t_j + t_a) * (2 * t_j + t_a) == pytest.approx(D10, rel=1e-12)
    assert ref.duration == pytest.approx(4 * t_j + 2 * t_a, rel=1e-9)
    assert ref.duration >= bang_bang(0.0, -D10, V1, A1, T).duration


@pytest.mark.parametrize('distance, jerk', [(D10, 100.0), (-D10, 30.0), (math.radians(90.0), 50.0),
                                            (math.radians(1.0), 1000.0)])
def test_jerk_limited_respects_limits_and_reaches_goal(distance, jerk):
    ref = jerk_limited(0.5, 0.5 + distance, V1, A1, jerk, T)
    assert np.max(np.abs(ref.velocity)) <= V1 * (1 + 1e-9)
    assert np.max(np.abs(ref.acceleration)) <= A1 * (1 + 1e-9)
    assert np.max(np.abs(ref.jerk)) <= jerk * (1 + 1e-9)
    assert ref.position[-1] == pytest.approx(0.5 + distance, abs=1e-12)
    just_before = sample(ref, ref.duration * (1 - 1e-12))
    assert just_before.position == pytest.approx(0.5 + distance, abs=1e-9)
    assert ref.duration >= bang_bang(0.5, 0.5 + distance, V1, A1, T).duration
    # trapezoidal rule on a piecewise quadratic velocity: error T^2/12 times
    # the change of acceleration, so at most T^2 a_max / 6
    assert np.max(np.abs(integrate(ref, ref.velocity, 0.5) - ref.position)) <= T ** 2 * A1 / 6
    assert np.max(np.abs(integrate(ref, ref.acceleration, 0.0) - ref.velocity)) <= jerk * T ** 2
    assert np.max(np.abs(integrate(ref, ref.jerk, 0.0) - ref.acceleration)) <= 8 * jerk * T


def test_jerk_limited_tends_to_bang_bang():
    bang = bang_bang(0.0, D10, V1, A1, T).duration
    durations = [jerk_limited(0.0, D10, V1, A1, jerk, T).duration for jerk in (50, 500, 5e4)]
    assert durations == sorted(durations, reverse=True)
    assert durations[-1] == pytest.approx(bang, rel=1e-3)


@pytest.mark.parametrize('order, peak_velocity', [(5, 15 / 8), (7, 35 / 16)])
def test_smooth_step(order, peak_velocity):
    duration = 0.6
    ref = smooth_step(0.0, -D10, duration, T, order=order)
    assert ref.position[-1] == -D10
    assert sample(ref, duration / 2).velocity == pytest.approx(-peak_velocity * D10 / duration)
    a_max = np.max(np.abs(ref.acceleration))
    assert np.max(np.abs(integrate(ref, ref.velocity, 0.0) - ref.position)) <= T ** 2 * a_max / 6
    end = sample(ref, duration * (1 - 1e-9))
    assert end.velocity == pytest.approx(0.0, abs=1e-9)
    assert end.acceleration == pytest.approx(0.0, abs=1e-6)
    if order == 7:
        assert sample(ref, 0.0).jerk == 0.0


def test_smooth_step_duration_meets_limits():
    jerk = 200.0
    duration = smooth_step_duration(-D10, V1, A1, jerk)
    ref = smooth_step(0.0, -D10, duration, T / 10)
    assert duration == pytest.approx(math.sqrt(10 / math.sqrt(3) * D10 / A1), rel=1e-9)
    assert np.max(np.abs(ref.acceleration)) == pytest.approx(A1, rel=1e-4)
    assert np.max(np.abs(ref.velocity)) <= V1 and np.max(np.abs(ref.jerk)) <= jerk


@pytest.mark.parametrize('call, message', [
    (lambda: bang_bang(0.0, 1.0, 0.0, A1, T), 'max_velocity must be positive'),
    (lambda: bang_bang(0.0, 1.0, V1, -1.0, T), 'max_acceleration must be positive'),
    (lambda: bang_bang(0.0, 1.0, V1, A1, 0.0), 'period must be positive'),
    (lambda: bang_bang(0.0, math.nan, V1, A1, T), 'goal must be finite'),
    (lambda: bang_bang(0.0, 1.0, math.inf, A1, T), 'max_velocity must be positive and finite'),
    (lambda: bang_bang(0.0, 1.0, V1, A1, T, hold=-1.0), 'hold must be non-negative'),
    (lambda: jerk_limited(math.inf, 1.0, V1, A1, 10.0, T), 'start must be finite'),
    (lambda: jerk_limited(0.0, 1.0, V1, A1, 0.0, T), 'max_jerk must be positive'),
    (lambda: smooth_step(0.0, 1.0, 0.0, T), 'duration must be positive'),
    (lambda: smooth_step(0.0, 1.0, 1.0, T, order=6), 'order must be 5 or 7'),
    (lambda: sample(bang_bang(0.0, 1.0, V1, A1, T), math.nan), 'times must be finite'),
])
def test_invalid_input_raises(call, message):
    with pytest.raises(ValueError, match=message):
        call()


def test_reference_arrays_are_validated_and_read_only():
    ref = bang_bang(0.0, D10, V1, A1, T)
    with pytest.raises(ValueError, match='read-only'):
        ref.position[0] = 1.0
    with pytest.raises(ValueError, match='velocity has 3 samples'):
        Reference(t=[0.0, T], position=[0.0, 0.0], velocity=[0.0] * 3, acceleration=[0.0, 0.0],
                  jerk=[0.0, 0.0], duration=0.0)
    with pytest.raises(ValueError, match='uniform'):
        Reference(t=[0.0, T, 3 * T], position=[0.0] * 3, velocity=[0.0] * 3,
                  acceleration=[0.0] * 3, jerk=[0.0] * 3, duration=0.0)


def test_module_does_not_import_rclpy():
    tree = ast.parse(Path(reference_module.__file__).read_text())
    names = {alias.name.split('.')[0] for node in ast.walk(tree)
             if isinstance(node, (ast.Import, ast.ImportFrom))
             for alias in getattr(node, 'names', [])}
    modules = {node.module.split('.')[0] for node in ast.walk(tree)
               if isinstance(node, ast.ImportFrom) and node.module}
    assert 'rclpy' not in names | modules
