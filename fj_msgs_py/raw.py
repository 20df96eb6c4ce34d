"""Per-tick messages kept serialized: a stamp and float64 arrays patched into CDR bytes.

rclpy's ``publish(msg)`` converts the whole Python message to its C struct and Fast DDS
serializes that, every call. Measured here (6 joints, per publish, no subscriber): a
``JointState`` 7 us, a ``control_msgs/JointTrajectoryControllerState`` 25 us (its nested
points), a ``Clock`` 4.5 us; ``publish(bytes)`` of the same message already serialized
(``rcl_publish_serialized_message``) 2 to 4 us whatever the type. A 1 kHz tick publishes
three to six such messages whose layout never changes (the joint names and the array
lengths are fixed at start-up); only the stamp and the values do.

:class:`SerializedTemplate` serializes a message once (``rclpy.serialization``) and finds
where its stamp and its float64 arrays sit in the bytes: it serializes a copy with
sentinel values in them and looks for each sentinel's bytes, which must occur exactly
once. A tick then writes the stamp (``int32 sec, uint32 nanosec``, little-endian as the
encapsulation header says) and the arrays (``float64``, bit for bit) into those places and
publishes ``bytes(buffer)``. The bytes decode to the message filled the usual way
(``fill_joint_state`` and friends), every float bit for bit (``test/test_raw_messages.py``),
so a subscriber cannot tell the difference. (Only the CDR padding bytes may differ: those
of ``serialize_message`` are whatever its buffer held.) The length is the message's own,
as a normal ``publish`` sends it, not the longer buffer ``serialize_message`` returns.
"""
from __future__ import annotations

import struct
from typing import Sequence

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

from fj_msgs_py.convert import NS_PER_S, ContractError

_INT32 = (-2 ** 31, 2 ** 31 - 1)
_STAMP = struct.Struct('<iI')
#: Encapsulation header of little-endian plain CDR (XCDR1: what Fast DDS, Cyclone DDS and
#: Connext write for ROS types on every supported host; the length walk assumes it).
_CDR_LE = (b'\x00\x01',)


def _resolve(msg, path: str):
    """(parent, attribute) of a dotted field path such as ``'reference.positions'``."""
    *parents, leaf = path.split('.')
    for name in parents:
        msg = getattr(msg, name)
    return msg, leaf


#: Bytes (= alignment in plain CDR) of each primitive type.
_PRIMITIVE = {'boolean': 1, 'octet': 1, 'char': 1, 'uint8': 1, 'int8': 1, 'uint16': 2,
              'int16': 2, 'uint32': 4, 'int32': 4, 'float': 4, 'float32': 4, 'uint64': 8,
              'int64': 8, 'double': 8, 'float64': 8}


def _cdr_end(msg, pos: int) -> int:
    """Offset (from the CDR origin, after the encapsulation header) just past ``msg``
    serialized from ``pos`` in plain CDR (XCDR1): a primitive aligned to its size, a
    string as uint32 length (incl. the NUL) and bytes, a sequence as uint32 count and its
    elements, a nested message member by member."""
    for slot, kind in zip(msg.__slots__, msg.SLOT_TYPES):
        pos = _field_end(getattr(msg, slot[1:]), kind, pos)
    return pos


def _kinds(kind) -> set[str]:
    """The class names of a ``SLOT_TYPES`` entry and its bases (rosidl_parser.definition
    types, told apart by name: the generated message classes carry them, and naming them
    needs no import of rosidl_parser here)."""
    return {cls.__name__ for cls in type(kind).__mro__}


def _field_end(value, kind, pos: int) -> int:
    kinds = _kinds(kind)
    if 'BasicType' in kinds:
        size = _PRIMITIVE.get(kind.typename)
        if size is None:
            raise ContractError(f'type {kind.typename} not supported')
        return -(-pos // size) * size + size
    if kinds & {'UnboundedString', 'BoundedString'}:
        return -(-pos // 4) * 4 + 4 + len(value.encode()) + 1
    if 'NamespacedType' in kinds:
        return _cdr_end(value, pos)
    if 'AbstractSequence' in kinds:
        pos = -(-pos // 4) * 4 + 4
    elif 'Array' not in kinds:
        raise ContractError(f'field type {type(kind).__name__} not supported')
    for item in value:
        pos = _field_end(item, kind.value_type, pos)
    return pos


def _exact_length(msg) -> int:
    """The serialized length of ``msg``: ``serialize_message`` returns a buffer a few bytes
    longer (212 bytes for a 6-joint JointState whose CDR takes 208, which is what a normal
    ``publish`` puts on the wire; a reader such as rosbags refuses the longer one)."""
    return 4 + _cdr_end(msg, 0)


def _find_once(buf: bytes, pattern: bytes, what: str) -> int:
    first = buf.find(pattern)
    if first < 0 or buf.find(pattern, first + 1) >= 0:
        raise ContractError(f'{what}: sentinel found {buf.count(pattern)} times in the '
                            f'serialized message, expected once')
    return first


class SerializedTemplate:
    """``msg`` (a message instance) held serialized; ``arrays`` (dotted paths of its
    non-empty float64 array fields) and the ``stamp`` (a path to a ``Time``, or None) can
    be overwritten in place. ``msg`` itself is not changed."""

    __slots__ = ('msg_type', 'buffer', 'views', '_stamp_offset')

    def __init__(self, msg, arrays: Sequence[str] = (), stamp: str | None = 'header.stamp'):
        self.msg_type = type(msg)
        base = serialize_message(msg)
        if base[:2] not in _CDR_LE:
            raise ContractError(f'not little-endian CDR (encapsulation {base[:4].hex()})')
        length = _exact_length(msg)
        if length > len(base) or length % 4:   # never for these types (4- or 8-byte ends)
            raise ContractError(f'serialized length {length} of {len(base)} bytes: not '
                                f'plain CDR or not a multiple of 4')
        base = base[:length]
        probe = deserialize_message(base, self.msg_type)   # a copy for the sentinels (raises
                                                           # if the length were short)
        rng = np.random.default_rng(0x5EED)
        sentinels = {}
        for path in arrays:
            parent, leaf = _resolve(probe, path)
            n = len(getattr(parent, leaf))
            if n == 0:
                raise ContractError(f'{path}: empty in the template (its length is fixed)')
            values = rng.uniform(1.0, 2.0, n) * 1e200        # finite, no bit pattern repeats
            setattr(parent, leaf, values.tolist())
            sentinels[path] = values
        if stamp is not None:
            parent, leaf = _resolve(probe, stamp)
            t = getattr(parent, leaf)
            t.sec, t.nanosec = 0x5A3C1E2D, 0x2B4D6F1A
        marked = serialize_message(probe)[:len(base)]
        if _exact_length(probe) != len(base):
            raise ContractError('the sentinels changed the serialized length')
        self.buffer = bytearray(base)
        self._stamp_offset = None if stamp is None else _find_once(
            marked, _STAMP.pack(0x5A3C1E2D, 0x2B4D6F1A), stamp)
        self.views = {}
        for path, values in sentinels.items():
            offset = _find_once(marked, values.astype('<f8').tobytes(), path)
            self.views[path] = np.frombuffer(self.buffer, dtype='<f8', count=values.size,
                                             offset=offset)

    def set_stamp(self, ns: int) -> None:
        """The stamp = ``ns`` nanoseconds (``nanosec`` in [0, 1e9), as ``ns_to_stamp``)."""
        sec, nanosec = divmod(int(ns), NS_PER_S)
        if not _INT32[0] <= sec <= _INT32[1]:
            raise ContractError(f'time {ns} ns does not fit a builtin_interfaces/Time '
                                f'(int32 sec)')
        _STAMP.pack_into(self.buffer, self._stamp_offset, sec, nanosec)

    def set(self, path: str, values) -> None:
        """Array ``path`` = ``values`` (same length, converted to float64 as numpy does)."""
        view = self.views[path]
        vec = np.asarray(values, dtype=np.float64)
        if vec.shape != view.shape:
            raise ContractError(f'{path}: shape {vec.shape}, expected {view.shape}')
        view[:] = vec

    def data(self) -> bytes:
        """The serialized message now (a copy: the buffer may be refilled at once)."""
        return bytes(self.buffer)

    def message(self):
        """The message now, deserialized (for tests and tools)."""
        return deserialize_message(bytes(self.buffer), self.msg_type)
