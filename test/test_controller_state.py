"""``~/controller_state`` (control_msgs/JointTrajectoryControllerState) in a lockstep run.

The harness of test_nodes: the controller in process, encoder ticks sent by hand, a
JointPlant stepped with each answer's torque. Each tick's JTC state is checked against the
labelled /fj/controller_state and the torque of the same tick.
"""
import numpy as np
import rclpy.qos

from control_msgs.msg import JointTrajectoryControllerState
from fj_control.nodes.jtc_state import fill_state
from fj_msgs_py.convert import msg_to_controller_state
from fj_plant_sim.joint_plant import JointPlant
from test_nodes import MS, NAMES, TWO, Drive, Probe, controller, move, ros  # noqa: F401

TOPIC = '/controller/controller_state'


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _lockstep(ros, ticks, **params):
    """A move to (0.05, -0.04) over 0.2 s; per tick (stamp, torque msg, labelled state)
    and the JTC states received, in order."""
    ctrl = controller(ros, mode='robust', robust_gain_override=[0.05], **params)
    probe = ros.add(Probe)
    received = []
    probe.create_subscription(JointTrajectoryControllerState, TOPIC, received.append,
                              rclpy.qos.QoSProfile(depth=10_000))
    drive = Drive(ros, probe, ctrl)
    ros.spin_until(lambda: ctrl.jtc_state._publisher.get_subscription_count() > 0, 'matching')
    plant = JointPlant(TWO.joints, TWO.controller.period)
    drive.send(move(goal=(0.05, -0.04), duration=0.2), accepted=True)
    sent = []
    stamp = 10 * MS
    for _ in range(ticks):
        answer = drive.tick(stamp, position=plant.measured_motor_angle)
        sent.append((stamp, answer, probe.states[-1]))
        plant.step(np.asarray(answer.effort))
        stamp += MS
    expected = len(range(0, ticks, ctrl.jtc_state.decimation))
    ros.spin_until(lambda: len(received) >= expected, 'the JTC states')
    return ctrl, sent, received


def test_each_tick_publishes_a_jtc_state_consistent_with_the_torque_and_the_table(ros):
    ctrl, sent, received = _lockstep(ros, 300)
    assert len(received) == len(sent) == 300
    moved = 0.0
    for (stamp, torque_msg, labelled), msg in zip(sent, received):
        assert _stamp_ns(msg) == stamp == _stamp_ns(torque_msg)     # the tick's time
        assert list(msg.joint_names) == list(NAMES)
        joints, table = msg_to_controller_state(labelled)
        assert list(joints) == list(NAMES)
        reference, feedback, error = (np.array(p.positions) for p in
                                      (msg.reference, msg.feedback, msg.error))
        assert np.array_equal(reference, table[:, 0])
        assert np.array_equal(feedback, table[:, 3])
        assert np.array_equal(error, reference - feedback)           # bit for bit
        assert np.array_equal(np.array(msg.error.velocities),
                              np.array(msg.reference.velocities)
                              - np.array(msg.feedback.velocities))
        assert np.array_equal(np.array(msg.reference.velocities), table[:, 1])
        assert np.array_equal(np.array(msg.feedback.velocities), table[:, 4])
        assert np.array_equal(np.array(msg.output.effort), np.array(torque_msg.effort))
        moved = max(moved, float(np.abs(error).max()))
    final = np.array(received[-1].reference.positions)
    assert np.allclose(final, [0.05, -0.04], atol=1e-12)             # the move ran
    assert moved > 1e-6                                              # with a tracking error
    assert ctrl.jtc_state.published == 300


def test_decimation_publishes_every_nth_tick_from_the_first(ros):
    _, sent, received = _lockstep(ros, 50, controller_state_decimation=7)
    assert [_stamp_ns(m) for m in received] == [sent[k][0] for k in range(0, 50, 7)]
    for k, msg in zip(range(0, 50, 7), received):
        assert np.array_equal(np.array(msg.output.effort), np.array(sent[k][1].effort))


def test_fill_state_maps_the_table_columns():
    state = np.array([[1.0, 2.0, 9.0, 0.25, 0.5, 9.0, 9.0],
                      [-1.0, 0.0, 9.0, -0.75, 0.125, 9.0, 9.0]])
    msg = fill_state(JointTrajectoryControllerState(joint_names=['a', 'b']), 3_000_000_007,
                     state, np.array([1.5, -2.5]))
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 7)
    assert list(msg.reference.positions) == [1.0, -1.0]
    assert list(msg.reference.velocities) == [2.0, 0.0]
    assert list(msg.feedback.positions) == [0.25, -0.75]
    assert list(msg.error.positions) == [0.75, -0.25]
    assert list(msg.error.velocities) == [1.5, -0.125]
    assert list(msg.output.effort) == [1.5, -2.5]

