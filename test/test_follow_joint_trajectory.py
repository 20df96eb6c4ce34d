"""~/follow_joint_trajectory through an rclpy ActionClient, in process, against the controller.

Harness of test_nodes (a private Context, one SingleThreadedExecutor, encoder ticks sent by
hand and each answer waited for). The plant is either a JointPlant stepped in the test with
each answer's torque (lockstep), or an encoder that never moves (a stuck joint: the error
grows with the reference). Times are counted in ticks, never on the wall clock.
"""
import numpy as np
import pytest
import rclpy.node
from action_msgs.msg import GoalStatus
from builtin_interfaces.msg import Duration
from rclpy.action import ActionClient

from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import JointTolerance
from fj_control.core import goal_tracking as gt
from fj_control.nodes.follow_joint_trajectory import jerk_limited_stop
from fj_msgs_py.convert import msg_to_controller_state, points_to_trajectory_msg
from fj_plant_sim.joint_plant import JointPlant
from test_nodes import (MS, NAMES, TWO, Drive, Probe, close, controller, move,  # noqa: F401
                        ros)

SUCCEEDED, CANCELED, ABORTED = (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_CANCELED,
                                GoalStatus.STATUS_ABORTED)
MAX_JERK = np.array([j.max_jerk for j in TWO.joints])
MAX_ACCELERATION = np.array([j.max_acceleration for j in TWO.joints])
BASE = 10 * MS                 # first tick


def goal(trajectory, path=(), at_goal=(), goal_time=0.0):
    """A Goal: ``path``/``at_goal`` are (name, position, velocity) tolerances."""
    return FollowJointTrajectory.Goal(
        trajectory=trajectory,
        path_tolerance=[JointTolerance(name=n, position=p, velocity=v) for n, p, v in path],
        goal_tolerance=[JointTolerance(name=n, position=p, velocity=v) for n, p, v in at_goal],
        goal_time_tolerance=Duration(sec=int(goal_time), nanosec=round(goal_time % 1 * 1e9)))


#: Who hosts the action server: 'thread' (the controller's executor) or 'process' (the
#: trajectory intake child; test_follow_joint_trajectory_process.py runs these tests so).
INTAKE = 'thread'


class Rig:
    """Controller, probe, action client; ``tick()`` steps the plant (or a stuck encoder)."""

    def __init__(self, ros, stuck=False, mode='conventional', **params):
        self.ros = ros
        self.ctrl = controller(ros, mode=mode, trajectory_intake=INTAKE, **params)
        if INTAKE == 'process':
            ros.spin_until(self.ctrl.trajectory_intake.ready.is_set, 'the intake child')
        self.probe = ros.add(Probe)
        self.drive = Drive(ros, self.probe, self.ctrl)
        self.client_node = ros.add(rclpy.node.Node, [], node_name='fjt_client')
        self.client = ActionClient(self.client_node, FollowJointTrajectory,
                                   '/controller/follow_joint_trajectory')
        ros.spin_until(self.client.server_is_ready, 'the action server')
        self.plant = None if stuck else JointPlant(TWO.joints, TWO.controller.period)
        self.stamp = BASE
        self.states, self.torques = [], []
        self.feedback = []
        self._goal_ids, self.decided, self.sent = {}, set(), 0
        if INTAKE == 'process':
            self._record_decisions()
        self.tick()

    def tick(self):
        position = (0.0, 0.0) if self.plant is None else self.plant.measured_motor_angle
        answer = self.drive.tick(self.stamp, position=position)
        torque = np.asarray(answer.effort)
        self.torques.append(torque)
        self.states.append(msg_to_controller_state(self.probe.states[-1])[1].copy())
        if self.plant is not None:
            self.plant.step(torque)
        self.stamp += MS

    def send(self, g):
        """Send ``g``; returns the result future (the goal is always accepted)."""
        future = self.client.send_goal_async(g, feedback_callback=self.feedback.append)
        self.ros.spin_until(future.done, 'the goal response')
        handle = future.result()
        assert handle.accepted
        self.handle = handle
        result = handle.get_result_async()
        self._goal_ids[id(result)] = bytes(handle.goal_id.uuid)
        self.sent += 1
        return result

    def _record_decisions(self):
        """With the server in the intake child, the result reaches the client one hop (and
        some wall time) after the controller decided: note the tick of the decision."""
        server = self.ctrl.follow_joint_trajectory
        finish = server._finish

        def recording(goal, *args, **kwargs):
            finish(goal, *args, **kwargs)
            self.decided.add(bytes(goal.handle.goal_id))
        server._finish = recording

    def wait(self, result):
        """The result without ticking (rejections: decided in the worker)."""
        self.ros.spin_until(result.done, 'the result')
        return result.result()

    def run(self, result, max_ticks=3000):
        """Tick until ``result`` is done (with the server in the child: until the controller
        decided it); (response, ticks it took)."""
        ticks = 0
        goal_id = self._goal_ids.get(id(result))
        while not result.done():
            if INTAKE == 'process' and goal_id in self.decided:
                self.tick()            # in process the result comes with the next spin
                return self.wait(result), ticks + 1
            assert ticks < max_ticks, 'no result'
            self.tick()
            ticks += 1
            self.ros.executor.spin_once(timeout_sec=0)
        return result.result(), ticks

    def settle(self):
        """Until every goal sent has reached the controller (from the intake child, when it
        hosts the server), the preparation workers are idle and the goal is applied."""
        server = self.ctrl.follow_joint_trajectory
        self.ros.spin_until(lambda: server.counters['goals_received'] >= self.sent
                            and self.ctrl.preparation_idle and server.idle, 'the workers')

    def reference(self):
        return np.array(self.states)[:, :, 0]

    def detach(self):
        """Take every node off the executor (a second rig follows in the same test); an
        intake child, which hosts the action server, is stopped."""
        if self.ctrl.trajectory_intake is not None:
            self.ctrl.trajectory_intake.stop()
        for node in list(self.ros.executor.get_nodes()):
            self.ros.executor.remove_node(node)


# ----------------------------------------------------------------------- success ---

def test_a_goal_succeeds_inside_its_goal_tolerance_with_feedback(ros):
    rig = Rig(ros, action_feedback_period=0.02)
    trajectory = move(goal=(0.02, -0.03), duration=0.3)
    result = rig.send(goal(trajectory, at_goal=[('axis1', 1e-3, 0.0), ('axis6', 1e-3, 0.0)]))
    response, ticks = rig.run(result)
    assert response.status == SUCCEEDED
    assert response.result.error_code == FollowJointTrajectory.Result.SUCCESSFUL
    assert ticks >= 300                    # not before the last point
    reference = rig.reference()
    assert np.allclose(reference[-1], [0.02, -0.03], atol=1e-12)
    estimate = np.array(rig.states)[-1, :, 3]
    assert np.all(np.abs(reference[-1] - estimate) <= 1e-3)
    # feedback every 20 ticks while active: desired - actual = error, desired = the reference
    assert abs(len(rig.feedback) - ticks / 20) <= 2, len(rig.feedback)
    for message in rig.feedback:
        f = message.feedback
        assert list(f.joint_names) == list(NAMES)
        assert np.allclose(np.subtract(f.desired.positions, f.actual.positions),
                           f.error.positions, atol=1e-15)
    last = rig.feedback[-1].feedback
    stamp_ticks = (last.header.stamp.sec * 10**9 + last.header.stamp.nanosec - BASE) // MS
    assert np.allclose(last.desired.positions, reference[stamp_ticks], atol=0)


# ------------------------------------------------------------------- error codes ---

def _bad_goals():
    ok = move(goal=(0.02, -0.02), duration=0.2)

    def with_(**change):
        t = move(goal=(0.02, -0.02), duration=0.2)
        for key, value in change.items():
            if key == 'names':
                t.joint_names = value
            elif key == 'velocity':
                t.points[-1].velocities = value
            elif key == 'position':
                t.points[-1].positions = value
            elif key == 'stamp':
                t.header.stamp.sec, t.header.stamp.nanosec = value
        return t
    r = FollowJointTrajectory.Result
    fast = points_to_trajectory_msg(list(NAMES), [0.002], [[0.3, 0.0]])
    return {
        'unknown joint': (goal(with_(names=['axis1', 'axis9'])), r.INVALID_JOINTS),
        'duplicate joint': (goal(with_(names=['axis1', 'axis1'])), r.INVALID_JOINTS),
        'no joints': (goal(with_(names=[])), r.INVALID_JOINTS),
        'partial without the parameter': (goal(points_to_trajectory_msg(
            ['axis1'], [0.2], [[0.02]], [[0.0]], [[0.0]])), r.INVALID_JOINTS),
        'no points': (goal(points_to_trajectory_msg(list(NAMES), np.zeros(0),
                                                    np.zeros((0, 2)))), r.INVALID_GOAL),
        'non-zero end velocity': (goal(with_(velocity=[0.1, 0.0])), r.INVALID_GOAL),
        'outside the limits': (goal(with_(position=[0.02, 7.0])), r.INVALID_GOAL),
        'infeasible': (goal(fast), r.INVALID_GOAL),
        'bad tolerance': (goal(ok, path=[('axis1', -2.0, 0.0)]), r.INVALID_GOAL),
        'tolerance of an unknown joint': (goal(ok, at_goal=[('axis9', 0.1, 0.0)]),
                                          r.INVALID_GOAL),
        'old header': (goal(with_(stamp=(0, 1_000_000))), r.OLD_HEADER_TIMESTAMP),
    }


@pytest.mark.parametrize('label', list(_bad_goals()))
def test_each_bad_goal_aborts_with_its_code_and_changes_nothing(ros, label):
    rig = Rig(ros)
    for _ in range(400):               # now = 0.41 s: a goal stamped 1 ms and 0.2 s long is old
        rig.tick()
    hold = rig.ctrl.servo.reference.hold_position
    bad, code = _bad_goals()[label]
    response = rig.wait(rig.send(bad))
    assert response.status == ABORTED
    assert response.result.error_code == code, response.result.error_string
    assert response.result.error_string
    reference = rig.ctrl.servo.reference
    assert reference.holding and np.array_equal(reference.hold_position, hold)
    rig.tick()
    assert np.array_equal(rig.reference()[-1], hold)


def test_a_bad_goal_leaves_the_active_goal_running(ros):
    rig = Rig(ros)
    first = rig.send(goal(move(goal=(0.02, -0.02), duration=0.2)))
    rig.settle()
    for _ in range(50):
        rig.tick()
    response = rig.wait(rig.send(goal(move(names=('axis1', 'axis9')))))
    assert response.result.error_code == FollowJointTrajectory.Result.INVALID_JOINTS
    response, ticks = rig.run(first)
    assert response.status == SUCCEEDED and ticks >= 150


# -------------------------------------------------------------------- tolerances ---

def test_a_path_tolerance_violation_aborts_and_the_reference_stops_jerk_limited(ros):
    rig = Rig(ros, stuck=True)             # the encoder never moves: error = reference
    result = rig.send(goal(move(goal=(0.1, -0.1), duration=0.5),
                           path=[('axis1', 0.005, 0.0)]))
    rig.settle()                           # the goal in force before the ticks are counted
    response, ticks = rig.run(result)
    assert response.status == ABORTED
    assert response.result.error_code == FollowJointTrajectory.Result.PATH_TOLERANCE_VIOLATED
    assert 'axis1 position error' in response.result.error_string
    assert ticks < 500                     # while moving
    error = np.array(rig.states)[:, 0, 0] - np.array(rig.states)[:, 0, 3]
    first = int(np.argmax(np.abs(error) > 0.005))     # the first tick outside the tolerance
    assert f'at t = {(BASE + first * MS) / 1e9:.6g} s' in response.result.error_string
    assert f'axis1 position error {error[first]:.6g} > 0.005' in response.result.error_string
    for _ in range(600):
        rig.tick()
    reference = rig.reference()
    assert np.all(np.abs(np.diff(reference[-50:], axis=0)) == 0)       # holds still
    assert abs(reference[-1, 0]) < 0.1                                 # stopped short
    jerk = np.diff(reference[-650:], 3, axis=0) / 1e-3 ** 3
    # the quintic move's own jerk before the stop, ruckig's bound during it
    stop = jerk[len(jerk) - 600 + 10:]
    peak = np.abs(stop).max(axis=0)
    assert np.all(peak <= MAX_JERK * (1 + 1e-6)) and np.all(peak >= 0.99 * MAX_JERK), peak


def test_a_goal_not_reached_in_goal_time_aborts_with_goal_tolerance_violated(ros):
    rig = Rig(ros, stuck=True)
    result = rig.send(goal(move(goal=(0.02, -0.02), duration=0.2),
                           at_goal=[('axis1', 1e-3, 0.0)], goal_time=0.05))
    rig.settle()
    start = rig.stamp - MS                  # started at the last tick before it was applied
    response, ticks = rig.run(result)
    assert response.status == ABORTED
    assert response.result.error_code == FollowJointTrajectory.Result.GOAL_TOLERANCE_VIOLATED
    end_tick = round((rig.stamp - MS - start) / MS)
    assert end_tick in (251, 252), end_tick      # first tick with t - t_end > 50 ms
    assert rig.ctrl.follow_joint_trajectory.counters['aborted_goal_tolerance_violated'] == 1


# ------------------------------------------------------------------------ cancel ---

def test_cancel_stops_jerk_limited_holds_and_ends_canceled(ros):
    rig = Rig(ros)
    result = rig.send(goal(move(goal=(0.3, -0.3), duration=0.6)))
    rig.settle()
    for _ in range(250):
        rig.tick()
    future = rig.handle.cancel_goal_async()
    ros.spin_until(future.done, 'the cancel response')
    assert len(future.result().goals_canceling) == 1
    # the stop is planned by the preparation worker: let it be in place before ticking on
    # (with the server in the child, the cancel reaches the controller after the response)
    server = rig.ctrl.follow_joint_trajectory
    ros.spin_until(lambda: server._goal is not None and server._goal.canceling,
                   'the cancel in the controller')
    rig.settle()
    response, ticks = rig.run(result)
    assert response.status == CANCELED
    reference = rig.reference()
    moving = np.abs(reference[-1] - reference[-2])
    assert np.all(moving == 0)                           # at rest when it ends
    assert 0.05 < reference[-1, 0] < 0.3                  # stopped short of the goal
    assert ticks > 10                                    # the lead plus the stop
    jerk = np.diff(reference[-ticks - 3:], 3, axis=0) / 1e-3 ** 3
    peak = np.abs(jerk[12:]).max(axis=0)          # after the lead: the stop, time-optimal
    assert np.all(peak <= MAX_JERK * (1 + 1e-6)) and np.all(peak >= 0.99 * MAX_JERK), peak
    acceleration = np.diff(reference[-ticks:], 2, axis=0) / 1e-3 ** 2
    assert np.all(np.abs(acceleration[12:]) <= (1 + 1e-6) * np.maximum(
        MAX_ACCELERATION, np.abs(acceleration[0])))
    for _ in range(20):
        rig.tick()
    assert np.array_equal(rig.reference()[-1], reference[-1])   # holds


def test_jerk_limited_stop_reaches_rest_within_the_bounds():
    points = jerk_limited_stop([0.0, 1.0], [1.0, -0.5], [2.0, 0.0], MAX_ACCELERATION,
                               MAX_JERK, 1e-3)
    assert np.all(points.velocities[-1] == 0) and np.all(points.accelerations[-1] == 0)
    a = points.accelerations
    assert np.all(np.abs(a) <= np.maximum(MAX_ACCELERATION, 2.0) + 1e-9)
    assert np.all(np.abs(np.diff(a, axis=0)) <= MAX_JERK * 1e-3 * (1 + 1e-9))
    # v(t) integrates a(t): the trapezoid rule on the 1 ms grid, to 1e-4 rad/s
    v = np.concatenate([[[1.0, -0.5]], points.velocities])
    a_full = np.concatenate([[[2.0, 0.0]], a])
    assert np.allclose(np.diff(v, axis=0), 0.5e-3 * (a_full[1:] + a_full[:-1]), atol=1e-4)
    assert jerk_limited_stop([0.0], [0.0], [0.0], [1.0], [1.0], 1e-3) is None


# -------------------------------------------------------------------- preemption ---

def test_a_second_goal_preempts_the_first(ros):
    rig = Rig(ros)
    first = rig.send(goal(move(goal=(0.2, -0.2), duration=0.6)))
    rig.settle()
    for _ in range(100):
        rig.tick()
    second = rig.send(goal(move(goal=(0.15, -0.15), duration=0.5)))
    rig.settle()
    response = rig.wait(first)
    assert response.status == ABORTED
    assert response.result.error_code == FollowJointTrajectory.Result.INVALID_GOAL
    assert 'preempted by a newer goal' in response.result.error_string
    response, ticks = rig.run(second)
    assert response.status == SUCCEEDED and ticks >= 400
    assert np.allclose(rig.reference()[-1], [0.15, -0.15], atol=1e-12)


def test_a_topic_trajectory_preempts_the_goal(ros):
    rig = Rig(ros)
    result = rig.send(goal(move(goal=(0.2, -0.2), duration=0.6)))
    rig.settle()
    for _ in range(100):
        rig.tick()
    rig.drive.send(move(goal=(0.01, 0.01), duration=0.2), accepted=True)
    response = rig.wait(result)
    assert response.status == ABORTED
    assert 'preempted by a trajectory on the topic' in response.result.error_string
    for _ in range(250):
        rig.tick()
    assert np.allclose(rig.reference()[-1], [0.01, 0.01], atol=1e-12)
    assert rig.ctrl.follow_joint_trajectory.counters['preempted'] == 1


# ---------------------------------------------------------------- partial joints ---

def test_a_partial_goal_moves_its_joint_and_the_others_hold(ros):
    rig = Rig(ros, allow_partial_joints_goal=True)
    hold = rig.ctrl.servo.reference.hold_position
    partial = points_to_trajectory_msg(['axis6'], [0.3], [[0.04]], [[0.0]], [[0.0]])
    response, ticks = rig.run(rig.send(goal(partial)))
    assert response.status == SUCCEEDED, response.result.error_string
    reference = rig.reference()
    assert np.all(reference[:, 0] == hold[0])           # axis1 never moved
    assert reference[-1, 1] == pytest.approx(0.04, abs=1e-12)
    assert ticks >= 300


# ------------------------------------------------- sec. 4.1: the action = the topic ---

def _step_run(ros, through_action: bool):
    """The sec. 4.1 step (axis 1's jerk-limited reference, dense points, explicit start
    stamp) on both joints through the topic or the action, lockstep with a JointPlant;
    (torques, states, response) over the step's 2001 ticks from the start."""
    from fj_control.bringup import sim as bringup
    from fj_control.experiments import grid as ex
    ref = ex.axis_reference(TWO.joints[0], TWO.controller.period, ex.DEFAULT_JERK)
    start = BASE + 20 * MS
    message = bringup.reference_message(list(NAMES), ref, start)
    rig = Rig(ros, mode='robust', robust_gain_override=[0.05])
    result = None
    if through_action:
        result = rig.send(goal(message))
        rig.settle()
    else:
        rig.drive.send(message, accepted=True)
    while rig.stamp < start + len(ref.t) * MS:
        rig.tick()
    response = None
    if result is not None:
        response = rig.wait(result)
    rig.detach()
    return np.array(rig.torques), np.array(rig.states), response


def test_the_joint_step_through_the_action_gives_the_numbers_of_the_topic(ros):
    torques_topic, states_topic, _ = _step_run(ros, through_action=False)
    torques_action, states_action, response = _step_run(ros, through_action=True)
    assert response.status == SUCCEEDED, response.result.error_string
    assert len(torques_topic) == len(torques_action) > 2000
    assert np.array_equal(torques_action, torques_topic)           # bit for bit
    assert np.array_equal(states_action, states_topic)
    assert states_topic[:, 0, 0].min() == pytest.approx(-np.radians(10.0), abs=1e-12)
    assert np.abs(torques_topic).max() > 1.0                         # a real move ran


# ------------------------------------------------------------------------ faults ---

def test_a_controller_fault_aborts_the_goal_and_the_torque_is_zero(ros):
    rig = Rig(ros, stuck=True)
    result = rig.send(goal(move(goal=(0.1, -0.1), duration=0.5)))
    rig.settle()
    for _ in range(20):
        rig.tick()
    rig.drive.tick(rig.stamp, position=(2.0, 0.0))    # an implausible jump: the fault
    response = rig.wait(result)
    assert response.status == ABORTED
    assert response.result.error_code == FollowJointTrajectory.Result.PATH_TOLERANCE_VIOLATED
    assert 'controller fault: encoder of joint axis1 jumped' in response.result.error_string
    assert np.all(np.asarray(rig.probe.torques[-1].effort) == 0.0)


# ------------------------------------------------ cancel while in preparation ---

def _held_second_goal_run(ros, hold: bool):
    """Goal A (0.6 s) runs; with ``hold``, after 50 ticks goal B is sent, its preparation
    is held in the worker (a hook waits on an event), B is canceled and 100 ticks pass
    before the worker is released. Without ``hold`` the same ticks, no B. Returns the
    torques, the states, A's response, B's response and the probe's torque count over
    the held ticks."""
    import threading
    from fj_control.core.preparation import TRAJECTORY
    rig = Rig(ros)
    first = rig.send(goal(move(goal=(0.2, -0.2), duration=0.6)))
    rig.settle()
    for _ in range(50):
        rig.tick()
    second, answers = None, None
    server = rig.ctrl.follow_joint_trajectory
    if hold:
        entered, release = threading.Event(), threading.Event()
        prepare = server._worker._prepare[TRAJECTORY]

        def held(job):
            entered.set()
            release.wait(60.0)
            return prepare(job)
        server._worker._prepare[TRAJECTORY] = held
        first_handle = rig.handle
        second = rig.send(goal(move(goal=(-0.1, 0.1), duration=0.3)))
        ros.spin_until(entered.is_set, 'the worker to take goal B')
        cancel = rig.handle.cancel_goal_async()
        ros.spin_until(cancel.done, 'the cancel response')
        assert len(cancel.result().goals_canceling) == 1
        rig.handle = first_handle
    before = len(rig.probe.torques)
    for _ in range(100):
        rig.tick()
        assert second is None or not second.done()          # still in preparation
    answers = len(rig.probe.torques) - before
    if hold:
        release.set()
        rig.settle()
        second = rig.wait(second)
    response, _ = rig.run(first)
    torques, states = np.array(rig.torques), np.array(rig.states)
    rig.detach()
    return torques, states, response, second, answers, dict(server.counters)


def test_a_goal_canceled_in_preparation_ends_canceled_and_the_motion_runs_on(ros):
    torques_alone, states_alone, _, _, _, _ = _held_second_goal_run(ros, hold=False)
    torques, states, response, second, answers, counters = _held_second_goal_run(
        ros, hold=True)
    assert second.status == CANCELED
    assert second.result.error_code == FollowJointTrajectory.Result.SUCCESSFUL
    assert answers == 100                     # one torque per tick while it was held
    assert np.all(np.isfinite(torques)) and np.abs(torques).max() > 0.1
    assert response.status == SUCCEEDED       # goal A ran on, as if B had never come
    if INTAKE == 'process':      # the result's extra hop through the child takes wall time:
        n = min(len(torques), len(torques_alone))       # compare the ticks both runs made
        torques, torques_alone, states, states_alone = (
            torques[:n], torques_alone[:n], states[:n], states_alone[:n])
    assert len(torques) == len(torques_alone) > 600
    assert np.array_equal(torques, torques_alone)                 # bit for bit
    assert np.array_equal(states, states_alone)
    assert np.allclose(states[-1, :, 0], [0.2, -0.2], atol=1e-12)
    assert counters['goals_received'] == 2 and counters['goals_accepted'] == 1
    assert counters['canceled'] == 1 and counters['succeeded'] == 1


# ------------------------------------------------------- counters on /diagnostics ---

def _diagnostic_values(rig):
    count = len(rig.probe.diagnostics)
    rig.ctrl.publish_diagnostics()
    rig.ros.spin_until(lambda: len(rig.probe.diagnostics) > count, 'the diagnostics')
    (status,) = [s for s in rig.probe.diagnostics[-1].status
                 if s.name == 'fj_control: controller']
    return {kv.key: kv.value for kv in status.values if kv.key.startswith('action_')}


def test_every_goal_end_is_counted_on_diagnostics(ros):
    rig = Rig(ros)
    r = FollowJointTrajectory.Result
    assert set(_diagnostic_values(rig).values()) == {'0'}
    for _ in range(400):            # now = 0.41 s: a goal stamped 1 ms and 0.2 s long is old
        rig.tick()
    bad = _bad_goals()
    for label in ('unknown joint', 'no points', 'old header'):
        assert rig.wait(rig.send(bad[label][0])).result.error_code == bad[label][1]
    response, _ = rig.run(rig.send(goal(move(goal=(0.02, -0.02), duration=0.2))))
    assert response.status == SUCCEEDED
    first = rig.send(goal(move(goal=(0.1, -0.1), duration=0.6)))
    rig.settle()
    for _ in range(20):
        rig.tick()
    second = rig.send(goal(move(goal=(0.05, -0.05), duration=0.6)))
    rig.settle()
    assert rig.wait(first).status == ABORTED                      # preempted
    for _ in range(20):
        rig.tick()
    cancel = rig.handle.cancel_goal_async()
    ros.spin_until(cancel.done, 'the cancel response')
    assert rig.run(second)[0].status == CANCELED
    tight = goal(move(goal=(0.0, 0.0), duration=0.3), path=[('axis1', 1e-9, 0.0)])
    response, _ = rig.run(rig.send(tight))
    assert response.result.error_code == r.PATH_TOLERANCE_VIOLATED
    values = _diagnostic_values(rig)
    expected = {'goals_received': 7, 'goals_accepted': 4,
                'goals_rejected_invalid_goal': 1, 'goals_rejected_invalid_joints': 1,
                'goals_rejected_old_header_timestamp': 1, 'succeeded': 1, 'canceled': 1,
                'preempted': 1, 'aborted_path_tolerance_violated': 1,
                'aborted_goal_tolerance_violated': 0, 'aborted_invalid_goal': 0,
                'aborted_internal_error': 0}
    assert values == {f'action_{k}': str(v) for k, v in expected.items()}
    ends = sum(v for k, v in expected.items() if k not in ('goals_received', 'goals_accepted'))
    assert ends == expected['goals_received']                     # each goal ends once


# ------------------------------------------------------------------ teardown ---

def test_teardown_leaves_no_action_server_in_the_graph(ros):
    """A torn-down rig's participant is gone: an observer in another context sees the
    action's status publisher go away (with the garbage collector off, so nothing but the
    teardown can remove it). A leftover server from an earlier test made the action
    client's ``server_is_ready`` flip while its endpoints were discovered (issue 14)."""
    import gc
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from test_nodes import robot_overrides
    from fj_control.nodes.controller_node import ControllerNode
    observer = ros.add(rclpy.node.Node, [], node_name='observer')
    status = '/controller/follow_joint_trajectory/_action/status'
    gc.disable()
    try:
        context = rclpy.Context()
        rclpy.init(context=context)
        executor = SingleThreadedExecutor(context=context)
        ctrl = ControllerNode(context=context, parameter_overrides=robot_overrides(TWO) + [
            rclpy.parameter.Parameter('mode', value='conventional')])
        client_node = rclpy.node.Node('fjt_client', context=context)
        client = ActionClient(client_node, FollowJointTrajectory,
                              '/controller/follow_joint_trajectory')
        for node in (ctrl, client_node):
            executor.add_node(node)
        ros.spin_until(client.server_is_ready, 'the action server')
        ros.spin_until(lambda: len(observer.get_publishers_info_by_topic(status)) == 1,
                       'the observer to see the server')
        close(executor, [ctrl, client_node], context)
        ros.spin_until(lambda: not observer.get_publishers_info_by_topic(status),
                       'the server to leave the graph')
        names = [n for n, _ in observer.get_node_names_and_namespaces()]
        assert 'controller' not in names and 'fjt_client' not in names
    finally:
        gc.enable()
