"""`fj-identify ros` against the shipped plant node, each in its own process (lockstep).

The plant node runs as ``python -m fj_control.nodes.plant_node`` with the example true
robot as its parameter file; ``fj-identify ros`` (another process) takes the controller's
place on the topics, knowing only config/robot.yaml. Lockstep makes the run the same
sequence of states as the in-process ``fj-identify sim``, so the done-when accuracy holds
(K, J_L within 3 %, J_m within 5 %, f_r and f_a within 1 %: the identified values are
within 0.7 % on this run, see docs/identification.md).
"""
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from fj_control.core.params import load_robot
from fj_control.identify import output

ROOT = Path(__file__).resolve().parents[1]
TRUE = ROOT / 'config' / 'examples' / 'true_robot.yaml'


def _env():
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return env


def _plant(*extra):
    return subprocess.Popen(
        [sys.executable, '-m', 'fj_control.nodes.plant_node', '--ros-args',
         '--params-file', str(TRUE), '-p', 'plant_model:=decoupled', *extra],
        env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True)


def _stop(proc):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.stdout.read() if proc.stdout else ''


@pytest.mark.timeout(900)
def test_ros_against_the_plant_node_process(tmp_path):
    plant = _plant('-p', 'sim_mode:=lockstep')
    try:
        ident = subprocess.run(
            [sys.executable, '-m', 'fj_control.identify.cli', 'ros', '--joint', 'axis1',
             '--periods', '3', '--period-s', '1.0', '--watchdog-s', '60',
             '--out', str(tmp_path)],
            env=_env(), capture_output=True, text=True, timeout=800)
    finally:
        plant_log = _stop(plant)
    assert ident.returncode == 0, ident.stdout + ident.stderr + plant_log
    identified = output.read_identified(tmp_path / 'identified.yaml')['axis1']
    truth = output.joint_truth(load_robot(TRUE).joints[0])
    assert identified['stiffness'] == pytest.approx(truth['stiffness'], rel=0.03)
    assert identified['link_inertia'] == pytest.approx(truth['link_inertia'], rel=0.03)
    assert identified['motor_inertia'] == pytest.approx(truth['motor_inertia'], rel=0.05)
    rows = (tmp_path / 'identification.csv').read_text().splitlines()[1:]
    by_name = {r.split(',')[2]: float(r.split(',')[3]) for r in rows}
    for name in ('resonance_hz', 'antiresonance_hz'):
        assert by_name[name] == pytest.approx(truth[name], rel=0.01)


@pytest.mark.timeout(300)
def test_ros_refuses_while_a_controller_publishes(tmp_path):
    """A second torque publisher (a controller still up): refused before any torque is sent."""
    import rclpy
    from sensor_msgs.msg import JointState

    from fj_control.identify import cli
    from fj_msgs_py import qos, topics
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('fake_controller', context=context)
    node.create_publisher(JointState, topics.TORQUE_COMMAND, qos.CONTROL_STREAM)
    try:
        code = cli.main(['ros', '--joint', 'axis1', '--periods', '3', '--period-s', '1.0',
                         '--out', str(tmp_path)])
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert code == 3
    assert not (tmp_path / 'identified.yaml').exists()
