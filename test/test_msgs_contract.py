"""The message contract (fj_msgs_py): conversions, encodings, validation, QoS.

In-process and fast; only the last test touches DDS (a private rclpy Context).
"""
import array
import math
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fj_msgs_py import qos, topics
from fj_msgs_py.convert import (CONTROLLER_STATE_FIELDS, GAIN_FIELDS, ContractError, NameIndex,
                                all_finite, controller_state_to_msg, fill_joint_state,
                                fill_labelled, gains_to_msg, joint_state_to_arrays,
                                labelled_to_msg, load_inertia_to_msg, make_clock,
                                make_diagnostic, make_diagnostic_array, make_joint_state,
                                msg_to_controller_state, msg_to_gains, msg_to_labelled,
                                msg_to_load_inertia, ns_to_stamp, points_to_trajectory_msg,
                                stamp_to_ns, trajectory_to_points)
from fj_msgs_py.validate import (parse_trajectory, validate_gains, validate_joint_state,
                                 validate_trajectory)

JOINTS = ('axis1', 'axis2', 'axis3')
LIMITS = np.array([[-1.0, 1.0], [-2.0, 2.0], [-3.0, 3.0]])
# Values whose float64 bits are easy to lose: non-terminating binary, subnormal, -0, max.
AWKWARD = [0.1, 1.0 / 3.0, math.pi, 5e-324, -0.0, 1.7976931348623157e308]


def bits(values):
    return np.asarray(values, dtype=np.float64).view(np.uint64).tolist()


# ------------------------------------------------------------------ time ---

def test_time_round_trip_keeps_nanosec_in_range():
    assert (ns_to_stamp(1_500_000_001).sec, ns_to_stamp(1_500_000_001).nanosec) == (1, 500_000_001)
    assert (ns_to_stamp(-1).sec, ns_to_stamp(-1).nanosec) == (-1, 999_999_999)
    for ns in (0, 1, 999_999_999, 1_000_000_000, -1, -1_000_000_001, 2 ** 31 * 10 ** 9 - 1):
        assert stamp_to_ns(ns_to_stamp(ns)) == ns
    assert stamp_to_ns(Duration(sec=2, nanosec=5)) == 2_000_000_005
    clock = make_clock(3_000_000_007)
    assert (clock.clock.sec, clock.clock.nanosec) == (3, 7)
    with pytest.raises(ContractError, match='int32'):
        ns_to_stamp(2 ** 31 * 10 ** 9)


# ----------------------------------------------------------- joint state ---

def test_joint_state_is_reordered_to_the_configured_names():
    msg = make_joint_state(['axis3', 'axis1', 'axis2'], 5, position=[3.0, 1.0, 2.0],
                           velocity=[-3.0, -1.0, -2.0])
    position, velocity, effort = joint_state_to_arrays(msg, NameIndex(JOINTS))
    assert position.tolist() == [1.0, 2.0, 3.0]
    assert velocity.tolist() == [-1.0, -2.0, -3.0]
    assert effort is None


def test_name_index_is_cached_and_rebuilt_when_the_names_change():
    index = NameIndex(JOINTS)
    first = index.index_for(['axis2', 'axis3', 'axis1'])
    assert first.tolist() == [2, 0, 1]
    assert index.index_for(['axis2', 'axis3', 'axis1']) is first       # same names: cached
    assert index.index_for(('axis2', 'axis3', 'axis1')) is first       # a tuple too
    assert index.index_for(['axis1', 'axis2', 'axis3']).tolist() == [0, 1, 2]
    # Extra names are ignored by the conversion (validate_joint_state rejects them).
    assert index.index_for(['x', 'axis3', 'axis2', 'axis1']).tolist() == [3, 2, 1]
    with pytest.raises(ContractError, match=r"lacks configured joints \['axis3'\]"):
        index.index_for(['axis1', 'axis2'])
    with pytest.raises(ContractError, match='duplicate'):
        index.index_for(['axis1', 'axis1', 'axis2', 'axis3'])
    with pytest.raises(ContractError, match='duplicate'):
        NameIndex(['a', 'a'])


def test_joint_state_from_numpy_carries_exact_float64_values():
    names = [f'j{i}' for i in range(len(AWKWARD))]
    single = np.array(AWKWARD[:5], dtype=np.float32).tolist() + [1.0]   # float32 in: widened
    msg = make_joint_state(names, Time(sec=4, nanosec=2), position=np.array(AWKWARD),
                           effort=np.array(single, dtype=np.float32))
    assert isinstance(msg.position, array.array) and msg.position.typecode == 'd'
    assert bits(msg.position) == bits(AWKWARD)
    assert bits(msg.effort) == bits(single)
    assert len(msg.velocity) == 0
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (4, 2)
    wire = deserialize_message(serialize_message(msg), JointState)
    assert bits(wire.position) == bits(AWKWARD)
    position, _, _ = joint_state_to_arrays(wire, NameIndex(names))
    assert bits(position) == bits(AWKWARD)


def test_make_joint_state_rejects_a_wrong_length():
    with pytest.raises(ContractError, match=r'effort: shape \(2,\), expected \(3,\)'):
        make_joint_state(JOINTS, 0, effort=[1.0, 2.0])


def test_fill_joint_state_writes_in_place_and_copies_the_stamp():
    msg = make_joint_state(JOINTS, 0, effort=np.zeros(3))
    buffer = msg.effort
    encoder_stamp = Time(sec=7, nanosec=11)
    fill_joint_state(msg, encoder_stamp, effort=np.array([0.5, -1.5, 2.5]))
    assert msg.effort is buffer and msg.effort.tolist() == [0.5, -1.5, 2.5]
    assert msg.header.stamp is not encoder_stamp
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (7, 11)
    fill_joint_state(msg, 12_000_000_013, position=[1.0, 2.0, 3.0])    # empty field: allocated
    assert msg.position.tolist() == [1.0, 2.0, 3.0] and msg.effort.tolist() == [0.5, -1.5, 2.5]
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 13)


def test_fill_joint_state_works_with_rclpy_field_checks_on():
    msg = JointState(check_fields=True)    # what ROS_PYTHON_CHECK_FIELDS=1 gives every message
    msg.name = list(JOINTS)
    fill_joint_state(msg, 1, position=np.array([0.1, 0.2, 0.3]), velocity=np.zeros(3))
    assert bits(msg.position) == bits([0.1, 0.2, 0.3])


@pytest.mark.parametrize('values, expected', [
    ([1.0, -2.0, 0.0], True),
    ([1e308, 1e308, -1e308], True),          # the sum overflows, the values are finite
    ([1.0, math.nan, 2.0], False),
    ([math.inf, -math.inf], False),
    ([], True),
])
def test_all_finite_is_exact(values, expected):
    assert all_finite(array.array('d', values)) is expected


# ------------------------------------------------------ joint state checks ---

def good_joint_state():
    return make_joint_state(['axis2', 'axis1', 'axis3'], 9, position=[0.2, 0.1, 0.3],
                            velocity=[2.0, 1.0, 3.0])


def _set(attribute, value):
    def mutate(msg):
        setattr(msg, attribute, value)
    return mutate


JOINT_STATE_REJECTIONS = {
    'no-names': (_set('name', []), 'no joint names'),
    'duplicate': (_set('name', ['axis1', 'axis1', 'axis3']), 'duplicate joint names'),
    'missing': (_set('name', ['axis1', 'axis2', 'axis9']), "lacks configured joints ['axis3']"),
    'short-position': (_set('position', array.array('d', [0.1, 0.2])),
                       'position has 2 values for 3 names'),
    'no-velocity': (_set('velocity', array.array('d')), 'velocity missing'),
    'nan': (_set('position', array.array('d', [0.1, math.nan, 0.3])),
            'non-finite position value nan for joint axis1'),
    'inf': (_set('velocity', array.array('d', [0.1, 0.2, math.inf])),
            'non-finite velocity value inf for joint axis3'),
    'effort-length': (_set('effort', array.array('d', [1.0])), 'effort has 1 values for 3 names'),
}


@pytest.mark.parametrize('case', list(JOINT_STATE_REJECTIONS))
def test_validate_joint_state_reasons(case):
    mutate, reason = JOINT_STATE_REJECTIONS[case]
    msg = good_joint_state()
    mutate(msg)
    assert reason in validate_joint_state(msg, NameIndex(JOINTS))


def test_validate_joint_state_accepts_good_and_flags_extras_stamp_and_types():
    index = NameIndex(JOINTS)
    assert validate_joint_state(good_joint_state(), index) == ''
    assert validate_joint_state(good_joint_state(), JOINTS) == ''
    huge = make_joint_state(JOINTS, 1, position=[1e308] * 3, velocity=[-1e308] * 3)
    assert validate_joint_state(huge, index) == ''       # the sums overflow, the values are fine
    extra = make_joint_state(JOINTS + ('axis7',), 1, position=np.zeros(4), velocity=np.zeros(4))
    assert "unknown joint names ['axis7']" in validate_joint_state(extra, index)
    unstamped = make_joint_state(JOINTS, 0, position=np.zeros(3), velocity=np.zeros(3))
    assert validate_joint_state(unstamped, index, require_stamp=True) == 'header.stamp not set'
    assert validate_joint_state(unstamped, index, need=('position',)) == ''
    assert 'effort missing' in validate_joint_state(unstamped, index, need=('effort',))
    assert 'malformed' in validate_joint_state(JointTrajectory(), index)


# ------------------------------------------------------------ trajectory ---

def good_trajectory():
    """Three points for the joints in message order axis3, axis1, axis2."""
    positions = np.array([[0.0, 0.0, 0.0], [1.5, 0.5, -1.0], [3.0, 1.0, -2.0]])  # at the limits
    velocities = np.array([[0.0, 0.0, 0.0], [3.0, 1.0, -2.0], [0.0, 0.0, 0.0]])
    return points_to_trajectory_msg(['axis3', 'axis1', 'axis2'], [0.0, 0.5, 1.25], positions,
                                    velocities, start_time_ns=2_000_000_003)


def test_trajectory_round_trip_reorders_joints_to_the_configured_order():
    msg = good_trajectory()
    assert (msg.points[2].time_from_start.sec, msg.points[2].time_from_start.nanosec) == \
        (1, 250_000_000)
    parsed = trajectory_to_points(msg, JOINTS)
    assert parsed.names_order_index.tolist() == [1, 2, 0]
    assert parsed.times.tolist() == [0.0, 0.5, 1.25]
    assert parsed.positions.tolist() == [[0.0, 0.0, 0.0], [0.5, -1.0, 1.5], [1.0, -2.0, 3.0]]
    assert parsed.velocities.tolist() == [[0.0, 0.0, 0.0], [1.0, -2.0, 3.0], [0.0, 0.0, 0.0]]
    assert parsed.accelerations is None
    assert parsed.start_time_ns == 2_000_000_003 and parsed.duration == 1.25
    assert not parsed.positions.flags.writeable
    wire = deserialize_message(serialize_message(msg), JointTrajectory)
    assert trajectory_to_points(wire, NameIndex(JOINTS)).positions.tolist() == \
        parsed.positions.tolist()


def test_valid_trajectory_is_accepted_at_its_limits_and_without_velocities():
    assert validate_trajectory(good_trajectory(), JOINTS, LIMITS) == ''
    bare = points_to_trajectory_msg(JOINTS, [0.0], [[-1.0, -2.0, -3.0]])
    parsed, reason = parse_trajectory(bare, JOINTS, LIMITS)
    assert reason == '' and parsed.velocities is None and parsed.start_time_ns == 0


def _point(k, **fields):
    def mutate(msg):
        for name, value in fields.items():
            if name == 'time_from_start':
                value = Duration(sec=value[0], nanosec=value[1])
            else:
                value = array.array('d', value)
            setattr(msg.points[k], name, value)
    return mutate


def _names(names):
    def mutate(msg):
        msg.joint_names = names
    return mutate


def _two_joints(msg):
    fresh = points_to_trajectory_msg(['axis1', 'axis2'], [0.0, 1.0], np.zeros((2, 2)))
    msg.joint_names, msg.points = fresh.joint_names, fresh.points


def _stamp(msg):
    msg.header.stamp.sec = -1


REJECTIONS = {
    'no-points': (lambda m: setattr(m, 'points', []), 'empty trajectory: no points'),
    'no-joint-names': (_names([]), 'empty trajectory: no joint_names'),
    'unknown-joint': (_names(['axis3', 'axis9', 'axis2']), "unknown joint names ['axis9']"),
    'duplicate-joint': (_names(['axis3', 'axis3', 'axis2']), "duplicate joint names ['axis3']"),
    'missing-joint': (_two_joints, "missing joints ['axis3']"),
    'short-positions': (_point(1, positions=[1.0, 2.0]), 'point 1: 2 positions for 3 joint_names'),
    'short-velocities': (_point(2, velocities=[1.0]), 'point 2: 1 velocities for 3 joint_names'),
    'velocities-dropped': (_point(1, velocities=[]), 'point 1: velocities missing'),
    'accelerations-late': (_point(2, accelerations=[0.0, 0.0, 0.0]),
                           'point 2: accelerations given though point 0 has none'),
    'effort-length': (_point(0, effort=[1.0]), 'point 0: 1 effort for 3 joint_names'),
    'nan-position': (_point(1, positions=[0.0, math.nan, 0.0]),
                     'point 1: non-finite positions value nan for joint axis1'),
    'inf-velocity': (_point(2, velocities=[0.0, 0.0, math.inf]),
                     'point 2: non-finite velocities value inf for joint axis2'),
    'repeated-time': (_point(2, time_from_start=(0, 500_000_000)),
                      'point 2: time_from_start 0.5 s is not after point 1'),
    'decreasing-time': (_point(1, time_from_start=(2, 0)),
                        'point 2: time_from_start 1.25 s is not after point 1 (2.0 s)'),
    'negative-time': (_point(0, time_from_start=(-1, 500_000_000)),
                      'point 0: negative time_from_start (-0.5 s)'),
    'bad-nanosec': (_point(1, time_from_start=(0, 1_500_000_000)), 'nanosec 1500000000'),
    'negative-stamp': (_stamp, 'header.stamp'),
    'above-limit': (_point(2, positions=[3.0, 1.0 + 1e-9, -2.0]),
                    'point 2: joint axis1 position 1.000000001 outside its limits [-1.0, 1.0]'),
    'below-limit': (_point(1, positions=[-3.5, 0.0, 0.0]),
                    'point 1: joint axis3 position -3.5 outside its limits [-3.0, 3.0]'),
}


@pytest.mark.parametrize('case', list(REJECTIONS))
def test_trajectory_rejection_reason(case):
    mutate, reason = REJECTIONS[case]
    msg = good_trajectory()
    mutate(msg)
    result = validate_trajectory(msg, JOINTS, LIMITS)
    assert reason in result, result
    parsed, again = parse_trajectory(msg, NameIndex(JOINTS), LIMITS)
    assert parsed is None and again == result


def test_trajectory_to_points_raises_and_validation_never_does():
    msg = good_trajectory()
    msg.points = []
    with pytest.raises(ContractError, match='no points'):
        trajectory_to_points(msg, JOINTS)
    assert 'malformed trajectory message' in validate_trajectory(JointState(), JOINTS, LIMITS)
    point = JointTrajectoryPoint(positions=[0.0, 0.0, 0.0])
    point.time_from_start = Duration(sec=0)
    assert validate_trajectory(JointTrajectory(joint_names=list(JOINTS), points=[point]),
                               JOINTS, LIMITS) == ''
    with pytest.raises(ValueError, match='position_limits'):
        validate_trajectory(msg, JOINTS, LIMITS[:2])        # a configuration error raises


# -------------------------------------------------------- labelled arrays ---

def gains():
    return gains_to_msg(['axis2', 'axis1'], GAIN_FIELDS, [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])


def test_gains_layout_is_labelled_row_major():
    msg = gains()
    first, second = msg.layout.dim
    assert (first.label, first.size, first.stride) == ('joints:axis2,axis1', 2, 6)
    assert (second.label, second.size, second.stride) == \
        ('fields:inertia_ratio,robust_gain_k,robust_P', 3, 3)
    assert msg.layout.data_offset == 0
    assert msg.data.tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]   # data[i*F + j] = values[i, j]
    joints, fields, values = msg_to_gains(deserialize_message(serialize_message(msg),
                                                              Float64MultiArray))
    assert joints == ('axis2', 'axis1') and fields == GAIN_FIELDS
    assert values.tolist() == [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    # Rows in the controller's order through a NameIndex.
    assert values[NameIndex(['axis1', 'axis2']).index_for(joints)][:, 1].tolist() == [5.0, 2.0]
    assert validate_gains(msg, ['axis1', 'axis2']) == ''


def test_labelled_layout_honours_data_offset():
    msg = labelled_to_msg(['a', 'b'], ['x'], [[7.0], [8.0]])
    msg.layout.data_offset = 2
    msg.data = array.array('d', [0.0, 0.0, 7.0, 8.0])
    assert msg_to_labelled(msg)[2].tolist() == [[7.0], [8.0]]


def _dim(k, **fields):
    def mutate(msg):
        for name, value in fields.items():
            setattr(msg.layout.dim[k], name, value)
    return mutate


def _data(values):
    def mutate(msg):
        msg.data = array.array('d', values)
    return mutate


MALFORMED_GAINS = {
    'three-dims': (lambda m: m.layout.dim.append(MultiArrayDimension(label='x:a', size=1)),
                   'layout has 3 dimensions, expected 2'),
    'one-dim': (lambda m: m.layout.dim.pop(), 'layout has 1 dimensions'),
    'wrong-kind': (_dim(0, label='axes:axis2,axis1'), "does not start with 'joints:'"),
    'no-kind': (_dim(1, label='inertia_ratio,robust_gain_k,robust_P'),
                "does not start with 'fields:'"),
    'size-mismatch': (_dim(0, size=3, stride=9), 'joints: 2 names in the label but size 3'),
    'stride': (_dim(1, stride=2), 'strides (6, 2) do not match a row-major (2, 3) table'),
    'short-data': (_data([1.0, 2.0, 3.0, 4.0, 5.0]), 'data has 5 values, expected'),
    'duplicate-joint': (_dim(0, label='joints:axis1,axis1'), 'duplicate joints'),
    'empty-name': (_dim(0, label='joints:axis1,'), "joints label '' is empty"),
    'nan': (_data([1.0, 2.0, 3.0, 4.0, math.nan, 6.0]),
            'non-finite value nan at axis1, robust_gain_k'),
    'missing-field': (_dim(1, label='fields:inertia_ratio,robust_gain_k,other'),
                      "lack fields ['robust_P']"),
}


@pytest.mark.parametrize('case', list(MALFORMED_GAINS))
def test_malformed_gains_are_rejected_with_a_reason(case):
    mutate, reason = MALFORMED_GAINS[case]
    msg = gains()
    mutate(msg)
    result = validate_gains(msg, ['axis1', 'axis2'])
    assert result.startswith('malformed gains') and reason in result, result
    with pytest.raises(ContractError):
        msg_to_gains(msg)


def test_gains_for_other_joints_and_bad_inputs_are_rejected():
    assert 'differ from configured' in validate_gains(gains(), JOINTS)
    assert 'malformed gains message' in validate_gains(JointState(), JOINTS)
    with pytest.raises(ContractError, match=r"lack fields \['robust_P'\]"):
        gains_to_msg(['axis1'], ('inertia_ratio', 'robust_gain_k'), [[1.0, 2.0]])
    with pytest.raises(ContractError, match='contains , : or whitespace'):
        gains_to_msg(['axis,1'], GAIN_FIELDS, [[1.0, 2.0, 3.0]])
    with pytest.raises(ContractError, match=r'shape \(3,\), expected \(1, 3\)'):
        gains_to_msg(['axis1'], GAIN_FIELDS, [1.0, 2.0, 3.0])


def test_controller_state_round_trip_and_in_place_fill():
    values = np.arange(21.0).reshape(3, 7)
    msg = controller_state_to_msg(JOINTS, np.zeros((3, 7)))
    assert msg.layout.dim[1].label == 'fields:' + ','.join(CONTROLLER_STATE_FIELDS)
    buffer = msg.data
    fill_labelled(msg, values)
    assert msg.data is buffer
    joints, decoded = msg_to_controller_state(msg)
    assert joints == JOINTS and decoded.tolist() == values.tolist()
    assert decoded[1, CONTROLLER_STATE_FIELDS.index('s')] == 12.0
    with pytest.raises(ContractError, match='expected'):
        msg_to_controller_state(gains())
    with pytest.raises(ContractError, match='shape'):
        fill_labelled(msg, np.zeros((3, 6)))


def test_load_inertia_round_trip():
    joints, inertia = msg_to_load_inertia(load_inertia_to_msg(JOINTS, [1000.0, 1500.0, 400.0]))
    assert joints == JOINTS and inertia.tolist() == [1000.0, 1500.0, 400.0]
    with pytest.raises(ContractError, match='positive'):
        msg_to_load_inertia(load_inertia_to_msg(JOINTS, [1000.0, 0.0, 400.0]))


# ------------------------------------------------------------ diagnostics ---

def test_diagnostics():
    status = make_diagnostic('fj/controller', 1, 'late ticks', {'overruns': 3, 'p99_ms': 0.1})
    assert status.level == DiagnosticStatus.WARN and status.name == 'fj/controller'
    assert [(kv.key, kv.value) for kv in status.values] == [('overruns', '3'), ('p99_ms', '0.1')]
    assert make_diagnostic('x', DiagnosticStatus.ERROR, 'e', {}).level == DiagnosticStatus.ERROR
    with pytest.raises(ContractError, match='level 7'):
        make_diagnostic('x', 7, '', {})
    array_msg = make_diagnostic_array(5_000_000_001, [status])
    assert (array_msg.header.stamp.sec, array_msg.header.stamp.nanosec) == (5, 1)
    assert array_msg.status[0] is status


# -------------------------------------------------------- names and QoS ---

def test_names_and_types():
    for name in topics.TOPIC_TYPES:
        assert name.startswith('/')
    assert topics.TOPIC_TYPES[topics.TORQUE_COMMAND] is JointState
    assert set(topics.SERVICE_TYPES) == {'~/reset', '~/rebuild_schedule'}


def test_qos_profiles():
    assert qos.CONTROL_STREAM.reliability == ReliabilityPolicy.RELIABLE
    assert qos.CONTROL_STREAM.depth == 1
    assert qos.CONTROL_STREAM.durability == DurabilityPolicy.VOLATILE
    assert qos.TRAJECTORY.reliability == ReliabilityPolicy.RELIABLE
    assert qos.TRAJECTORY.history == HistoryPolicy.KEEP_ALL     # no silent loss in a burst
    assert qos.LATCHED.durability == DurabilityPolicy.TRANSIENT_LOCAL and qos.LATCHED.depth == 1
    assert qos.CLOCK.reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos.CLOCK_PUBLISHER.reliability == ReliabilityPolicy.RELIABLE


# --------------------------------------------------------------- DDS ---

def test_latched_gains_reach_a_subscriber_created_after_publishing():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes = []
    try:
        server = rclpy.create_node('gain_server_probe', context=context)
        nodes.append(server)
        publisher = server.create_publisher(Float64MultiArray, topics.ROBUST_GAINS, qos.LATCHED)
        publisher.publish(gains())
        controller = rclpy.create_node('controller_probe', context=context)
        nodes.append(controller)
        received = []
        controller.create_subscription(Float64MultiArray, topics.ROBUST_GAINS, received.append,
                                       qos.LATCHED)
        for node in nodes:
            executor.add_node(node)
        deadline = time.monotonic() + 10.0
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert len(received) == 1
        joints, fields, values = msg_to_gains(received[0])
        assert joints == ('axis2', 'axis1') and fields == GAIN_FIELDS
        assert values.tolist() == [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
