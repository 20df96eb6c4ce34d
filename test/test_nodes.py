"""The nodes in process: a private rclpy Context, one executor, messages on the real topics.

Encoder ticks are sent by hand from a probe node (a synthetic drive), so every test is a
deterministic sequence of messages; spinning has a wall-clock deadline only as a guard
against a hang, never as an assertion.
"""
import math
import time
from types import SimpleNamespace

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.action import ActionClient
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from fj_control.core.joint_controller import design_joint
from fj_control.core.params import RobotConfig, load_robot
from fj_control.nodes import robot_overrides
from fj_control.nodes.controller_node import ControllerNode
from fj_control.nodes.gain_server_node import GainServerNode
from fj_control.nodes.plant_node import PlantNode
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import (load_inertia_to_msg, make_joint_state, msg_to_controller_state,
                                msg_to_gains, points_to_trajectory_msg, stamp_to_ns)

ROBOT = load_robot()
TWO = RobotConfig(joints=(ROBOT.joints[0], ROBOT.joints[5]), controller=ROBOT.controller)
NAMES = TWO.names            # ('axis1', 'axis6')
MS = 1_000_000
S = 1_000_000_000


class Probe(Node):
    """Test driver: publishes encoders, trajectories, load inertia; records the outputs."""

    def __init__(self, **kwargs):
        super().__init__('probe', **kwargs)
        self.encoders = self.create_publisher(JointState, topics.MOTOR_ENCODERS,
                                              qos.CONTROL_STREAM)
        self.trajectory = self.create_publisher(JointTrajectory, topics.JOINT_TRAJECTORY,
                                                qos.TRAJECTORY)
        self.load = self.create_publisher(Float64MultiArray, topics.LOAD_INERTIA, qos.LATCHED)
        deep = rclpy.qos.QoSProfile(depth=10_000)
        self.torques, self.states, self.diagnostics, self.gains, self.clock = [], [], [], [], []
        self.create_subscription(JointState, topics.TORQUE_COMMAND, self.torques.append, deep)
        self.create_subscription(Float64MultiArray, topics.CONTROLLER_STATE, self.states.append,
                                 deep)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.diagnostics.append,
                                 deep)
        self.create_subscription(Float64MultiArray, topics.ROBUST_GAINS, self.gains.append,
                                 qos.LATCHED)
        self.create_subscription(Clock, topics.CLOCK, self.clock.append, qos.CLOCK)


@pytest.fixture
def ros():
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes = []

    def add(cls, params=(), **kwargs):
        node = cls(context=context, parameter_overrides=list(params), **kwargs)
        nodes.append(node)
        executor.add_node(node)
        return node

    def spin_until(condition, what='condition', timeout=20.0):
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            executor.spin_once(timeout_sec=0.01)

    def call(client, request=None):
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(request or Trigger.Request())
        spin_until(future.done, 'the service response')
        return future.result()

    yield SimpleNamespace(add=add, spin_until=spin_until, call=call, executor=executor,
                          context=context)
    close(executor, nodes, context)


def close(executor, nodes, context):
    """The fixture's teardown. ``Node.destroy_node`` destroys no waitable: an action client
    (or server) left alive keeps its node's handle, and so the context's DDS participant with
    the node's endpoints, alive into the next tests (until the garbage collector finds it),
    where a leftover ``/controller/follow_joint_trajectory`` disturbs the action client's
    server discovery. So action clients are destroyed here; the controller node destroys
    its action server itself."""
    executor.shutdown()
    for node in nodes:
        for waitable in [w for w in node.waitables if isinstance(w, ActionClient)]:
            waitable.destroy()
        node.destroy_node()
    rclpy.try_shutdown(context=context)


def controller(ros, mode='conventional', **params):
    params.setdefault('watchdog_periods', 100_000)   # 100 s: only the watchdog test trips it
    extra = [Parameter('mode', value=mode)] + [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(ControllerNode, robot_overrides(TWO) + extra)


class Drive:
    """Sends encoder ticks by hand and waits for each answer."""

    def __init__(self, ros, probe, ctrl):
        self.ros, self.probe, self.ctrl = ros, probe, ctrl
        for pub in (probe.encoders, probe.trajectory, ctrl._torque_pub, ctrl._state_pub,
                    ctrl._diag_pub):
            ros.spin_until(lambda: pub.get_subscription_count() > 0, 'matching')

    def tick(self, stamp_ns, position=(0.0, 0.0)):
        torques, states = len(self.probe.torques), len(self.probe.states)
        self.probe.encoders.publish(make_joint_state(NAMES, stamp_ns, position=position,
                                                     velocity=[0.0, 0.0]))
        self.ros.spin_until(lambda: len(self.probe.torques) > torques
                            and len(self.probe.states) > states, 'the answer')
        return self.probe.torques[-1]

    def reference(self):
        return msg_to_controller_state(self.probe.states[-1])[1][:, 0]

    def send(self, msg, accepted=False):
        counters = self.ctrl.servo.counters
        before = counters['rejected_trajectories']
        self.probe.trajectory.publish(msg)
        if accepted:
            self.ros.spin_until(lambda: self.ctrl.servo.reference.pending, 'the trajectory')
        else:
            self.ros.spin_until(lambda: counters['rejected_trajectories'] > before,
                                'the rejection')


def move(goal=(0.05, -0.05), duration=1.0, start_ns=0, names=NAMES):
    """One quintic segment to ``goal``, at rest there (positions, velocities, accelerations)."""
    return points_to_trajectory_msg(list(names), [duration], [list(goal)], [[0.0, 0.0]],
                                    [[0.0, 0.0]], start_time_ns=start_ns)


# ------------------------------------------------------------------ encoders ---

def test_nan_encoder_is_dropped_counted_and_never_propagated(ros):
    ctrl = controller(ros)
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    drive.tick(1 * MS)
    probe.encoders.publish(make_joint_state(NAMES, 2 * MS, position=[math.nan, 0.0],
                                            velocity=[0.0, 0.0]))
    ros.spin_until(lambda: ctrl.servo.counters['dropped'] == 1, 'the drop')
    drive.tick(3 * MS)
    assert [stamp_to_ns(m.header.stamp) for m in probe.torques] == [1 * MS, 3 * MS]
    for msg in probe.torques:
        effort = np.asarray(msg.effort)
        assert np.all(np.isfinite(effort)) and np.all(np.abs(effort) <= ctrl.servo.limit)
    assert ctrl.servo.counters['ticks'] == 2


# -------------------------------------------------------------- trajectories ---

def _bad(base=None, **change):
    """``base`` (default ``move()``) with one field broken: names, the first point's
    position / velocity / time_from_start nanosec, or the header stamp nanosec."""
    msg = move() if base is None else base
    for key, value in change.items():
        if key == 'names':
            msg.joint_names = value
        elif key == 'position':
            msg.points[0].positions = value
        elif key == 'velocity':
            msg.points[0].velocities = value
        elif key == 'nanosec':
            msg.points[0].time_from_start.nanosec = value
        elif key == 'stamp':
            msg.header.stamp.nanosec = value
    return msg


def _two_points_same_time():
    msg = points_to_trajectory_msg(list(NAMES), [0.5, 0.5], [[0.0, 0.0], [0.1, 0.1]])
    return msg


@pytest.mark.parametrize('label', ['nan', 'inf', 'length', 'unknown', 'duplicate', 'times',
                                   'empty', 'limits', 'past'])
def test_each_rejection_leaves_the_active_motion_unchanged(ros, label):
    ctrl = controller(ros)
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    drive.tick(10 * MS)
    drive.send(move(), accepted=True)
    drive.tick(11 * MS)
    drive.tick(12 * MS)
    sampler = ctrl.servo.reference.sampler
    assert sampler is not None
    bad = {
        'nan': lambda: _bad(position=[math.nan, 0.0]),
        'inf': lambda: _bad(velocity=[0.0, math.inf]),
        'length': lambda: _bad(position=[0.1]),
        'unknown': lambda: _bad(names=['axis1', 'axis9']),
        'duplicate': lambda: _bad(names=['axis1', 'axis1']),
        'times': _two_points_same_time,
        'empty': lambda: JointTrajectory(joint_names=list(NAMES)),
        'limits': lambda: _bad(position=[0.05, 7.0]),          # axis6 limit 6.11 rad
        'past': lambda: move(start_ns=5 * MS),                  # the last tick was 12 ms
    }[label]()
    drive.send(bad)
    assert ctrl.servo.reference.sampler is sampler and not ctrl.servo.reference.pending
    assert ctrl.last_rejection
    drive.tick(13 * MS)
    expected = sampler.sample(3e-3)[0]                          # 3 ms after its start
    np.testing.assert_array_equal(drive.reference(), expected)


def test_future_start_and_replacement_through_the_topic(ros):
    ctrl = controller(ros)
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    t0 = S
    drive.tick(t0)
    # small, slow moves: the controller checks dynamic feasibility (0.1 rad in 20 ms is not)
    drive.send(move(goal=(0.001, 0.0), duration=0.5, start_ns=t0 + 5 * MS), accepted=True)
    refs = []
    for k in range(1, 11):
        drive.tick(t0 + k * MS)
        refs.append(drive.reference()[0])
    assert refs[:5] == [0.0] * 5 and refs[5] > 0.0        # holds until its stamp, then moves
    state = ctrl.servo.reference.sampler.sample(5e-3)     # A's state at the last tick
    drive.send(move(goal=(-0.001, 0.0), duration=0.5), accepted=True)   # stamp 0: now
    drive.tick(t0 + 11 * MS)
    new = ctrl.servo.reference.sampler
    np.testing.assert_allclose(new.sample(0.0), state, atol=1e-15)  # starts from A's state
    assert abs(drive.reference()[0] - refs[-1]) < 2 * abs(refs[-1] - refs[-2]) + 1e-9


# ------------------------------------------------------------------ watchdog ---

def _levels(probe, name='controller'):
    return [s.level for m in probe.diagnostics for s in m.status if name in s.name]


def test_watchdog_zero_torque_diagnostics_and_reset(ros):
    ctrl = controller(ros, watchdog_periods=250)        # 250 ms of steady time
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    reset = ros.add(Node, [], node_name='caller').create_client(Trigger, '/controller/reset')
    drive.tick(1 * MS, position=(0.2, 0.1))
    drive.send(move(), accepted=True)
    drive.tick(2 * MS, position=(0.2, 0.1))
    ros.spin_until(lambda: DiagnosticStatus.ERROR in _levels(probe)
                   and not np.any(probe.torques[-1].effort), 'the fault and its zero torque')
    assert ctrl.servo.faulted and ctrl.servo.watchdog.trips == 1
    assert len(probe.torques) == 3                               # 2 answers + the zero torque
    assert not ros.call(reset).success                           # encoders still stale
    answer = drive.tick(3 * MS, position=(0.4, 0.1))
    assert np.all(np.asarray(answer.effort) == 0.0)              # faulted: zero torque
    result = ros.call(reset)
    assert result.success, result.message
    assert not ctrl.servo.faulted and ctrl.servo.reference.holding
    np.testing.assert_allclose(ctrl.servo.reference.hold_position,
                               np.array([0.4, 0.1]) / ctrl.servo.r)
    drive.tick(4 * MS, position=(0.4, 0.1))
    count = len(probe.diagnostics)
    ctrl.publish_diagnostics()
    ros.spin_until(lambda: len(probe.diagnostics) > count, 'diagnostics')
    assert _levels(probe)[-1] == DiagnosticStatus.OK


# --------------------------------------------------------------- parameters ---

def test_parameter_change_takes_effect_and_invalid_ones_change_nothing(ros):
    ctrl = controller(ros, mode='robust')
    assert ctrl.set_parameters([Parameter('controller.slope', value=55.0)])[0].successful
    assert ctrl.servo.controller.slope.tolist() == [55.0, 55.0]
    result = ctrl.set_parameters_atomically([
        Parameter('controller.slope', value=60.0),
        Parameter('robust_gain_override', value=[-1.0])])
    assert not result.successful and 'robust_gain_override' in result.reason
    assert ctrl.servo.controller.slope.tolist() == [55.0, 55.0]
    assert ctrl.get_parameter('controller.slope').value == 55.0
    assert not ctrl.set_parameters([Parameter('mode', value='fast')])[0].successful
    assert not ctrl.set_parameters([Parameter('controller.slope', value=5000.0)])[0].successful
    assert not ctrl.set_parameters([Parameter('joints', value=['x'])])[0].successful
    assert ctrl.set_parameters([Parameter('robust_gain_override', value=[0.07, 0.08])])[0] \
        .successful
    assert ctrl.servo.controller.robust_gain.tolist() == [0.07, 0.08]
    assert ctrl.set_parameters([Parameter('mode', value='conventional')])[0].successful
    assert ctrl.servo.controller.modification.tolist() == [0.0, 0.0]
    described = {d.name: d for d in ctrl.describe_parameters(['joints', 'controller.slope',
                                                               'watchdog_periods'])}
    assert described['joints'].read_only
    assert described['controller.slope'].floating_point_range[0].to_value == 1000.0
    assert described['watchdog_periods'].integer_range[0].from_value == 1


def test_mode_change_is_rejected_while_a_trajectory_runs(ros):
    ctrl = controller(ros)
    probe = ros.add(Probe)
    drive = Drive(ros, probe, ctrl)
    drive.tick(1 * MS)
    drive.send(move(), accepted=True)
    drive.tick(2 * MS)
    result = ctrl.set_parameters([Parameter('mode', value='modified')])[0]
    assert not result.successful and 'holding' in result.reason
    assert ctrl.get_parameter('mode').value == 'conventional'


# --------------------------------------------------------------------- gains ---

def test_gains_follow_the_load_inertia(ros, tmp_path):
    cache = tmp_path / 'schedule.json'
    server = ros.add(GainServerNode, robot_overrides(TWO)
                     + [Parameter('cache_file', value=str(cache))])
    ctrl = controller(ros, mode='robust')
    probe = ros.add(Probe)
    servo = ctrl.servo
    ros.spin_until(lambda: servo.gain_source == 'gain_server', 'the gains')
    assert servo.design_ratio.tolist() == [1.0, 1.0] and cache.is_file()
    probe.load.publish(load_inertia_to_msg(['axis1'], [2.0 * TWO.joints[0].link_inertia]))
    ros.spin_until(lambda: servo.design_ratio[0] == 2.0, 'the redesign')
    k = server.schedules.robust['axis1'].gain(2.0)
    assert servo.controller.robust_gain[0] == pytest.approx(k, rel=1e-12)
    np.testing.assert_array_equal(servo.controller.k[0],
                                  design_joint(TWO.joints[0].at_inertia(2.0), TWO.controller)
                                  .feedback)
    ros.spin_until(lambda: probe.gains and msg_to_gains(probe.gains[-1])[2][0, 0] == 2.0,
                   'the gains message')
    joints, fields, values = msg_to_gains(probe.gains[-1])
    assert joints == NAMES and fields[0] == 'inertia_ratio' and 'robust_gain_k_ff' in fields
    assert server.set_parameters([Parameter('inertia_ratio', value=[1.0, 1.5])])[0].successful
    ros.spin_until(lambda: servo.design_ratio.tolist() == [1.0, 1.5], 'the parameter')
    assert not server.set_parameters([Parameter('inertia_ratio', value=[0.0])])[0].successful
    rebuild = ros.add(Node, [], node_name='caller').create_client(
        Trigger, '/gain_server/rebuild_schedule')
    assert ros.call(rebuild).success
    again = ros.add(GainServerNode, robot_overrides(TWO)
                    + [Parameter('cache_file', value=str(cache))], namespace='second')
    assert again.schedules.to_dict() == server.schedules.to_dict()   # read from the cache


# --------------------------------------------------------------------- plant ---

def test_lockstep_plant_publishes_clock_then_encoders_and_steps_on_the_torque(ros):
    plant = ros.add(PlantNode, robot_overrides(TWO) + [Parameter('autostart', value=False)])
    ctrl = controller(ros, use_sim_time=True)
    probe = ros.add(Probe)
    for pub, count in ((plant._encoder_pub, 1), (ctrl._torque_pub, 2), (plant._clock_pub, 2)):
        ros.spin_until(lambda: pub.get_subscription_count() >= count, 'matching')
    plant.start()
    ros.spin_until(lambda: len(probe.torques) >= 50, 'fifty ticks')
    plant.start()                                   # idempotent
    stamps = [stamp_to_ns(m.header.stamp) for m in probe.torques]
    assert stamps[:50] == [k * MS for k in range(50)]
    assert stamp_to_ns(probe.clock[0].clock) == 0
    assert plant.counters['stale_torques'] == 0
    assert plant.set_parameters([Parameter('inertia_ratio', value=[2.0])])[0].successful
    assert plant.plant.joints[1].link_inertia == 2.0 * TWO.joints[1].link_inertia
    assert not plant.set_parameters([Parameter('stiffness_error', value=[-1.0])])[0].successful


def test_realtime_plant_holds_the_torque_and_counts_late_ones(ros):
    plant = ros.add(PlantNode, robot_overrides(TWO) + [Parameter('sim_mode', value='realtime')])
    ros.spin_until(lambda: plant.counters['ticks'] >= 6, 'six ticks')
    # nobody answers: every tick after the first finds its torque missing
    assert plant.counters['late_torques'] == plant.counters['ticks'] - 1
    assert not hasattr(plant, '_clock_pub')


def test_invalid_robot_parameters_fail_with_the_reason(ros):
    bad = robot_overrides(TWO) + [Parameter('axis1.stiffness', value=-1.0)]
    with pytest.raises(ValueError, match='stiffness must be a positive'):
        ros.add(ControllerNode, bad)


def test_gravity_and_transport_delay_parameters(ros):
    """gravity_axes on a robot that is not the URDF's fails with the reason; on the six-axis
    robot the servo gets the feedforward (or none with gravity_feedforward false); the
    transport delay reaches the servo and its controller; a delay of 2 is refused."""
    with pytest.raises(ValueError, match='needs the joints'):
        ros.add(ControllerNode, robot_overrides(TWO) + [
            Parameter('gravity_axes', value=['axis2'])])
    six = robot_overrides(ROBOT)
    node = ros.add(ControllerNode, six + [Parameter('gravity_axes', value=['axis2', 'axis3']),
                                          Parameter('transport_delay_periods', value=1)])
    assert node.servo.gravity.axes == ('axis2', 'axis3')
    assert node.servo.transport_delay == 1 and node.servo.controller.transport_delay == 1
    off = ros.add(ControllerNode, six + [Parameter('gravity_axes', value=['axis2']),
                                         Parameter('gravity_feedforward', value=False)],
                  namespace='off')
    assert off.servo.gravity is None and off.servo.transport_delay == 0
    with pytest.raises(Exception, match='transport_delay_periods'):
        ros.add(ControllerNode, six + [Parameter('transport_delay_periods', value=2)],
                namespace='bad')
