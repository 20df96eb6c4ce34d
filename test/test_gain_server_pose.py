"""Gain server scheduling by pose: link angles -> M_ii(q) of the six-axis model -> gains."""
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fj_control.core.params import load_robot
from fj_control.core.robot_model import POSES, RobotModel
from fj_control.nodes.gain_server_node import GainServerNode
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import make_joint_state, msg_to_gains

ROBOT = load_robot()


def test_gains_follow_the_pose_through_the_model():
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    server = GainServerNode(context=context, parameter_overrides=[
        Parameter('pose_topic', value='/test/pose'), Parameter('pose_period', value=0.0)])
    probe = Node('probe', context=context)
    gains = []
    probe.create_subscription(Float64MultiArray, topics.ROBUST_GAINS, gains.append, qos.LATCHED)
    pose_pub = probe.create_publisher(JointState, '/test/pose', qos.STATE)
    for node in (server, probe):
        executor.add_node(node)
    try:
        deadline = time.monotonic() + 20.0
        while pose_pub.get_subscription_count() == 0 or not gains:
            assert time.monotonic() < deadline, 'no match'
            executor.spin_once(timeout_sec=0.01)
        model = RobotModel()
        q = np.asarray(POSES['v'], dtype=float)       # full horizontal reach: axis 1 at 2x
        expected = model.load_inertia(q) / np.array([j.link_inertia for j in ROBOT.joints])
        names = list(ROBOT.names)
        pose_pub.publish(make_joint_state(names[::-1], 0, position=q[::-1]))   # any order
        while not np.allclose(msg_to_gains(gains[-1])[2][:, 0], expected, rtol=1e-9):
            assert time.monotonic() < deadline, 'gains did not follow the pose'
            executor.spin_once(timeout_sec=0.01)
        joints, fields, values = msg_to_gains(gains[-1])
        assert list(joints) == names
        assert values[0, 0] == pytest.approx(1.999, abs=0.01)       # axis-1 ratio of pose v
        k = server.schedules.robust['axis1'].gain(values[0, 0])
        assert values[0, fields.index('robust_gain_k')] == pytest.approx(k, rel=1e-12)
    finally:
        executor.shutdown()
        server.destroy_node()
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
