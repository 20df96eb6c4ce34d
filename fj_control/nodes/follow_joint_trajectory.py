"""``~/follow_joint_trajectory``: control_msgs/action/FollowJointTrajectory on the controller node.

The decisions are those of ``fj_control.core.goal_tracking`` (joint_trajectory_controller
semantics, docs/follow_joint_trajectory.md); this class only moves goals between the
action server, a preparation thread and the control tick:

* **accept, then judge.** Every goal is accepted (a rejected goal carries no result, so
  its error code could not reach MoveIt). A worker thread (its own
  ``PreparationWorker``) converts the goal, runs ``validate_goal`` and ``goal_tolerances``,
  fills the joints a partial goal leaves out with their reference at the start (they
  hold), runs the dynamic feasibility check the topic path runs and ``prepare_points``.
  A ``GoalRejected`` or an infeasible trajectory aborts the goal with its code
  (``INVALID_JOINTS``, ``INVALID_GOAL``, ``OLD_HEADER_TIMESTAMP``) and changes nothing.
* **hand-over in O(1)** after a tick (``on_tick``) or from a 5 ms steady timer:
  ``Servo.submit`` of the prepared plan, exactly as a topic trajectory. Applying a goal
  preempts the active one (it ends aborted, ``INVALID_GOAL``, "preempted by a newer
  goal"); a trajectory applied from the topic does the same (``on_topic_trajectory``).
* **each tick** of the active goal, from its start time on: error = reference - estimate
  (link side: the state table's ``reference`` - ``link_angle_estimate``, ``reference_velocity``
  - ``link_velocity_estimate``), judged by ``GoalTracker.update(t)`` with ``t`` the
  tick stamp [s]. ``PATH_TOLERANCE_VIOLATED`` aborts and stops the reference (below);
  ``GOAL_TOLERANCE_VIOLATED`` aborts (the reference already holds the last point);
  success succeeds. Feedback (desired, actual, error) every ``action_feedback_period`` of
  tick time. A servo fault (zero torque) aborts the goal with ``PATH_TOLERANCE_VIOLATED``.
* **cancel, and the hold after a path violation**: a jerk-limited stop of the reference
  from its state at ``stop_lead_periods`` after the last tick (so the state it starts
  from is exact: the active trajectory runs on until then), to zero velocity and
  acceleration within each joint's ``max_acceleration`` and ``max_jerk`` (ruckig's
  velocity interface, sampled every control period; dense points through the same
  ``prepare_points``). A cancelled goal ends ``canceled`` when the stop is over.

Time is the controller's tick time (encoder stamps; in lockstep ``/clock``), also for
``OLD_HEADER_TIMESTAMP`` (now = the last tick). A stamp before the last tick whose
trajectory has not ended is refused by the servo (the state there is gone) and aborts
with ``INVALID_GOAL``; JTC would start it part-way.
"""
from __future__ import annotations

import mmap
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np
import ruckig
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.clock import Clock, ClockType
from rclpy.task import Future
from trajectory_msgs.msg import JointTrajectoryPoint

from control_msgs.action import FollowJointTrajectory
from fj_control.core import goal_tracking as gt
from fj_control.core.preparation import PreparationWorker
from fj_control.core.servo import NS_PER_S, prepare_points
from fj_control.core.trajectory import TrajectoryPoints
from fj_control.nodes import descriptor
from fj_control.nodes.goal_wire import MAX_GOAL_ENTRIES, decode_goal, encode_goal

ACTION_NAME = '~/follow_joint_trajectory'
#: Steady-time period [s] of the timer that hands prepared goals over while no tick comes.
HANDOVER_PERIOD = 0.005
#: Longest jerk-limited stop sampled [s] (a stop from max velocity takes well under 1 s).
MAX_STOP_DURATION = 10.0
#: Result codes by name, for the /diagnostics counters (``goals_rejected_<name>``, ...).
CODE_NAMES = {gt.SUCCESSFUL: 'successful', gt.INVALID_GOAL: 'invalid_goal',
              gt.INVALID_JOINTS: 'invalid_joints',
              gt.OLD_HEADER_TIMESTAMP: 'old_header_timestamp',
              gt.PATH_TOLERANCE_VIOLATED: 'path_tolerance_violated',
              gt.GOAL_TOLERANCE_VIOLATED: 'goal_tolerance_violated'}


@dataclass
class _Goal:
    handle: Any
    future: Future
    tracker: Optional[gt.GoalTracker] = None
    start_ns: Optional[int] = None        # tick time the trajectory starts at
    plan: Any = None
    canceling: bool = False               # cancel accepted; stop under way (or to come)
    stop_end_ns: Optional[int] = None     # tick time the stop is over
    last_feedback_ns: Optional[int] = None
    done: bool = False


@dataclass(frozen=True)
class _GoalJob:
    goal: _Goal
    request: Any


@dataclass(frozen=True)
class _StopJob:
    goal: Optional[_Goal]
    start_ns: int
    epoch: int                            # reference owner when queued


@dataclass
class _Prepared:
    job: Any
    code: int = gt.SUCCESSFUL
    message: str = ''
    plan: Any = None
    start_ns: int = 0
    tolerances: Any = None
    end_offset: float = 0.0               # last point's time from the start [s]
    note: str = ''


class FollowJointTrajectoryServer:
    """The action server of a ``ControllerNode`` (``node``): see the module docstring."""

    def __init__(self, node, feasibility=None):
        self.node = node
        self.servo = node.servo
        self.joints = tuple(node.robot.names)
        self._feasibility = feasibility
        joints = node.robot.joints
        self._position_limits = np.array([j.position_limits for j in joints], dtype=float)
        self._max_velocity = np.array([j.max_velocity for j in joints], dtype=float)
        self._max_acceleration = np.array([j.max_acceleration for j in joints], dtype=float)
        self._max_jerk = np.array([j.max_jerk for j in joints], dtype=float)
        p = node.declare_parameter
        self.allow_partial = p('allow_partial_joints_goal', False, descriptor(
            'accept goals naming only some joints (the others hold)', read_only=True)).value
        self.allow_nonzero_end = p('allow_nonzero_velocity_at_trajectory_end', False, descriptor(
            'accept goals whose last point has a non-zero velocity', read_only=True)).value
        goal_time = p('constraints.goal_time', 0.0, descriptor(
            'default time allowed after the last point to reach the goal tolerance [s] '
            '(0 = no limit)', read_only=True, low=0.0, high=3600.0)).value
        stopped = p('constraints.stopped_velocity_tolerance', gt.STOPPED_VELOCITY_TOLERANCE,
                    descriptor('default goal velocity tolerance [rad/s] (0 = not checked)',
                               read_only=True, low=0.0, high=100.0)).value
        trajectory, goal = {}, {}
        for name in self.joints:
            trajectory[name] = p(f'constraints.{name}.trajectory', 0.0, descriptor(
                f'default path position tolerance of {name} [rad] (0 = not checked)',
                read_only=True, low=0.0, high=100.0)).value
            goal[name] = p(f'constraints.{name}.goal', 0.0, descriptor(
                f'default goal position tolerance of {name} [rad] (0 = not checked)',
                read_only=True, low=0.0, high=100.0)).value
        self.defaults = gt.default_tolerances(self.joints, goal_time=goal_time,
                                              stopped_velocity_tolerance=stopped,
                                              trajectory=trajectory, goal=goal)
        self.feedback_period_ns = round(p('action_feedback_period', 0.02, descriptor(
            'FollowJointTrajectory feedback period [s of tick time]', read_only=True,
            low=0.0, high=10.0)).value * NS_PER_S)
        self.stop_lead_periods = p('stop_lead_periods', 10, descriptor(
            'a cancel (or the hold after a path tolerance violation) stops the reference '
            'from its state this many control periods after the last tick', read_only=True,
            low=1, high=10_000, integer=True)).value
        self._goal: Optional[_Goal] = None       # the goal owning the reference
        self._waiting: list[_Goal] = []          # accepted, not yet applied or ended
        self._epoch = 0                          # + 1 whenever a goal or the topic takes over
        self.counters = new_counters()
        self._worker = PreparationWorker(self._prepare, lambda message: (None, 'unused'),
                                         lambda: None)
        intake = getattr(node, 'trajectory_intake', None)
        self._remote = intake if intake is not None and intake.action_name else None
        self._server = None
        if self._remote is None:               # trajectory_intake: thread
            self._server = ActionServer(node, FollowJointTrajectory, ACTION_NAME,
                                        execute_callback=self._execute,
                                        goal_callback=lambda request: GoalResponse.ACCEPT,
                                        cancel_callback=self._on_cancel)
        node.create_timer(HANDOVER_PERIOD, self._on_timer,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._feedback = FollowJointTrajectory.Feedback(joint_names=list(self.joints))

    # --- action callbacks (executor thread) ------------------------------------------

    async def _execute(self, handle):
        """Queue the goal for preparation; the result comes from the tick (or the worker)."""
        goal = _Goal(handle, Future())
        self.counters['goals_received'] += 1
        self._waiting.append(goal)
        reason = self._worker.submit_trajectory(_GoalJob(goal, handle.request), 0)
        if reason:
            self._finish(goal, 'abort', gt.INVALID_GOAL, f'goal not queued: {reason}')
        return await goal.future

    def _take_remote(self) -> None:
        """Goals and cancels the intake child forwarded (``trajectory_intake: process``)."""
        inbox = self._remote.goal_inbox
        while inbox:
            kind, goal_id, payload = inbox.popleft()
            if kind == 'goal':
                handle = RemoteGoalHandle(self._remote, goal_id)
                goal = _Goal(handle, RemoteResult(handle))
                self.counters['goals_received'] += 1
                self._waiting.append(goal)
                reason = self._worker.submit_trajectory(_GoalJob(goal, payload), 0)
                if reason:
                    self._finish(goal, 'abort', gt.INVALID_GOAL, f'goal not queued: {reason}')
                continue
            goal = next((g for g in [self._goal] + self._waiting if g is not None
                         and getattr(g.handle, 'goal_id', None) == goal_id), None)
            if goal is not None and not goal.done:
                goal.handle.is_cancel_requested = True
                self._on_cancel(goal.handle)

    def _on_cancel(self, handle) -> CancelResponse:
        goal = self._find(handle)
        if goal is None or goal.done:
            return CancelResponse.REJECT
        goal.canceling = True
        if goal is self._goal:
            self._submit_stop(goal)
        # a goal still in preparation is ended canceled when its result is taken
        return CancelResponse.ACCEPT

    def _find(self, handle) -> Optional[_Goal]:
        for goal in [self._goal] + self._waiting:
            if goal is not None and goal.handle is handle:
                return goal
        return None

    # --- the worker thread -------------------------------------------------------------

    def _prepare(self, job) -> tuple:
        """Worker thread: a goal or a stop to a prepared plan; never raises (a rejection or
        any exception becomes the result's code and message)."""
        try:
            if isinstance(job, _StopJob):
                return self._prepare_stop(job), ''
            return self._prepare_goal(job), ''
        except gt.GoalRejected as rejected:
            return _Prepared(job, rejected.code, rejected.message), ''
        except Exception as exc:  # noqa: BLE001 - e.g. ruckig failing: the goal still ends
            return _Prepared(job, gt.INVALID_GOAL,
                             f'not prepared: {type(exc).__name__}: {exc}'), ''

    def _prepare_goal(self, job: _GoalJob) -> _Prepared:
        max_points = self.node._max_points
        payload = job.request
        if not isinstance(payload, (bytes, bytearray, memoryview, mmap.mmap)):
            payload = encode_goal(payload, max_points, MAX_GOAL_ENTRIES)   # in process
        fields = decode_goal(payload, max_points, MAX_GOAL_ENTRIES)
        points, start_ns = fields.points, fields.stamp_ns
        last_tick = self.servo.reference.last_tick_ns
        now_ns = last_tick if last_tick is not None else self.node.get_clock().now().nanoseconds
        index = gt.validate_goal(
            self.joints, fields.names, points, start_time=start_ns / NS_PER_S,
            now=now_ns / NS_PER_S, allow_partial_joints=self.allow_partial,
            allow_nonzero_velocity_at_end=self.allow_nonzero_end,
            position_limits=self._position_limits, max_velocity=self._max_velocity,
            multi_dof_joints=list(fields.multi_dof_names))
        tolerances = gt.goal_tolerances(self.defaults, self.joints, fields.path_tolerance,
                                        fields.goal_tolerance, fields.goal_time_tolerance)
        start = self.servo.reference.predict_start(start_ns)        # a snapshot
        points = self._full(points, index, start)
        note = ''
        if self._feasibility is not None:      # as the topic path (controller_node)
            zero = np.zeros(self.servo.n)
            state = start if start is not None else (points.positions[0], zero, zero)
            result = self._feasibility.check_feasibility(
                points, state, self.node._feasibility_limits, policy=self.node._infeasible)
            if result.points is None:
                raise gt.GoalRejected(gt.INVALID_GOAL, f'infeasible: {result.reason}')
            if result.scale != 1.0:
                note = f'time-scaled x{result.scale:.4g} to be feasible ({result.reason})'
            points = result.points
        plan, reason = prepare_points(points, self.servo.n, None if start is None else start[:2])
        if reason:
            raise gt.GoalRejected(gt.INVALID_GOAL, reason)
        return _Prepared(job, plan=plan, start_ns=start_ns, tolerances=tolerances,
                         end_offset=float(points.times[-1]), note=note)

    def _full(self, points: TrajectoryPoints, index: np.ndarray, start) -> TrajectoryPoints:
        """Points for every controller joint: the goal's columns at ``index``; the other
        joints at their reference position at the start, velocity and acceleration 0."""
        n, m = self.servo.n, len(points.times)
        if len(index) == n and np.array_equal(index, np.arange(n)):
            return points
        hold = (np.zeros(n) if start is None else np.asarray(start[0], dtype=float))

        def column(values, fill):
            if values is None:
                return None
            table = np.tile(fill, (m, 1))
            table[:, index] = values
            return table
        return TrajectoryPoints(points.times, column(points.positions, hold),
                                column(points.velocities, np.zeros(n)),
                                column(points.accelerations, np.zeros(n)))

    def _prepare_stop(self, job: _StopJob) -> _Prepared:
        """A jerk-limited stop from the reference state at ``job.start_ns`` (see module doc)."""
        start = self.servo.reference.predict_start(job.start_ns)
        if start is None:
            return _Prepared(job, gt.INVALID_GOAL, 'no reference yet')
        points = jerk_limited_stop(*start, self._max_acceleration, self._max_jerk,
                                   self.servo.period)
        if points is None:
            return _Prepared(job, start_ns=job.start_ns)          # at rest: nothing to do
        plan, reason = prepare_points(points, self.servo.n, start[:2])
        if reason:
            return _Prepared(job, gt.INVALID_GOAL, reason)
        return _Prepared(job, plan=plan, start_ns=job.start_ns,
                         end_offset=float(points.times[-1]))

    # --- hand-over and tracking (executor thread) ---------------------------------------

    def _cancel_over(self, goal: _Goal, t_ns: Optional[int]) -> bool:
        """End a canceling goal canceled once its stop is over at tick time ``t_ns``."""
        if (goal.stop_end_ns is not None and t_ns is not None and t_ns >= goal.stop_end_ns
                and goal.handle.is_cancel_requested):
            self._finish(goal, 'canceled', gt.SUCCESSFUL, 'canceled')
            return True
        return False

    def _on_timer(self) -> None:
        """Steady timer: hand-over while no tick comes; a fault or a finished stop ends the
        active goal even without ticks (a tripped watchdog means none come)."""
        if self._remote is not None and self._remote.goal_inbox:
            self._take_remote()
        self._take()
        goal = self._goal
        if goal is None or goal.done:
            return
        if self.servo.faulted:
            self._finish(goal, 'abort', gt.PATH_TOLERANCE_VIOLATED,
                         f'controller fault: {self.servo.watchdog.reason}')
        elif goal.canceling:
            self._cancel_over(goal, self.servo.reference.last_tick_ns)

    def _take(self) -> None:
        for result in self._worker.take():
            prepared = result.value
            if prepared is None:                    # an exception in the worker
                job = None
                message = result.reason
            else:
                job, message = prepared.job, prepared.message
            if isinstance(job, _StopJob):
                self._apply_stop(prepared)
            elif job is not None:
                self._apply_goal(prepared)
            else:
                self.node.get_logger().error(f'follow_joint_trajectory: {message}')

    def _apply_goal(self, prepared: _Prepared) -> None:
        goal = prepared.job.goal
        if goal.done:
            return
        if goal.canceling:
            self._finish(goal, 'canceled', gt.SUCCESSFUL, 'canceled before it started')
            return
        if prepared.code != gt.SUCCESSFUL:
            self._finish(goal, 'abort', prepared.code, prepared.message)
            return
        reason = self.servo.submit(prepared.plan, prepared.start_ns)
        if reason:
            self._finish(goal, 'abort', gt.INVALID_GOAL, reason)
            return
        self._epoch += 1
        self.counters['goals_accepted'] += 1
        if self._goal is not None and not self._goal.done:
            self._finish(self._goal, 'abort', gt.INVALID_GOAL, 'preempted by a newer goal',
                         preempted=True)
        last = self.servo.reference.last_tick_ns
        goal.start_ns = prepared.start_ns or last          # None: starts at the first tick
        goal.plan = prepared.plan
        offset = 0.0 if goal.start_ns is None else goal.start_ns / NS_PER_S
        goal.tracker = gt.GoalTracker(self.joints, prepared.tolerances,
                                      offset + prepared.end_offset)
        if goal in self._waiting:
            self._waiting.remove(goal)
        self._goal = goal
        self.node.get_logger().info(
            f'goal accepted: {len(prepared.plan.points.times)} points over '
            f'{prepared.end_offset:.3f} s{"; " + prepared.note if prepared.note else ""}')

    def _submit_stop(self, goal: Optional[_Goal]) -> None:
        """Queue the jerk-limited stop; holding already, the stop of ``goal`` is over now."""
        last = self.servo.reference.last_tick_ns or 0
        if self.servo.reference.holding:
            if goal is not None:
                goal.stop_end_ns = last
            return
        start = last + self.stop_lead_periods * self.servo.period_ns
        reason = self._worker.submit_trajectory(_StopJob(goal, start, self._epoch), 0)
        if reason:
            self.node.get_logger().error(f'stop not queued: {reason}')

    def _apply_stop(self, prepared: _Prepared) -> None:
        goal = prepared.job.goal
        if prepared.job.epoch != self._epoch:
            return                                   # a goal or the topic took over meanwhile
        if prepared.code != gt.SUCCESSFUL:    # the trajectory runs on to its end
            self.node.get_logger().error(f'stop failed: {prepared.message}')
            if goal is not None:
                reference = self.servo.reference
                goal.stop_end_ns = reference.end_ns or reference.last_tick_ns or 0
            return
        if prepared.plan is None:                    # already at rest
            if goal is not None:
                goal.stop_end_ns = prepared.start_ns
            return
        reason = self.servo.submit(prepared.plan, prepared.start_ns)
        if reason:                                   # the lead was too short: again
            self.node.get_logger().warning(f'stop resubmitted: {reason}',
                                           throttle_duration_sec=1.0)
            self._submit_stop(goal)
            return
        if goal is not None:
            goal.stop_end_ns = prepared.start_ns + round(prepared.end_offset * NS_PER_S)

    def on_topic_trajectory(self) -> None:
        """A trajectory from the topic was applied: it preempts the active goal."""
        self._epoch += 1
        goal = self._goal
        if goal is not None and not goal.done:
            self._finish(goal, 'abort', gt.INVALID_GOAL,
                         'preempted by a trajectory on the topic', preempted=True)
        self._goal = None

    def on_tick(self, out) -> None:
        """After each tick's torque is out: hand-over, then judge the active goal. An
        exception here never reaches the tick's callback: it aborts the goal instead."""
        try:
            self._on_tick(out)
        except Exception as exc:  # noqa: BLE001 - the control loop must go on
            self.node.get_logger().error(f'follow_joint_trajectory: {type(exc).__name__}: '
                                         f'{exc}', throttle_duration_sec=1.0)
            goal = self._goal
            if goal is not None and not goal.done:
                self._goal = None
                goal.done = True
                self.counters['aborted_internal_error'] += 1
                goal.future.set_result(FollowJointTrajectory.Result(
                    error_code=gt.INVALID_GOAL, error_string=f'internal error: {exc}'))

    def _on_tick(self, out) -> None:
        if self._remote is not None and self._remote.goal_inbox:
            self._take_remote()
        if self._worker.has_results:
            self._take()
        goal = self._goal
        if goal is None or goal.done:
            return
        t_ns = out.stamp_ns
        if self.servo.faulted:
            self._finish(goal, 'abort', gt.PATH_TOLERANCE_VIOLATED,
                         f'controller fault: {self.servo.watchdog.reason}')
            return
        if goal.start_ns is None:           # submitted before the first tick: starts now
            goal.start_ns = t_ns
            goal.tracker.end_time = t_ns / NS_PER_S + goal.tracker.end_time
        if t_ns < goal.start_ns:
            return
        state = out.state
        error_position = state[:, 0] - state[:, 3]
        error_velocity = state[:, 1] - state[:, 4]
        if goal.canceling:
            if not self._cancel_over(goal, t_ns):
                self._publish_feedback(goal, t_ns, state, error_position, error_velocity)
            return
        outcome = goal.tracker.update(t_ns / NS_PER_S, error_position, error_velocity)
        if outcome.status == gt.SUCCEEDED:
            self._finish(goal, 'succeed', gt.SUCCESSFUL, '')
        elif outcome.status == gt.ABORTED:
            self._finish(goal, 'abort', outcome.error_code, outcome.message)
            if outcome.error_code == gt.PATH_TOLERANCE_VIOLATED:
                self._submit_stop(None)               # hold: stop the reference
        else:
            self._publish_feedback(goal, t_ns, state, error_position, error_velocity)

    def _publish_feedback(self, goal: _Goal, t_ns: int, state, error_position,
                          error_velocity) -> None:
        if goal.last_feedback_ns is not None and \
                t_ns - goal.last_feedback_ns < self.feedback_period_ns:
            return
        goal.last_feedback_ns = t_ns
        f = self._feedback
        f.header.stamp.sec, f.header.stamp.nanosec = divmod(int(t_ns), NS_PER_S)
        f.desired = JointTrajectoryPoint(positions=state[:, 0].tolist(),
                                         velocities=state[:, 1].tolist())
        f.actual = JointTrajectoryPoint(positions=state[:, 3].tolist(),
                                        velocities=state[:, 4].tolist())
        f.error = JointTrajectoryPoint(positions=error_position.tolist(),
                                       velocities=error_velocity.tolist())
        for point in (f.desired, f.actual, f.error):
            offset = t_ns - goal.start_ns
            point.time_from_start.sec, point.time_from_start.nanosec = divmod(
                max(0, int(offset)), NS_PER_S)
        goal.handle.publish_feedback(f)

    def _finish(self, goal: _Goal, how: str, code: int, message: str,
                preempted: bool = False) -> None:
        """End ``goal``: ``how`` 'succeed' | 'abort' | 'canceled', with the result code;
        counted once (``count_end``)."""
        if goal.done:
            return
        goal.done = True
        if goal in self._waiting:
            self._waiting.remove(goal)
        if goal is self._goal:
            self._goal = None
        self.counters[count_end(how, code, started=goal.tracker is not None,
                                preempted=preempted)] += 1
        handle = goal.handle
        if how == 'canceled' and not handle.is_cancel_requested:
            how = 'abort'                 # rclpy allows canceled only after a request
        if handle.is_active:
            getattr(handle, how)()
        text = f'goal {how}: code {code}{": " + message if message else ""}'
        if code == gt.SUCCESSFUL:    # rclpy: one severity per call site
            self.node.get_logger().info(text)
        else:
            self.node.get_logger().warning(text)
        goal.future.set_result(FollowJointTrajectory.Result(error_code=code,
                                                            error_string=message))

    @property
    def idle(self) -> bool:
        """Nothing in or out of the preparation worker, and no goal from the intake child
        waiting to be taken (tests wait for this)."""
        return self._worker.idle and (self._remote is None or not self._remote.goal_inbox)

    def stop(self) -> None:
        self._worker.stop()

    def destroy(self) -> None:
        """Stop the worker and destroy the action server (idempotent). ``Node.destroy_node``
        destroys no waitable: an action server left alive keeps the node's rcl handle, and
        so the context's DDS participant with its endpoints, alive after the node is gone."""
        self.stop()
        if self._server is not None:
            self._server.destroy()
            self._server = None


class RemoteGoalHandle:
    """A goal held by the intake child's action server, as this server sees it: the
    ``ServerGoalHandle`` calls it makes become frames to the child."""

    def __init__(self, intake, goal_id: bytes):
        self.intake, self.goal_id = intake, goal_id
        self.is_cancel_requested = False        # set when the child forwards a cancel
        self.is_active = True
        self.how = b'A'

    def publish_feedback(self, feedback) -> None:
        from rclpy.serialization import serialize_message
        self.intake.send_feedback(self.goal_id, serialize_message(feedback))

    def _end(self, how: bytes) -> None:
        self.how, self.is_active = how, False

    def succeed(self) -> None:
        self._end(b'S')

    def abort(self) -> None:
        self._end(b'A')

    def canceled(self) -> None:
        self._end(b'C')


class RemoteResult:
    """The result future of a ``RemoteGoalHandle``: setting it sends the goal's end."""

    def __init__(self, handle: RemoteGoalHandle):
        self.handle = handle

    def set_result(self, result) -> None:
        self.handle.intake.send_end(self.handle.goal_id, self.handle.how,
                                    result.error_code, result.error_string)


def new_counters() -> dict:
    """The server's counters (on /diagnostics with the prefix ``action_``), all 0.

    ``goals_received`` counts every goal; each ends in exactly one of the others but
    ``goals_accepted`` (valid and applied: it took over the reference), so
    received = rejected + canceled + succeeded + preempted + aborted + the goals in flight."""
    counters = dict(goals_received=0, goals_accepted=0)
    for code in (gt.INVALID_GOAL, gt.INVALID_JOINTS, gt.OLD_HEADER_TIMESTAMP):
        counters[f'goals_rejected_{CODE_NAMES[code]}'] = 0
    counters.update(succeeded=0, canceled=0, preempted=0)
    for code in (gt.PATH_TOLERANCE_VIOLATED, gt.GOAL_TOLERANCE_VIOLATED, gt.INVALID_GOAL):
        counters[f'aborted_{CODE_NAMES[code]}'] = 0
    counters['aborted_internal_error'] = 0
    return counters


def count_end(how: str, code: int, started: bool, preempted: bool) -> str:
    """The counter a goal's end goes to: ``how`` 'succeed' | 'abort' | 'canceled'; a goal
    that never ``started`` (was not applied) and is aborted was rejected with ``code``."""
    if how == 'succeed':
        return 'succeeded'
    if how == 'canceled':
        return 'canceled'
    if preempted:
        return 'preempted'
    return f'{"aborted" if started else "goals_rejected"}_{CODE_NAMES[code]}'


def jerk_limited_stop(position, velocity, acceleration, max_acceleration, max_jerk,
                      period: float) -> Optional[TrajectoryPoints]:
    """Points every ``period`` bringing (p, v, a) per joint to rest, time-optimal under
    |a| <= max_acceleration and |jerk| <= max_jerk (ruckig, velocity interface, target
    v = a = 0, all joints synchronised to end together); None when already at rest.

    A start acceleration above its bound widens that bound to it (ruckig could not
    plan otherwise)."""
    position, velocity, acceleration = (np.asarray(x, dtype=float)
                                        for x in (position, velocity, acceleration))
    n = len(position)
    if not (np.any(velocity != 0.0) or np.any(acceleration != 0.0)):
        return None
    otg = ruckig.Ruckig(n, period)
    inp = ruckig.InputParameter(n)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position = position.tolist()
    inp.current_velocity = velocity.tolist()
    inp.current_acceleration = acceleration.tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = np.maximum(np.abs(velocity), 1.0).tolist()   # unused by Velocity
    inp.max_acceleration = np.maximum(max_acceleration, np.abs(acceleration)).tolist()
    inp.max_jerk = np.asarray(max_jerk, dtype=float).tolist()
    trajectory = ruckig.Trajectory(n)
    result = otg.calculate(inp, trajectory)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise ValueError(f'ruckig could not plan the stop ({result})')
    duration = float(trajectory.duration)
    if not duration <= MAX_STOP_DURATION:
        raise ValueError(f'stop of {duration} s is longer than {MAX_STOP_DURATION} s')
    steps = max(1, int(np.ceil(duration / period - 1e-9)))
    times = period * np.arange(1, steps + 1)
    p, v, a = np.empty((steps, n)), np.empty((steps, n)), np.empty((steps, n))
    for k, t in enumerate(times):
        p[k], v[k], a[k] = trajectory.at_time(min(float(t), duration))
    v[-1] = 0.0
    a[-1] = 0.0
    return TrajectoryPoints(times, p, v, a)
