"""FollowJointTrajectory goals, as joint_trajectory_controller (JTC) judges them; no rclpy.

Three steps, each a plain function or class on arrays and times [s]:

1. :func:`validate_goal`: may this goal run? It returns the controller index of each goal
   joint, or raises :class:`GoalRejected` with the action's error code.
   - ``INVALID_JOINTS``: no joint names; duplicates; a name the controller does not
     have; not every controller joint named, unless ``allow_partial_joints``; multi-DOF
     joints.
   - ``INVALID_GOAL``: points that cannot be sampled (none; wrong widths; not finite; times
     not strictly increasing); a non-zero velocity at the last point (JTC's
     ``allow_nonzero_velocity_at_trajectory_end`` false); a position outside its limits
     or a velocity above its maximum (feasibility).
   - ``OLD_HEADER_TIMESTAMP``: a non-zero start stamp such that the trajectory ends
     before ``now``.
2. :func:`goal_tolerances`: the tolerances of a goal. Each requested value is resolved
   against the defaults as JTC resolves them (:func:`resolve_tolerance`: > 0 replaces,
   0 keeps the default, -1 removes it). Unlike JTC, which logs and falls back to the
   defaults, an unknown joint or an illegal (other negative) value rejects the goal with
   ``INVALID_GOAL``: bad input changes nothing.
3. :class:`GoalTracker`: JTC's per-update decision.
   - While ``t`` is before the last point, and on the first update in any case: a path
     tolerance exceeded on any joint aborts with ``PATH_TOLERANCE_VIOLATED``.
   - From the last point's time ``t_end`` on: within the goal tolerance on every joint
     succeeds. Outside it after ``t_end + goal_time`` aborts with
     ``GOAL_TOLERANCE_VIOLATED``. ``goal_time`` 0 waits without limit, as in JTC.

   A tolerance of 0 is not checked. A check fails where ``|error| > tolerance``.

The error codes are those of control_msgs/action/FollowJointTrajectory_Result, copied as
numbers so that the core needs no message package (test_goal_tracking.py compares them).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Mapping, Optional, Sequence

import numpy as np

from fj_control.core.trajectory import TrajectoryPoints, validate_points

SUCCESSFUL = 0
INVALID_GOAL = -1
INVALID_JOINTS = -2
OLD_HEADER_TIMESTAMP = -3
PATH_TOLERANCE_VIOLATED = -4
GOAL_TOLERANCE_VIOLATED = -5

#: JointTolerance's special value: remove the default (the joint may move freely).
ERASE = -1.0
#: JTC's default goal velocity tolerance (constraints.stopped_velocity_tolerance).
STOPPED_VELOCITY_TOLERANCE = 0.01
_ERASE_EPS = float(np.finfo(np.float32).eps)        # JTC compares -1 to float epsilon
_END_VELOCITY_EPS = float(np.finfo(np.float32).eps)  # "non-zero" end velocity


class GoalRejected(ValueError):
    """A goal that is not executed: ``code`` (the action's error code) and ``message``."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


def _per_joint(value, n: int, name: str) -> np.ndarray:
    array = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValueError(f'{name} must be finite and >= 0 per joint, got {array!r}')
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class StateTolerances:
    """|error| bounds per controller joint [rad, rad/s, rad/s^2]; 0 = not checked."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    @classmethod
    def of(cls, n: int, position=0.0, velocity=0.0, acceleration=0.0) -> 'StateTolerances':
        return cls(_per_joint(position, n, 'position'), _per_joint(velocity, n, 'velocity'),
                   _per_joint(acceleration, n, 'acceleration'))

    def violations(self, joints: Sequence[str], error_position, error_velocity=None,
                   error_acceleration=None) -> list[str]:
        """'<joint> <quantity> error <e> > <tolerance>' for every bound exceeded."""
        found = []
        for quantity, bound, error in (('position', self.position, error_position),
                                       ('velocity', self.velocity, error_velocity),
                                       ('acceleration', self.acceleration,
                                        error_acceleration)):
            if error is None:
                continue
            error = np.asarray(error, dtype=float)
            bad = (bound > 0) & ~(np.abs(error) <= bound)        # NaN error violates too
            found += [f'{joints[i]} {quantity} error {error[i]:.6g} > {bound[i]:.6g}'
                      for i in np.flatnonzero(bad)]
        return found


@dataclass(frozen=True, eq=False)
class SegmentTolerances:
    """Path tolerances (while moving), goal tolerances (at the end), goal time [s]."""

    path: StateTolerances
    goal: StateTolerances
    goal_time: float = 0.0


def default_tolerances(joints: Sequence[str], *, goal_time: float = 0.0,
                       stopped_velocity_tolerance: float = STOPPED_VELOCITY_TOLERANCE,
                       trajectory: Optional[Mapping[str, float]] = None,
                       goal: Optional[Mapping[str, float]] = None) -> SegmentTolerances:
    """JTC's defaults from its ``constraints`` parameters.

    ``trajectory[joint]`` is the path position tolerance and ``goal[joint]`` the goal
    position tolerance (0 or absent = not checked). ``stopped_velocity_tolerance`` is the
    goal velocity tolerance of every joint, and ``goal_time`` the time allowed after the
    last point [s].
    """
    n = len(joints)
    for name, given in (('trajectory', trajectory or {}), ('goal', goal or {})):
        unknown = sorted(set(given) - set(joints))
        if unknown:
            raise ValueError(f'{name} tolerances for unknown joints {unknown}')
    if not (np.isfinite(goal_time) and goal_time >= 0):
        raise ValueError(f'goal_time must be finite and >= 0, got {goal_time!r}')
    path = StateTolerances.of(n, [(trajectory or {}).get(j, 0.0) for j in joints])
    at_goal = StateTolerances.of(n, [(goal or {}).get(j, 0.0) for j in joints],
                                 stopped_velocity_tolerance)
    return SegmentTolerances(path, at_goal, float(goal_time))


def resolve_tolerance(default: float, requested: float) -> float:
    """JointTolerance semantics: > 0 replaces, 0 keeps ``default``, -1 removes (0 = none).

    Any other negative or non-finite value raises ``ValueError``.
    """
    requested = float(requested)
    if not np.isfinite(requested):
        raise ValueError(f'tolerance {requested!r} is not finite')
    if requested > 0.0:
        return requested
    if abs(requested - ERASE) < _ERASE_EPS:
        return 0.0
    if requested < 0.0:
        raise ValueError(f'tolerance {requested!r}: only > 0, 0 (default) and -1 (none)')
    return float(default)


@dataclass(frozen=True)
class JointToleranceRequest:
    """One control_msgs/JointTolerance entry of a goal."""

    name: str
    position: float = 0.0
    velocity: float = 0.0
    acceleration: float = 0.0


def _resolved(defaults: StateTolerances, joints: Sequence[str],
              requests: Sequence[JointToleranceRequest], kind: str) -> StateTolerances:
    values = {q: getattr(defaults, q).copy() for q in ('position', 'velocity', 'acceleration')}
    index = {name: i for i, name in enumerate(joints)}
    for request in requests:
        if request.name not in index:
            raise GoalRejected(INVALID_GOAL, f'{kind} names joint {request.name!r}, which '
                               f'this controller does not have ({list(joints)})')
        i = index[request.name]
        for quantity, array in values.items():
            try:
                array[i] = resolve_tolerance(array[i], getattr(request, quantity))
            except ValueError as error:
                raise GoalRejected(INVALID_GOAL, f'{kind} of joint {request.name!r}, '
                                   f'{quantity}: {error}') from None
    return StateTolerances(**{q: _frozen(a) for q, a in values.items()})


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def goal_tolerances(defaults: SegmentTolerances, joints: Sequence[str],
                    path_tolerance: Sequence[JointToleranceRequest] = (),
                    goal_tolerance: Sequence[JointToleranceRequest] = (),
                    goal_time_tolerance: float = 0.0) -> SegmentTolerances:
    """The tolerances a goal runs with: its requests resolved against ``defaults``.

    ``goal_time_tolerance`` [s] follows :func:`resolve_tolerance` as well, as in JTC. An
    unknown joint or an illegal value raises :class:`GoalRejected` (``INVALID_GOAL``).
    """
    try:
        goal_time = resolve_tolerance(defaults.goal_time, goal_time_tolerance)
    except ValueError as error:
        raise GoalRejected(INVALID_GOAL, f'goal_time_tolerance: {error}') from None
    return SegmentTolerances(_resolved(defaults.path, joints, path_tolerance, 'path_tolerance'),
                             _resolved(defaults.goal, joints, goal_tolerance, 'goal_tolerance'),
                             goal_time)


def goal_points(times, positions, velocities=(), accelerations=()) -> TrajectoryPoints:
    """TrajectoryPoints from per-point lists as a JointTrajectory carries them.

    Velocities and accelerations must be given for every point or for none. Ragged or
    non-numeric input raises :class:`GoalRejected` (``INVALID_GOAL``).
    """
    def table(rows, name):
        rows = [list(r) for r in rows]
        if not any(rows):
            return None
        if not all(rows):
            raise GoalRejected(INVALID_GOAL, f'{name} given for some points but not all')
        try:
            return np.array(rows, dtype=float)
        except (TypeError, ValueError):
            raise GoalRejected(INVALID_GOAL, f'{name}: points of different lengths') from None
    try:
        time_array = np.array(list(times), dtype=float)
    except (TypeError, ValueError):
        raise GoalRejected(INVALID_GOAL, 'time_from_start not numeric') from None
    position_table = table(positions, 'positions')
    return TrajectoryPoints(time_array,
                            np.zeros((len(time_array), 0)) if position_table is None
                            else position_table,
                            table(velocities, 'velocities'),
                            table(accelerations, 'accelerations'))


def goal_points_flat(times_ns, fields) -> TrajectoryPoints:
    """:func:`goal_points` from flat arrays, in O(1) Python steps (no loop over points).

    ``times_ns`` (m,) int64 [ns]; ``fields`` three ``(lengths, values)`` pairs (positions,
    velocities, accelerations): ``lengths`` (m,) the size of each point's array and
    ``values`` their concatenation. Same results and reasons as :func:`goal_points`.
    """
    times_ns = np.asarray(times_ns, dtype=np.int64)
    m = len(times_ns)

    def table(lengths, values, name):
        lengths = np.asarray(lengths, dtype=np.int64)
        if not lengths.any():
            return None
        if not lengths.all():
            raise GoalRejected(INVALID_GOAL, f'{name} given for some points but not all')
        width = int(lengths[0])
        if np.any(lengths != width) or len(values) != m * width:
            raise GoalRejected(INVALID_GOAL, f'{name}: points of different lengths')
        return np.array(values, dtype=float).reshape(m, width)
    (p_len, p_val), (v_len, v_val), (a_len, a_val) = fields
    position_table = table(p_len, p_val, 'positions')
    return TrajectoryPoints(times_ns / 1e9,
                            np.zeros((m, 0)) if position_table is None else position_table,
                            table(v_len, v_val, 'velocities'),
                            table(a_len, a_val, 'accelerations'))


def validate_goal(joints: Sequence[str], goal_joints: Sequence[str], points: TrajectoryPoints,
                  *, start_time: float, now: float, allow_partial_joints: bool = False,
                  allow_nonzero_velocity_at_end: bool = False, position_limits=None,
                  max_velocity=None, multi_dof_joints: Sequence[str] = ()) -> np.ndarray:
    """Controller index of each goal joint, or :class:`GoalRejected` (see the module doc).

    ``points`` in ``goal_joints`` order; ``start_time`` the header stamp [s] (0 = start
    now); ``position_limits`` (N, 2) and ``max_velocity`` (N,) in ``joints`` order, or None.
    """
    if multi_dof_joints:
        raise GoalRejected(INVALID_JOINTS, f'multi-DOF joints {list(multi_dof_joints)}: this '
                           'controller has single-DOF joints only')
    if not goal_joints:
        raise GoalRejected(INVALID_JOINTS, 'the goal names no joints')
    if len(set(goal_joints)) != len(goal_joints):
        counts = Counter(goal_joints)                       # O(n), not list.count: O(n^2)
        duplicates = sorted(j for j, c in counts.items() if c > 1)
        raise GoalRejected(INVALID_JOINTS, f'joints named more than once: {duplicates}')
    unknown = [j for j in goal_joints if j not in joints]
    if unknown:
        raise GoalRejected(INVALID_JOINTS, f'joints {unknown} are not this controller\'s '
                           f'({list(joints)})')
    missing = [j for j in joints if j not in goal_joints]
    if missing and not allow_partial_joints:
        raise GoalRejected(INVALID_JOINTS, f'joints {missing} missing from the goal (partial '
                           'goals need allow_partial_joints_goal)')
    index = np.array([list(joints).index(j) for j in goal_joints], dtype=np.intp)

    reason = validate_points(points)
    if not reason and points.positions.shape[1] != len(goal_joints):
        reason = (f'points have {points.positions.shape[1]} positions for '
                  f'{len(goal_joints)} joint names')
    if reason:
        raise GoalRejected(INVALID_GOAL, reason)
    if points.velocities is not None and not allow_nonzero_velocity_at_end:
        end = np.abs(points.velocities[-1]) > _END_VELOCITY_EPS
        if end.any():
            i = int(np.flatnonzero(end)[0])
            value = float(points.velocities[-1, i])
            raise GoalRejected(INVALID_GOAL, f'velocity of the last point of joint '
                               f'{goal_joints[i]} is not zero: {value!r}')
    if position_limits is not None:
        limits = np.asarray(position_limits, dtype=float)[index]
        outside = (points.positions < limits[:, 0]) | (points.positions > limits[:, 1])
        if outside.any():
            k, i = np.argwhere(outside)[0]
            raise GoalRejected(INVALID_GOAL, f'point {k}: joint {goal_joints[i]} position '
                               f'{float(points.positions[k, i])!r} outside its limits '
                               f'[{float(limits[i, 0])}, {float(limits[i, 1])}]')
    if max_velocity is not None and points.velocities is not None:
        bound = np.asarray(max_velocity, dtype=float)[index]
        fast = np.abs(points.velocities) > bound
        if fast.any():
            k, i = np.argwhere(fast)[0]
            raise GoalRejected(INVALID_GOAL, f'point {k}: joint {goal_joints[i]} velocity '
                               f'{float(points.velocities[k, i])!r} above its maximum '
                               f'{float(bound[i])}')
    if start_time != 0.0 and start_time + points.times[-1] < now:
        raise GoalRejected(OLD_HEADER_TIMESTAMP, f'the trajectory starts at {start_time!r} s '
                           f'and ends at {start_time + float(points.times[-1])!r} s, before now '
                           f'({now!r} s)')
    return index


ACTIVE, SUCCEEDED, ABORTED = 'active', 'succeeded', 'aborted'


@dataclass(frozen=True)
class Outcome:
    """A goal's state after an update: ``status`` ACTIVE/SUCCEEDED/ABORTED, result code."""

    status: str
    error_code: int = SUCCESSFUL
    message: str = ''


@dataclass
class GoalTracker:
    """JTC's decision per update for one accepted goal (see the module doc).

    ``end_time`` is the absolute time of the last point [s]. Once SUCCEEDED or ABORTED the
    outcome no longer changes.
    """

    joints: Sequence[str]
    tolerances: SegmentTolerances
    end_time: float
    outcome: Outcome = field(default_factory=lambda: Outcome(ACTIVE))
    _first: bool = True

    def update(self, t: float, error_position, error_velocity=None,
               error_acceleration=None) -> Outcome:
        """Judge the errors (reference - feedback, per controller joint) at time ``t``."""
        if self.outcome.status != ACTIVE:
            return self.outcome
        errors = (error_position, error_velocity, error_acceleration)
        if t < self.end_time or self._first:
            violated = self.tolerances.path.violations(self.joints, *errors)
            self._first = False
            if violated:
                self.outcome = Outcome(ABORTED, PATH_TOLERANCE_VIOLATED,
                                       f'path tolerance violated at t = {t:.6g} s: '
                                       + '; '.join(violated))
                return self.outcome
        if t < self.end_time:
            return self.outcome
        violated = self.tolerances.goal.violations(self.joints, *errors)
        if not violated:
            self.outcome = Outcome(SUCCEEDED)
        elif self.tolerances.goal_time > 0 and t - self.end_time > self.tolerances.goal_time:
            self.outcome = Outcome(ABORTED, GOAL_TOLERANCE_VIOLATED,
                                   f'goal tolerance not reached {t - self.end_time:.6g} s after '
                                   f'the last point (goal_time_tolerance '
                                   f'{self.tolerances.goal_time:.6g} s): '
                                   + '; '.join(violated))
        return self.outcome
