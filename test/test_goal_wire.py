"""Issue 11: a FollowJointTrajectory goal through ``goal_wire`` gives what ``goal_points`` gives.

The intake child encodes each goal (``encode_goal``) and the controller decodes it
(``decode_goal``) without a loop over points; the in-process server goes the same way.
Property test: for goals with random (also ragged, partly missing, non-finite) point
arrays, the decoded points equal ``goal_tracking.goal_points`` on the message, or both
reject with the same reason. Hostile counts are refused on the header alone.
"""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from builtin_interfaces.msg import Duration
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTolerance
from fj_control.core import goal_tracking as gt
from fj_control.nodes.goal_wire import MAX_GOAL_ENTRIES, decode_goal, encode_goal
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

values = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def goals(draw):
    m = draw(st.integers(0, 6))
    width = draw(st.integers(0, 3))
    points = []
    for k in range(m):
        point = JointTrajectoryPoint()
        for field in ('positions', 'velocities', 'accelerations'):
            size = draw(st.sampled_from([0, width, width, width + 1]))
            setattr(point, field, draw(st.lists(values, min_size=size, max_size=size)))
        point.time_from_start = Duration(sec=draw(st.integers(-2, 3)),
                                         nanosec=draw(st.integers(0, 999_999_999)))
        points.append(point)
    trajectory = JointTrajectory(joint_names=draw(st.lists(st.text(max_size=5), max_size=4)),
                                 points=points)
    trajectory.header.stamp.sec = draw(st.integers(-5, 5))
    trajectory.header.stamp.nanosec = draw(st.integers(0, 999_999_999))
    tolerance = st.builds(JointTolerance, name=st.text(max_size=4), position=values,
                          velocity=values, acceleration=values)
    return FollowJointTrajectory.Goal(
        trajectory=trajectory, path_tolerance=draw(st.lists(tolerance, max_size=2)),
        goal_tolerance=draw(st.lists(tolerance, max_size=2)),
        goal_time_tolerance=Duration(sec=draw(st.integers(0, 3)), nanosec=5))


def _same(a, b):
    if a is None or b is None:
        return a is None and b is None
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


@settings(max_examples=300, deadline=None)
@given(goals())
def test_decoded_goal_equals_goal_points_or_both_reject_alike(request):
    trajectory = request.trajectory
    expected, reason = None, None
    try:
        expected = gt.goal_points(
            [(q.time_from_start.sec * 10**9 + q.time_from_start.nanosec) / 1e9
             for q in trajectory.points],
            [q.positions for q in trajectory.points], [q.velocities for q in trajectory.points],
            [q.accelerations for q in trajectory.points])
    except gt.GoalRejected as rejected:
        reason = (rejected.code, rejected.message)
    try:
        fields = decode_goal(encode_goal(request, 100, MAX_GOAL_ENTRIES), 100, MAX_GOAL_ENTRIES)
    except gt.GoalRejected as rejected:
        assert reason == (rejected.code, rejected.message)
        return
    assert reason is None
    got = fields.points
    assert np.array_equal(got.times, expected.times)
    for name in ('positions', 'velocities', 'accelerations'):
        assert _same(getattr(got, name), getattr(expected, name)), name
    assert fields.names == tuple(trajectory.joint_names)
    assert fields.stamp_ns == trajectory.header.stamp.sec * 10**9 + trajectory.header.stamp.nanosec
    assert fields.goal_time_tolerance == (request.goal_time_tolerance.sec * 10**9 + 5) / 1e9
    for wire, message in ((fields.path_tolerance, request.path_tolerance),
                          (fields.goal_tolerance, request.goal_tolerance)):
        assert [t.name for t in wire] == [t.name for t in message]
        assert np.array_equal([[t.position, t.velocity, t.acceleration] for t in wire],
                              [[t.position, t.velocity, t.acceleration] for t in message],
                              equal_nan=True)


def _request(points=3, names=('axis1', 'axis2')):
    trajectory = JointTrajectory(joint_names=list(names), points=[
        JointTrajectoryPoint(positions=[0.0] * 2, time_from_start=Duration(sec=k + 1))
        for k in range(points)])
    return FollowJointTrajectory.Goal(trajectory=trajectory)


def test_too_many_points_are_refused_on_the_header_alone():
    payload = encode_goal(_request(points=11), max_points=10, max_names=MAX_GOAL_ENTRIES)
    assert len(payload) < 400                               # no arrays encoded
    with pytest.raises(gt.GoalRejected) as rejected:
        decode_goal(payload, 10, MAX_GOAL_ENTRIES)
    assert rejected.value.code == gt.INVALID_GOAL
    assert rejected.value.message == '11 points, more than max_trajectory_points 10'


def test_twenty_thousand_names_are_refused_on_their_count():
    payload = encode_goal(_request(names=['axis1'] * 20_000), 10, MAX_GOAL_ENTRIES)
    assert len(payload) < 400
    with pytest.raises(gt.GoalRejected) as rejected:
        decode_goal(payload, 10, MAX_GOAL_ENTRIES)
    assert rejected.value.code == gt.INVALID_JOINTS
    assert '20000 joint names' in rejected.value.message


def test_duplicate_names_are_found_in_linear_time_with_their_names():
    names = [f'j{k}' for k in range(500)] * 2
    points = gt.goal_points([1.0], [[0.0] * len(names)])
    with pytest.raises(gt.GoalRejected) as rejected:
        gt.validate_goal(names[:500], names, points, start_time=0.0, now=0.0)
    assert rejected.value.code == gt.INVALID_JOINTS
    assert rejected.value.message.startswith("joints named more than once: ['j0', 'j1'")
