"""The ``moveit_controllers.yaml`` of docs/follow_joint_trajectory.md names the real action.

MoveIt's simple controller manager sends FollowJointTrajectory goals to
``<controller name>/<action_ns>`` with the listed joints; both are checked against a
controller node built from the package's config (config/robot.yaml).
"""
import re
from pathlib import Path

import rclpy
import yaml
from rclpy.action import get_action_server_names_and_types_by_node
from rclpy.executors import SingleThreadedExecutor

from fj_control.core.params import load_robot
from fj_control.nodes.controller_node import ControllerNode

DOC = Path(__file__).resolve().parents[1] / 'docs' / 'follow_joint_trajectory.md'


def moveit_snippet() -> dict:
    """The YAML block of the doc's MoveIt section."""
    section = DOC.read_text(encoding='utf-8').split('## MoveIt', 1)[1]
    (block,) = re.findall(r'```yaml\n(.*?)```', section, flags=re.S)[:1]
    return yaml.safe_load(block)


def test_the_snippet_is_a_follow_joint_trajectory_controller_of_the_config_joints():
    doc = moveit_snippet()
    assert doc['moveit_controller_manager'] == \
        'moveit_simple_controller_manager/MoveItSimpleControllerManager'
    manager = doc['moveit_simple_controller_manager']
    (name,) = manager['controller_names']
    entry = manager[name]
    assert entry['type'] == 'FollowJointTrajectory'
    assert entry['joints'] == list(load_robot().names)          # config/robot.yaml's order


def test_the_snippet_points_at_the_node_action_and_its_joints():
    manager = moveit_snippet()['moveit_simple_controller_manager']
    (name,) = manager['controller_names']
    entry = manager[name]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = None
    try:
        node = ControllerNode(context=context)          # the package config's parameters
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        actions = {}
        for _ in range(200):
            actions = dict(get_action_server_names_and_types_by_node(
                node, node.get_name(), node.get_namespace()))
            if actions:
                break
            executor.spin_once(timeout_sec=0.01)
        action = f"/{name}/{entry['action_ns']}"           # what MoveIt connects to
        assert actions == {action: ['control_msgs/action/FollowJointTrajectory']}
        assert list(node.follow_joint_trajectory.joints) == entry['joints']
        assert list(node.robot.names) == entry['joints']
        executor.shutdown()
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
