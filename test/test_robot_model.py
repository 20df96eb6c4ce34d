"""Rigid-body model of urdf/fj165.urdf: hand-computed kinematics, gravity and inertia.

Dimensions used in the hand computations (urdf/fj165.urdf, docs/robot_model.md):
axis1 at z 0.35; shoulder (axis2) 0.30 ahead and 0.325 above it, so at (0.30, 0, 0.675);
upper arm a2 = 1.15; elbow offset a3 = 0.20 (axis4 above axis3 at q = 0); forearm
d4 = 1.20 (axis3 to wrist centre along axis4); flange d6 = 0.215 beyond the wrist centre;
payload centre (the tool point) lp = 0.20 beyond the flange. At q = 0 every frame is
parallel to the base: upper arm up +z, forearm and flange along +x.
"""
import ast
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio
import pytest

from fj_control.core import robot_model
from fj_control.core.params import load_robot
from fj_control.core.robot_model import (POSES, URDF_PATH, RobotModel, RobotModelError,
                                         flange_down, plot_axis1_inertia)

G = 9.81


@pytest.fixture(scope='module')
def config():
    return load_robot()


def random_poses(model, n, seed=0):
    return np.random.default_rng(seed).uniform(model.lower, model.upper, (n, 6))


# --- URDF against config/robot.yaml ----------------------------------------------------------

def test_joint_limits_come_from_the_config(model, config):
    for i, joint in enumerate(config.joints):
        assert model.model.names[i + 1] == joint.name
        np.testing.assert_allclose([model.lower[i], model.upper[i]], joint.position_limits,
                                   atol=1e-6)
        assert model.velocity_limit[i] == pytest.approx(joint.max_velocity, abs=1e-6)
        # effort = peak motor torque x gear ratio (link side)
        assert model.effort_limit[i] == pytest.approx(joint.torque_limit * joint.gear_ratio)


# --- mass matrix -----------------------------------------------------------------------------

def test_mass_matrix_is_symmetric_positive_definite(model):
    for q in random_poses(model, 50):
        M = model.mass_matrix(q)
        assert M.shape == (6, 6)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 1e-3
        # Column j is the inverse dynamics of a unit acceleration of joint j (RNEA, not CRBA).
        columns = [pinocchio.rnea(model.model, model.model.createData(), q, np.zeros(6), e)
                   for e in np.eye(6)]
        reference = np.array(columns).T - model.gravity(q)[:, None]
        np.testing.assert_allclose(M, reference, rtol=0, atol=1e-8 * np.abs(M).max())


def test_axis1_inertia_at_zero_pose_from_the_urdf_by_parallel_axes(model):
    # Independent oracle: at q = 0 all frames are parallel to the base, so each link's
    # centre of mass is the sum of the joint origins above it plus its inertial origin,
    # and M_11 = sum(izz + m (x^2 + y^2)) over the moving links and the payload.
    root = ET.parse(URDF_PATH).getroot()
    origin_of = {j.find('child').get('link'): (j.find('parent').get('link'),
                                               np.array(j.find('origin').get('xyz').split(),
                                                        dtype=float))
                 for j in root.iter('joint')}

    def link_origin(name):
        if name not in origin_of:
            return np.zeros(3)
        parent, xyz = origin_of[name]
        return link_origin(parent) + xyz

    expected = 0.0
    for name in ('link1', 'link2', 'link3', 'link4', 'link5', 'link6', 'payload'):
        inertial = root.find(f"link[@name='{name}']/inertial")
        com = link_origin(name) + np.array(inertial.find('origin').get('xyz').split(), float)
        mass = float(inertial.find('mass').get('value'))
        expected += float(inertial.find('inertia').get('izz')) + mass * (com[0]**2 + com[1]**2)
    assert model.load_inertia(np.zeros(6))[0] == pytest.approx(expected, rel=1e-12)


def test_coriolis_matrix_is_consistent_with_the_mass_matrix(model):
    h = 1e-6
    for q, qd in zip(random_poses(model, 5, seed=1), random_poses(model, 5, seed=2) * 0.3):
        C = model.coriolis(q, qd)
        np.testing.assert_allclose(model.nonlinear_effects(q, qd), C @ qd + model.gravity(q),
                                   atol=1e-8)
        # dM/dt - 2C is skew-symmetric (passivity); dM/dt by central differences along qd.
        M_dot = (model.mass_matrix(q + h * qd) - model.mass_matrix(q - h * qd)) / (2 * h)
        N = M_dot - 2 * C
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-5 * np.abs(M_dot).max() + 1e-6)


# --- inertia ratio ---------------------------------------------------------------------------

def test_axis1_inertia_range_matches_the_config(model, config):
    # Flange-down workspace grid (41 x 41 over axes 2 and 3): M_11 spans 198.0 (pose i,
    # folded) to 2002.1 kg m^2 (pose v, full reach), the configured 0.2-2.0 x 1000 to 1 %.
    low, high = model.load_inertia_range()
    joint = config.joints[0]
    cfg_low, cfg_high = joint.inertia_range
    assert low[0] == pytest.approx(cfg_low * joint.link_inertia, rel=0.01)
    assert high[0] == pytest.approx(cfg_high * joint.link_inertia, rel=0.01)
    # Poses i and v (not grid points) give the ends in ratio to the model's pose iii.
    assert model.inertia_ratio(POSES['i'])[0] == pytest.approx(cfg_low, abs=0.01)
    assert model.inertia_ratio(POSES['v'])[0] == pytest.approx(cfg_high, abs=0.01)
    np.testing.assert_allclose(model.inertia_ratio(POSES['iii']), 1.0, rtol=1e-12)


def test_model_inertia_lies_inside_the_configured_range(model, config):
    # What GainSchedule.build covers is inertia_range x link_inertia: every pose of the grid
    # (rated payload) must be inside it. Axes 2-6 strictly (config follows the model, with
    # margins, docs/robot_model.md "Achieved inertias"); axis 1 to the 1 % of the test above.
    low, high = model.load_inertia_range()
    for i, joint in enumerate(config.joints):
        slack = 0.01 if i == 0 else 0.0
        cfg_low, cfg_high = (r * joint.link_inertia for r in joint.inertia_range)
        assert low[i] >= cfg_low * (1 - slack), joint.name
        assert high[i] <= cfg_high * (1 + slack), joint.name


def test_axes_5_and_6_do_not_depend_on_the_pose(model):
    # The payload's distance from axis 5 and its inertia about the flange normal are fixed.
    low, high = model.load_inertia_range()
    np.testing.assert_allclose(low[4:], high[4:], rtol=1e-9)
    np.testing.assert_allclose(low[4:], model.nominal_inertia[4:], rtol=1e-9)


def test_nominal_inertias_as_documented(model, config):
    # docs/robot_model.md, "Achieved inertias" (pose iii: axis2 30 deg, axis3 20 deg, q5 40 deg).
    np.testing.assert_allclose(model.nominal_inertia,
                               [1001.5, 755.1, 474.5, 17.59, 33.83, 5.14], rtol=2e-3)
    # The configured link_inertia is that value: axis 1 to 1 % (masses tuned to 1000),
    # axes 2-6 rounded to three significant figures (at most 0.11 % off).
    configured = np.array([j.link_inertia for j in config.joints])
    assert configured[0] == pytest.approx(model.nominal_inertia[0], rel=0.01)
    np.testing.assert_allclose(configured[1:], model.nominal_inertia[1:], rtol=1.5e-3)


def test_payload_mass_changes_only_the_payload(model):
    empty = RobotModel(payload_mass=0.0)
    rated = RobotModel(payload_mass=165.0)
    q = np.zeros(6)
    np.testing.assert_allclose(rated.mass_matrix(q), model.mass_matrix(q), atol=1e-9)
    difference = model.load_inertia(q) - empty.load_inertia(q)
    # Block 0.40 x 0.43 x 0.43 m, 165 kg: ixx = 165 (0.43^2 + 0.43^2) / 12 = 5.08475 about the
    # flange normal (axis 6); axis 5 sees iyy = 165 (0.40^2 + 0.43^2) / 12 = 4.74238 plus
    # 165 (0.215 + 0.20)^2 = 28.4171 by parallel axes.
    assert difference[5] == pytest.approx(5.08475, rel=1e-5)
    assert difference[4] == pytest.approx(4.74238 + 165 * 0.415**2, rel=1e-5)
    # The nominal stays that of the rated payload, so the empty robot reads below 1.
    np.testing.assert_allclose(empty.nominal_inertia, model.nominal_inertia)
    assert np.all(empty.inertia_ratio(POSES['iii']) < 1.0)
    with pytest.raises(RobotModelError, match='payload_mass'):
        RobotModel(payload_mass=-1.0)


# --- kinematics ------------------------------------------------------------------------------

def test_forward_kinematics_of_hand_checked_poses(model):
    # q = 0: x = 0.30 + d4 + d6 + lp = 0.30 + 1.20 + 0.215 + 0.20 = 1.915,
    #        z = 0.35 + 0.325 + a2 + a3 = 0.675 + 1.15 + 0.20 = 2.025.
    np.testing.assert_allclose(model.forward_kinematics(np.zeros(6)), [1.915, 0.0, 2.025],
                               atol=1e-12)
    # axis2 = 90 deg (beyond its 76 deg limit; FK does not check limits): the upper arm
    # lies along +x, the elbow offset too, the forearm points down (-z):
    # x = 0.30 + 1.15 + 0.20 = 1.65, z = 0.675 - (1.20 + 0.215 + 0.20) = -0.94.
    np.testing.assert_allclose(model.forward_kinematics([0, math.pi / 2, 0, 0, 0, 0]),
                               [1.65, 0.0, -0.94], atol=1e-12)
    # axis1 = 90 deg, axis3 = -90 deg: forearm straight up, the elbow offset points back
    # (-x before axis 1 turns): (0.30 - 0.20, 0, 0.675 + 1.15 + 1.615) = (0.10, 0, 3.44),
    # then axis 1 turns x into y: (0, 0.10, 3.44).
    np.testing.assert_allclose(model.forward_kinematics([math.pi / 2, 0, -math.pi / 2, 0, 0, 0]),
                               [0.0, 0.10, 3.44], atol=1e-12)
    # Wrist centre at q = 0: (0.30 + 1.20, 0, 2.025) = (1.50, 0, 2.025).
    np.testing.assert_allclose(model.wrist_centre(np.zeros(6)), [1.50, 0.0, 2.025], atol=1e-12)


def test_flange_down_hangs_the_payload_under_the_wrist(model):
    for q in model.workspace_grid(9):
        rotation, tool = model.tool_pose(q)
        np.testing.assert_allclose(rotation[:, 0], [0, 0, -1], atol=1e-12)
        np.testing.assert_allclose(tool, model.wrist_centre(q) - [0, 0, 0.415], atol=1e-12)


def test_jacobian_matches_finite_differences(model):
    h = 1e-7
    for q in random_poses(model, 5, seed=3):
        J = model.jacobian(q)
        assert J.shape == (6, 6)
        numeric = np.array([(model.forward_kinematics(q + h * e)
                             - model.forward_kinematics(q - h * e)) / (2 * h)
                            for e in np.eye(6)]).T
        np.testing.assert_allclose(J[:3], numeric, atol=1e-6)


def test_inverse_kinematics_round_trip(model):
    rng = np.random.default_rng(4)
    grid = model.workspace_grid(15)
    for q_true in grid[rng.choice(len(grid), 10, replace=False)]:
        target = model.forward_kinematics(q_true)
        q = model.inverse_kinematics(target, q_true + rng.normal(0, 0.05, 6), wrist='down')
        np.testing.assert_allclose(model.forward_kinematics(q), target, atol=1e-6)
        np.testing.assert_allclose(model.tool_pose(q)[0][:, 0], [0, 0, -1], atol=1e-9)
    # 'hold' keeps axes 4-6 where q0 has them.
    q0 = np.radians([10, 20, 10, 30, 40, -20])
    target = model.forward_kinematics(q0) + [0.1, -0.1, 0.05]
    q = model.inverse_kinematics(target, q0)
    np.testing.assert_allclose(model.forward_kinematics(q), target, atol=1e-6)
    np.testing.assert_array_equal(q[3:], q0[3:])


def test_rectangle_near_full_reach_is_reachable_flange_down(model, config):
    # Corners of a horizontal 0.3 x 0.8 m rectangle at z = 0.6 m, 2.2-2.5 m out.
    q = POSES['iii']
    for corner in ([2.2, -0.4, 0.6], [2.5, -0.4, 0.6], [2.5, 0.4, 0.6], [2.2, 0.4, 0.6]):
        q = model.inverse_kinematics(corner, q, wrist='down')
        np.testing.assert_allclose(model.forward_kinematics(q), corner, atol=1e-6)
        assert 1.3 < model.inertia_ratio(q)[0] <= config.joints[0].inertia_range[1]


def test_unreachable_target_and_bad_input_raise(model):
    with pytest.raises(RobotModelError, match='no solution'):
        model.inverse_kinematics([4.0, 0.0, 0.5], POSES['iii'], wrist='down')
    with pytest.raises(RobotModelError, match='6 finite'):
        model.mass_matrix(np.zeros(5))
    with pytest.raises(RobotModelError, match="'hold' or 'down'"):
        model.inverse_kinematics([2.0, 0, 0.5], POSES['iii'], wrist='free')


# --- gravity ---------------------------------------------------------------------------------

def test_gravity_on_axis1_is_zero(model):
    for q in random_poses(model, 30, seed=5):
        assert model.gravity(q)[0] == pytest.approx(0.0, abs=1e-9)


def test_gravity_on_axis2_by_hand(model):
    # Holding torque g2 = -G sum(m_k dx_k), dx_k = centre-of-mass x minus the shoulder's 0.30.
    # q = 0 (upper arm up, forearm and flange along +x):
    #   link2 190 kg, dx 0;  link3 80 kg, dx -0.05;  link4 40 kg, dx 0.35 + 0.40 = 0.75;
    #   link5 30 kg, dx 1.20 + 0.05 = 1.25;  link6 5 kg, dx 1.20 + 0.215 - 0.02 = 1.395;
    #   payload 165 kg, dx 1.20 + 0.215 + 0.20 = 1.615.
    #   sum = -4 + 30 + 37.5 + 6.975 + 266.475 = 336.95 kg m  ->  g2 = -3305.48 N m.
    assert model.gravity(np.zeros(6))[1] == pytest.approx(-G * 336.95, rel=1e-9)
    # axis3 = -90 deg (forearm straight up): link3's centre (-0.05, 0.15) in its frame turns
    # to dx = -0.15; everything on axis 4 sits a3 = 0.20 behind: dx = -0.20.
    #   sum = 80 (-0.15) + (40 + 30 + 5 + 165)(-0.20) = -60 kg m  ->  g2 = g3 = +588.6 N m.
    tau = model.gravity([0, 0, -math.pi / 2, 0, 0, 0])
    assert tau[1] == pytest.approx(G * 60.0, rel=1e-9)
    assert tau[2] == pytest.approx(G * 60.0, rel=1e-9)


# --- figure and imports ----------------------------------------------------------------------

def test_plot_axis1_inertia_writes_a_png(tmp_path):
    path = plot_axis1_inertia(tmp_path / 'axis1_inertia.png')
    assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_module_imports_neither_rclpy_nor_matplotlib_at_import():
    tree = ast.parse(Path(robot_model.__file__).read_text(encoding='utf-8'))
    top = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            top.update(alias.name.split('.')[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            top.add(node.module.split('.')[0])
    assert not top & {'rclpy', 'matplotlib'}
    assert 'rclpy' not in Path(robot_model.__file__).read_text(encoding='utf-8')


def test_flange_down_pose_angles():
    q = flange_down(0.3, 0.2, q1=0.1, q6=0.4)
    np.testing.assert_allclose(q, [0.1, 0.3, 0.2, 0.0, math.pi / 2 - 0.5, 0.4])
