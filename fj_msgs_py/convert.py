"""Conversions between fj_control's ROS messages and numpy arrays.

Written for a 1 kHz loop. rclpy (Jazzy, 7.1.6) stores every ``float64[]``
field as an ``array.array('d')`` and its setter runs ``array.array('d', value)``
on whatever it is given. Measured here (6 joints, per call):

* ``msg.position = ndarray``: 1.0 us, elementwise (78 us for 1000 values), and it
  fails outright when ``ROS_PYTHON_CHECK_FIELDS=1`` (an ndarray is no Sequence);
* ``msg.position = array.array('d', a.tobytes())``: 0.37 us, a memcpy at any size,
  valid in both modes; this is what the builders here do;
* ``memoryview(msg.position)[:] = memoryview(a)``: 0.29 us, in place, for
  preallocated messages (``fill_joint_state``, ``fill_labelled``); assigning
  the same array back would copy it again;
* reading: ``np.asarray(msg.position)`` is a zero-copy view (buffer protocol),
  0.39 us with the reordering index applied; ``b''.join`` of the points' arrays
  stacks a 1000-point trajectory in 0.09 ms (``np.array`` of them: 0.5 ms).

Arrays are reordered through a precomputed index (``NameIndex``), never
through per-element Python. Values pass through bit-exact (float64 in, out).

Errors in what a message holds raise ``ContractError`` (a ``ValueError``) with
a reason; the non-raising gatekeepers for incoming messages are in
``fj_msgs_py.validate``.
"""
from __future__ import annotations

import array
import functools
import math
import re
from collections import Counter
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, MultiArrayLayout
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

NS_PER_S = 1_000_000_000
_INT32 = (-2 ** 31, 2 ** 31 - 1)

#: Fields of /fj/robust_gains every gain message must carry (more are allowed).
GAIN_FIELDS = ('inertia_ratio', 'robust_gain_k', 'robust_P')
#: Fields of /fj/controller_state, per joint, in this order. Units: reference,
#: link_angle_estimate [rad] link side; modified_reference (theta_f) [rad] motor
#: side; velocities [rad/s]; s the sliding variable; torque [N m] motor side.
CONTROLLER_STATE_FIELDS = ('reference', 'reference_velocity', 'modified_reference',
                           'link_angle_estimate', 'link_velocity_estimate', 's', 'torque')
#: Field of /fj/load_inertia: link-side load inertia J_L [kg m^2].
LOAD_INERTIA_FIELDS = ('load_inertia',)
#: Row and column kinds of the labelled layout (see ``labelled_to_msg``).
JOINTS_KIND = 'joints'
FIELDS_KIND = 'fields'


class ContractError(ValueError):
    """A message (or arrays meant for one) that breaks the fj_control message contract."""


# ---------------------------------------------------------------- time ---

def stamp_to_ns(stamp) -> int:
    """Nanoseconds of a ``builtin_interfaces`` ``Time`` or ``Duration`` (``sec``, ``nanosec``)."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def ns_to_stamp(ns: int) -> Time:
    """``builtin_interfaces/Time`` for ``ns`` nanoseconds; ``nanosec`` is always in [0, 1e9)."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    if not _INT32[0] <= sec <= _INT32[1]:
        raise ContractError(f'time {ns} ns does not fit a builtin_interfaces/Time (int32 sec)')
    return Time(sec=sec, nanosec=nanosec)


def ns_to_duration(ns: int) -> Duration:
    """``builtin_interfaces/Duration`` for ``ns`` nanoseconds (same split as ``ns_to_stamp``)."""
    stamp = ns_to_stamp(ns)
    return Duration(sec=stamp.sec, nanosec=stamp.nanosec)


def make_clock(ns: int) -> Clock:
    """``rosgraph_msgs/Clock`` at ``ns`` nanoseconds."""
    return Clock(clock=ns_to_stamp(ns))


def _set_stamp(target: Time, stamp) -> None:
    """Copy ``stamp`` (a ``Time`` or int nanoseconds) into ``target`` without aliasing."""
    if isinstance(stamp, (int, np.integer)):
        stamp = ns_to_stamp(stamp)
    target.sec = stamp.sec
    target.nanosec = stamp.nanosec


# ---------------------------------------------------------- float arrays ---

def _as_vector(values, n: int, what: str) -> np.ndarray:
    """``values`` as a contiguous float64 vector of length ``n``."""
    vec = np.ascontiguousarray(values, dtype=np.float64)
    if vec.shape != (n,):
        raise ContractError(f'{what}: shape {vec.shape}, expected ({n},)')
    return vec


def to_float_array(values) -> array.array:
    """``values`` as ``array.array('d')`` by one memcpy (fast; valid with field checks on)."""
    return array.array('d', np.ascontiguousarray(values, dtype=np.float64).ravel().tobytes())


def all_finite(values) -> bool:
    """True if every value of a 1-D float field (``array('d')`` or vector) is finite.

    Exact and cheap in the common case: any inf or NaN element makes the
    plain sum non-finite, so a finite sum (0.2 us for 6 values) settles it;
    only a non-finite sum (a bad value, or overflow) is checked elementwise.
    ``np.isfinite(a).all()`` alone costs 0.9 us.
    """
    return math.isfinite(sum(values)) or bool(np.isfinite(np.asarray(values, np.float64)).all())


def _write_field(msg, attribute: str, vec: np.ndarray) -> None:
    """Copy ``vec`` into the ``array('d')`` field of ``msg`` in place (or replace it if resized).

    In place means no setter call: rclpy's setter copies whatever it is given.
    """
    target = getattr(msg, attribute)
    if len(target) == len(vec):
        memoryview(target)[:] = memoryview(vec)
    else:
        setattr(msg, attribute, array.array('d', vec.tobytes()))


# ----------------------------------------------------------- joint state ---

class NameIndex:
    """Reorders arrays from a message's joint order into a configured order.

    Build once per node with the configured names; ``index_for(msg.name)``
    returns the column of each configured joint in the message, recomputed only
    when the message's name list differs from the previous one (a list compare,
    ~0.1 us for 6 names). The message may name more joints than configured;
    the extra ones are ignored here (``validate_joint_state`` rejects them).
    """

    __slots__ = ('names', '_cached_names', '_index')

    def __init__(self, names: Iterable[str]):
        self.names = tuple(names)
        if len(set(self.names)) != len(self.names):
            raise ContractError(f'duplicate configured joint names: {list(self.names)}')
        self._cached_names: list | None = None
        self._index = np.zeros(0, dtype=np.intp)

    def __len__(self) -> int:
        return len(self.names)

    def index_for(self, msg_names: Sequence[str]) -> np.ndarray:
        """Column in ``msg_names`` of each configured joint, (N,); raises ``ContractError``."""
        if msg_names == self._cached_names:
            return self._index
        msg_names = list(msg_names)  # a tuple never equals the cached list
        if msg_names == self._cached_names:
            return self._index
        column = {name: i for i, name in enumerate(msg_names)}
        if len(column) != len(msg_names):
            raise ContractError(f'duplicate joint names in message: {msg_names}')
        missing = [name for name in self.names if name not in column]
        if missing:
            raise ContractError(f'message lacks configured joints {missing} (has {msg_names})')
        index = np.array([column[name] for name in self.names], dtype=np.intp)
        index.flags.writeable = False
        self._cached_names, self._index = msg_names, index
        return index


def as_name_index(names) -> NameIndex:
    """``names`` if it already is a ``NameIndex``, else a new one (build yours once, for speed)."""
    return names if isinstance(names, NameIndex) else NameIndex(names)


def joint_state_to_arrays(msg: JointState, names_order) -> tuple:
    """``(position, velocity, effort)`` of ``msg`` in the order of ``names_order``.

    ``names_order`` is a ``NameIndex`` (or a name sequence, slower). Each
    result is a new float64 array of shape (N,), or ``None`` where the message
    leaves the field empty. Raises ``ContractError`` if a configured joint is
    missing or a non-empty field's length differs from ``len(msg.name)``.
    """
    index = as_name_index(names_order).index_for(msg.name)
    n = len(msg.name)
    out = []
    for label, field in (('position', msg.position), ('velocity', msg.velocity),
                         ('effort', msg.effort)):
        size = len(field)
        if size == 0:
            out.append(None)
        elif size != n:
            raise ContractError(f'{label} has {size} values for {n} names')
        else:
            out.append(np.asarray(field, dtype=np.float64)[index])
    return tuple(out)


def make_joint_state(names: Sequence[str], stamp, position=None, velocity=None,
                     effort=None) -> JointState:
    """A new ``sensor_msgs/JointState``; ``stamp`` is a ``Time`` or int nanoseconds.

    Fields given as ``None`` stay empty; given arrays must have shape (len(names),)
    and are carried bit-exact as float64.
    """
    msg = JointState()
    msg.name = list(names)
    _set_stamp(msg.header.stamp, stamp)
    n = len(msg.name)
    if position is not None:
        msg.position = array.array('d', _as_vector(position, n, 'position').tobytes())
    if velocity is not None:
        msg.velocity = array.array('d', _as_vector(velocity, n, 'velocity').tobytes())
    if effort is not None:
        msg.effort = array.array('d', _as_vector(effort, n, 'effort').tobytes())
    return msg


def fill_joint_state(msg: JointState, stamp, position=None, velocity=None,
                     effort=None) -> JointState:
    """Update a preallocated ``JointState`` in place and return it.

    The stamp is copied (never aliased, so passing the encoder message's stamp
    is safe). Fields given as ``None`` are left as they are; given arrays of
    shape (len(msg.name),) overwrite the existing buffer without allocating.
    Publishing copies the message, so it may be refilled right after publish().
    """
    _set_stamp(msg.header.stamp, stamp)
    n = len(msg.name)
    if position is not None:
        _write_field(msg, 'position', _as_vector(position, n, 'position'))
    if velocity is not None:
        _write_field(msg, 'velocity', _as_vector(velocity, n, 'velocity'))
    if effort is not None:
        _write_field(msg, 'effort', _as_vector(effort, n, 'effort'))
    return msg


# ------------------------------------------------------------ trajectory ---

@dataclass(frozen=True, eq=False)
class ParsedTrajectory:
    """A trajectory as arrays, joints in the controller's configured order.

    ``names_order_index[i]`` is the column of configured joint i in the
    message; ``times`` (M,) [s] from the start, strictly increasing;
    ``positions`` (M, N) [rad] link side; ``velocities``/``accelerations``
    (M, N) or ``None`` when the message carries none; ``start_time_ns`` the
    header stamp, 0 meaning "start now". Arrays are read-only.
    """

    names_order_index: np.ndarray
    times: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None
    accelerations: np.ndarray | None
    start_time_ns: int

    @property
    def duration(self) -> float:
        """Time of the last point [s]."""
        return float(self.times[-1])


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    if a is not None:
        a.flags.writeable = False
    return a


def _stack(points, attribute: str, m: int, n: int, index: np.ndarray) -> np.ndarray:
    """(M, N) float64 from equal-length ``array('d')`` fields, columns reordered by ``index``."""
    raw = b''.join([getattr(p, attribute) for p in points])
    return np.frombuffer(raw, dtype=np.float64).reshape(m, n)[:, index]


_POINT_FIELDS = ('positions', 'velocities', 'accelerations', 'effort')


def check_trajectory_names(names: Sequence[str], configured: Sequence[str]) -> str:
    """'' if ``names`` are exactly the ``configured`` joints once each (any order); O(names)."""
    if not names:
        return 'empty trajectory: no joint_names'
    counts = Counter(names)
    if len(counts) != len(names):
        return f'duplicate joint names {sorted(n for n, c in counts.items() if c > 1)}'
    known = set(configured)
    unknown = [name for name in names if name not in known]
    if unknown:
        return f'unknown joint names {unknown} (configured: {list(configured)})'
    missing = [name for name in configured if name not in counts]
    if missing:
        return (f'missing joints {missing}: every configured joint must be in the '
                f'trajectory (configured: {list(configured)})')
    return ''


def check_point_layout(n: int, sizes: np.ndarray, nanosec: np.ndarray) -> str:
    """'' if every point has ``n`` positions and each optional field empty in every point or
    ``n`` long in every point (as point 0), and ``time_from_start.nanosec`` in [0, 1e9).

    ``sizes`` (M, 4): lengths of positions, velocities, accelerations, effort per point;
    ``nanosec`` (M,). Vectorised; the reason names the first bad point and its first fault.
    """
    present = sizes[0] != 0
    checks = [(sizes[:, 0] != n, lambda k: f'point {k}: {sizes[k, 0]} positions for {n} '
                                           f'joint_names')]
    for j, label in enumerate(_POINT_FIELDS[1:], start=1):
        column = sizes[:, j]
        if present[j]:
            checks.append((column == 0, lambda k, label=label:
                           f'point {k}: {label} missing though point 0 has them'))
            checks.append((column != n, lambda k, label=label, j=j:
                           f'point {k}: {sizes[k, j]} {label} for {n} joint_names'))
        else:
            checks.append((column != 0, lambda k, label=label:
                           f'point {k}: {label} given though point 0 has none'))
    checks.append(((nanosec < 0) | (nanosec >= NS_PER_S), lambda k:
                   f'point {k}: time_from_start nanosec {nanosec[k]} not in [0, 1e9)'))
    bad = np.zeros(len(sizes), dtype=bool)
    for flags, _ in checks:
        bad |= flags
    if not bad.any():
        return ''
    k = int(np.argmax(bad))
    return next(reason(k) for flags, reason in checks if flags[k])


def finish_trajectory(configured: Sequence[str], index: np.ndarray, times_ns: np.ndarray,
                      arrays: Mapping[str, np.ndarray | None], stamp_sec: int,
                      stamp_nanosec: int) -> tuple:
    """``(ParsedTrajectory, '')`` or ``(None, reason)`` from stacked arrays (M, N) in the
    configured order: finiteness, time order and the header stamp."""
    for label, values in arrays.items():
        if values is not None and not np.isfinite(values).all():
            k, i = np.argwhere(~np.isfinite(values))[0]
            return None, (f'point {k}: non-finite {label} value {values[k, i]} '
                          f'for joint {configured[i]}')
    if (times_ns < 0).any():
        k = int(np.argmax(times_ns < 0))
        return None, f'point {k}: negative time_from_start ({times_ns[k] / NS_PER_S} s)'
    steps = np.diff(times_ns)
    if (steps <= 0).any():
        k = int(np.argmax(steps <= 0)) + 1
        return None, (f'point {k}: time_from_start {times_ns[k] / NS_PER_S} s is not after '
                      f'point {k - 1} ({times_ns[k - 1] / NS_PER_S} s); times must strictly '
                      f'increase')
    start_ns = stamp_sec * NS_PER_S + stamp_nanosec
    if start_ns < 0 or not 0 <= stamp_nanosec < NS_PER_S:
        return None, (f'negative or malformed header.stamp (sec={stamp_sec}, '
                      f'nanosec={stamp_nanosec})')
    parsed = ParsedTrajectory(
        names_order_index=_frozen(index), times=_frozen(times_ns / NS_PER_S),
        positions=_frozen(arrays['positions']), velocities=_frozen(arrays['velocities']),
        accelerations=_frozen(arrays['accelerations']), start_time_ns=int(start_ns))
    return parsed, ''


def parse_trajectory_arrays(msg: JointTrajectory, joint_names) -> tuple:
    """``(ParsedTrajectory, '')`` or ``(None, reason)``: structure, finiteness and timing.

    Shared by ``trajectory_to_points`` and ``fj_msgs_py.validate``; it checks
    everything except the joint limits. Every configured joint must be named
    exactly once and no other (no partial trajectories, see validate.py). O(names +
    points); the serialized form has the same checks in ``fj_msgs_py.cdr``.
    """
    configured = as_name_index(joint_names).names
    names = list(msg.joint_names)
    points = msg.points
    if not names:
        return None, 'empty trajectory: no joint_names'
    if not points:
        return None, 'empty trajectory: no points'
    reason = check_trajectory_names(names, configured)
    if reason:
        return None, reason
    n, m = len(names), len(points)
    column = {name: i for i, name in enumerate(names)}
    index = np.array([column[name] for name in configured], dtype=np.intp)
    sizes = np.array([[len(p.positions), len(p.velocities), len(p.accelerations), len(p.effort)]
                      for p in points], dtype=np.int64).reshape(m, 4)
    seconds = np.array([p.time_from_start.sec for p in points], dtype=np.int64)
    nanosec = np.array([p.time_from_start.nanosec for p in points], dtype=np.int64)
    reason = check_point_layout(n, sizes, nanosec)
    if reason:
        return None, reason
    arrays = {label: (_stack(points, label, m, n, index) if j == 0 or sizes[0, j] else None)
              for j, label in enumerate(_POINT_FIELDS)}
    return finish_trajectory(configured, index, seconds * NS_PER_S + nanosec, arrays,
                             msg.header.stamp.sec, msg.header.stamp.nanosec)


def trajectory_to_points(msg: JointTrajectory, joint_names) -> ParsedTrajectory:
    """The trajectory as arrays in the order of ``joint_names``; raises ``ContractError``.

    Does not check joint limits: call ``fj_msgs_py.validate.parse_trajectory``
    (or ``validate_trajectory``) on untrusted input.
    """
    parsed, reason = parse_trajectory_arrays(msg, joint_names)
    if reason:
        raise ContractError(reason)
    return parsed


def points_to_trajectory_msg(joint_names: Sequence[str], times, positions, velocities=None,
                             accelerations=None, start_time_ns: int = 0) -> JointTrajectory:
    """A ``JointTrajectory`` from arrays (for tests and demos).

    ``times`` (M,) [s] from the start, rounded to whole nanoseconds; the others
    (M, N) with columns in ``joint_names`` order; ``None`` leaves a field empty.
    """
    names = list(joint_names)
    times = np.asarray(times, dtype=np.float64)
    m, n = times.shape[0], len(names)
    fields = {'positions': positions, 'velocities': velocities, 'accelerations': accelerations}
    table = {}
    for label, values in fields.items():
        if values is not None:
            values = np.ascontiguousarray(values, dtype=np.float64)
            if values.shape != (m, n):
                raise ContractError(f'{label}: shape {values.shape}, expected ({m}, {n})')
            table[label] = values
    msg = JointTrajectory()
    msg.joint_names = names
    msg.header.stamp = ns_to_stamp(start_time_ns)
    points = []
    for k in range(m):
        point = JointTrajectoryPoint()
        point.time_from_start = ns_to_duration(round(times[k] * NS_PER_S))
        for label, values in table.items():
            setattr(point, label, array.array('d', values[k].tobytes()))
        points.append(point)
    msg.points = points
    return msg


# -------------------------------------------------------- labelled arrays ---

_BAD_LABEL = re.compile(r'[,:\s]')


def _check_labels(labels: Sequence[str], kind: str) -> tuple:
    labels = tuple(labels)
    if not labels:
        raise ContractError(f'no {kind}')
    for label in labels:
        if not isinstance(label, str) or not label or _BAD_LABEL.search(label):
            raise ContractError(f'{kind} label {label!r} is empty or contains , : or whitespace')
    if len(set(labels)) != len(labels):
        raise ContractError(f'duplicate {kind}: {list(labels)}')
    return labels


def labelled_to_msg(rows: Sequence[str], cols: Sequence[str], values,
                    row_kind: str = JOINTS_KIND, col_kind: str = FIELDS_KIND) -> Float64MultiArray:
    """A ``Float64MultiArray`` carrying an (N, F) table and the names of its rows and columns.

    Encoding: a standard row-major 2-D layout whose dimension labels also hold
    the names, ``'<kind>:<name>,<name>,...'``::

        dim[0]: label 'joints:axis1,axis2', size N, stride N*F
        dim[1]: label 'fields:inertia_ratio,robust_gain_k,robust_P', size F, stride F
        data_offset 0; data[i*F + j] = values[i, j]

    Sizes and strides keep their std_msgs meaning, so generic tools read the
    shape right, and the message describes itself (no second topic to keep in
    sync). Names must not contain ',', ':' or whitespace (ROS names never do).
    """
    rows, cols = _check_labels(rows, row_kind), _check_labels(cols, col_kind)
    n, f = len(rows), len(cols)
    table = np.ascontiguousarray(values, dtype=np.float64)
    if table.shape != (n, f):
        raise ContractError(f'values: shape {table.shape}, expected ({n}, {f})')
    layout = MultiArrayLayout(data_offset=0, dim=[
        MultiArrayDimension(label=f'{row_kind}:{",".join(rows)}', size=n, stride=n * f),
        MultiArrayDimension(label=f'{col_kind}:{",".join(cols)}', size=f, stride=f)])
    return Float64MultiArray(layout=layout, data=array.array('d', table.tobytes()))


@functools.lru_cache(maxsize=64)
def _parse_label(label: str, size: int, kind: str) -> tuple:
    """Names in a dimension label ``'<kind>:a,b,c'`` (cached: a stream repeats its labels)."""
    head, sep, body = label.partition(':')
    if head != kind or not sep:
        raise ContractError(f'dimension label {label!r} does not start with {kind + ":"!r}')
    names = tuple(body.split(',')) if body else ()
    if len(names) != size:
        raise ContractError(f'{kind}: {len(names)} names in the label but size {size}')
    return _check_labels(names, kind)


def msg_to_labelled(msg: Float64MultiArray, row_kind: str = JOINTS_KIND,
                    col_kind: str = FIELDS_KIND) -> tuple:
    """``(rows, cols, values (N, F))`` from a message built by ``labelled_to_msg``.

    Honours ``data_offset``; raises ``ContractError`` on a layout that is not
    exactly two labelled dimensions with consistent sizes, strides and data
    length, or on non-finite values.
    """
    dims = msg.layout.dim
    if len(dims) != 2:
        raise ContractError(f'layout has {len(dims)} dimensions, expected 2 '
                            f'({row_kind}, {col_kind})')
    rows = _parse_label(dims[0].label, dims[0].size, row_kind)
    cols = _parse_label(dims[1].label, dims[1].size, col_kind)
    n, f = len(rows), len(cols)
    if dims[0].stride != n * f or dims[1].stride != f:
        raise ContractError(f'strides ({dims[0].stride}, {dims[1].stride}) do not match a '
                            f'row-major ({n}, {f}) table, expected ({n * f}, {f})')
    offset = msg.layout.data_offset
    if len(msg.data) != offset + n * f:
        raise ContractError(f'data has {len(msg.data)} values, expected data_offset {offset} '
                            f'+ {n}*{f}')
    values = np.asarray(msg.data, dtype=np.float64)[offset:].reshape(n, f).copy()
    if not math.isfinite(values.sum()) and not np.isfinite(values).all():  # see all_finite
        i, j = np.argwhere(~np.isfinite(values))[0]
        raise ContractError(f'non-finite value {values[i, j]} at {rows[i]}, {cols[j]}')
    return rows, cols, values


def fill_labelled(msg: Float64MultiArray, values) -> Float64MultiArray:
    """Overwrite the data of a ``labelled_to_msg`` message in place (same shape); return it."""
    dims = msg.layout.dim
    shape = (dims[0].size, dims[1].size)
    table = np.ascontiguousarray(values, dtype=np.float64)
    if table.shape != shape or msg.layout.data_offset != 0:
        raise ContractError(f'values: shape {table.shape}, message holds {shape}')
    _write_field(msg, 'data', table.ravel())
    return msg


def gains_to_msg(joint_names: Sequence[str], fields: Sequence[str], values) -> Float64MultiArray:
    """The /fj/robust_gains message: ``values`` (N, F), one row per joint, one column per field."""
    missing = [name for name in GAIN_FIELDS if name not in fields]
    if missing:
        raise ContractError(f'gains lack fields {missing} (required: {list(GAIN_FIELDS)})')
    return labelled_to_msg(joint_names, fields, values)


def msg_to_gains(msg: Float64MultiArray, required: Sequence[str] = GAIN_FIELDS) -> tuple:
    """``(joint_names, field_names, values (N, F))``; raises ``ContractError`` if malformed."""
    joints, fields, values = msg_to_labelled(msg)
    missing = [name for name in required if name not in fields]
    if missing:
        raise ContractError(f'gains lack fields {missing} (have {list(fields)})')
    return joints, fields, values


def controller_state_to_msg(joint_names: Sequence[str], values) -> Float64MultiArray:
    """The /fj/controller_state message: ``values`` (N, 7), columns ``CONTROLLER_STATE_FIELDS``.

    Build once, then update every tick with ``fill_labelled(msg, values)``.
    """
    return labelled_to_msg(joint_names, CONTROLLER_STATE_FIELDS, values)


def msg_to_controller_state(msg: Float64MultiArray) -> tuple:
    """``(joint_names, values (N, 7))`` with columns in ``CONTROLLER_STATE_FIELDS`` order."""
    joints, fields, values = msg_to_labelled(msg)
    if fields != CONTROLLER_STATE_FIELDS:
        raise ContractError(f'controller state fields {list(fields)}, expected '
                            f'{list(CONTROLLER_STATE_FIELDS)}')
    return joints, values


def load_inertia_to_msg(joint_names: Sequence[str], inertia) -> Float64MultiArray:
    """The /fj/load_inertia message: ``inertia`` (N,) link-side J_L [kg m^2]."""
    return labelled_to_msg(joint_names, LOAD_INERTIA_FIELDS,
                           np.asarray(inertia, dtype=np.float64).reshape(-1, 1))


def msg_to_load_inertia(msg: Float64MultiArray) -> tuple:
    """``(joint_names, inertia (N,))``; raises ``ContractError`` if malformed or not positive."""
    joints, fields, values = msg_to_labelled(msg)
    if fields != LOAD_INERTIA_FIELDS:
        raise ContractError(f'load inertia fields {list(fields)}, '
                            f'expected {list(LOAD_INERTIA_FIELDS)}')
    if (values <= 0.0).any():
        raise ContractError(f'load inertia must be positive, got {values[:, 0].tolist()}')
    return joints, values[:, 0]


# ------------------------------------------------------------ diagnostics ---

def _level_byte(level) -> bytes:
    if isinstance(level, (bytes, bytearray)):
        level = level[0]
    level = int(level)
    if level not in (0, 1, 2, 3):
        raise ContractError(f'diagnostic level {level} is not OK 0, WARN 1, ERROR 2 or STALE 3')
    return bytes([level])


def _format_value(value) -> str:
    if isinstance(value, (float, np.floating)):
        return repr(float(value))  # shortest string that reads back to the same float
    return str(value)


def make_diagnostic(name: str, level, message: str, values: Mapping | None = None,
                    hardware_id: str = '') -> DiagnosticStatus:
    """A ``DiagnosticStatus``; ``level`` is 0..3 or the ``DiagnosticStatus`` byte constant.

    ``values`` become ``KeyValue`` pairs in their given order; floats are
    written with ``repr`` so they read back exactly.
    """
    pairs = [KeyValue(key=str(key), value=_format_value(value))
             for key, value in (values or {}).items()]
    return DiagnosticStatus(level=_level_byte(level), name=name, message=message,
                            hardware_id=hardware_id, values=pairs)


def make_diagnostic_array(stamp, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    """A ``DiagnosticArray`` stamped ``stamp`` (a ``Time`` or int nanoseconds)."""
    msg = DiagnosticArray(status=list(statuses))
    _set_stamp(msg.header.stamp, stamp)
    return msg
