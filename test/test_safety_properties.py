"""Property-based tests (hypothesis) of trajectory, encoder and gains validation.

For any input: the validators never raise, and they return either a valid result or a
reason; the serialized-trajectory decoder agrees with rclpy's deserializer followed by
the message validator (an independent oracle), on valid and on broken messages alike;
an encoder sample of any value gives a finite torque within the limit or a reason.
"""
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fj_control.core.params import RobotConfig, load_robot
from fj_control.core.servo import GainUpdate, Servo, ServoSettings
from fj_msgs_py.cdr import parse_trajectory_bytes, trajectory_counts
from fj_msgs_py.convert import NameIndex
from fj_msgs_py.validate import parse_trajectory

ROBOT = load_robot()
TWO = RobotConfig(joints=(ROBOT.joints[0], ROBOT.joints[5]), controller=ROBOT.controller)
JOINTS = ('a1', 'a2', 'a3')
LIMITS = np.array([[-1.0, 1.0], [-2.0, 2.0], [-3.0, 3.0]])
FAST = settings(max_examples=80, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.floats(min_value=-2.0, max_value=2.0))
names = st.lists(st.sampled_from(JOINTS + ('a4', '', 'a1 ')), min_size=0, max_size=5)


@st.composite
def trajectories(draw):
    """JointTrajectory messages, mostly near-valid, often broken in one place."""
    joint_names = draw(st.one_of(st.permutations(JOINTS), names))
    n = len(joint_names)
    m = draw(st.integers(0, 6))
    fields = draw(st.sets(st.sampled_from(['velocities', 'accelerations', 'effort'])))
    msg = JointTrajectory(joint_names=list(joint_names))
    msg.header.stamp.sec = draw(st.integers(-2, 5))
    msg.header.stamp.nanosec = draw(st.sampled_from([0, 7, 999_999_999]))
    t = 0
    for _ in range(m):
        point = JointTrajectoryPoint()
        size = draw(st.sampled_from([n, n, n, max(n - 1, 0), n + 1]))
        point.positions = draw(st.lists(floats, min_size=size, max_size=size))
        for field in fields:
            k = draw(st.sampled_from([n, n, n, 0, 1]))
            setattr(point, field, draw(st.lists(floats, min_size=k, max_size=k)))
        t += draw(st.integers(-1, 3)) * 250_000_000
        point.time_from_start.sec = t // 1_000_000_000
        point.time_from_start.nanosec = draw(st.sampled_from(
            [t % 1_000_000_000, t % 1_000_000_000, 1_500_000_000]))
        msg.points.append(point)
    return msg


@FAST
@given(trajectories())
def test_the_cdr_decoder_agrees_with_rclpy_and_the_message_validator(msg):
    raw = serialize_message(msg)
    oracle, expected = parse_trajectory(deserialize_message(raw, JointTrajectory),
                                        NameIndex(JOINTS), LIMITS)
    parsed, reason = parse_trajectory_bytes(raw, NameIndex(JOINTS), LIMITS, 10_000)
    if len(msg.joint_names) > len(JOINTS):          # rejected on the count, before decoding
        assert parsed is None and 'joint_names for 3 configured joints' in reason
        return
    assert reason == expected
    if oracle is None:
        assert parsed is None and reason
    else:
        for field in ('times', 'positions', 'velocities', 'accelerations'):
            a, b = getattr(oracle, field), getattr(parsed, field)
            assert (a is None and b is None) or np.array_equal(a, b)
        assert parsed.start_time_ns == oracle.start_time_ns


@FAST
@given(trajectories(), st.data())
def test_truncated_or_corrupted_bytes_never_raise(msg, data):
    raw = bytearray(serialize_message(msg))
    cut = data.draw(st.integers(0, len(raw)))
    flips = data.draw(st.lists(st.tuples(st.integers(0, max(len(raw) - 1, 0)),
                                         st.integers(0, 255)), max_size=4))
    broken = raw[:cut]
    for i, value in flips:
        if i < len(broken):
            broken[i] = value
    parsed, reason = parse_trajectory_bytes(bytes(broken), NameIndex(JOINTS), LIMITS, 10_000)
    assert (parsed is None) == bool(reason)
    names, points, why = trajectory_counts(bytes(broken))
    assert isinstance(names, int) and isinstance(points, int) and isinstance(why, str)


def test_a_20000_name_trajectory_is_rejected_on_its_count():
    msg = JointTrajectory(joint_names=['a1'] * 20_000)
    msg.points = [JointTrajectoryPoint(positions=[0.0] * 20_000)]
    raw = serialize_message(msg)
    assert trajectory_counts(raw) == (20_000, 1, '')
    parsed, reason = parse_trajectory_bytes(raw, NameIndex(JOINTS), LIMITS, 10_000)
    assert parsed is None and reason.startswith('20000 joint_names for 3 configured joints')
    # the message path is O(names) too and names the duplicate
    msg.joint_names = ['a1'] * 19_999 + ['a2']
    assert "duplicate joint names ['a1']" in parse_trajectory(msg, NameIndex(JOINTS), LIMITS)[1]


# ------------------------------------------------------------------ encoders ---

samples = st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                             st.floats(min_value=-1.0, max_value=1.0)), min_size=0, max_size=3)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(-5, 400), samples), min_size=1, max_size=40))
def test_any_encoder_stream_gives_a_safe_torque_or_a_reason(stream):
    s = Servo(TWO, ServoSettings.from_controller(TWO.controller, mode='conventional'))
    s.submit(_move(), 0)
    limit = s.limit
    for stamp_ms, values in stream:
        out, reason = s.on_encoder(stamp_ms * 1_000_000, values, stamp_ms * 1e-3,
                                   clock_ns=200_000_000)
        if out is None:
            assert reason
        else:
            assert out.torque.shape == (2,) and np.all(np.isfinite(out.torque))
            assert np.all(np.abs(out.torque) <= limit)
    ticks = s.counters['ticks'] + s.counters['repeated']
    dropped = s.counters['dropped'] + s.counters['stale'] + s.counters['future_stamps']
    assert ticks + dropped == len(stream)                       # every sample accounted for


def _move():
    from fj_control.core.trajectory import TrajectoryPoints
    return TrajectoryPoints([0.3], [[0.01, -0.01]], [[0.0, 0.0]], [[0.0, 0.0]])


# --------------------------------------------------------------------- gains ---

values = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.floats(min_value=0.0, max_value=3.0))


@settings(max_examples=200, deadline=None)
@given(st.lists(values, min_size=0, max_size=3), st.lists(values, min_size=0, max_size=3),
       st.one_of(st.none(), st.lists(values, min_size=2, max_size=2)))
def test_check_gains_never_raises_and_accepts_exactly_the_valid_ones(ratio, k, k_ff):
    s = Servo(TWO, ServoSettings.from_controller(TWO.controller, mode='conventional'))
    reason = s.check_gains(GainUpdate(ratio, k, k_ff))
    ranges = [j.inertia_range for j in TWO.joints]
    valid = (len(ratio) == 2 and len(k) == 2
             and all(math.isfinite(x) and x >= 0 for x in list(ratio) + list(k)
                     + list(k_ff or []))
             and all(lo <= r <= hi for r, (lo, hi) in zip(ratio, ranges)))
    assert (reason == '') == valid, reason
