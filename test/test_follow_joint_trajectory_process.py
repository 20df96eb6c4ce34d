"""Issue 11: the FollowJointTrajectory tests again, with the action server in the intake child.

With ``trajectory_intake: process`` rclpy's typed take of a goal happens in the child
(``nodes/trajectory_intake.py``), which forwards it as ``goal_wire`` bytes; feedback and
the end go back over its stdin. Every test of test_follow_joint_trajectory.py that drives
the action through a client runs here unchanged against that layout: same codes, same
references, same counters. Below, the tick goes on while a 100,000-point goal is taken.
"""
import threading

import numpy as np
import pytest

import test_follow_joint_trajectory as fjt
from test_follow_joint_trajectory import Rig, goal
from test_nodes import MS, NAMES, ros  # noqa: F401
from fj_msgs_py.convert import points_to_trajectory_msg


@pytest.fixture(autouse=True)
def _process_intake(monkeypatch):
    monkeypatch.setattr(fjt, 'INTAKE', 'process')


_SHARED = [name for name in dir(fjt) if name.startswith('test_') and name not in (
    'test_jerk_limited_stop_reaches_rest_within_the_bounds',      # no action server
    'test_teardown_leaves_no_action_server_in_the_graph')]        # builds its own node
for _name in _SHARED:
    globals()[_name] = getattr(fjt, _name)


def test_the_intake_child_hosts_the_action_server_and_counts_its_goals(ros):
    rig = Rig(ros)
    assert rig.ctrl.follow_joint_trajectory._server is None      # none in this process
    response, _ = rig.run(rig.send(goal(fjt.move(goal=(0.02, -0.02), duration=0.3))))
    assert response.status == fjt.SUCCEEDED
    intake = rig.ctrl.trajectory_intake
    assert intake.counters['intake_goals'] == 1
    assert intake.counters['intake_feedback_dropped'] == 0


def test_ticks_are_answered_while_a_100k_point_goal_is_taken_by_the_child(ros):
    """The goal is accepted and played; the controller answered every tick sent while the
    child took it (rclpy's typed take: seconds for 100,000 points) and forwarded it."""
    m = 100_000
    rig = Rig(ros, max_trajectory_points=200_000)
    n = len(NAMES)
    times = np.arange(1, m + 1) * 1e-3
    positions = np.zeros((m, n))
    positions[:, 0] = 0.01 * (1 - np.cos(np.pi * times / times[-1])) / 2
    trajectory = points_to_trajectory_msg(list(NAMES), times, positions)
    sent = threading.Event()
    future = []

    def send():                      # another thread, so that ticks go on meanwhile
        future.append(rig.client.send_goal_async(goal(trajectory)))
        sent.set()
    threading.Thread(target=send, daemon=True).start()
    reference, during = rig.ctrl.servo.reference, 0
    while not (reference.pending or reference.active):
        rig.tick()
        during += 1
        assert during < 1_000_000
    rig.tick()
    assert sent.is_set() and future[0].done() and future[0].result().accepted
    assert reference.active and reference.sampler.end_time == pytest.approx(m * 1e-3)
    assert during >= 20, during              # ticks went on while it was taken
    assert rig.ctrl.servo.counters['ticks'] == len(rig.torques)
    assert rig.ctrl.trajectory_intake.counters['intake_goals'] == 1
