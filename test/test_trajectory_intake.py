"""Issue 11, finding 2 through DDS: trajectories taken off DDS by a child process.

``fj_control.nodes.trajectory_intake``: the child forwards each message's CDR bytes
unchanged, refuses oversized ones with their size, is restarted when it dies and exits
when its parent dies (SIGKILL included). Through the controller node (``trajectory_intake:
process``): a trajectory arrives, is accepted and played as through the in-process
subscription; an oversized one is counted and rejected; ticks are answered while a
100,000-point trajectory is taken, decoded and prepared.
"""
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
import rclpy
import rclpy.node
from rclpy.serialization import serialize_message
from trajectory_msgs.msg import JointTrajectory

from fj_control.nodes.trajectory_intake import TrajectoryIntake
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import points_to_trajectory_msg
from test_nodes import MS, NAMES, Drive, Probe, controller, ros  # noqa: F401

TOPIC = '/fj_test/intake_trajectory'


def _wait(condition, what, timeout=60.0):
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.01)


def _trajectory(points: int, names=NAMES) -> JointTrajectory:
    n = len(names)
    return points_to_trajectory_msg(list(names), np.arange(1, points + 1) * 1e-3,
                                    np.zeros((points, n)), np.zeros((points, n)),
                                    np.zeros((points, n)))


@pytest.fixture
def sender():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.node.Node('intake_sender', context=context)
    pub = node.create_publisher(JointTrajectory, TOPIC, qos.TRAJECTORY)
    yield pub
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:                                  # a zombie child of ours counts as gone
        done, _ = os.waitpid(pid, os.WNOHANG)
        return done == 0
    except ChildProcessError:
        return True


def test_child_forwards_bytes_refuses_oversize_and_is_restarted(sender):
    got, large, events = [], [], []
    small, big = serialize_message(_trajectory(10)), serialize_message(_trajectory(2000))
    intake = TrajectoryIntake(TOPIC, 'intake_under_test', max_bytes=len(small) + 100,
                              depth=100, on_trajectory=lambda b, n: got.append(bytes(b)),
                              on_too_large=large.append,
                              on_event=lambda text, level: events.append(level),
                              restart_delay=0.2)
    intake.start()
    try:
        _wait(intake.ready.is_set, 'the child to subscribe')
        _wait(lambda: sender.get_subscription_count() > 0, 'matching')
        sender.publish(small)
        sender.publish(big)
        sender.publish(small)
        _wait(lambda: len(got) == 2 and len(large) == 1, 'the frames')
        assert got == [small, small] and large == [len(big)]
        first = intake.pid
        os.kill(first, signal.SIGKILL)
        _wait(lambda: intake.counters['intake_starts'] == 2 and intake.ready.is_set()
              and intake.pid != first, 'the restart')
        assert intake.counters['intake_deaths'] == 1 and 'error' in events
        # the dead child's reader counts as matched until its lease ends: send until the
        # new one answers (a volatile reader misses what was sent before it matched)
        deadline = time.monotonic() + 60.0
        while len(got) < 3:
            assert time.monotonic() < deadline, 'no frame from the new child'
            sender.publish(small)
            time.sleep(0.2)
        assert got[-1] == small
    finally:
        intake.stop()
    assert not intake.alive and not _alive(intake.pid)


PARENT = textwrap.dedent("""
    import sys, time
    from fj_control.nodes.trajectory_intake import TrajectoryIntake
    intake = TrajectoryIntake('/fj_test/orphan', 'orphan_intake', 1000, 10,
                              lambda b, n: None, lambda n: None, lambda t, l: None)
    intake.start()
    intake.ready.wait(60)
    print(intake.pid, flush=True)
    time.sleep(600)
""")


def test_child_exits_when_its_parent_is_killed():
    parent = subprocess.Popen([sys.executable, '-c', PARENT], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        assert _alive(child)
        parent.kill()
        parent.wait()
        _wait(lambda: not _alive(child), 'the orphaned child to exit', timeout=30.0)
    finally:
        parent.kill()


def _process_controller(ros, **params):
    ctrl = controller(ros, trajectory_intake='process', **params)
    _wait(lambda: ctrl.trajectory_intake.ready.is_set(), 'the intake child')
    return ctrl


def test_controller_with_a_process_intake_accepts_and_rejects_as_in_process(ros):
    ctrl = _process_controller(ros, max_trajectory_points=1000)
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    drive.tick(1 * MS)
    drive.send(_trajectory(2000))                          # over max_trajectory_points
    assert ctrl.counters['trajectories_too_large'] == 1
    assert 'more than a trajectory of max_trajectory_points 1000' in ctrl.last_rejection
    ref = points_to_trajectory_msg(list(NAMES), [0.5], [[0.01, -0.02]])
    drive.send(ref, accepted=True)
    for k in range(2, 700):
        drive.tick(k * MS)
    assert np.allclose(drive.reference(), [0.01, -0.02], atol=1e-12)
    ctrl.publish_diagnostics()
    ros.spin_until(lambda: probe.diagnostics, 'diagnostics')
    values = {kv.key: kv.value for s in probe.diagnostics[-1].status for kv in s.values}
    assert values['trajectory_intake'] == f'process {ctrl.trajectory_intake.pid}'
    assert values['trajectories_too_large'] == '1' and values['intake_forwarded'] == '1'
    intake, first = ctrl.trajectory_intake, ctrl.trajectory_intake.pid
    os.kill(first, signal.SIGKILL)                      # the child dies mid-run
    k = 700
    while not (intake.counters['intake_deaths'] == 1 and intake.ready.is_set()
               and intake.pid != first):
        drive.tick(k * MS)                              # the loop goes on meanwhile
        k += 1
    home = points_to_trajectory_msg(list(NAMES), [0.5], [[0.0, 0.0]])
    while ctrl.trajectory_intake.counters['intake_forwarded'] == 1:   # see the test above
        probe.trajectory.publish(home)
        for _ in range(10):
            drive.tick(k * MS)
            k += 1
        time.sleep(0.01)     # paced: a publish on every tick raised RCLError "cannot
                             # publish data" once, in a loaded full run
    for k in range(k, k + 200):           # copies still in flight arrive and are applied
        drive.tick(k * MS)
    k += 1
    ros.spin_until(lambda: ctrl.preparation_idle, 'the worker')
    ros.spin_until(lambda: ctrl.servo.reference.pending or ctrl.servo.reference.active,
                   'the trajectory')
    for k in range(k, k + 700):
        drive.tick(k * MS)
    assert np.allclose(drive.reference(), [0.0, 0.0], atol=1e-12)
    assert ctrl.servo.counters['ticks'] == k and ctrl.servo.watchdog.state != 'fault'
    pid = intake.pid
    ctrl.destroy_node()
    _wait(lambda: not _alive(pid), 'the child to exit with its node')


def test_ticks_are_answered_while_a_100k_point_trajectory_arrives_through_the_child(ros):
    ctrl = _process_controller(ros, max_trajectory_points=200_000)
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    m = 100_000
    drive.tick(1 * MS)
    stop, published = threading.Event(), threading.Event()

    def publish():                     # another thread, so that ticks go on meanwhile
        probe.trajectory.publish(_trajectory(m))
        published.set()

    threading.Thread(target=publish, daemon=True).start()
    k, during = 2, 0
    reference = ctrl.servo.reference
    while not (reference.pending or reference.active):
        drive.tick(k * MS)
        k += 1
        during += 1
        assert during < 1_000_000 and not stop.is_set()
    drive.tick(k * MS)
    assert published.is_set() and reference.active and reference.sampler.end_time == m * 1e-3
    assert during >= 20, during
    assert ctrl.servo.counters['ticks'] == k


def test_gains_come_through_the_child_and_an_oversized_one_is_refused_on_its_size(ros):
    """The child owns the gains subscription too: a valid message is decoded by the
    worker and applied; a 2-million-value one is refused in the child on its size (the
    controller never deserializes it) and counted; the gains in force stay."""
    from std_msgs.msg import Float64MultiArray
    from test_safety_nodes import gains
    ctrl = _process_controller(ros, mode='robust')
    probe = ros.add(Probe)
    sender = ros.add(rclpy.node.Node, [], node_name='gains_sender')
    publisher = sender.create_publisher(Float64MultiArray, topics.ROBUST_GAINS, qos.LATCHED)
    ros.spin_until(lambda: publisher.get_subscription_count() > 0, 'matching')
    publisher.publish(gains(ratio=(1.5, 1.0)))
    ros.spin_until(lambda: ctrl.servo.gains is not None, 'the gains applied')
    applied = ctrl.servo.gains
    assert np.allclose(applied.inertia_ratio, [1.5, 1.0])
    huge = gains(ratio=(2.0, 1.0))
    huge.data = list(huge.data) + [0.0] * 2_000_000
    publisher.publish(huge)
    ros.spin_until(lambda: ctrl.counters['gains_too_large'] == 1, 'the refusal')
    assert ctrl.servo.counters['rejected_gains'] == 1 and ctrl.servo.gains is applied
    assert ctrl.trajectory_intake.counters['intake_gains'] == 1
    Drive(ros, probe, ctrl).tick(1 * MS)          # the loop answers
