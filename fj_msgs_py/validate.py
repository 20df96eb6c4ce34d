"""Gatekeepers for incoming messages: each returns '' when acceptable, else the reason.

They never raise on anything a message contains (a reason string instead);
they raise ``ValueError`` only for bad *arguments* (configuration), which is
a programming error that must not hide behind a rejected message.

Partial trajectories are rejected: a trajectory must name every configured
joint exactly once. (JTC lets unnamed joints hold; here the hold position
would have to come from the controller's state, and the robust input
modification shapes all joints' references from one time base, so one
message that says everything is simpler and safer. A sender that wants a
joint to hold repeats its current position.)
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from fj_msgs_py.convert import (GAIN_FIELDS, ContractError, ParsedTrajectory, all_finite,
                                as_name_index, msg_to_gains, parse_trajectory_arrays)

_JOINT_STATE_FIELDS = ('position', 'velocity', 'effort')


def _limits(position_limits, n: int) -> np.ndarray:
    limits = np.asarray(position_limits, dtype=np.float64)
    if limits.shape != (n, 2) or not (limits[:, 0] <= limits[:, 1]).all():
        raise ValueError(f'position_limits must be ({n}, 2) rows of [low, high], got {limits!r}')
    return limits


def parse_trajectory(msg: JointTrajectory, joint_names,
                     position_limits) -> tuple[ParsedTrajectory | None, str]:
    """``(parsed, '')`` for an acceptable trajectory, else ``(None, reason)``; one pass.

    ``position_limits`` (N, 2) [rad] link side, rows in ``joint_names`` order,
    inclusive. Checks, in this order: joint_names and points present; no
    duplicate, unknown or missing joint names; per point, positions of full
    length and velocities/accelerations/effort empty or full length, present in
    every point or in none; every value finite; time_from_start non-negative
    and strictly increasing (the first may be 0); header.stamp non-negative;
    every position target within its joint's limits.
    """
    names = as_name_index(joint_names)
    limits = _limits(position_limits, len(names))
    try:
        parsed, reason = parse_trajectory_arrays(msg, names)
    except Exception as exc:  # noqa: BLE001 - a wrong message type must not raise either
        return None, f'malformed trajectory message: {type(exc).__name__}: {exc}'
    if reason:
        return None, reason
    reason = check_limits(parsed, names, limits)
    return (None, reason) if reason else (parsed, '')


def check_limits(parsed: ParsedTrajectory, joint_names, position_limits) -> str:
    """'' if every position target of ``parsed`` is inside its joint's limits (inclusive)."""
    names = as_name_index(joint_names)
    limits = _limits(position_limits, len(names))
    low, high = limits[:, 0], limits[:, 1]
    outside = (parsed.positions < low) | (parsed.positions > high)
    if outside.any():
        k, i = np.argwhere(outside)[0]
        return (f'point {k}: joint {names.names[i]} position {parsed.positions[k, i]} '
                f'outside its limits [{low[i]}, {high[i]}]')
    return ''


def validate_trajectory(msg: JointTrajectory, joint_names, position_limits) -> str:
    """'' if ``msg`` may be executed, else why not (see ``parse_trajectory`` for the checks)."""
    return parse_trajectory(msg, joint_names, position_limits)[1]


def validate_joint_state(msg: JointState, expected_names,
                         need: Sequence[str] = ('position', 'velocity'),
                         require_stamp: bool = False) -> str:
    """'' if ``msg`` names exactly the expected joints and carries finite ``need`` fields.

    ``expected_names`` is a ``NameIndex`` (fast: the name check is a list
    compare, and the index is then cached for ``joint_state_to_arrays``) or a
    sequence. Every field must be empty or as long as ``name``; the fields in
    ``need`` must be present and finite (others are not checked for values).
    """
    for label in need:
        if label not in _JOINT_STATE_FIELDS:
            raise ValueError(f'need: {label!r} is not one of {_JOINT_STATE_FIELDS}')
    index = as_name_index(expected_names)
    try:
        names = msg.name
        if not names:
            return 'no joint names'
        try:
            index.index_for(names)
        except ContractError as exc:
            return str(exc)
        n = len(names)
        if n != len(index):
            unknown = [name for name in names if name not in index.names]
            return f'unknown joint names {unknown} (expected: {list(index.names)})'
        for label in _JOINT_STATE_FIELDS:
            field = getattr(msg, label)
            size = len(field)
            if size not in (0, n):
                return f'{label} has {size} values for {n} names'
            if label in need:
                if size == 0:
                    return f'{label} missing (needed: {list(need)})'
                if not all_finite(field):
                    values = np.asarray(field, dtype=np.float64)
                    i = int(np.argmax(~np.isfinite(values)))
                    return f'non-finite {label} value {values[i]} for joint {names[i]}'
        if require_stamp and msg.header.stamp.sec == 0 and msg.header.stamp.nanosec == 0:
            return 'header.stamp not set'
    except Exception as exc:  # noqa: BLE001 - a wrong message type must not raise either
        return f'malformed joint state message: {type(exc).__name__}: {exc}'
    return ''


def validate_gains(msg: Float64MultiArray, joint_names,
                   required_fields: Sequence[str] = GAIN_FIELDS) -> str:
    """'' if ``msg`` is a well-formed gains table for exactly the configured joints (any order)."""
    configured = as_name_index(joint_names).names
    try:
        joints, _, _ = msg_to_gains(msg, required_fields)
    except ContractError as exc:
        return f'malformed gains: {exc}'
    except Exception as exc:  # noqa: BLE001 - a wrong message type must not raise either
        return f'malformed gains message: {type(exc).__name__}: {exc}'
    missing = [name for name in configured if name not in joints]
    unknown = [name for name in joints if name not in configured]
    if missing or unknown:
        return f'gains joints {list(joints)} differ from configured {list(configured)}'
    return ''
