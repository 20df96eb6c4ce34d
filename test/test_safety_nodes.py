"""Issue 11 through the nodes in process: hostile messages, floods, large trajectories.

Same harness as test_nodes (a private Context, a probe node sending encoder ticks by hand
and waiting for each answer). Counts, not clocks: "no tick missed" is every encoder tick
answered with its own stamp; "unchanged" is bit for bit against a clean run.
"""
import math
import threading

import numpy as np
import pytest
import rclpy
import rclpy.node
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from fj_control.nodes import robot_overrides
from fj_control.nodes.controller_node import ControllerNode
from fj_control.nodes.plant_node import PlantNode
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import (gains_to_msg, make_joint_state, msg_to_controller_state,
                                points_to_trajectory_msg, stamp_to_ns)
from fj_plant_sim.joint_plant import JointPlant
from test_nodes import MS, NAMES, TWO, Drive, Probe, _bad, controller, move, ros  # noqa: F401

LIMIT = np.array([j.torque_limit for j in TWO.joints])


def _diag(probe, key):
    for msg in reversed(probe.diagnostics):
        for status in msg.status:
            if 'controller' in status.name:
                return {kv.key: kv.value for kv in status.values}[key], status
    raise AssertionError('no controller diagnostics')


def gains(ratio=(1.0, 1.0), names=NAMES, k=(0.1, 0.1)):
    table = np.column_stack([ratio, k, np.ones(len(names))])
    return gains_to_msg(list(names), ('inertia_ratio', 'robust_gain_k', 'robust_P'), table)


# ------------------------------------------------------- finding 1 through ROS ---

@pytest.mark.parametrize('ratio', [1e300, 1e-300])
def test_one_hostile_gains_message_is_rejected_and_the_loop_goes_on(ros, ratio):
    ctrl = controller(ros, mode='robust', robust_gain_override=[0.1])
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    publisher = ros.add(rclpy.node.Node, [], node_name='gains_sender').create_publisher(
        Float64MultiArray, topics.ROBUST_GAINS, qos.LATCHED)
    drive.tick(1 * MS)
    publisher.publish(gains(ratio=(ratio, 1.0)))
    ros.spin_until(lambda: ctrl.servo.counters['rejected_gains'] == 1, 'the rejection')
    for k in range(2, 12):
        drive.tick(k * MS)
    assert ctrl.servo.counters['ticks'] == 11 and ctrl.servo.design_ratio.tolist() == [1, 1]
    ctrl.publish_diagnostics()     # (a periodic one sent before the rejection may come first)
    ros.spin_until(lambda: probe.diagnostics and _diag(probe, 'rejected_gains')[0] == '1',
                   'diagnostics counting the rejection')


# --------------------------------------------------- finding 4 through ROS ---

def test_hostile_encoders_trip_a_named_fault_and_future_stamps_are_dropped(ros):
    ctrl = controller(ros)
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    t0 = ctrl.get_clock().now().nanoseconds        # stamps near the node's clock
    for k in range(5):
        drive.tick(t0 + k * MS)
    probe.encoders.publish(make_joint_state(NAMES, t0 + 1000 * 10 ** 9, position=[0.0, 0.0],
                                            velocity=[0.0, 0.0]))
    ros.spin_until(lambda: ctrl.servo.counters['future_stamps'] == 1, 'the drop')
    answer = drive.tick(t0 + 5 * MS)                  # a real stamp after it: answered
    assert stamp_to_ns(answer.header.stamp) == t0 + 5 * MS
    assert ctrl.servo.counters['stale'] == 0 and not ctrl.servo.faulted
    answer = drive.tick(t0 + 6 * MS, position=(1e300, 0.0))
    assert np.all(np.asarray(answer.effort) == 0.0) and ctrl.servo.faulted   # same tick
    ctrl.publish_diagnostics()
    ros.spin_until(lambda: probe.diagnostics, 'diagnostics')
    state, status = _diag(probe, 'state')
    assert state == 'fault' and 'axis1' in status.message and '5e+297' in status.message


# ------------------------------------------ the fuzz: >= 2000 hostile messages ---

def _bad_trajectories():
    """Trajectories every one of which must be rejected (2 joints: axis1, axis6)."""
    def with_(**change):
        return _bad(move(goal=(0.001, -0.001), duration=0.5), **change)
    many = points_to_trajectory_msg(list(NAMES), [0.5, 0.5], [[0.0, 0.0], [0.0, 0.0]])
    return [
        with_(position=[math.nan, 0.0]), with_(position=[0.0, math.inf]),
        with_(velocity=[math.nan, 0.0]), with_(position=[0.1]),
        with_(names=['axis1', 'axis9']), with_(names=['axis1', 'axis1']),
        with_(names=['axis1'] * 20_000), with_(names=[]), with_(nanosec=1_500_000_000),
        with_(position=[0.0, 7.0]), JointTrajectory(joint_names=list(NAMES)), many,
        move(goal=(0.001, 0.0), duration=0.5, start_ns=1),     # before the current tick
    ] + [msg for msg, _ in INFEASIBLE.values()]


# finding 3: accepted before the feasibility check (valid at the points), each one rejected
# now, with the quantity the reason must name
INFEASIBLE = {
    '1 ns step': (points_to_trajectory_msg(list(NAMES), [1e-9], [[0.05, 0.0]]), 'velocity'),
    '10 ms move': (points_to_trajectory_msg(list(NAMES), [0.01], [[0.1, 0.0]]), 'velocity'),
    # positions only, inside +-pi at the points; the clamped spline peaks at 3.168 rad
    'spline overshoot': (points_to_trajectory_msg(list(NAMES), [2.2, 2.8, 3.4],
                                                  [[3.0, 0.0], [3.12, 0.0], [2.8, 0.0]]),
                         'position 3.16828 rad above the limit 3.14159'),
    'v, a of 1e300 at the points': (points_to_trajectory_msg(
        list(NAMES), [0.5], [[0.01, 0.0]], [[1e300, 0.0]], [[1e300, 0.0]]), 'velocity'),
}


@pytest.mark.parametrize('case', list(INFEASIBLE))
def test_finding_3_infeasible_trajectories_are_rejected_naming_joint_time_and_quantity(ros, case):
    msg, quantity = INFEASIBLE[case]
    ctrl = controller(ros)
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    drive.tick(1 * MS)
    drive.send(msg)
    assert 'rejected: infeasible: axis1 at t=' in ctrl.last_rejection
    assert quantity in ctrl.last_rejection
    assert ctrl.servo.reference.holding                 # nothing changed
    drive.tick(2 * MS)
    assert drive.reference().tolist() == [0.0, 0.0]     # still holding where it was


def _bad_encoders(stamp_ns):
    """(message, counter it must raise) for encoder messages the servo must drop."""
    def js(names=NAMES, position=(0.0, 0.0), stamp=stamp_ns):
        return make_joint_state(list(names), stamp, position=list(position),
                                velocity=[0.0] * len(position))
    return [(js(position=(math.nan, 0.0)), 'dropped'), (js(names=('axis1', 'axis2')), 'dropped'),
            (js(names=('axis1',), position=(0.0,)), 'dropped'),
            (js(stamp=stamp_ns - 2 * MS), 'stale')]


def _bad_gains():
    return [gains(ratio=(1e300, 1.0)), gains(ratio=(1.0, 1e-300)), gains(ratio=(-1.0, 1.0)),
            gains(names=('axis1', 'axis2')), gains(k=(-1.0, 0.1)),
            Float64MultiArray(data=[1.0, 2.0])]


def _lockstep_run(ros, hostile: bool, ticks: int = 300):
    """Controller + a JointPlant in the test, one motion; with ``hostile`` 7 malformed
    messages per tick (5 trajectories, 1 encoder, 1 gains). Returns (states, torques,
    sent counts, controller)."""
    ctrl = controller(ros, mode='robust', robust_gain_override=[0.05])
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    sender = ros.add(rclpy.node.Node, [], node_name='hostile')
    gains_pub = sender.create_publisher(Float64MultiArray, topics.ROBUST_GAINS, qos.LATCHED)
    ros.spin_until(lambda: gains_pub.get_subscription_count() > 0, 'matching')
    plant = JointPlant(TWO.joints, TWO.controller.period)
    base = 10 * MS
    drive.tick(base, position=plant.measured_motor_angle)
    drive.send(move(goal=(0.02, -0.02), duration=0.2), accepted=True)
    trajectories, encoders, gain_msgs = _bad_trajectories(), None, _bad_gains()
    sent = dict(trajectories=0, encoders=0, gains=0)
    states, torques = [], []
    servo = ctrl.servo
    for k in range(1, ticks + 1):
        stamp = base + k * MS
        answer = drive.tick(stamp, position=plant.measured_motor_angle)
        assert stamp_to_ns(answer.header.stamp) == stamp            # this tick's answer
        torque = np.asarray(answer.effort)
        torques.append(torque.copy())
        states.append(msg_to_controller_state(probe.states[-1])[1].copy())
        plant.step(torque)
        if not hostile:
            continue
        rejected = servo.counters['rejected_trajectories']
        for j in range(5):
            probe.trajectory.publish(trajectories[(5 * k + j) % len(trajectories)])
        sent['trajectories'] += 5
        encoders = _bad_encoders(stamp)
        message, counter = encoders[k % len(encoders)]
        before = servo.counters[counter]
        probe.encoders.publish(message)                  # depth 1: wait for each one
        ros.spin_until(lambda: servo.counters[counter] > before, 'the encoder drop')
        sent['encoders'] += 1
        seen = servo.counters['rejected_gains'] + ctrl._worker.counters['gains_coalesced']
        gains_pub.publish(gain_msgs[k % len(gain_msgs)])
        sent['gains'] += 1
        ros.spin_until(lambda: servo.counters['rejected_gains']
                       + ctrl._worker.counters['gains_coalesced'] > seen, 'the gains')
        ros.spin_until(lambda: servo.counters['rejected_trajectories'] >= rejected + 5,
                       'the trajectory rejections')
    ros.spin_until(lambda: ctrl.preparation_idle, 'the worker')
    return np.array(states), np.array(torques), sent, ctrl


def test_fuzz_leaves_the_motion_bit_identical_and_misses_no_tick(ros):
    clean_states, clean_torques, _, _ = _lockstep_run(ros, hostile=False)
    for node in list(ros.executor.get_nodes()):
        ros.executor.remove_node(node)
    states, torques, sent, ctrl = _lockstep_run(ros, hostile=True)
    total = sum(sent.values())
    assert total >= 2000 and sent['trajectories'] == 1500, sent
    counters = ctrl.servo.counters
    assert counters['ticks'] == 301                           # every tick answered, once
    assert counters['rejected_trajectories'] == sent['trajectories']
    assert counters['dropped'] + counters['stale'] == sent['encoders']
    assert counters['rejected_gains'] + ctrl._worker.counters['gains_coalesced'] == sent['gains']
    assert np.all(np.isfinite(torques)) and np.all(np.abs(torques) <= LIMIT)
    assert np.array_equal(states, clean_states) and np.array_equal(torques, clean_torques)
    assert np.abs(clean_states[:, :, 0]).max() > 0.01          # a real motion ran


# ----------------------------------- finding 2: the tick runs while work is done ---

def test_ticks_are_answered_while_a_100k_point_trajectory_is_prepared(ros):
    ctrl = controller(ros, max_trajectory_points=200_000)
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    m = 100_000
    big = points_to_trajectory_msg(list(NAMES), np.arange(1, m + 1) * 1e-3, np.zeros((m, 2)),
                                   np.zeros((m, 2)), np.zeros((m, 2)))
    drive.tick(1 * MS)
    probe.trajectory.publish(big)
    ros.spin_until(lambda: not ctrl.preparation_idle, 'the worker to start')
    during = 0
    k = 2
    while not ctrl.preparation_idle:
        drive.tick(k * MS)
        k += 1
        during += 1
    reference = ctrl.servo.reference
    ros.spin_until(lambda: reference.pending or reference.active, 'the hand-over')
    drive.tick(k * MS)
    assert reference.active and reference.sampler.end_time == m * 1e-3
    assert during >= 20, during                 # the old node answered none meanwhile
    assert ctrl.servo.counters['ticks'] == k


def test_a_trajectory_above_the_size_limit_is_rejected_before_decoding(ros):
    ctrl = controller(ros, max_trajectory_points=1000)
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    m = 1001
    drive.send(points_to_trajectory_msg(list(NAMES), np.arange(1, m + 1) * 1e-3,
                                        np.zeros((m, 2))))
    assert '1001 points, more than max_trajectory_points 1000' in ctrl.last_rejection
    many = move()
    many.joint_names = ['axis1'] * 20_000 + ['axis6']
    drive.send(many)
    assert '240120 bytes, more than a trajectory of max_trajectory_points 1000' \
        in ctrl.last_rejection                    # rejected on its size: nothing decoded
    assert ctrl.counters['trajectories_too_large'] == 1


# --------------------------------------------------------- finding 6: bursts ---

def test_five_bursts_of_201_trajectories_are_all_accounted_for():
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    ctrl = ControllerNode(context=context, parameter_overrides=robot_overrides(TWO) + [
        Parameter('mode', value='conventional'), Parameter('watchdog_periods', value=100_000)])
    sender = rclpy.node.Node('burst', context=context)
    executor.add_node(ctrl)
    executor.add_node(sender)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.01)
                                               for _ in iter(stop.is_set, True)])
    try:
        pub = sender.create_publisher(JointTrajectory, topics.JOINT_TRAJECTORY, qos.TRAJECTORY)
        encoders = sender.create_publisher(JointState, topics.MOTOR_ENCODERS, qos.CONTROL_STREAM)
        spinner.start()
        while pub.get_subscription_count() == 0 or encoders.get_subscription_count() == 0:
            stop.wait(0.01)
        encoders.publish(make_joint_state(NAMES, 1 * MS, position=[0.0, 0.0],
                                          velocity=[0.0, 0.0]))
        while ctrl.servo.counters['ticks'] == 0:
            stop.wait(0.01)
        invalid = move(goal=(math.nan, 0.0))
        for burst in range(5):
            valid = move(goal=(0.001, 0.0), duration=0.5, start_ns=(10 + burst) * 10 ** 9)
            for msg in [invalid] * 100 + [valid] + [invalid] * 100:
                pub.publish(msg)
        for _ in range(3000):
            if (ctrl.servo.counters['rejected_trajectories'] == 1000
                    and ctrl.servo.reference.replaced == 4 and ctrl.preparation_idle):
                break
            stop.wait(0.01)
        assert ctrl.servo.counters['rejected_trajectories'] == 1000
        assert ctrl.servo.reference.replaced == 4 and ctrl.servo.reference.pending
        assert ctrl.counters['trajectories_too_large'] == 0
    finally:
        stop.set()
        spinner.join()
        executor.shutdown()
        ctrl.destroy_node()
        sender.destroy_node()
        rclpy.try_shutdown(context=context)


def test_a_gains_flood_is_coalesced_and_costs_no_tick(ros):
    ctrl = controller(ros, mode='robust', robust_gain_override=[0.1])
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    pub = ros.add(rclpy.node.Node, [], node_name='flood').create_publisher(
        Float64MultiArray, topics.ROBUST_GAINS, qos.LATCHED)
    ros.spin_until(lambda: pub.get_subscription_count() > 0, 'matching')
    ratios = np.linspace(0.5, 1.5, 2000)
    for k in range(200):
        for j in range(10):
            pub.publish(gains(ratio=(ratios[10 * k + j], 1.0)))
        drive.tick((k + 1) * MS)
    ros.spin_until(lambda: ctrl.preparation_idle, 'the worker')
    assert ctrl.servo.counters['ticks'] == 200
    assert ctrl._worker.counters['gains_coalesced'] > 0
    assert ctrl.servo.gains is not None and ctrl.servo.counters['rejected_gains'] == 0


# ------------------------------------- finding 5 (plant): commands stop -> zero ---

def test_realtime_plant_applies_zero_torque_after_the_command_timeout(ros):
    plant = ros.add(PlantNode, robot_overrides(TWO) + [
        Parameter('sim_mode', value='realtime'), Parameter('command_timeout_periods', value=5)])
    probe = ros.add(rclpy.node.Node, [], node_name='commander')
    pub = probe.create_publisher(JointState, topics.TORQUE_COMMAND, qos.CONTROL_STREAM)
    applied = []
    step = plant.plant.step
    plant.plant.step = lambda torque: (applied.append(np.array(torque)), step(torque))[1]
    ros.spin_until(lambda: pub.get_subscription_count() > 0 and plant.tick > 2, 'ticks')
    pub.publish(make_joint_state(NAMES, 0, effort=[1.0, 0.0]))
    ros.spin_until(lambda: plant._torque[0] == 1.0, 'the torque')
    ros.spin_until(lambda: plant.counters['command_timeouts'] == 1 and len(applied) > 0
                   and not np.any(applied[-1]), 'the timeout')
    on = [bool(np.any(t)) for t in applied]
    first = on.index(True)
    assert on[first:first + 5] == [True] * 5 and not any(on[first + 5:])   # 5 periods, then 0
    assert plant.timed_out
    pub.publish(make_joint_state(NAMES, 0, effort=[2.0, 0.0]))
    ros.spin_until(lambda: not plant.timed_out, 'commands back')
