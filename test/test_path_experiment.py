"""The sec. 4.2 path experiment: geometry, IK path, time scaling, and the path errors pinned."""
import csv
import math

import numpy as np
import pytest

from fj_control import path_experiment as pe
from fj_control.core.params import load_robot
from fj_control.core.robot_model import RobotModel

SHORT = pe.RoundedRectangle(centre=(2.1, 0.0, 0.5), size=(0.3, 0.4), radius=0.08)


@pytest.fixture(scope='module')
def robot():
    return load_robot()


@pytest.fixture(scope='module')
def model():
    return RobotModel()


@pytest.fixture(scope='module')
def path():
    return pe.RoundedRectangle()


@pytest.fixture(scope='module')
def ref(model, robot, path):
    return pe.path_trajectory(model, robot.joints, path, robot.controller.period)


@pytest.fixture(scope='module')
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('path')
    run = pe.run_path(out, path=SHORT, details=True, damping=False)
    with open(out / 'path.csv', encoding='utf-8') as stream:
        written = list(csv.DictReader(stream))
    return run, written, out


def turn_midpoints(path):
    dense = path.points(np.linspace(0.0, path.length, 40001))
    return np.array([dense[np.argmin(np.linalg.norm(dense - c, axis=1))] for c in path.corners])


# --- geometry ------------------------------------------------------------------------------

def test_rounded_rectangle_geometry(path):
    d, lx, ly = path.radius, *path.size
    turn = d / path.corner_shape()
    assert path.length == pytest.approx(2 * (lx + ly) - 8 * d + 4 * turn, rel=1e-12)
    ends = path.points([0.0, path.length])
    np.testing.assert_allclose(ends, [[1.85, 0.0, 0.5]] * 2, atol=1e-12)     # closed
    s = np.linspace(0.0, path.length, 100001)
    points = path.points(s)
    assert np.all(points[:, 2] == 0.5)                                        # horizontal
    np.testing.assert_allclose([points[:, 0].min(), points[:, 0].max(),
                                points[:, 1].min(), points[:, 1].max()],
                               [1.85, 2.35, -0.4, 0.4], atol=1e-12)
    speed = np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(s)
    np.testing.assert_allclose(speed, 1.0, atol=1e-6)                         # arc length
    # the turn's tangent points are d from the sharp corner: (1.85, -0.3) starts the first
    first = path.points([ly / 2 - d, ly / 2 - d + turn])
    np.testing.assert_allclose(first[:, :2], [[1.85, -0.3], [1.95, -0.4]], atol=1e-12)
    # curvature: continuous, zero on the sides, peak (pi/2) 1.875 / l in the turn middle
    h = s[1] - s[0]
    kappa = np.linalg.norm(np.gradient(np.gradient(points[:, :2], h, axis=0), h, axis=0), axis=1)
    assert kappa.max() == pytest.approx(path.peak_curvature, rel=1e-3)
    assert np.abs(np.diff(kappa)).max() < 0.01
    assert path.peak_curvature == pytest.approx(1.0 / 0.0577, rel=0.01)


def test_path_distance_of_known_points(path):
    distance = pe.PathDistance(path)
    np.testing.assert_allclose(distance([[2.1, 0.0, 0.5],          # centre: 0.25 to x sides
                                         [1.85, 0.1, 0.51],        # 1 cm above a side
                                         [1.80, 0.0, 0.5],         # 5 cm outside
                                         [2.35, 0.2, 0.5]]),       # on the far side
                               [0.25, 0.01, 0.05, 0.0], atol=1e-9)


# --- time scaling --------------------------------------------------------------------------

def test_time_optimal_scaling_of_a_straight_joint_line_is_the_trapezoid():
    # q(s) = c s: s' <= min v/|c| = 0.5, s'' <= min a/|c| = 1 -> trapezoid of 1/0.5 + 0.5/1
    ds = 1e-3
    s = np.arange(0.0, 1.0 + ds / 2, ds)
    c = np.array([1.0, -2.0, 0.5, 0.0, 0.0, 0.0])
    dq = np.tile(c, (len(s), 1))
    x = pe.time_optimal_scaling(ds, dq, np.zeros_like(dq), np.ones(6), 2.0 * np.ones(6))
    sd = np.sqrt(x)
    duration = np.sum(2.0 * ds / (sd[:-1] + sd[1:]))
    assert duration == pytest.approx(2.5, abs=1e-6)
    assert sd.max() == pytest.approx(0.5, rel=1e-9)
    assert sd[0] == sd[-1] == 0.0


def test_reference_lies_on_the_path_and_passes_the_corners(model, path, ref):
    s_grid, q_grid = pe.joint_path(model, path)
    ik = pe.tool_points(model, q_grid[::25])
    np.testing.assert_allclose(ik, path.points(s_grid[::25]), atol=1e-10)     # IK exact
    tool = pe.tool_points(model, ref.q)
    assert pe.PathDistance(path)(tool).max() < 1e-4                            # on the path
    gap = np.linalg.norm(np.diff(tool, axis=0), axis=1).max()
    assert gap < 3e-3                                                          # dense in time
    for point in turn_midpoints(path):                                         # goes round
        assert np.linalg.norm(tool - point, axis=1).min() < gap
    assert np.all(np.diff(ref.s) >= -1e-12)
    assert ref.s[0] == 0.0 and ref.s[-1] == pytest.approx(path.length, abs=1e-9)


def test_timing_respects_the_joint_limits(robot, ref):
    v = np.array([j.max_velocity for j in robot.joints])
    a = np.array([j.max_acceleration for j in robot.joints])
    assert np.all(np.abs(ref.qd) <= v * (1 + 1e-6))
    assert np.all(np.abs(ref.qdd) <= a * (1 + 1e-6))
    # near time-optimal: one limit is active somewhere (axis 3 here)
    assert max(np.max(np.abs(ref.qd) / v), np.max(np.abs(ref.qdd) / a)) > 0.99
    assert 1.0 <= ref.stretch < 1.05
    assert ref.duration == pytest.approx(2.345, abs=0.01)
    # rest to rest, and the derivatives are those of the position (1 ms differences)
    for series, start in ((ref.qd, 1e-12), (ref.qdd, 1e-9), (ref.qddd, 1e-3)):
        assert np.abs(series[0]).max() < start and np.all(series[-1] == 0.0)
    np.testing.assert_allclose(ref.q[-1], ref.q[0], atol=1e-9)
    t = ref.t[1]
    assert np.abs(np.gradient(ref.q, t, axis=0) - ref.qd)[1:-1].max() < 1e-3
    assert np.abs(np.gradient(ref.qd, t, axis=0) - ref.qdd)[1:-1].max() < 0.05
    # jerk-limited: bounded, about (peak s'') / 10 ms through the filters
    assert np.abs(ref.qddd).max() < 600.0


# --- the experiment ------------------------------------------------------------------------

def test_robust_ff_follows_the_path_far_better_than_conventional(short_run):
    run, _, _ = short_run
    rows = {r['method']: r for r in run.rows}
    conv, robust, ff = rows['conventional'], rows['robust'], rows['robust_ff']
    # values of this deterministic run (short path, 1.63 s), pinned to 5 %
    assert conv['max_path_error_mm'] == pytest.approx(13.01, rel=0.05)
    assert conv['rms_path_error_mm'] == pytest.approx(4.04, rel=0.05)
    assert robust['max_path_error_mm'] == pytest.approx(11.29, rel=0.05)
    assert ff['max_path_error_mm'] == pytest.approx(1.79, rel=0.05)
    assert ff['rms_path_error_mm'] == pytest.approx(0.80, rel=0.05)
    assert ff['max_path_error_mm'] < 0.2 * conv['max_path_error_mm']
    assert robust['rms_path_error_mm'] < conv['rms_path_error_mm']
    assert conv['duration_s'] == ff['duration_s'] == pytest.approx(1.626, abs=0.01)
    assert all(r['peak_torque_ratio'] < 1.0 for r in run.rows)        # no saturation


def test_csv_and_figures_are_written(short_run):
    run, written, out = short_run
    assert list(written[0]) == list(pe.CSV_COLUMNS)
    assert [r['method'] for r in written] == list(pe.PATH_METHODS)
    assert float(written[0]['max_path_error_mm']) == pytest.approx(
        run.rows[0]['max_path_error_mm'], rel=1e-5)
    for name in ('fig9_path.png', 'fig10_corners.png', 'path_error.png'):
        assert (out / name).stat().st_size > 10_000
    assert '| robust_ff |' in pe.markdown_table(run.rows)


def test_gravity_through_the_controller_offset_biases_robust_ff(model, robot, short_run):
    run, _, _ = short_run
    ratios = pe.design_ratios(model, robot.joints, run.ref.q[0])
    books = [pe.GainBook(j, robot.controller) for j in robot.joints]
    link, _ = pe.simulate_path('robust_ff', run.ref, model, robot.joints, robot, ratios, books,
                               gravity='offset')
    error = pe.PathDistance(SHORT)(pe.tool_points(model, link))
    # the disturbance observer takes gravity for a motor torque: mm of static error
    assert error[-1] > 1e-3 > 1e-3 * run.rows[2]['end_path_error_mm']
    assert error.max() > 2 * run.error['robust_ff'].max()
    with pytest.raises(ValueError, match='gravity must be one of'):
        pe.simulate_path('robust_ff', run.ref, model, robot.joints, robot, ratios, books,
                         gravity='sideways')


def test_design_inertia_is_the_models_at_the_start_pose(model, robot, ref):
    ratios = pe.design_ratios(model, robot.joints, ref.q[0])
    design = [j.at_inertia(r).link_inertia for j, r in zip(robot.joints, ratios)]
    np.testing.assert_allclose(design, model.load_inertia(ref.q[0]))
    assert ratios[1] < 0.6 and ratios[4] > 2.0     # config and model disagree on axes 2, 5
    assert math.isclose(ratios[0], 1.05, abs_tol=0.01)
