"""A FollowJointTrajectory goal as flat bytes: what crosses from the intake child to the controller.

Why (docs/safety.md, "FollowJointTrajectory goals"): rclpy's action server takes a goal with
its typed deserialization, 31 us per point with six joints, holding the interpreter; a
100,000-point goal taken in the controller's process stopped its torque for 4 s. With
``trajectory_intake: process`` the action server lives in the intake child, which pays
that cost, and hands the controller this encoding, which the controller reads in O(1)
Python steps (``numpy.frombuffer`` views; no loop over points or names beyond the bounds).
The in-process server (``trajectory_intake: thread``) goes through the same encoding, so
both modes judge a goal by the same code.

Layout (little-endian)::

    uint32 header length h, then h bytes of JSON:
        points m, names (or null when over max_names), names_count, stamp_ns,
        multi_dof names, component (bool), path / goal tolerances [[name, p, v, a], ...]
        (or null when over max_names), goal_time_s, arrays (bool: false when m is over
        max_points or the names over max_names: nothing else was encoded)
    if arrays: int64[m] time_from_start [ns], then for positions, velocities and
        accelerations: uint32[m] lengths, float64[sum of lengths] values.
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass

import numpy as np

from fj_control.core import goal_tracking as gt
from fj_control.core.trajectory import TrajectoryPoints

NS_PER_S = 1_000_000_000
_U32 = struct.Struct('<I')
_FIELDS = ('positions', 'velocities', 'accelerations')
#: Most joint names (and multi-DOF names, and tolerance entries of each kind) a goal may
#: carry: a valid goal names each of the controller's joints at most once; beyond this the
#: goal is refused on its count, before anything is built from the names.
MAX_GOAL_ENTRIES = 1000


@dataclass(frozen=True)
class GoalFields:
    """A decoded goal: what ``FollowJointTrajectoryServer`` judges."""

    names: tuple
    points: TrajectoryPoints
    stamp_ns: int
    multi_dof_names: tuple
    path_tolerance: tuple          # of gt.JointToleranceRequest
    goal_tolerance: tuple
    goal_time_tolerance: float     # [s]


def _duration_ns(duration) -> int:
    return int(duration.sec) * NS_PER_S + int(duration.nanosec)


def _tolerances(entries, limit: int):
    if len(entries) > limit:
        return None
    return [[str(t.name), float(t.position), float(t.velocity), float(t.acceleration)]
            for t in entries]


def encode_goal(request, max_points: int, max_names: int) -> bytes:
    """The bytes of a ``FollowJointTrajectory.Goal`` (any object with its fields).

    Over ``max_points`` points, or over ``max_names`` joint names, multi-DOF names or
    tolerances, only the header is encoded (the counts), so a hostile goal costs O(bounds).
    """
    trajectory = request.trajectory
    points = trajectory.points
    m, names = len(points), trajectory.joint_names
    multi_dof = request.multi_dof_trajectory.joint_names
    small = len(names) <= max_names
    header = dict(
        points=m, names=[str(x) for x in names] if small else None, names_count=len(names),
        stamp_ns=_duration_ns(trajectory.header.stamp),
        multi_dof=[str(x) for x in multi_dof[:max_names]],
        component=bool(len(request.component_path_tolerance)
                       or len(request.component_goal_tolerance)),
        path=_tolerances(request.path_tolerance, max_names),
        goal=_tolerances(request.goal_tolerance, max_names),
        goal_time_s=_duration_ns(request.goal_time_tolerance) / NS_PER_S)
    header['arrays'] = bool(m <= max_points and small)
    text = json.dumps(header).encode()
    parts = [_U32.pack(len(text)), text]
    if header['arrays']:
        parts.append(np.fromiter((_duration_ns(q.time_from_start) for q in points),
                                 dtype='<i8', count=m).tobytes())
        for field in _FIELDS:
            columns = [getattr(q, field) for q in points]
            parts.append(np.fromiter((len(c) for c in columns), dtype='<u4', count=m).tobytes())
            parts.append(np.array([v for c in columns for v in c], dtype='<f8').tobytes()
                         if not all(hasattr(c, 'tobytes') for c in columns)
                         else b''.join(c.tobytes() for c in columns))
    return b''.join(parts)


def decode_goal(payload, max_points: int, max_names: int) -> GoalFields:
    """The goal in ``payload`` (``encode_goal``'s bytes), or :class:`gt.GoalRejected`.

    Checks, in this order: the point count (``INVALID_GOAL``), component tolerances
    (``INVALID_GOAL``), the name count (``INVALID_JOINTS``), the tolerance counts
    (``INVALID_GOAL``), then the point tables as :func:`gt.goal_points` checks them."""
    view = memoryview(payload)
    (size,) = _U32.unpack_from(view, 0)
    header = json.loads(bytes(view[4:4 + size]))
    m = int(header['points'])
    if m > max_points:
        raise gt.GoalRejected(gt.INVALID_GOAL,
                              f'{m} points, more than max_trajectory_points {max_points}')
    if header['component']:
        raise gt.GoalRejected(gt.INVALID_GOAL, 'component tolerances (multi-DOF joints) '
                              'are not supported')
    if header['names'] is None or header['names_count'] > max_names:
        raise gt.GoalRejected(gt.INVALID_JOINTS, f"{header['names_count']} joint names, more "
                              f'than the {max_names} this controller can take')
    for key in ('path', 'goal'):
        if header[key] is None:
            raise gt.GoalRejected(gt.INVALID_GOAL, f'more than {max_names} {key}_tolerance '
                                  'entries')
    offset = 4 + size
    times = np.frombuffer(view, dtype='<i8', count=m, offset=offset)
    offset += 8 * m
    fields = []
    for _ in _FIELDS:
        lengths = np.frombuffer(view, dtype='<u4', count=m, offset=offset)
        offset += 4 * m
        count = int(lengths.sum(dtype=np.int64))
        values = np.frombuffer(view, dtype='<f8', count=count, offset=offset)
        offset += 8 * count
        fields.append((lengths, values))
    points = gt.goal_points_flat(times, fields)

    def requests(rows):
        return tuple(gt.JointToleranceRequest(*row) for row in rows)
    return GoalFields(tuple(header['names']), points, int(header['stamp_ns']),
                      tuple(header['multi_dof']), requests(header['path']),
                      requests(header['goal']), float(header['goal_time_s']))


__all__ = ['GoalFields', 'MAX_GOAL_ENTRIES', 'decode_goal', 'encode_goal']
