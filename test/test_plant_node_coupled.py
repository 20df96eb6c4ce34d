"""The plant node with ``plant_model: coupled``: the six-axis robot behind the topics.

A test node answers each encoder tick k (stamp t_k = k T) with a chosen torque stamped
t_k and records LINK_STATE_TRUE by stamp, so the run is the lockstep sequence: the link
state stamped t_{k+1} is the plant after one period with torque k. The ``ros`` fixture
(private context, one executor, spinning with a wall-clock guard only) is test_nodes'.
"""
import dataclasses

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from test_nodes import MS, TWO, Probe, ros  # noqa: F401 - ros is the fixture

from fj_control.core.params import RobotConfig, load_robot
from fj_control.core.robot_model import POSES, RobotModel
from fj_control.nodes import robot_overrides
from fj_control.nodes.plant_node import PlantNode
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import make_joint_state, stamp_to_ns
from fj_plant_sim.coupled_plant import CoupledRobotPlant

ROBOT = load_robot()
Q0 = POSES['iii']


class TorqueAnswer(Node):
    """Answers encoder tick k with ``torques[k]`` (stamped as the tick) while k < len."""

    def __init__(self, names, torques, **kwargs):
        super().__init__('torque_answer', **kwargs)
        self.names, self.torques = list(names), np.asarray(torques, dtype=float)
        self.link: dict[int, np.ndarray] = {}
        self.torque_pub = self.create_publisher(JointState, topics.TORQUE_COMMAND,
                                                qos.CONTROL_STREAM)
        self.create_subscription(JointState, topics.MOTOR_ENCODERS, self._on_encoders,
                                 qos.CONTROL_STREAM)
        self.create_subscription(JointState, topics.LINK_STATE_TRUE, self._on_link,
                                 QoSProfile(depth=10_000))

    def _on_encoders(self, msg: JointState) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        k = stamp // MS
        if k < len(self.torques):
            self.torque_pub.publish(make_joint_state(self.names, stamp,
                                                     effort=self.torques[k]))

    def _on_link(self, msg: JointState) -> None:
        self.link[stamp_to_ns(msg.header.stamp)] = np.array(msg.position)


def coupled_params(robot=ROBOT, **params):
    """Robot parameters + a coupled lockstep plant at pose iii, started by hand."""
    values = dict(plant_model='coupled', autostart=False, resend_timeout=0.0,
                  initial_position=list(Q0))
    values.update(params)
    return robot_overrides(robot) + [Parameter(k, value=v) for k, v in values.items()]


def run_lockstep(ros, torques, robot=ROBOT, **params) -> np.ndarray:
    """Link angles (ticks + 1, 6) stamped 0, T, ..., len(torques) T from the node."""
    plant = ros.add(PlantNode, coupled_params(robot, **params))
    answer = ros.add(TorqueAnswer, names=robot.names, torques=torques)
    for pub in (plant._encoder_pub, plant._link_pub, answer.torque_pub):
        ros.spin_until(lambda: pub.get_subscription_count() > 0, 'matching')
    plant.start()
    last = len(torques) * MS
    ros.spin_until(lambda: last in answer.link, 'the last tick')
    assert plant.counters['stale_torques'] == plant.counters['rejected_torques'] == 0
    return np.array([answer.link[k * MS] for k in range(len(torques) + 1)])


def test_preloaded_robot_held_by_gravity_torque_stays_in_static_equilibrium(ros):
    """With the spring twisted by g(q0)/K, the motor torque g(q0)/r holds q0 exactly.

    Coulomb friction is off here: its smoothing, held over each fine step, is unstable
    near w_m = 0 (F_c h / (w_eps J_m) ~ 10), so round-off grows into a ~1e-2 rad/s motor
    creep that drifts the link by ~1e-6 rad in 0.2 s.
    """
    frictionless = RobotConfig(joints=tuple(dataclasses.replace(j, coulomb_friction=0.0)
                                            for j in ROBOT.joints),
                               controller=ROBOT.controller)
    model = CoupledRobotPlant(ROBOT.joints, RobotModel())
    hold = model.gravity_compensation(Q0)
    assert abs(hold[1]) > 10.0 and abs(hold[2]) > 5.0     # g/r of axes 2, 3 [N m]: not trivial
    link = run_lockstep(ros, np.tile(hold, (200, 1)), frictionless)
    assert np.abs(link - Q0).max() < 1e-6


@pytest.mark.parametrize('preload', [True, False])
def test_node_link_states_equal_the_offline_plant_stepped_with_the_same_torques(ros, preload):
    rng = np.random.default_rng(7)
    oracle = CoupledRobotPlant(ROBOT.joints, RobotModel(), ROBOT.controller.period)
    torques = oracle.gravity_compensation(Q0) + rng.uniform(-3.0, 3.0, (100, 6))
    oracle.reset(Q0, preload=preload)
    expected = [oracle.link_angle.copy()]
    for tau in torques:
        oracle.step(tau)
        expected.append(oracle.link_angle.copy())
    link = run_lockstep(ros, torques, preload=preload)
    np.testing.assert_array_equal(link, np.array(expected))
    if not preload:          # unloaded spring: the arm sags under gravity (> 0.1 mrad here)
        assert np.abs(link[-1] - Q0).max() > 1e-4


def test_coupled_needs_the_urdf_joints_in_order(ros):
    with pytest.raises(ValueError, match=r"needs the URDF's joints \['axis1'.*got \['axis1', "
                                         r"'axis6'\]"):
        ros.add(PlantNode, coupled_params(TWO))


@pytest.mark.parametrize('name, value', [('inertia_ratio', [1.2]),
                                         ('inertia_error', [0.0, 0.1, 0.0, 0.0, 0.0, 0.0])])
def test_coupled_rejects_a_model_inertia_parameter_at_start(ros, name, value):
    with pytest.raises(ValueError, match=f"{name}: must be .* with plant_model 'coupled' "
                                         r'\(the inertia comes from the robot model\)'):
        ros.add(PlantNode, coupled_params(**{name: value}))


def test_coupled_live_parameters_inertia_rejected_stiffness_rebuilds_keeping_state(ros):
    plant = ros.add(PlantNode, coupled_params())
    before, x = plant.plant, plant.plant.x.copy()
    result = plant.set_parameters([Parameter('inertia_ratio', value=[2.0])])[0]
    assert not result.successful and 'inertia comes from the robot model' in result.reason
    assert plant.plant is before and np.all(plant._true['inertia_ratio'] == 1.0)
    np.testing.assert_array_equal(plant.plant.x, x)

    assert plant.set_parameters([Parameter('stiffness_error', value=[0.1])])[0].successful
    nominal = np.array([j.stiffness for j in ROBOT.joints])
    np.testing.assert_allclose(plant.plant.k, 1.1 * nominal, rtol=1e-15)
    np.testing.assert_array_equal(plant.plant.x, x)      # same state, new springs
    assert plant.plant.robot is before.robot and plant.plant.time == before.time

    probe = ros.add(Probe)
    ros.spin_until(lambda: plant._diag_pub.get_subscription_count() > 0, 'matching')
    plant.publish_diagnostics()
    ros.spin_until(lambda: probe.diagnostics, 'the diagnostics')
    values = {kv.key: kv.value for kv in probe.diagnostics[-1].status[0].values}
    assert values['plant_model'] == 'coupled'
