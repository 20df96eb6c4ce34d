"""FollowJointTrajectory goal validation, tolerances and tracking (pure core, JTC semantics)."""
import numpy as np
import pytest

from fj_control.core import goal_tracking as gt
from fj_control.core.goal_tracking import (GoalRejected, GoalTracker, JointToleranceRequest,
                                           default_tolerances, goal_points, goal_tolerances,
                                           resolve_tolerance, validate_goal)

JOINTS = ['axis1', 'axis2', 'axis3']
LIMITS = [[-3.0, 3.0], [-1.0, 2.0], [-2.5, 2.5]]
VMAX = [1.9, 1.5, 1.7]


def points(times=(0.5, 1.0), positions=((0.1, 0.2, 0.3), (0.2, 0.4, 0.6)), velocities=()):
    return goal_points(times, positions, velocities)


def rejected(code, **kwargs):
    arguments = dict(joints=JOINTS, goal_joints=JOINTS, points=points(), start_time=0.0,
                     now=10.0, position_limits=LIMITS, max_velocity=VMAX)
    arguments.update(kwargs)
    with pytest.raises(GoalRejected) as info:
        validate_goal(**arguments)
    assert info.value.code == code
    return info.value.message


def test_codes_are_the_actions():
    from control_msgs.action import FollowJointTrajectory
    result = FollowJointTrajectory.Result
    assert (gt.SUCCESSFUL, gt.INVALID_GOAL, gt.INVALID_JOINTS, gt.OLD_HEADER_TIMESTAMP,
            gt.PATH_TOLERANCE_VIOLATED, gt.GOAL_TOLERANCE_VIOLATED) == (
        result.SUCCESSFUL, result.INVALID_GOAL, result.INVALID_JOINTS,
        result.OLD_HEADER_TIMESTAMP, result.PATH_TOLERANCE_VIOLATED,
        result.GOAL_TOLERANCE_VIOLATED)


def test_a_valid_goal_maps_its_joints_to_the_controllers():
    index = validate_goal(JOINTS, ['axis3', 'axis1', 'axis2'], points(), start_time=0.0,
                          now=5.0, position_limits=LIMITS, max_velocity=VMAX)
    assert index.tolist() == [2, 0, 1]
    partial = validate_goal(JOINTS, ['axis2'], goal_points([1.0], [[0.5]]), start_time=0.0,
                            now=0.0, allow_partial_joints=True)
    assert partial.tolist() == [1]


def test_invalid_joints():
    assert 'no joints' in rejected(gt.INVALID_JOINTS, goal_joints=[])
    assert "['axis9']" in rejected(gt.INVALID_JOINTS, goal_joints=['axis1', 'axis2', 'axis9'])
    assert 'more than once' in rejected(gt.INVALID_JOINTS,
                                        goal_joints=['axis1', 'axis1', 'axis2'])
    assert "['axis3'] missing" in rejected(gt.INVALID_JOINTS, goal_joints=['axis1', 'axis2'],
                                          points=goal_points([1.0], [[0.0, 0.0]]))
    assert 'multi-DOF' in rejected(gt.INVALID_JOINTS, multi_dof_joints=['base'])


def test_invalid_goal():
    assert 'no points' in rejected(gt.INVALID_GOAL, points=goal_points([], []))
    assert 'strictly increasing' in rejected(gt.INVALID_GOAL, points=points(times=(1.0, 1.0)))
    assert '2 positions for 3' in rejected(gt.INVALID_GOAL,
                                           points=goal_points([1.0], [[0.0, 0.0]]))
    assert 'not finite' in rejected(gt.INVALID_GOAL, points=points(
        positions=((0.1, np.nan, 0.3), (0.2, 0.4, 0.6))))
    with pytest.raises(GoalRejected, match='different lengths') as info:
        goal_points([0.5, 1.0], [[0.1, 0.2, 0.3], [0.2, 0.4]])
    assert info.value.code == gt.INVALID_GOAL
    assert 'some points but not all' in str(pytest.raises(
        GoalRejected, goal_points, [0.5, 1.0], [[0, 0, 0], [1, 1, 1]], [[0, 0, 0], []]).value)
    # JTC: the last point must come to rest unless allow_nonzero_velocity_at_end
    moving = points(velocities=((0.1, 0.1, 0.1), (0.0, 0.2, 0.0)))
    assert 'axis2 is not zero: 0.2' in rejected(gt.INVALID_GOAL, points=moving)
    assert validate_goal(JOINTS, JOINTS, moving, start_time=0.0, now=0.0,
                         allow_nonzero_velocity_at_end=True).tolist() == [0, 1, 2]
    # feasibility: limits in the controller's joint order, checked in the goal's order
    assert 'axis2 position 2.5 outside its limits [-1.0, 2.0]' in rejected(
        gt.INVALID_GOAL, goal_joints=['axis2', 'axis1', 'axis3'],
        points=goal_points([1.0], [[2.5, 0.0, 0.0]]))
    assert 'axis3 velocity 1.8 above its maximum 1.7' in rejected(
        gt.INVALID_GOAL, points=points(velocities=((0.0, 0.0, 1.8), (0.0, 0.0, 0.0))))


def test_old_header_timestamp():
    # stamp 8 s + last point 1 s = 9 s < now 10 s: over before it could start
    assert 'ends at 9.0 s' in rejected(gt.OLD_HEADER_TIMESTAMP, start_time=8.0, now=10.0)
    assert validate_goal(JOINTS, JOINTS, points(), start_time=9.5, now=10.0).size == 3
    assert validate_goal(JOINTS, JOINTS, points(), start_time=0.0, now=1e9).size == 3


def test_resolve_tolerance_as_joint_tolerance_defines_it():
    assert resolve_tolerance(0.05, 0.2) == 0.2          # > 0 replaces
    assert resolve_tolerance(0.05, 0.0) == 0.05         # 0 keeps the default
    assert resolve_tolerance(0.05, -1.0) == 0.0         # -1 erases: not checked
    for bad in (-0.5, float('nan'), float('inf')):
        with pytest.raises(ValueError):
            resolve_tolerance(0.05, bad)


def test_goal_tolerances_over_defaults():
    defaults = default_tolerances(JOINTS, goal_time=0.5, trajectory={'axis1': 0.1},
                                  goal={'axis2': 0.01})
    assert defaults.path.position.tolist() == [0.1, 0.0, 0.0]
    assert defaults.goal.position.tolist() == [0.0, 0.01, 0.0]
    assert defaults.goal.velocity.tolist() == [0.01] * 3          # stopped_velocity_tolerance
    got = goal_tolerances(defaults, JOINTS,
                          path_tolerance=[JointToleranceRequest('axis1', -1.0, 0.3),
                                          JointToleranceRequest('axis3', 0.2)],
                          goal_tolerance=[JointToleranceRequest('axis2', 0.0, -1.0, 0.4)],
                          goal_time_tolerance=2.0)
    assert got.path.position.tolist() == [0.0, 0.0, 0.2]
    assert got.path.velocity.tolist() == [0.3, 0.0, 0.0]
    assert got.goal.position.tolist() == [0.0, 0.01, 0.0]
    assert got.goal.velocity.tolist() == [0.01, 0.0, 0.01]
    assert got.goal.acceleration.tolist() == [0.0, 0.4, 0.0]
    assert got.goal_time == 2.0
    assert goal_tolerances(defaults, JOINTS).goal_time == 0.5
    assert defaults.path.position.tolist() == [0.1, 0.0, 0.0]     # defaults unchanged
    with pytest.raises(GoalRejected, match="joint 'axis7'") as info:
        goal_tolerances(defaults, JOINTS, goal_tolerance=[JointToleranceRequest('axis7', 1)])
    assert info.value.code == gt.INVALID_GOAL
    with pytest.raises(GoalRejected, match='velocity'):
        goal_tolerances(defaults, JOINTS, path_tolerance=[JointToleranceRequest('axis1', 0,
                                                                                -0.2)])
    with pytest.raises(GoalRejected, match='goal_time_tolerance'):
        goal_tolerances(defaults, JOINTS, goal_time_tolerance=-3.0)
    with pytest.raises(ValueError, match='unknown joints'):
        default_tolerances(JOINTS, trajectory={'axis8': 0.1})


def tracker(end_time=2.0, goal_time=0.5, path=0.05, goal=0.01):
    tolerances = default_tolerances(JOINTS, goal_time=goal_time,
                                    trajectory={j: path for j in JOINTS},
                                    goal={j: goal for j in JOINTS})
    return GoalTracker(JOINTS, tolerances, end_time)


def test_path_tolerance_aborts_while_moving():
    track = tracker()
    assert track.update(0.0, [0.0, 0.0, 0.0]).status == gt.ACTIVE
    assert track.update(1.0, [0.0, 0.05, 0.0]).status == gt.ACTIVE     # = bound: inside
    outcome = track.update(1.5, [0.0, -0.0501, 0.0])
    assert (outcome.status, outcome.error_code) == (gt.ABORTED, gt.PATH_TOLERANCE_VIOLATED)
    assert 'axis2 position error -0.0501 > 0.05' in outcome.message and 't = 1.5 s' in \
        outcome.message
    assert track.update(1.6, [0.0, 0.0, 0.0]) is outcome                # final stays final


def test_path_tolerance_is_not_checked_after_the_end_but_on_the_first_update():
    late = tracker(end_time=2.0)
    late.update(0.0, [0.0, 0.0, 0.0])
    assert late.update(2.1, [0.0, 0.2, 0.0]).status == gt.ACTIVE        # goal check only
    first = tracker(end_time=2.0)
    assert first.update(3.0, [0.0, 0.2, 0.0]).error_code == gt.PATH_TOLERANCE_VIOLATED


def test_goal_reached_within_the_goal_time():
    track = tracker(end_time=2.0, goal_time=0.5)
    track.update(0.0, [0, 0, 0])
    assert track.update(2.0, [0.02, 0.0, 0.0]).status == gt.ACTIVE      # 0.02 > 0.01
    assert track.update(2.5, [0.02, 0.0, 0.0]).status == gt.ACTIVE      # 0.5 s: not yet late
    assert track.update(2.5001, [0.01, 0.0, 0.0], [0.0, 0.01, 0.0]).status == gt.SUCCEEDED


def test_goal_tolerance_violated_after_the_goal_time():
    track = tracker(end_time=2.0, goal_time=0.5)
    track.update(0.0, [0, 0, 0])
    assert track.update(2.3, [0.0, 0.0, 0.0], [0.0, 0.0, 0.02]).status == gt.ACTIVE
    outcome = track.update(2.51, [0.0, 0.0, 0.0], [0.0, 0.0, 0.02])
    assert outcome.error_code == gt.GOAL_TOLERANCE_VIOLATED
    assert 'axis3 velocity error 0.02 > 0.01' in outcome.message
    assert '0.51 s after the last point' in outcome.message


def test_zero_goal_time_waits_without_limit_and_nan_errors_violate():
    track = tracker(end_time=1.0, goal_time=0.0)
    track.update(0.0, [0, 0, 0])
    assert track.update(1e6, [0.02, 0.0, 0.0]).status == gt.ACTIVE
    assert track.update(1e6 + 1, [0.0, 0.0, 0.0]).status == gt.SUCCEEDED
    nan = tracker()
    assert nan.update(0.0, [0.0, np.nan, 0.0]).error_code == gt.PATH_TOLERANCE_VIOLATED


def test_untoleranced_joints_are_free():
    free = GoalTracker(JOINTS, default_tolerances(JOINTS, stopped_velocity_tolerance=0.0), 1.0)
    assert free.update(0.0, [5.0, -5.0, 9.0], [3.0, 3.0, 3.0]).status == gt.ACTIVE
    assert free.update(1.0, [5.0, -5.0, 9.0], [3.0, 3.0, 3.0]).status == gt.SUCCEEDED
