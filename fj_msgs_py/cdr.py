"""``trajectory_msgs/JointTrajectory`` straight from its serialized (CDR) bytes, in bounded steps.

Why: rclpy's own deserialisation of a 100,000-point trajectory took 3.8 s here and held
the GIL for up to 275 ms at a time (``bench/`` and docs/safety.md), so a thread doing it
froze the control loop. This decoder reads the counts first (a trajectory with more
points or joint names than allowed is rejected before anything is built), walks the
points with short Python steps (other threads get the GIL between them) and gathers the
values into numpy arrays in chunks. It produces the same ``ParsedTrajectory`` and the
same rejection reasons as ``convert.parse_trajectory_arrays`` on the message (a test
checks both against ``rclpy.serialization.deserialize_message``).

Layout (OMG XCDR1 as Fast DDS writes it; alignment counts from the end of the 4-byte
encapsulation header)::

    encapsulation  00 01 00 00                  (CDR little endian)
    header         int32 sec, uint32 nanosec, string frame_id
    joint_names    uint32 count, then per name: uint32 length (with NUL), bytes
    points         uint32 count, then per point:
                     4 x float64[]: uint32 count, (align 8) count x float64
                     time_from_start: int32 sec, uint32 nanosec

A string is a uint32 length including the terminating NUL, then the bytes; uint32 and
int32 are aligned to 4, float64 to 8 (only when the sequence is not empty).
"""
from __future__ import annotations

import struct

import numpy as np

from fj_msgs_py.convert import (_POINT_FIELDS, NS_PER_S, as_name_index, check_point_layout,
                                check_trajectory_names, finish_trajectory)

_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')
_ORIGIN = 4                       # alignment origin: after the encapsulation header
_LITTLE_ENDIAN = (b'\x00\x01', b'\x00\x03')   # CDR_LE, PL_CDR_LE
#: Points gathered per numpy call (keeps each GIL-holding call short).
CHUNK = 8192


class _Truncated(ValueError):
    pass


def _align(offset: int, size: int) -> int:
    return offset + (-(offset - _ORIGIN)) % size


def _u32(raw, offset: int) -> tuple[int, int]:
    offset = _align(offset, 4)
    if offset + 4 > len(raw):
        raise _Truncated(f'ends at byte {len(raw)} before a count at {offset}')
    return _U32.unpack_from(raw, offset)[0], offset + 4


def _string(raw, offset: int) -> tuple[str, int]:
    length, offset = _u32(raw, offset)
    end = offset + length
    if length == 0 or end > len(raw):
        raise _Truncated(f'string of {length} bytes at {offset} does not fit')
    return bytes(raw[offset:end - 1]).decode('utf-8', errors='replace'), end


def _time(raw, offset: int) -> tuple[int, int, int]:
    offset = _align(offset, 4)
    if offset + 8 > len(raw):
        raise _Truncated(f'ends at byte {len(raw)} before a time at {offset}')
    sec, nanosec = _TIME.unpack_from(raw, offset)
    return sec, nanosec, offset + 8


def trajectory_counts(raw) -> tuple[int, int, str]:
    """``(joint names, points, '')`` read from the bytes without decoding the points, or
    ``(0, 0, reason)``. Costs O(joint names)."""
    try:
        if bytes(raw[:2]) not in _LITTLE_ENDIAN:
            return 0, 0, f'not little-endian CDR (encapsulation {bytes(raw[:4])!r})'
        _, _, offset = _time(raw, _ORIGIN)
        _, offset = _string(raw, offset)
        names, offset = _u32(raw, offset)
        if names * 5 > len(raw) - offset:
            return 0, 0, f'{names} joint names cannot fit in {len(raw)} bytes'
        for _ in range(names):
            _, offset = _string(raw, offset)
        points, offset = _u32(raw, offset)
        return names, points, ''
    except (_Truncated, struct.error) as exc:
        return 0, 0, f'truncated trajectory message: {exc}'


def parse_trajectory_cdr(raw, joint_names, max_points: int) -> tuple:
    """``(ParsedTrajectory, '')`` or ``(None, reason)`` from serialized JointTrajectory bytes.

    Same checks and reasons as ``convert.parse_trajectory_arrays`` (no joint limits), and
    before any decoding: more joint names than configured joints, or more than
    ``max_points`` points, is rejected. Never raises on what the bytes hold.
    """
    configured = as_name_index(joint_names).names
    n_conf = len(configured)
    try:
        if bytes(raw[:2]) not in _LITTLE_ENDIAN:
            return None, f'not little-endian CDR (encapsulation {bytes(raw[:4])!r})'
        stamp_sec, stamp_nanosec, offset = _time(raw, _ORIGIN)
        _, offset = _string(raw, offset)
        count, offset = _u32(raw, offset)
        if count > n_conf:
            return None, (f'{count} joint_names for {n_conf} configured joints: every '
                          f'configured joint must be named exactly once '
                          f'(configured: {list(configured)})')
        names = []
        for _ in range(count):
            name, offset = _string(raw, offset)
            names.append(name)
        m, offset = _u32(raw, offset)
        if not names:
            return None, 'empty trajectory: no joint_names'
        if m == 0:
            return None, 'empty trajectory: no points'
        if m > max_points:
            return None, f'{m} points, more than max_trajectory_points {max_points}'
        if m * 24 > len(raw) - offset:        # a point takes at least 4 counts + a time
            return None, f'{m} points cannot fit in {len(raw)} bytes'
        reason = check_trajectory_names(names, configured)
        if reason:
            return None, reason
        n = len(names)
        sizes = np.empty((m, 4), dtype=np.int64)
        starts = np.empty((m, 4), dtype=np.int64)
        seconds = np.empty(m, dtype=np.int64)
        nanosec = np.empty(m, dtype=np.int64)
        size_of = len(raw)
        unpack_u32, unpack_time = _U32.unpack_from, _TIME.unpack_from
        for k in range(m):         # short steps: other threads get the GIL in between
            row_sizes, row_starts = sizes[k], starts[k]
            for j in range(4):
                offset += (-(offset - _ORIGIN)) % 4
                size = unpack_u32(raw, offset)[0]
                offset += 4
                if size:
                    offset += (-(offset - _ORIGIN)) % 8
                row_sizes[j], row_starts[j] = size, offset
                offset += 8 * size
                if offset > size_of:
                    raise _Truncated(f'point {k} runs past the end ({size_of} bytes)')
            offset += (-(offset - _ORIGIN)) % 4
            seconds[k], nanosec[k] = unpack_time(raw, offset)
            offset += 8
        reason = check_point_layout(n, sizes, nanosec)
        if reason:
            return None, reason
        column = {name: i for i, name in enumerate(names)}
        index = np.array([column[name] for name in configured], dtype=np.intp)
        doubles = np.frombuffer(raw, dtype='<f8', count=(len(raw) - _ORIGIN) // 8,
                                offset=_ORIGIN)
        arrays = {}
        for j, label in enumerate(_POINT_FIELDS):
            if j and not sizes[0, j]:
                arrays[label] = None
                continue
            out = np.empty((m, n_conf))
            first = (starts[:, j] - _ORIGIN) // 8           # index of each point's value 0
            for lo in range(0, m, CHUNK):                   # bounded numpy calls
                hi = min(m, lo + CHUNK)
                out[lo:hi] = doubles[first[lo:hi, None] + index[None, :]]
            arrays[label] = out
        return finish_trajectory(configured, index, seconds * NS_PER_S + nanosec, arrays,
                                 stamp_sec, stamp_nanosec)
    except (_Truncated, struct.error, IndexError, ValueError) as exc:
        return None, f'truncated or malformed trajectory message: {exc}'


def parse_trajectory_bytes(raw, joint_names, position_limits, max_points: int) -> tuple:
    """As ``fj_msgs_py.validate.parse_trajectory`` (with the joint limits), from bytes."""
    from fj_msgs_py.validate import check_limits
    parsed, reason = parse_trajectory_cdr(raw, joint_names, max_points)
    if reason:
        return None, reason
    reason = check_limits(parsed, as_name_index(joint_names), position_limits)
    return (None, reason) if reason else (parsed, '')


__all__ = ['CHUNK', 'parse_trajectory_bytes', 'parse_trajectory_cdr', 'trajectory_counts']
