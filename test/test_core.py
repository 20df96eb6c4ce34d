"""Core: model, observer, state feedback, controller invariants and the experiment's key numbers."""
import ast
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from fj_control.core.closed_loop import closed_loop_matrix, damping_ratios
from fj_control.core.joint_controller import JointController, design_joint
from fj_control.core.model import observer_matrices, plant_matrices, zoh
from fj_control.core.observer import discrete_poles, observer_error_matrix, poles_from_spec
from fj_control.core.params import (ControllerParams, ParameterError, joint_from_mapping,
                                    load_robot)
from fj_control.core.state_feedback import augmented_matrices, feedback_design

ROBOT = load_robot()
AXIS1 = ROBOT.joints[0]
CTRL = ROBOT.controller


def test_core_imports_no_ros():
    for path in Path(__file__).resolve().parents[1].joinpath('fj_control', 'core').glob('*.py'):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ''] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                assert name.split('.')[0] not in {'rclpy', 'std_msgs', 'sensor_msgs',
                                                  'trajectory_msgs', 'diagnostic_msgs',
                                                  'rosgraph_msgs'}, f'{path.name} imports {name}'


def test_undamped_two_mass_resonance_matches_closed_form():
    joint = dataclasses.replace(AXIS1, motor_damping=0.0, spring_damping=0.0, link_damping=0.0)
    a, _ = plant_matrices(joint)
    w = np.sort(np.abs(np.linalg.eigvals(a).imag))[-1]
    r, jm, k, jl = joint.gear_ratio, joint.motor_inertia, joint.stiffness, joint.link_inertia
    assert w == pytest.approx(math.sqrt(k * (1 / jl + 1 / (r * r * jm))), rel=1e-9)
    assert w == pytest.approx(101.5504800579, rel=1e-9)  # 2.5e6 (1/1000 + 1/320)


def test_observer_form_is_paper_eq2_without_damping():
    joint = dataclasses.replace(AXIS1, motor_damping=0.0, spring_damping=0.0, link_damping=0.0)
    a, b, c = observer_matrices(joint)
    r, jm, k, jl = joint.gear_ratio, joint.motor_inertia, joint.stiffness, joint.link_inertia
    eq2 = np.array([[0, -k / (r * jm), 0], [1 / r, 0, -1], [0, k / jl, 0]])
    np.testing.assert_allclose(a[1:, 1:], eq2)
    np.testing.assert_allclose(b[1:, 0], [1 / jm, 0, 0])
    np.testing.assert_allclose(c, [[1, 0, 0, 0]])


def test_zoh_matches_fine_euler_integration():
    a, b = plant_matrices(AXIS1)
    phi, gam = zoh(a, b, 1e-3)
    x, u, h = np.array([0.1, 2.0, 0.0005, -0.3]), 10.0, 1e-7
    y = x.copy()
    for _ in range(10000):
        y = y + h * (a @ y + b[:, 0] * u)
    np.testing.assert_allclose(phi @ x + gam[:, 0] * u, y, rtol=1e-4, atol=1e-9)


@pytest.mark.parametrize('ratio', [0.2, 1.0, 2.0])
def test_feedback_places_requested_poles(ratio):
    joint = AXIS1.at_inertia(ratio)
    fb = feedback_design(joint, CTRL)
    a, b, _ = observer_matrices(joint)
    phi5, gam5, _ = augmented_matrices(*zoh(a, b, CTRL.period), CTRL.period)
    placed = np.linalg.eigvals(phi5 - gam5 @ fb.k[None, :])
    wanted = discrete_poles(poles_from_spec(CTRL.feedback_poles, joint.anti_resonance), CTRL.period)
    np.testing.assert_allclose(np.sort_complex(placed), np.sort_complex(wanted), atol=1e-9)
    assert fb.kp > 0


@pytest.mark.parametrize('disturbance', [False, True])
def test_observer_places_poles_and_error_decays(disturbance):
    d = design_joint(AXIS1, CTRL, disturbance=disturbance)
    a, b, c = observer_matrices(AXIS1, disturbance=True)
    n = 5 if disturbance else 4
    err = observer_error_matrix(d.phi[:n, :n], c[:, :n], d.observer_gain[:n])
    spec = CTRL.observer_poles + (((CTRL.disturbance_pole, 1.0),) if disturbance else ())
    wanted = discrete_poles(poles_from_spec(spec, AXIS1.resonance), CTRL.period)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(err)), np.sort_complex(wanted),
                               atol=1e-9)
    e = np.ones(n)
    for _ in range(2000):     # 2 s: even the slow disturbance pole (0.3 x resonance) is gone
        e = err @ e
    assert np.abs(e).max() < 1e-12


def test_closed_loop_of_nominal_plant_has_the_placed_poles():
    """Separation principle: nominal loop poles = feedback poles + observer poles."""
    d = design_joint(AXIS1, CTRL)
    m = closed_loop_matrix(lambda: JointController([d], [0.0], [0.0]), AXIS1, CTRL.period)
    z = np.linalg.eigvals(m)
    fb = discrete_poles(poles_from_spec(CTRL.feedback_poles, AXIS1.anti_resonance), CTRL.period)
    for pole in fb:
        assert np.min(np.abs(z - pole)) < 2e-3
    zeta, _ = damping_ratios(m, CTRL.period)
    assert zeta.min() > 0.6   # nominal: the placed 0.7 and 0.8 pairs (spring damping adds a little)


def test_controller_never_returns_nan_or_over_limit():
    d = design_joint(AXIS1, CTRL)
    ctrl = JointController([d, d], [0.0, 1.0], [0.0, 0.05])
    tau = ctrl.step(np.array([1e3, -1e3]), np.zeros(2), np.zeros(2), np.zeros(2))
    assert np.all(np.abs(tau) <= AXIS1.torque_limit)
    tau = ctrl.step(np.array([np.nan, 0.0]), np.zeros(2), np.zeros(2), np.zeros(2))
    assert np.all(np.isfinite(tau)) and tau[0] == 0.0 and ctrl.fault[0] and not ctrl.fault[1]


def test_holds_position_at_rest():
    d = design_joint(AXIS1, CTRL)
    ctrl = JointController([d], [1.0], [0.05])
    ctrl.reset(np.array([0.5 * AXIS1.gear_ratio]))
    for _ in range(100):
        tau = ctrl.step(np.array([0.5 * AXIS1.gear_ratio]), np.array([0.5]), np.zeros(1), np.zeros(1))
    assert abs(tau[0]) < 1e-9


@pytest.mark.parametrize('field,value,match', [
    ('link_inertia', 0.0, 'link_inertia must be a positive'),
    ('stiffness', -1.0, 'stiffness must be a positive'),
    ('gear_ratio', float('nan'), 'gear_ratio must be a positive'),
    ('link_damping', -1.0, 'link_damping must be a non-negative'),
    ('inertia_range', (2.0, 3.0), 'inertia_range'),
])
def test_bad_joint_parameters_raise_clear_errors(field, value, match):
    with pytest.raises(ParameterError, match=match):
        dataclasses.replace(AXIS1, **{field: value})


def test_bad_config_mapping_raises():
    with pytest.raises(ParameterError, match='unknown parameters'):
        joint_from_mapping('axis1', {'gear_ratio': 100.0, 'stifness': 1.0})
    with pytest.raises(ParameterError, match='feedback_poles must give 5'):
        ControllerParams(feedback_poles=((1.0, 0.7),))
    with pytest.raises(ParameterError, match='period'):
        ControllerParams(period=0.0)
