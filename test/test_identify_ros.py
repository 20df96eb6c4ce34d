"""fj-identify through the ROS topics: the plant node (lockstep) and the identifier node."""
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from fj_control.core.params import load_robot  # noqa: E402
from fj_control.identify import cli, output  # noqa: E402
from fj_control.identify.experiment import Settings  # noqa: E402
from fj_control.identify.runner import IdentifierNode, spin_until  # noqa: E402
from fj_msgs_py import qos, topics  # noqa: E402
from fj_msgs_py.convert import make_joint_state  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TRUE = ROOT / 'config' / 'examples' / 'true_robot.yaml'


@pytest.mark.timeout(600)
def test_sim_through_the_plant_node(tmp_path):
    """The example true robot, axis 1: done-when accuracy, and the three outputs."""
    code = cli.main(['sim', '--true-params', str(TRUE), '--joint', 'axis1', '--periods', '3',
                     '--period-s', '1.0', '--out', str(tmp_path)])
    assert code == 0
    identified = output.read_identified(tmp_path / 'identified.yaml')['axis1']
    truth = output.joint_truth(load_robot(TRUE).joints[0])
    assert identified['stiffness'] == pytest.approx(truth['stiffness'], rel=0.03)
    assert identified['link_inertia'] == pytest.approx(truth['link_inertia'], rel=0.03)
    assert identified['motor_inertia'] == pytest.approx(truth['motor_inertia'], rel=0.05)
    rows = (tmp_path / 'identification.csv').read_text().splitlines()
    assert rows[0] == ','.join(output.CSV_COLUMNS)
    by_name = {r.split(',')[2]: float(r.split(',')[3]) for r in rows[1:]}
    for name in ('resonance_hz', 'antiresonance_hz'):
        assert by_name[name] == pytest.approx(truth[name], rel=0.01)
    assert (tmp_path / 'bode_axis1.png').stat().st_size > 10_000
    record = np.load(tmp_path / 'run_axis1.npz')
    assert record['abort_reason'] == ''
    # the file overlays config/robot.yaml as ROS parameters
    doc = yaml.safe_load((tmp_path / 'identified.yaml').read_text())
    assert set(doc['/**']['ros__parameters']) == {'axis1'}


def test_refused_amplitude_writes_nothing(tmp_path):
    code = cli.main(['sim', '--true-params', str(TRUE), '--joint', 'axis1', '--amplitude',
                     '500', '--direct', '--out', str(tmp_path)])
    assert code == 3
    assert not (tmp_path / 'identified.yaml').exists()


def test_unknown_joint_is_a_clear_error(tmp_path, capsys):
    assert cli.main(['sim', '--true-params', str(TRUE), '--joint', 'axis9', '--direct',
                     '--out', str(tmp_path)]) == 2
    assert 'axis9' in capsys.readouterr().err


def test_node_aborts_on_an_encoder_message_without_its_joints():
    robot = load_robot()
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        node = IdentifierNode(robot, Settings(joint='axis1', periods=3, period_s=1.0),
                              context=context, start_parameter_services=False)
        source = rclpy.create_node('encoders', context=context)
        torques = []
        source.create_subscription(JointState, topics.TORQUE_COMMAND,
                                   lambda m: torques.append(np.array(m.effort)),
                                   qos.CONTROL_STREAM)
        pub = source.create_publisher(JointState, topics.MOTOR_ENCODERS, qos.CONTROL_STREAM)
        executor.add_node(node)
        executor.add_node(source)
        spin_until(executor, lambda: pub.get_subscription_count() > 0, 10.0, 'discovery')
        zeros = np.zeros(6)
        for k in range(3):
            pub.publish(make_joint_state(robot.names, k * 1_000_000, position=zeros))
            spin_until(executor, lambda: len(torques) > k, 10.0, 'a torque')
        assert not node.run.aborted and np.all(np.isfinite(torques[-1]))
        pub.publish(make_joint_state(robot.names[:5], 3_000_000, position=zeros[:5]))
        spin_until(executor, lambda: node.run.aborted, 10.0, 'the abort')
        assert 'encoder lost' in node.run.abort_reason
        source.destroy_node()
        node.destroy_node()
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=context)


def test_gain_server_designs_from_identified_yaml(tmp_path):
    """identified.yaml as an extra --params-file after robot.yaml: the node's robot has it."""
    from fj_control.nodes.gain_server_node import GainServerNode
    path = tmp_path / 'identified.yaml'
    output.write_identified(path, {'axis1': {'stiffness': 1.9e6, 'link_inertia': 1357.0,
                                             'motor_inertia': 0.00886}})
    context = rclpy.Context()
    rclpy.init(context=context)
    node = None
    try:
        node = GainServerNode(context=context, start_parameter_services=False, cli_args=[
            '--ros-args', '--params-file', str(ROOT / 'config' / 'robot.yaml'),
            '--params-file', str(path)])
        axis1, axis2 = node.robot.joints[0], node.robot.joints[1]
        assert (axis1.stiffness, axis1.link_inertia, axis1.motor_inertia) == \
            (1.9e6, 1357.0, 0.00886)
        assert axis1.gear_ratio == 200.0 and axis2 == load_robot().joints[1]
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
