"""Gain schedule: exact at the grid, close to the LMI between, identical after a JSON trip."""
import ast
import dataclasses
import json
import math
import timeit
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from fj_control.core import schedule
from fj_control.core.params import ControllerParams, load_robot
from fj_control.core.robust_gain import robust_design, s_loop_bandwidth
from fj_control.core.schedule import GainSchedule, build_schedules

D = 80.0


@pytest.fixture(scope='module')
def robot():
    return dataclasses.replace(load_robot(), controller=ControllerParams(robust_weight_d=D))


@pytest.fixture(scope='module')
def axis1(robot):
    return robot.joints[0]


@pytest.fixture(scope='module')
def table(axis1, robot):
    return GainSchedule.build(axis1, robot.controller)


def synthetic(p_of_ratio, ratios=(0.2, 0.35, 0.6, 1.0, 1.5, 2.0)):
    """A schedule with made-up grid values, to test the interpolant by itself."""
    return GainSchedule(joint_name='test', stiffness=2.5e6, link_inertia=1000.0,
                        link_damping=200.0, weight_h=1.0, weight_d=D, gamma=120.0,
                        uncertainty=0.2, ratios=ratios, p_grid=[p_of_ratio(r) for r in ratios])


def test_grid_is_geometric_over_the_inertia_range(table, axis1, robot):
    ratios = np.array(table.ratios)
    assert len(ratios) == robot.controller.schedule_points
    assert table.inertia_range == pytest.approx(axis1.inertia_range, rel=1e-15)
    np.testing.assert_allclose(ratios[1:] / ratios[:-1], (2.0 / 0.2) ** (1 / 6), rtol=1e-12)


def test_schedule_equals_lmi_at_grid_points(table, axis1, robot):
    for ratio in (table.ratios[0], table.ratios[3], table.ratios[-1]):
        exact = robust_design(axis1, ratio, robot.controller, gamma=table.gamma)
        assert table.P(ratio) == pytest.approx(exact.p, rel=1e-12)
        assert table.gain(ratio) == pytest.approx(exact.k, rel=1e-12)


def test_one_gamma_for_the_range(table, axis1, robot):
    # gamma = 1.5 x minimum; the minimum does not depend on the inertia ratio
    assert table.gamma_source == 'auto'
    assert table.gamma == pytest.approx(robust_design(axis1, 0.5, robot.controller).gamma,
                                        rel=1e-8)


def test_max_relative_error_against_exact_lmi(table):
    error, where = table.max_relative_error(fine_points=200)
    assert error < 1e-7                     # measured 2.4e-10: the solver's accuracy
    assert 0.2 <= where <= 2.0


def test_gain_is_flat_and_P_proportional_to_ratio(table):
    # every vertex of Eq. 10 scales as 1/J_L, so P = ratio P(1) and k is constant
    ratios = np.geomspace(0.2, 2.0, 50)
    np.testing.assert_allclose(table.P(ratios), ratios * table.P(1.0), rtol=1e-8)
    np.testing.assert_allclose(table.gain(ratios), table.gain(1.0), rtol=1e-8)


def test_float_and_array_lookups_agree(table):
    ratios = np.array([0.1, 0.2, 0.27, 0.5, 1.0, 1.9, 2.0, 5.0])
    values = table.gain(ratios)
    assert values.shape == ratios.shape
    np.testing.assert_allclose(values, [table.gain(float(r)) for r in ratios], rtol=1e-14)
    assert isinstance(table.gain(1.0), float) and isinstance(table.P(1), float)
    assert table.gain(np.float64(0.5)) == table.gain(0.5)
    assert table.gain(ratios.reshape(2, 4)).shape == (2, 4)


def test_ends_are_held_outside_the_range(table):
    assert table.gain(0.05) == table.gain(0.2)
    assert table.P(10.0) == table.P(2.0)


def test_interpolant_is_a_log_log_cubic_spline():
    def curved(r):
        return 0.06 * r ** 1.3 * (1 + 0.2 * math.sin(3 * r))

    table = synthetic(curved)
    x = np.log(table.ratios)
    oracle = CubicSpline(x, np.log(table.p_grid), bc_type='not-a-knot')
    fine = np.geomspace(0.2, 2.0, 301)
    np.testing.assert_allclose(table.P(fine), np.exp(oracle(np.log(fine))), rtol=1e-13)
    np.testing.assert_allclose([table.P(float(r)) for r in fine], table.P(fine), rtol=1e-14)
    expected_k = table.P(fine) * 2.5e6 / (fine * 1000.0 * D ** 2)
    np.testing.assert_allclose(table.gain(fine), expected_k, rtol=1e-14)


def test_power_law_is_reproduced_exactly():
    table = synthetic(lambda r: 0.03 * r ** 0.7)
    fine = np.geomspace(0.2, 2.0, 101)
    np.testing.assert_allclose(table.P(fine), 0.03 * fine ** 0.7, rtol=1e-12)


def test_round_trip_through_json(table, axis1, robot):
    text = json.dumps(table.to_dict())
    restored = GainSchedule.from_dict(json.loads(text))
    fine = np.geomspace(0.15, 2.5, 97)
    np.testing.assert_array_equal(restored.gain(fine), table.gain(fine))
    assert restored.gamma == table.gamma and restored.ratios == table.ratios
    assert restored.matches(axis1, robot.controller)
    assert json.loads(text)['k'] == pytest.approx(list(table.k_grid), rel=1e-15)


def test_matches_detects_a_changed_design(table, axis1, robot):
    assert table.matches(axis1, robot.controller)
    assert not table.matches(axis1, dataclasses.replace(robot.controller, robust_weight_d=90.0))
    assert not table.matches(axis1, dataclasses.replace(robot.controller, gamma=200.0))
    assert not table.matches(axis1, dataclasses.replace(robot.controller, schedule_points=9))
    assert not table.matches(axis1.scaled(stiffness=1.1), robot.controller)
    assert not table.matches(robot.joints[1], robot.controller)


def test_from_dict_rejects_bad_data(table):
    data = table.to_dict()
    with pytest.raises(ValueError, match='not a gain schedule'):
        GainSchedule.from_dict({**data, 'format': 'other'})
    with pytest.raises(ValueError, match='version 99'):
        GainSchedule.from_dict({**data, 'version': 99})
    with pytest.raises(ValueError, match='missing or has a bad field'):
        GainSchedule.from_dict({k: v for k, v in data.items() if k != 'P'})
    with pytest.raises(ValueError, match='P values must be positive'):
        GainSchedule.from_dict({**data, 'P': [-1.0] + data['P'][1:]})
    with pytest.raises(ValueError, match='ratios must be positive and increasing'):
        GainSchedule.from_dict({**data, 'ratios': data['ratios'][::-1]})


def test_bad_inputs_raise(table, axis1, robot):
    with pytest.raises(ValueError, match='inertia ratio must be positive'):
        table.gain(0.0)
    with pytest.raises(ValueError, match='inertia ratios must be positive'):
        table.gain(np.array([1.0, -1.0]))
    with pytest.raises(ValueError, match='points must be an integer >= 2'):
        GainSchedule.build(axis1, robot.controller, points=1)
    with pytest.raises(ValueError, match='weight_d must be positive'):
        GainSchedule(joint_name='x', stiffness=1.0, link_inertia=1.0, link_damping=0.0,
                     weight_h=1.0, weight_d=0.0, gamma=1.0, uncertainty=0.2,
                     ratios=[1.0], p_grid=[1.0])


def test_build_schedules_for_every_joint(robot):
    schedules = build_schedules(robot, points=3)
    assert tuple(schedules) == robot.names
    for joint in robot.joints:
        table = schedules[joint.name]
        assert table.inertia_range == pytest.approx(joint.inertia_range)
        ratios = np.array(table.ratios)
        bandwidth = s_loop_bandwidth(joint, ratios, table.gain(ratios))
        assert np.all(bandwidth > 0)


def test_single_ratio_range_gives_a_constant_schedule(axis1, robot):
    joint = dataclasses.replace(axis1, inertia_range=(1.0, 1.0))
    table = GainSchedule.build(joint, robot.controller)
    assert table.ratios == (1.0,)
    assert table.gain(0.5) == table.gain(1.0) == table.gain(3.0)
    assert table.matches(joint, robot.controller)


def test_float_lookup_is_cheap(table):
    seconds = timeit.timeit(lambda: table.gain(0.73), number=2000) / 2000
    assert seconds < 50e-6                  # measured about 0.7 us


def test_core_module_has_no_rclpy():
    tree = ast.parse(Path(schedule.__file__).read_text(encoding='utf-8'))
    modules = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
               for alias in node.names}
    modules |= {node.module for node in ast.walk(tree)
                if isinstance(node, ast.ImportFrom) and node.module}
    assert not any(name.split('.')[0] == 'rclpy' for name in modules)

