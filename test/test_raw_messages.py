"""fj_msgs_py.raw: the patched bytes read back as the message filled the usual way, every
field equal and every float bit for bit, for each per-tick message the nodes publish so.
(Not compared byte for byte with ``serialize_message``: its CDR padding bytes are
whatever was in its buffer, different from call to call.)"""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message

from control_msgs.msg import JointTrajectoryControllerState
from fj_control.nodes.jtc_state import ARRAYS, fill_raw, fill_state
from fj_msgs_py.convert import (ContractError, controller_state_to_msg, fill_joint_state,
                                fill_labelled, make_clock, make_joint_state)
from fj_msgs_py.raw import SerializedTemplate
from trajectory_msgs.msg import JointTrajectoryPoint

NAMES = [f'axis{i}' for i in range(1, 7)]
RNG = np.random.default_rng(7)


def _same(raw, filled) -> bool:
    """``raw``'s bytes decode to ``filled``; float arrays compared as bits (NaN, -0.0)."""
    return _equal_bits(deserialize_message(raw.data(), type(filled)), filled)


def _equal_bits(a, b) -> bool:
    for name in a.get_fields_and_field_types():
        x, y = getattr(a, name), getattr(b, name)
        if hasattr(x, 'get_fields_and_field_types'):
            if not _equal_bits(x, y):
                return False
        elif hasattr(x, 'tobytes'):
            if x.tobytes() != y.tobytes():
                return False
        elif x != y:
            return False
    return True


def _values(n):
    v = RNG.normal(size=n) * 10.0 ** RNG.integers(-8, 8, n)
    v[0] = -0.0                                  # signed zero and a NaN survive as bits too
    v[-1] = np.float64(np.frombuffer(b'\x01\x00\x00\x00\x00\x00\xf8\x7f', '<f8')[0])
    return v


@pytest.mark.parametrize('stamp', [0, 1, 999_999_999, 1_000_000_000, 123_456_789_012_345,
                                   -1_500_000_000])
def test_joint_state_bytes_equal_the_filled_message(stamp):
    msg = make_joint_state(NAMES, 0, position=np.zeros(6), velocity=np.zeros(6))
    raw = SerializedTemplate(msg, ('position', 'velocity'))
    for _ in range(3):
        p, v = _values(6), _values(6)
        raw.set_stamp(stamp)
        raw.set('position', p)
        raw.set('velocity', v)
        assert _same(raw, fill_joint_state(msg, stamp, position=p, velocity=v))
    assert raw.message().position.tobytes() == p.tobytes()


def test_effort_only_state_and_clock():
    torque = make_joint_state(NAMES, 0, effort=np.zeros(6))
    raw = SerializedTemplate(torque, ('effort',))
    e = _values(6)
    raw.set_stamp(42_000_000)
    raw.set('effort', e)
    assert _same(raw, fill_joint_state(torque, 42_000_000, effort=e))
    state = controller_state_to_msg(NAMES, np.zeros((6, 7)))
    raw = SerializedTemplate(state, ('data',), stamp=None)
    table = RNG.normal(size=(6, 7))
    raw.set('data', table.reshape(-1))
    assert _same(raw, fill_labelled(state, table))
    clock = SerializedTemplate(make_clock(0), stamp='clock')
    clock.set_stamp(3_000_000_007)
    assert _same(clock, make_clock(3_000_000_007))


def test_jtc_state_bytes_equal_fill_state():
    msg = JointTrajectoryControllerState(
        joint_names=NAMES, reference=JointTrajectoryPoint(), feedback=JointTrajectoryPoint(),
        error=JointTrajectoryPoint(), output=JointTrajectoryPoint())
    fill_state(msg, 0, np.zeros((6, 7)), np.zeros(6))
    raw = SerializedTemplate(msg, ARRAYS)
    state, torque = RNG.normal(size=(6, 7)), RNG.normal(size=6)
    fill_raw(raw, 5_000_000_001, state, torque)
    assert _same(raw, fill_state(msg, 5_000_000_001, state, torque))


def test_refusals():
    msg = make_joint_state(NAMES, 0, position=np.zeros(6))
    with pytest.raises(ContractError, match='empty'):
        SerializedTemplate(msg, ('velocity',))
    raw = SerializedTemplate(msg, ('position',))
    with pytest.raises(ContractError, match='shape'):
        raw.set('position', np.zeros(5))
    with pytest.raises(ContractError, match='int32'):
        raw.set_stamp(2 ** 31 * 1_000_000_000)


def _jtc_template():
    msg = JointTrajectoryControllerState(
        joint_names=NAMES, reference=JointTrajectoryPoint(), feedback=JointTrajectoryPoint(),
        error=JointTrajectoryPoint(), output=JointTrajectoryPoint())
    fill_state(msg, 9, RNG.normal(size=(6, 7)), RNG.normal(size=6))
    if hasattr(msg, 'speed_scaling_factor'):
        msg.speed_scaling_factor = 1.0
    return msg, ARRAYS, 'header.stamp'


def test_the_bytes_are_what_a_normal_publish_sends():
    """Over DDS, for each per-tick message: the same length and the same message as
    ``publish(msg)`` (a recorder such as rosbags refuses the trailing bytes that
    ``serialize_message`` leaves)."""
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from fj_msgs_py import qos
    cases = [
        (make_joint_state(NAMES, 7, position=np.arange(6.0), velocity=np.ones(6)),
         ('position', 'velocity'), 'header.stamp'),
        (make_joint_state(NAMES, 7, effort=np.arange(6.0)), ('effort',), 'header.stamp'),
        (controller_state_to_msg(NAMES, RNG.normal(size=(6, 7))), ('data',), None),
        (make_clock(3_000_000_007), (), 'clock'),
        _jtc_template(),
    ]
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node('raw_probe', context=context, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        for k, (msg, arrays, stamp) in enumerate(cases):
            got = []
            topic = f'/raw_probe_{k}'
            node.create_subscription(type(msg), topic, got.append, qos.STATE, raw=True)
            pub = node.create_publisher(type(msg), topic, qos.STATE)
            deadline = time.monotonic() + 10.0
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            raw = SerializedTemplate(msg, arrays, stamp)
            pub.publish(msg)
            pub.publish(raw.data())
            while len(got) < 2 and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            assert len(got) == 2, type(msg).__name__
            assert len(got[1]) == len(got[0]) == len(raw.data()), type(msg).__name__
            assert _equal_bits(deserialize_message(got[1], type(msg)), msg)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
