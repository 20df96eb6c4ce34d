"""Issue 11, findings 5 and 7: the shipped controller as a separate process.

* SIGINT / SIGTERM mid-motion, and an uncaught exception in a callback: zero torque is
  published before the process leaves (counted on the test's subscriber).
* A bad parameter file or value: exit status 2 and one line naming the file, the key
  and the reason, no traceback (``--debug`` adds it).

The wall clock appears only as guards against a hang.
"""
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import rclpy
import rclpy.node
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from fj_control.core.params import load_robot
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import make_joint_state, points_to_trajectory_msg

ROBOT = load_robot()
NAMES = list(ROBOT.names)
N = len(NAMES)
BOOM = textwrap.dedent('''
    import sys
    from fj_control.nodes import run_node
    from fj_control.nodes.controller_node import ControllerNode

    class Boom(ControllerNode):
        def _on_encoders(self, msg):
            super()._on_encoders(msg)
            if self.servo.counters['ticks'] >= 30:
                raise RuntimeError('injected fault in the encoder callback')

    run_node(Boom, sys.argv, events=True)
''')


def _controller(*extra, script=None):
    command = [sys.executable] + (['-c', script] if script else
                                  ['-m', 'fj_control.nodes.controller_node'])
    return subprocess.Popen(command + ['--ros-args', '-p', 'mode:=conventional', '-p',
                                       'watchdog_periods:=100000'] + list(extra),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ))


class Drive:
    """Encoder ticks at the probe's clock, the torques that come back."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.node.Node('drive', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.torques = []
        self.node.create_subscription(JointState, topics.TORQUE_COMMAND, self.torques.append,
                                      QoSProfile(depth=10_000))
        self.encoders = self.node.create_publisher(JointState, topics.MOTOR_ENCODERS,
                                                   qos.CONTROL_STREAM)
        self.trajectory = self.node.create_publisher(JointTrajectory, topics.JOINT_TRAJECTORY,
                                                     qos.TRAJECTORY)

    def spin_until(self, condition, what, timeout=60.0):
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            self.executor.spin_once(timeout_sec=0.01)

    def tick(self, position):
        count = len(self.torques)
        stamp = self.node.get_clock().now().nanoseconds
        self.encoders.publish(make_joint_state(NAMES, stamp, position=position,
                                               velocity=np.zeros(N)))
        self.spin_until(lambda: len(self.torques) > count, 'the answer', timeout=20.0)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _run_motion(drive, process):
    drive.spin_until(lambda: drive.encoders.get_subscription_count() > 0
                     and drive.trajectory.get_subscription_count() > 0
                     and drive.node.count_publishers(topics.TORQUE_COMMAND) > 0,
                     'the controller process')
    for _ in range(5):
        drive.tick(np.zeros(N))
    goal = np.full((1, N), 0.01)
    drive.trajectory.publish(points_to_trajectory_msg(NAMES, [0.5], goal, np.zeros((1, N)),
                                                      np.zeros((1, N))))
    assert drive.trajectory.wait_for_all_acked(Duration(seconds=10))
    moving = 0
    for _ in range(400):
        drive.tick(np.zeros(N))           # the robot "does not follow": torque builds up
        moving += bool(np.any(np.asarray(drive.torques[-1].effort)))
        if moving >= 20:
            break
    assert moving >= 20, 'no motion torque'
    assert process.poll() is None


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_mid_motion_ends_with_zero_torque(signum):
    process = _controller()
    drive = Drive()
    try:
        _run_motion(drive, process)
        count = len(drive.torques)
        process.send_signal(signum)
        drive.spin_until(lambda: process.poll() is not None, 'the exit')
        for _ in range(100):
            drive.executor.spin_once(timeout_sec=0.01)
        assert len(drive.torques) == count + 3, process.stderr.read()
        after = [np.asarray(m.effort) for m in drive.torques[count:]]
        assert process.returncode == 0, process.stderr.read()
        assert len(after) == 3 and all(np.all(e == 0.0) for e in after)
    finally:
        if process.poll() is None:
            process.kill()
        drive.close()


def test_an_uncaught_exception_ends_with_zero_torque_and_a_nonzero_status():
    process = _controller(script=BOOM)
    drive = Drive()
    try:
        drive.spin_until(lambda: drive.encoders.get_subscription_count() > 0,
                         'the controller process')
        ticks = 0
        while process.poll() is None and ticks < 200:
            count = len(drive.torques)
            stamp = drive.node.get_clock().now().nanoseconds
            drive.encoders.publish(make_joint_state(NAMES, stamp, position=np.zeros(N),
                                                    velocity=np.zeros(N)))
            drive.spin_until(lambda: len(drive.torques) > count or process.poll() is not None,
                             'an answer or the exit', 10.0)
            ticks += 1
        drive.spin_until(lambda: process.poll() is not None, 'the exit')
        drive.spin_until(lambda: len(drive.torques) >= 33, 'the zero torques', 5.0)
        stderr = process.stderr.read()
        assert process.returncode != 0 and 'injected fault' in stderr
        assert len(drive.torques) == 30 + 3        # 30 answers, then 3 zero torques
        assert all(np.all(np.asarray(m.effort) == 0.0) for m in drive.torques[30:])
    finally:
        if process.poll() is None:
            process.kill()
        drive.close()


# ------------------------------------------------------------- finding 7 ---

BAD_FILES = {
    'range': ('controller:\n  ros__parameters:\n    watchdog_periods: 0\n',
              'watchdog_periods out of range'),
    'robot': ('controller:\n  ros__parameters:\n    axis1.stiffness: -1.0\n',
              "joint 'axis1': stiffness must be a positive finite number, got -1.0"),
    'yaml': ('controller:\n  ros__parameters:\n    mode: [1, 2\n', "Couldn't parse params file"),
    'choice': ('controller:\n  ros__parameters:\n    infeasible: maybe\n',
               "parameter 'infeasible' must be one of ['reject', 'scale']"),
}


@pytest.mark.parametrize('case', list(BAD_FILES))
def test_a_bad_parameter_file_is_one_line_and_status_2(tmp_path, case):
    text, reason = BAD_FILES[case]
    path = tmp_path / f'{case}.yaml'
    path.write_text(text)
    process = _controller('--params-file', str(path))
    _, stderr = process.communicate(timeout=120)
    ours = [line for line in stderr.splitlines() if 'start-up failed' in line]
    assert process.returncode == 2 and 'Traceback' not in stderr, stderr
    assert len(ours) == 1 and ours[0].startswith(f'controller: start-up failed (parameter '
                                                 f'file {path})')
    assert reason in ours[0]
    other = [line for line in stderr.splitlines()
             if line not in ours and not line.startswith('[ERROR] [')]   # rcl's own log line
    assert other == []


def test_debug_shows_the_traceback_too(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text(BAD_FILES['range'][0])
    process = _controller('--params-file', str(path), '--debug')
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 2 and 'Traceback' in stderr
    assert stderr.strip().splitlines()[-1].startswith('controller: start-up failed')
