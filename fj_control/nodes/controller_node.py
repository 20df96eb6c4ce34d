"""Controller node: one control step for all joints per encoder message.

Topics (fj_msgs_py.topics; QoS fj_msgs_py.qos): in MOTOR_ENCODERS (control stream),
JOINT_TRAJECTORY (trajectory), ROBUST_GAINS (latched); out TORQUE_COMMAND (control
stream, stamped with the encoder stamp it answers), CONTROLLER_STATE (state),
/diagnostics. Service ``~/reset`` (std_srvs/Trigger) leaves a fault and holds.

All logic is in ``fj_control.core.servo.Servo``; this file converts messages to arrays
and back. Message work stays off the control tick (docs/safety.md): trajectories arrive
serialized (``raw=True``) and are decoded (``fj_msgs_py.cdr``), validated and prepared
(``PreparedTrajectory``) by a ``PreparationWorker`` thread, gains are coalesced and their
redesigns computed there too; the executor thread only applies finished results (O(1),
after each tick's torque is out, and from a 5 ms steady timer when no ticks come; the
EventsExecutor supports no guard conditions) and runs the encoder -> torque tick. On
exit (SIGINT, SIGTERM, an uncaught exception) ``safe_stop`` publishes zero torque.

Read-only options: ``gravity_axes`` (+ ``urdf_file``, ``payload_mass``,
``gravity_feedforward``) add the gravity feedforward of ``fj_control.core.gravity``;
``transport_delay_periods`` 1 compensates drives that apply a torque one period late
(CST over CAN). The watchdog timer runs on a steady clock (see the servo module: in lockstep
``/clock`` stops with the plant, so a sim-time timer would never fire).
"""
from __future__ import annotations

import time
from collections import deque

import numpy as np
from rclpy.duration import Duration
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from fj_control.core.preparation import TRAJECTORY, PreparationWorker
from fj_control.core.servo import (MODES, GainUpdate, ServoSettings, Watchdog,
                                   prepare_points)
from fj_control.core.trajectory import TrajectoryPoints
from fj_control.nodes.trajectory_intake import TrajectoryIntake
from fj_control.nodes.coupled_option import make_servo    # robust_ff_coupled (issue 15)
from fj_control.nodes import (LIVE_RANGES, declare_robot, declare_robot_model, descriptor,
                              run_node)
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import (NameIndex, controller_state_to_msg, joint_state_to_arrays,
                                make_diagnostic, make_diagnostic_array, make_joint_state,
                                msg_to_gains, stamp_to_ns)
from fj_msgs_py.cdr import parse_trajectory_bytes
from fj_msgs_py.raw import SerializedTemplate
from fj_msgs_py.validate import validate_gains, validate_joint_state

from fj_control.core import feasibility

DIAGNOSTIC_NAME = 'fj_control: controller'
_SETTINGS = {'mode': 'mode', 'controller.slope': 'slope', 'controller.ff_slope': 'ff_slope',
             'robust_gain_override': 'robust_gain_override',
             'redesign_threshold': 'redesign_threshold', 'watchdog_periods': 'watchdog_periods',
             'encoder_velocity_margin': 'encoder_velocity_margin',
             'encoder_limit_margin': 'encoder_limit_margin',
             'future_stamp_tolerance': 'future_stamp_tolerance'}
INFEASIBLE = ('reject', 'scale')
INTAKES = ('process', 'thread')
#: Zero-torque messages ``safe_stop`` sends (each waited for up to 0.1 s to be acknowledged).
ZERO_TORQUE_REPEATS = 3
#: Steady-time period [s] of the timer that applies prepared results while no tick comes.
HANDOVER_PERIOD = 0.005


class ControllerNode(Node):
    """Observer + state feedback + input modification for the configured joints."""

    NODE_NAME = 'controller'
    #: ``callable(stamp_ns, torque)`` given every torque published (composed process)
    torque_sink = None

    def __init__(self, **kwargs):
        super().__init__('controller', **kwargs)
        self.robot = declare_robot(self, live=LIVE_RANGES)
        n = len(self.robot.joints)
        mode = self.declare_parameter('mode', 'robust', descriptor(
            'conventional | modified | robust | robust_ff; changeable only while holding',
            constraints=f'one of {list(MODES)}')).value
        override = self.declare_parameter(
            'robust_gain_override', Parameter.Type.DOUBLE_ARRAY, descriptor(
                'robust gain k in place of the scheduled one: unset or [] none, [k] every '
                'joint, or one per joint (robust modes only)',
                constraints='values >= 0; 0, 1 or N values')).value
        threshold = self.declare_parameter('redesign_threshold', 0.02, descriptor(
            'relative change of a joint inertia ratio that triggers an observer/feedback '
            'redesign', low=0.0, high=0.99)).value
        periods = self.declare_parameter('watchdog_periods', 50, descriptor(
            'encoder silence (steady time, in control periods) before the zero-torque fault',
            low=1, high=1_000_000, integer=True)).value
        diag_period = self.declare_parameter('diagnostics_period', 1.0, descriptor(
            '/diagnostics publishing period [s] (steady time)', read_only=True,
            low=0.01, high=60.0)).value
        gravity_axes = self.declare_parameter(
            'gravity_axes', Parameter.Type.STRING_ARRAY, descriptor(
                'joints given the gravity feedforward g(q_d)/r and the deflection-compensated '
                'reference q_d + g(q_d)/K from the robot model (unset or [] = none)',
                read_only=True)).value or ()
        delay = self.declare_parameter('transport_delay_periods', 0, descriptor(
            'periods between a torque command and the drive applying it (0; 1 for CiA 402 CST '
            'over CAN): the controller predicts its state to then and samples the reference '
            'there', read_only=True, low=0, high=1, integer=True)).value
        enabled = self.declare_parameter('gravity_feedforward', True, descriptor(
            'apply the gravity feedforward on gravity_axes (false: none, e.g. for a plant '
            'without gravity; an empty array cannot be passed as an override)',
            read_only=True)).value
        gravity_axes = gravity_axes if enabled else ()
        plausible = ServoSettings()
        margins = {}
        for name, doc, low, high in (
                ('encoder_velocity_margin', 'an encoder sample may move at most this x the '
                 'joint max_velocity x the stamp difference (+4 counts); more trips the fault',
                 1.0, 1000.0),
                ('encoder_limit_margin', 'an encoder sample outside position_limits +- this '
                 '[rad, link side] trips the fault', 0.0, 10.0),
                ('future_stamp_tolerance', 'an encoder stamp more than this ahead of the '
                 "node's clock [s] is dropped (and never becomes the last tick)", 0.0, 3600.0)):
            margins[name] = self.declare_parameter(name, getattr(plausible, name), descriptor(
                doc, low=low, high=high)).value
        self._max_points = self.declare_parameter('max_trajectory_points', 50_000, descriptor(
            'largest trajectory accepted [points] (a MoveIt plan has a few thousand; 50 s of '
            '1 kHz dense points); larger ones are rejected before they are decoded',
            read_only=True, low=1, high=10_000_000, integer=True)).value
        self._infeasible = self.declare_parameter('infeasible', 'reject', descriptor(
            'a dynamically infeasible trajectory: reject it, or scale (slow it down until '
            'feasible)', read_only=True, constraints=f'one of {list(INFEASIBLE)}')).value
        if self._infeasible not in INFEASIBLE:
            raise ValueError(f"parameter 'infeasible' must be one of {list(INFEASIBLE)}, got "
                             f'{self._infeasible!r}')
        intake = self.declare_parameter('trajectory_intake', 'thread', descriptor(
            'who takes trajectory messages and FollowJointTrajectory goals off DDS: '
            '"process" (a child process, so an 18 MB message never holds this interpreter: '
            'docs/safety.md; config/controller.yaml) or "thread" (this node\'s executor; '
            'one-process harnesses and tests)',
            read_only=True, constraints=f'one of {list(INTAKES)}')).value
        if intake not in INTAKES:
            raise ValueError(f"parameter 'trajectory_intake' must be one of {list(INTAKES)}, "
                             f'got {intake!r}')
        gains_interval = self.declare_parameter('gains_interval', 0.01, descriptor(
            'shortest interval between two applied gains messages [s steady time]; newer '
            'ones in between are coalesced (only the newest is applied)', read_only=True,
            low=0.0, high=60.0)).value
        build_model = declare_robot_model(self)
        gravity = None
        if gravity_axes:
            from fj_control.core.gravity import GravityFeedforward
            gravity = GravityFeedforward(build_model(), self.robot.joints, tuple(gravity_axes))
        settings = ServoSettings.from_controller(
            self.robot.controller, mode=mode, robust_gain_override=tuple(override or ()),
            redesign_threshold=threshold, watchdog_periods=periods, **margins)
        self.servo = make_servo(self, settings, gravity, delay, build_model)  # issue 15

        names = self.robot.names
        self._names = NameIndex(names)
        self._limits = np.array([j.position_limits for j in self.robot.joints])
        self._torque_msg = make_joint_state(names, 0, effort=np.zeros(n))
        self._state_msg = controller_state_to_msg(names, np.zeros((n, 7)))
        # per tick only the stamp and the values change: published as patched CDR bytes
        # (fj_msgs_py/raw.py; the same bytes as the messages filled by fill_joint_state and
        # fill_labelled, without rclpy's conversion of the message at each publish)
        self._torque_raw = SerializedTemplate(self._torque_msg, ('effort',))
        self._state_raw = SerializedTemplate(self._state_msg, ('data',), stamp=None)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._clock_handle = self.get_clock().handle    # now() without an rclpy Time per tick
        self.last_rejection = ''
        self.counters = dict(trajectories_too_large=0, trajectories_scaled=0,
                             gains_rejected_early=0, gains_too_large=0)
        self._feasibility_limits = feasibility.FeasibilityLimits.from_robot(
            self.robot, period=self.servo.period, torque_margin=0.9)
        # bytes a trajectory of max_trajectory_points may take: 4 float64 fields + counts +
        # time per point, names and header
        self._max_bytes = self._max_points * (32 * n + 24) + 64 * n + 4096
        # a gains message: labels and a value per joint and field (a few hundred bytes)
        self._max_gains_bytes = 65536 + 1024 * n
        self._worker_names = NameIndex(names)    # the worker's own (NameIndex caches)
        self._worker = PreparationWorker(self._prepare_trajectory, self._prepare_gains,
                                         lambda: None, gains_interval=gains_interval)

        self._torque_pub = self.create_publisher(JointState, topics.TORQUE_COMMAND,
                                                 qos.CONTROL_STREAM)
        self._state_pub = self.create_publisher(Float64MultiArray, topics.CONTROLLER_STATE,
                                                qos.STATE)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               qos.DIAGNOSTICS)
        self.create_subscription(JointState, topics.MOTOR_ENCODERS, self._on_encoders,
                                 qos.CONTROL_STREAM)
        self.trajectory_intake = None
        self._intake_rejections: deque = deque()    # from the intake's reader thread
        if intake == 'thread':
            self.create_subscription(JointTrajectory, topics.JOINT_TRAJECTORY,
                                     self._on_trajectory, qos.TRAJECTORY, raw=True)
        else:
            self.trajectory_intake = TrajectoryIntake(
                self.resolve_topic_name(topics.JOINT_TRAJECTORY),
                f'{self.get_name()}_trajectory_intake', self._max_bytes, qos.TRAJECTORY.depth,
                on_trajectory=self._intake_trajectory,
                on_too_large=lambda size: self._intake_rejections.append(size),
                on_event=self._intake_event,
                action_name=f'{self.get_fully_qualified_name()}/follow_joint_trajectory',
                max_points=self._max_points,
                gains_topic=self.resolve_topic_name(topics.ROBUST_GAINS),
                max_gains_bytes=self._max_gains_bytes,
                on_gains=self._worker.submit_gains,        # bytes: decoded in the worker
                on_gains_too_large=lambda size: self._intake_rejections.append(('gains', size)))
            self.trajectory_intake.start()
        if self.trajectory_intake is None:
            self.create_subscription(Float64MultiArray, topics.ROBUST_GAINS, self._on_gains,
                                     qos.LATCHED_READER)
        self.create_service(Trigger, topics.RESET_SERVICE, self._on_reset)
        self._watchdog_timer = None
        self._start_watchdog_timer()
        self.create_timer(diag_period, self.publish_diagnostics, clock=self._steady)
        self.create_timer(HANDOVER_PERIOD, self._take_prepared, clock=self._steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        # --- FollowJointTrajectory (issue 14): nodes/follow_joint_trajectory.py ---
        from fj_control.nodes.follow_joint_trajectory import FollowJointTrajectoryServer
        self.follow_joint_trajectory = FollowJointTrajectoryServer(self, feasibility)
        from fj_control.nodes.jtc_state import JtcStatePublisher    # ~/controller_state
        self.jtc_state = JtcStatePublisher(self, names)
        # ------------------------------------------------------------------------------
        self.get_logger().info(
            f'controller up: {n} joints, mode {mode}, period {self.servo.period * 1e3:g} ms, '
            f'watchdog {self.servo.watchdog.timeout * 1e3:g} ms steady time, transport delay '
            f'{delay} period(s), gravity '
            f'feedforward on {list(gravity_axes) or "no joints"}')

    # --- helpers ----------------------------------------------------------------------

    def _now(self) -> float:
        """Steady time [s]: ``time.monotonic`` is the CLOCK_MONOTONIC that the node's STEADY_TIME
        clock (and so the watchdog timer) reads, without building an rclpy Time (~2 us)."""
        return time.monotonic()

    def _start_watchdog_timer(self) -> None:
        if self._watchdog_timer is not None:
            self.destroy_timer(self._watchdog_timer)
        interval = max(1e-3, 0.25 * self.servo.watchdog.timeout)
        self._watchdog_timer = self.create_timer(interval, self._check_watchdog,
                                                 clock=self._steady)

    def _publish_torque(self, stamp, torque) -> None:
        """TORQUE_COMMAND stamped ``stamp`` (int ns or a ``Time``) with ``torque`` (N,)."""
        stamp_ns = int(stamp) if isinstance(stamp, (int, np.integer)) else stamp_to_ns(stamp)
        raw = self._torque_raw
        raw.set_stamp(stamp_ns)
        raw.set('effort', torque)
        self._torque_pub.publish(raw.data())
        if self.torque_sink is not None:     # composed process (nodes/composed.py)
            self.torque_sink(stamp_ns, torque)

    # --- callbacks --------------------------------------------------------------------

    def _on_encoders(self, msg: JointState) -> None:
        reason = validate_joint_state(msg, self._names, need=('position',))
        if reason:
            self.servo.counters['dropped'] += 1
            self.get_logger().warning(f'encoder message dropped: {reason}',
                                      throttle_duration_sec=1.0)
            return
        position, _, _ = joint_state_to_arrays(msg, self._names)
        self.on_encoder_sample(stamp_to_ns(msg.header.stamp), position)

    def on_encoder_sample(self, stamp_ns: int, position) -> None:
        """One tick for the motor angles ``position`` (the node's joint order) stamped
        ``stamp_ns``: the encoder callback without its message, which the composed process's
        bridge or plant calls directly (``nodes/composed.py``)."""
        out, reason = self.servo.on_encoder(stamp_ns, position, self._now(),
                                            self._clock_handle.get_now().nanoseconds)
        if out is None:
            self.get_logger().warning(f'encoder message dropped: {reason}',
                                      throttle_duration_sec=1.0)
            return
        self._publish_torque(stamp_ns, out.torque)
        if not out.repeated:
            state = self._state_raw
            state.set('data', out.state.reshape(-1))
            self._state_pub.publish(state.data())
            self.jtc_state.on_tick(out)            # ~/controller_state (nodes/jtc_state.py)
        if self._worker.has_results:       # after the torque is out: never delays it
            self._take_prepared()
        # --- FollowJointTrajectory (issue 14): nodes/follow_joint_trajectory.py ---
        if not out.repeated:
            self.follow_joint_trajectory.on_tick(out)
        # ------------------------------------------------------------------------------

    def _on_trajectory(self, raw: bytes) -> None:
        """Serialized trajectory: size check, then to the worker (no decoding here)."""
        size = len(raw)
        if size > self._max_bytes:
            self._too_large(size)
        else:
            self._on_trajectory_bytes(raw, size)

    def _on_trajectory_bytes(self, raw, size: int) -> None:
        """A trajectory within the size limit, on the executor thread."""
        reason = self._worker.submit_trajectory(raw, size)
        if reason:
            self._rejected(f'trajectory rejected: {reason}')

    def _intake_trajectory(self, raw, size: int) -> None:
        """The intake's reader thread: to the worker; a refusal is reported by the executor
        thread (``_take_prepared``), which owns the counters and the log."""
        reason = self._worker.submit_trajectory(raw, size)
        if reason:
            self._intake_rejections.append(f'trajectory rejected: {reason}')

    def _too_large(self, size: int) -> None:
        self.counters['trajectories_too_large'] += 1
        self._rejected(f'trajectory rejected: {size} bytes, more than a trajectory of '
                       f'max_trajectory_points {self._max_points} can take '
                       f'({self._max_bytes} bytes)')

    def _intake_event(self, text: str, level: str) -> None:
        # one call site per severity: rclpy refuses a severity change at one call site
        if level == 'info':
            self.get_logger().info(text)
        elif level == 'warn':
            self.get_logger().warning(text)
        else:
            self.get_logger().error(text)

    def _rejected(self, reason: str) -> None:
        self.servo.reject()
        self.last_rejection = reason
        self.get_logger().warning(reason, throttle_duration_sec=0.2)

    def _prepare_trajectory(self, raw: bytes) -> tuple:
        """Worker thread: decode, validate, check feasibility, prepare; ``(job, reason)``."""
        parsed, reason = parse_trajectory_bytes(raw, self._worker_names, self._limits,
                                                self._max_points)
        if reason:
            return None, reason
        points = TrajectoryPoints(parsed.times, parsed.positions, parsed.velocities,
                                  parsed.accelerations)
        start = self.servo.reference.predict_start(parsed.start_time_ns)   # a snapshot
        note = ''
        # dynamic feasibility of the interpolated reference (core/feasibility.py), from the
        # start state the servo will join it to; policy: the 'infeasible' parameter
        zero = np.zeros(self.servo.n)
        state = start if start is not None else (points.positions[0], zero, zero)
        result = feasibility.check_feasibility(points, state, self._feasibility_limits,
                                               policy=self._infeasible)
        if result.points is None:
            return None, f'infeasible: {result.reason}'
        if result.scale != 1.0:
            note = f'time-scaled x{result.scale:.4g} to be feasible'
        points = result.points
        plan, reason = prepare_points(points, self.servo.n,
                                      None if start is None else start[:2])
        if reason:
            return None, reason
        return (plan, parsed.start_time_ns, note), ''

    def _prepare_gains(self, msg: Float64MultiArray) -> tuple:
        """Worker thread: validate the gains message (or its bytes, from the intake child:
        at most ``_max_gains_bytes``) and design what it needs."""
        if isinstance(msg, (bytes, bytearray)):
            try:
                msg = deserialize_message(bytes(msg), Float64MultiArray)
            except Exception as exc:  # noqa: BLE001 - malformed bytes: a rejection
                return None, f'gains message not readable: {type(exc).__name__}: {exc}'
        reason = validate_gains(msg, self._worker_names)
        if reason:
            return None, reason
        joints, fields, values = msg_to_gains(msg)
        rows = [joints.index(name) for name in self.robot.names]
        column = {field: i for i, field in enumerate(fields)}
        table = values[rows]
        update = GainUpdate(
            table[:, column['inertia_ratio']], table[:, column['robust_gain_k']],
            table[:, column['robust_gain_k_ff']] if 'robust_gain_k_ff' in column else None)
        reason = self.servo.prepare_gains(update)
        return (None, reason) if reason else (update, '')

    def _take_prepared(self) -> None:
        """Executor thread: apply what the worker finished, O(1) each."""
        while self._intake_rejections:
            item = self._intake_rejections.popleft()
            if isinstance(item, int):
                self._too_large(item)
            elif isinstance(item, tuple):           # ('gains', size) from the intake child
                self.servo.counters['rejected_gains'] += 1
                self.counters['gains_too_large'] += 1
                self.get_logger().warning(
                    f'gains rejected: {item[1]} bytes, more than a gains message of '
                    f'{self.servo.n} joints can take ({self._max_gains_bytes} bytes)',
                    throttle_duration_sec=1.0)
            else:
                self._rejected(item)
        for result in self._worker.take():
            if result.kind == TRAJECTORY:
                self._apply_trajectory(result)
            else:
                self._apply_gains(result)

    def _apply_trajectory(self, result) -> None:
        if result.reason:
            self._rejected(f'trajectory rejected: {result.reason}')
            return
        plan, start_ns, note = result.value
        reason = self.servo.submit(plan, start_ns)
        if reason:
            self.last_rejection = f'trajectory rejected: {reason}'
            self.get_logger().warning(self.last_rejection, throttle_duration_sec=0.2)
            return
        if note:
            self.counters['trajectories_scaled'] += 1
        # --- FollowJointTrajectory (issue 14): nodes/follow_joint_trajectory.py ---
        self.follow_joint_trajectory.on_topic_trajectory()     # preempts the active goal
        # ------------------------------------------------------------------------------
        self.get_logger().info(
            f'trajectory accepted: {len(plan.points.times)} points over '
            f'{plan.points.times[-1]:.3f} s, start '
            f'{"now" if start_ns == 0 else start_ns * 1e-9}{"; " + note if note else ""}',
            throttle_duration_sec=0.2)

    def _apply_gains(self, result) -> None:
        reason = result.reason
        if reason:
            self.servo.counters['rejected_gains'] += 1
        else:
            reason = self.servo.set_gains(result.value)
        if reason:
            self.get_logger().warning(f'gains rejected: {reason}', throttle_duration_sec=1.0)
            return
        self.get_logger().info(
            f'gains from the gain server: ratios '
            f'{np.round(result.value.inertia_ratio, 4).tolist()} '
            f'(k source {self.servo.gain_source})', throttle_duration_sec=1.0)

    def _on_gains(self, msg: Float64MultiArray) -> None:
        self._worker.submit_gains(msg)

    @property
    def preparation_idle(self) -> bool:
        """No message waiting in or coming out of the worker (tests wait for this)."""
        return self._worker.idle

    def safe_stop(self) -> None:
        """Zero torque a few times (waiting for each to be acknowledged, up to 0.1 s), then
        stop the worker. Called by ``run_node`` on every exit; safe to call twice."""
        try:
            zero = np.zeros(self.servo.n)
            for _ in range(ZERO_TORQUE_REPEATS):
                self._publish_torque(self.get_clock().now().to_msg(), zero)
                self._torque_pub.wait_for_all_acked(Duration(seconds=0.1))
        finally:
            self._stop_message_work()

    def _stop_message_work(self) -> None:
        if self.trajectory_intake is not None:
            self.trajectory_intake.stop()
        self._worker.stop()
        self.follow_joint_trajectory.stop()       # FollowJointTrajectory (issue 14)

    def destroy_node(self):
        self._stop_message_work()
        self.follow_joint_trajectory.destroy()    # FollowJointTrajectory (issue 14)
        return super().destroy_node()

    @staticmethod
    def _changes(params: list[Parameter]) -> dict:
        changes = {}
        for p in params:
            if p.name in _SETTINGS:
                value = p.value
                if p.name == 'robust_gain_override':
                    value = tuple(value or ())
                changes[_SETTINGS[p.name]] = value
        return changes

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate the whole set (all or nothing); applied in ``_after_set_parameters``."""
        changes = self._changes(params)
        reason = self.servo.check_settings(**changes) if changes else ''
        if reason:
            self.get_logger().warning(f'parameter change rejected: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: list[Parameter]) -> None:
        changes = self._changes(params)
        if not changes:
            return
        reason = self.servo.update_settings(**changes)   # validated just before
        if reason:
            self.get_logger().error(f'parameter change failed after validation: {reason}')
            return
        if 'watchdog_periods' in changes:
            self._start_watchdog_timer()
        self.get_logger().info(f'parameters applied: {changes}')

    def _check_watchdog(self) -> None:
        if self.servo.check_watchdog(self._now()):
            self.get_logger().error(f'watchdog: {self.servo.watchdog.reason}; zero torque until '
                                    f'~/reset')
            self._publish_torque(self.get_clock().now().to_msg(), np.zeros(self.servo.n))
            self.publish_diagnostics()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        ok, message = self.servo.reset(self._now())
        response.success, response.message = ok, message
        if ok:
            self.get_logger().info(f'reset: {message}')
        else:
            self.get_logger().warning(f'reset refused: {message}')
        self.publish_diagnostics()
        return response

    def publish_diagnostics(self) -> None:
        """Publish the servo's status on /diagnostics (also from the 1 s timer)."""
        s = self.servo
        state = s.watchdog.state
        if state == Watchdog.FAULT:
            level, message = DiagnosticStatus.ERROR, s.watchdog.reason
        elif state == Watchdog.WAITING:
            level, message = DiagnosticStatus.WARN, 'waiting for encoder messages'
        else:
            level, message = DiagnosticStatus.OK, 'running'
        intake = self.trajectory_intake
        intake_values = {'trajectory_intake': 'thread'}
        if intake is not None:
            up = intake.alive and intake.ready.is_set()
            intake_values = {'trajectory_intake': f'process {intake.pid}' if up else 'down',
                             **intake.counters}
            if not up and level == DiagnosticStatus.OK:
                level, message = DiagnosticStatus.WARN, ('trajectory intake process down: no '
                                                         'trajectories are received')
        trajectory = 'active' if s.reference.active else 'pending' if s.reference.pending \
            else 'holding'
        values = {'state': state, 'mode': s.settings.mode, 'gain_source': s.gain_source,
                  'trajectory': trajectory, 'watchdog_trips': s.watchdog.trips,
                  'last_rejection': self.last_rejection, **s.counters,
                  'trajectories_overwritten': s.reference.replaced,
                  'splines_rebased': s.reference.rebased, **self.counters,
                  **self._worker.counters, **intake_values,
                  **{f'action_{k}': v for k, v in self.follow_joint_trajectory.counters.items()}}
        status = make_diagnostic(DIAGNOSTIC_NAME, level, message, values,
                                 hardware_id=self.get_fully_qualified_name())
        self._diag_pub.publish(make_diagnostic_array(self.get_clock().now().to_msg(), [status]))


def main(args=None):
    from fj_control.nodes.realtime_params import start_realtime
    run_node(ControllerNode, args, events=True, on_ready=start_realtime)


if __name__ == '__main__':
    main()
