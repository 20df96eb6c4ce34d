"""The sec. 4.2 path experiment: geometry, IK path, time scaling, and the path errors pinned."""
import csv
import dataclasses
import math

import numpy as np
import pytest

from fj_control.experiments import path as pe
from fj_control.experiments.grid import GainBook

SHORT = pe.RoundedRectangle(centre=(2.1, 0.0, 0.5), size=(0.3, 0.4), radius=0.08)
#: robust_ff_coupled runs its own reference and is tested in test_coupled_path (time)
METHODS = tuple(m for m in pe.PATH_METHODS if m != 'robust_ff_coupled')


@pytest.fixture(scope='module')
def path():
    return pe.RoundedRectangle()


@pytest.fixture(scope='module')
def ref(model, robot, path):
    return pe.path_trajectory(model, robot.joints, path, robot.controller.period)


@pytest.fixture(scope='module')
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('path')
    run = pe.run_path(out, METHODS, path=SHORT, details=True, damping=False)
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
    # just after the start of the closed path (where first and last vertex coincide)
    assert distance(path.points([1e-4, path.length - 1e-4])).max() < 1e-9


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
    # (the quintic spline of s(t) is clamped in s', s''; its jerk starts at < 0.3 % of peak)
    for series, start in ((ref.qd, 1e-12), (ref.qdd, 1e-9), (ref.qddd, 1.0)):
        assert np.abs(series[0]).max() < start and np.all(series[-1] == 0.0)
    np.testing.assert_allclose(ref.q[-1], ref.q[0], atol=1e-9)
    t = ref.t[1]
    assert np.abs(np.gradient(ref.q, t, axis=0) - ref.qd)[1:-1].max() < 1e-3
    assert np.abs(np.gradient(ref.qd, t, axis=0) - ref.qdd)[1:-1].max() < 0.05
    # jerk-limited: bounded, about (peak s'') / 10 ms through the filters
    assert np.abs(ref.qddd).max() < 600.0


# --- the experiment ------------------------------------------------------------------------

@pytest.mark.timeout(900)    # the first user of short_run pays for its 11 runs (> 300 s loaded)
def test_robust_ff_follows_the_path_far_better_than_conventional(short_run):
    run, _, _ = short_run
    rows = {r['method']: r for r in run.rows}
    conv, robust, ff = rows['conventional'], rows['robust'], rows['robust_ff']
    # values of this deterministic run (short path, 1.63 s), pinned to 5 %
    assert conv['max_path_error_mm'] == pytest.approx(13.01, rel=0.05)
    assert conv['rms_path_error_mm'] == pytest.approx(4.04, rel=0.05)
    # robust within the sec. 4.1 constraints (lambda 70, D 100) is worse than conventional in
    # max error on the path, better in RMS; the paper-like tuning is robust_aggressive
    assert robust['max_path_error_mm'] == pytest.approx(16.73, rel=0.05)
    assert rows['robust_aggressive']['max_path_error_mm'] == pytest.approx(11.29, rel=0.05)
    assert ff['max_path_error_mm'] == pytest.approx(1.79, rel=0.05)
    assert ff['rms_path_error_mm'] == pytest.approx(0.80, rel=0.05)
    assert ff['max_path_error_mm'] < 0.2 * conv['max_path_error_mm']
    assert robust['rms_path_error_mm'] == pytest.approx(5.74, rel=0.05)
    assert rows['robust_aggressive']['rms_path_error_mm'] < conv['rms_path_error_mm']
    assert conv['duration_s'] == ff['duration_s'] == pytest.approx(1.626, abs=0.01)
    assert all(r['peak_torque_ratio'] < 1.0 for r in run.rows)        # no saturation


def test_csv_and_figures_are_written(short_run):
    run, written, out = short_run
    assert list(written[0]) == list(pe.CSV_COLUMNS)
    assert [r['method'] for r in written] == list(METHODS)
    assert float(written[0]['max_path_error_mm']) == pytest.approx(
        run.rows[0]['max_path_error_mm'], rel=1e-5)
    for name in ('fig9_path.png', 'fig10_corners.png', 'path_error.png'):
        assert (out / name).stat().st_size > 10_000
    assert '| robust_ff |' in pe.markdown_table(run.rows)
    paper_and_peers = {'conventional', 'modified', 'robust', 'robust_scheduled', 'robust_ff',
                       'ppi_ff', 'shaper_zv', 'shaper_zvd'}
    assert paper_and_peers <= {r['method'] for r in written}
    assert all(math.isfinite(float(r[c])) for r in written for c in pe.CSV_COLUMNS[1:])


def test_gravity_through_the_controller_offset_biases_robust_ff(model, robot, short_run):
    run, _, _ = short_run
    ratios = pe.design_ratios(model, robot.joints, run.ref.q[0])
    books = [GainBook(j, robot.controller) for j in robot.joints]
    link, _ = pe.simulate_path('robust_ff', run.ref, model, robot.joints, robot, ratios, books,
                               gravity='offset')
    error = pe.PathDistance(SHORT)(pe.tool_points(model, link))
    # the disturbance observer takes gravity for a motor torque: mm of static error
    ff_row = next(r for r in run.rows if r['method'] == 'robust_ff')
    assert error[-1] > 1e-3 > 1e-3 * ff_row['end_path_error_mm']
    assert error.max() > 2 * run.error['robust_ff'].max()
    with pytest.raises(ValueError, match='gravity must be one of'):
        pe.simulate_path('robust_ff', run.ref, model, robot.joints, robot, ratios, books,
                         gravity='sideways')


def test_design_inertia_is_the_models_at_the_start_pose(model, robot, ref):
    ratios = pe.design_ratios(model, robot.joints, ref.q[0])
    design = [j.at_inertia(r).link_inertia for j, r in zip(robot.joints, ratios)]
    np.testing.assert_allclose(design, model.load_inertia(ref.q[0]))
    # config/robot.yaml's link_inertia is the model's M_ii at pose iii: ratios near 1
    np.testing.assert_allclose(ratios, [1.046, 1.044, 0.988, 1.073, 1.001, 0.999], atol=2e-3)
    along = pe.pose_ratios(model, robot.joints, ref.q)
    low, high = np.array([j.inertia_range for j in robot.joints]).T
    assert np.all(along.min(axis=0) >= low) and np.all(along.max(axis=0) <= high)
    assert math.isclose(ratios[0], 1.05, abs_tol=0.01)


# --- every method on the path ----------------------------------------------------------------

def rows_of(run):
    return {r['method']: r for r in run.rows}


def test_every_method_runs_the_path_without_saturating_or_diverging(short_run):
    run, _, _ = short_run
    rows = rows_of(run)
    assert list(rows) == list(METHODS)
    # values of this deterministic run, pinned to 5 %
    for method, max_mm in (('ppi_ff', 6.74), ('shaper_zv', 16.50), ('shaper_zvd', 20.42),
                           ('conventional_posesched', 14.07), ('robust_ff_posesched', 1.66)):
        assert rows[method]['max_path_error_mm'] == pytest.approx(max_mm, rel=0.05), method
    assert rows['robust_ff']['max_path_error_mm'] < rows['conventional']['max_path_error_mm']
    assert rows['robust_ff']['max_path_error_mm'] < rows['ppi_ff']['max_path_error_mm']
    # the model-based modification alone drifts (s' = -(B_L/J_L) s): still off at the end
    assert rows['modified']['end_path_error_mm'] > 1.0
    # robust_scheduled is robust with the scheduled k: the same k, the same run
    assert rows['robust_scheduled']['max_path_error_mm'] == pytest.approx(
        rows['robust']['max_path_error_mm'], abs=1e-3)
    for method in METHODS:
        if method != 'modified':
            assert rows[method]['end_path_error_mm'] < 1.0, method       # settles back
    assert rows['ppi_ff']['peak_torque_ratio'] <= 1.0


def test_shaped_runs_reach_the_final_point_later_and_off_the_path(short_run, model):
    run, _, _ = short_run
    rows = rows_of(run)
    for method in ('shaper_zv', 'shaper_zvd'):
        log = run.logs[method]
        command = log.reference
        # each axis delayed by its own shaper; the slowest (axis 1) sets the duration
        delay = log.duration - run.ref.duration
        assert 0.1 < delay < 0.5
        assert rows[method]['duration_s'] == pytest.approx(run.ref.duration + delay)
        assert log.t[-1] - log.duration >= pe.HOLD - 1e-9       # the hold is kept
        np.testing.assert_array_equal(command.q[-1], run.ref.q[-1])
        end = run.tool[method][-1]
        assert np.linalg.norm(end - model.forward_kinematics(run.ref.q[-1])) < 1e-4
        # different delays per axis: the command itself leaves the path (mm)
        assert rows[method]['command_path_error_mm'] > 1.0
    assert run.logs['shaper_zvd'].duration > run.logs['shaper_zv'].duration
    assert rows['conventional']['command_path_error_mm'] < 1e-3


def test_pose_scheduled_runs_stay_stable(short_run):
    run, _, _ = short_run
    rows = rows_of(run)
    for method, bound in (('conventional_posesched', 20.0), ('robust_ff_posesched', 2.5)):
        assert rows[method]['max_path_error_mm'] < bound
        assert rows[method]['end_path_error_mm'] < 1.0
        assert rows[method]['peak_torque_ratio'] < 1.0
        assert rows[method]['switches'] > 10
        assert np.all(np.isfinite(run.error[method]))


def test_pose_schedule_follows_the_load_inertia(short_run, model, robot):
    run, _, _ = short_run
    log = run.logs['robust_ff_posesched']
    ratios = pe.pose_ratios(model, robot.joints, run.ref.q)
    # t = 0: the start-pose design, and the start-pose gains
    np.testing.assert_allclose(log.design[0], run.ratios, rtol=1e-12)
    books = [GainBook(j, robot.controller) for j in robot.joints]
    start_k = [b.gain('scheduled_ff', float(r)) for b, r in zip(books, run.ratios)]
    np.testing.assert_allclose(log.gains[0], start_k, rtol=1e-9)   # (LMI solved anew)
    # where axis 1 is heaviest, its design is the grid point nearest M_11 at the last switch
    far = int(np.argmax(ratios[:, 0]))
    switch = far - far % int(round(pe.REDESIGN_PERIOD / robot.controller.period))
    assert ratios[far, 0] > 1.2 * run.ratios[0]
    grid = pe.inertia_grid(run.ratios[0], ratios[:, 0].min(), ratios[:, 0].max())
    nearest = grid[np.argmin(np.abs(np.log(grid / ratios[switch, 0])))]
    assert log.design[far, 0] == pytest.approx(nearest, rel=1e-12)
    assert log.design[far, 0] > 1.2 * log.design[0, 0]
    # the robust gain k of this model is inertia-independent: scheduling it changes nothing
    np.testing.assert_allclose(log.gains, np.broadcast_to(log.gains[0], log.gains.shape),
                               rtol=1e-9)
    assert run.logs['robust'].gains is None and run.logs['robust_scheduled'].gains is not None


def test_pose_schedule_is_the_gain_schedule_at_the_model_inertia(model, robot):
    books = [GainBook(j, robot.controller) for j in robot.joints[:1]] * 6
    schedule = pe.PoseSchedule.for_method('robust_scheduled', model, robot.joints, books)
    q = np.array([0.3, 0.2, -0.4, 0.5, -0.6, 0.1])
    ratios = model.load_inertia(q) / np.array([j.link_inertia for j in robot.joints])
    np.testing.assert_allclose(schedule.ratios(q), ratios, rtol=1e-14)
    np.testing.assert_allclose(schedule.gains(q),
                               [books[0].schedule.gain(float(r)) for r in ratios], rtol=1e-14)
    assert pe.PoseSchedule.for_method('robust', model, robot.joints, books).gains(q) is None
    assert pe.PoseSchedule.for_method('robust_ff', model, robot.joints, books,
                                      pose_gain=False).gains(q) is None


def test_inertia_grid_is_anchored_on_the_start_and_covers_the_range():
    grid = pe.inertia_grid(1.0, 1.0, 1.6, points=4)
    np.testing.assert_allclose(grid, 1.6 ** (np.arange(4) / 3), rtol=1e-12)
    inner = pe.inertia_grid(1.2, 1.0, 1.6, points=4)
    assert 1.2 in inner and inner[0] <= 1.0 and inner[-1] >= 1.6
    np.testing.assert_allclose(np.diff(np.log(inner)), math.log(1.6) / 3, rtol=1e-12)
    np.testing.assert_array_equal(pe.inertia_grid(0.7, 0.7, 0.7), [0.7])


@pytest.fixture(scope='module')
def small_grid(robot):
    ones = np.ones(6)
    high = np.array([1.5, 1, 1, 1, 1, 1])
    return pe.DesignGrid('conventional', robot.joints, robot, ones, ones, high, points=2)


def test_design_grid_install_gives_the_design_built_there(robot, small_grid):
    assert [len(g) for g in small_grid.ratios] == [2, 1, 1, 1, 1, 1]
    books = [GainBook(j, robot.controller) for j in robot.joints]
    ctrl = pe.build_path_controller('conventional', robot.joints, robot, np.ones(6), books)
    small_grid.install(ctrl, 0, 1)
    there = pe.build_path_controller('conventional', robot.joints, robot,
                                     [1.5, 1, 1, 1, 1, 1], books)
    for name in pe.DESIGN_ARRAYS:
        np.testing.assert_array_equal(getattr(ctrl, name), getattr(there, name), err_msg=name)
    # every other per-joint array of the controller is state or a method number, not design
    state = {'x_hat', 'iota', 'torque', 'pending', 'theta_m0', 'theta_f', 's', 'fault',
             'modification', 'robust_gain', 'feedforward'}
    per_joint = {k for k, v in vars(ctrl).items() if isinstance(v, np.ndarray)}
    assert per_joint - state == set(pe.DESIGN_ARRAYS)


def test_bumpless_switch_keeps_the_torque_of_the_step(robot, small_grid):
    books = [GainBook(j, robot.controller) for j in robot.joints]
    ctrl = pe.build_path_controller('conventional', robot.joints, robot, np.ones(6), books)
    ctrl.reset(np.zeros(6))
    zero = np.zeros(6)
    for i in range(50):          # a motor lagging a moving reference: integrator loaded
        ctrl.step(np.full(6, -1e-3 * i), np.full(6, 1e-3 * i), np.full(6, 0.1), zero, zero)
    inputs = (np.full(6, -0.05), np.full(6, 0.05), np.full(6, 0.1), zero, zero, zero)
    state = ctrl.get_state()
    old = ctrl.step(*inputs[:5])
    ctrl.set_state(state)
    small_grid.switch(ctrl, [0], [1], inputs, bumpless=True)
    np.testing.assert_array_equal(ctrl.get_state()[:, :6], state[:, :6])
    assert ctrl.iota[0] != state[0, 6]
    np.testing.assert_allclose(ctrl.step(*inputs[:5]), old, rtol=1e-9, atol=1e-9)
    ctrl.set_state(state)
    small_grid.install(ctrl, 0, 0)
    small_grid.switch(ctrl, [0], [1], inputs, bumpless=False)       # plain carry-over: a bump
    assert abs(ctrl.step(*inputs[:5])[0] - old[0]) > 1e-3


# --- the reference at any time, and shaped per axis ---------------------------------------------

def test_sample_reproduces_the_grid_and_interpolates_without_evaluator(ref):
    at = ref.sample(ref.t)
    for name in ('s', 'sd', 'sdd', 'q', 'qd', 'qdd', 'qddd'):
        np.testing.assert_array_equal(getattr(at, name), getattr(ref, name), err_msg=name)
    before = ref.sample([-0.1])
    np.testing.assert_array_equal(before.q[0], ref.q[0])
    assert np.all(before.qd == 0.0) and np.all(before.qddd == 0.0)
    plain = dataclasses.replace(ref, evaluator=None)
    mid = ref.t[:-1] + 0.3 * ref.period
    np.testing.assert_allclose(plain.sample(mid).q, ref.sample(mid).q, atol=1e-6)


def test_shape_path_is_the_sum_of_delayed_copies_per_axis(ref):
    times = [np.array([0.0, 0.0123]), np.array([0.0, 0.0371, 0.0742])] + [np.zeros(1)] * 4
    amps = [np.array([0.6, 0.4]), np.array([0.5, 0.3, 0.2])] + [np.ones(1)] * 4
    shaped = pe.shape_path(ref, list(zip(times, amps)))
    assert shaped.duration == pytest.approx(ref.duration + 0.0742, rel=1e-12)
    assert len(shaped.t) == len(ref.t) + math.ceil(0.0742 / ref.period)
    t = shaped.t
    expected = 0.6 * ref.sample(t).qd[:, 0] + 0.4 * ref.sample(t - 0.0123).qd[:, 0]
    np.testing.assert_allclose(shaped.qd[:, 0], expected, atol=1e-15)
    expected = sum(a * ref.sample(t - d).q[:, 1] for d, a in zip(times[1], amps[1]))
    np.testing.assert_allclose(shaped.q[:, 1], expected, atol=1e-12)
    np.testing.assert_allclose(shaped.qdd[:len(ref.t), 2:], ref.qdd[:, 2:], atol=0.0)
    np.testing.assert_array_equal(shaped.q[-1], ref.q[-1])
    assert np.all(shaped.qd[t >= shaped.duration] == 0.0)
    with pytest.raises(ValueError, match='sum to 1'):
        pe.shape_path(ref, [(np.array([0.0, 0.1]), np.array([0.5, 0.6]))] * 6)
