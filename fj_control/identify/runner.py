"""The identification run through the torque/encoder topics (thin rclpy layer over ``Run``).

:class:`IdentifierNode` takes the controller's place: it answers every MOTOR_ENCODERS
message with a TORQUE_COMMAND stamped like it (so a lockstep plant steps on it, and a
real-time plant or the CAN bridge applies it at once), the torques from
:meth:`experiment.Run.step`. An encoder message that fails validation or names other
joints aborts the excitation (encoder loss); so does a gap of more than ``gap_periods``
periods between encoder stamps (real time), or no encoder for ``watchdog_s`` of steady
time. After an abort it keeps holding while encoders come. :func:`run_sim` runs it against
the plant node (lockstep, the true robot's parameters) in one process.
"""
from __future__ import annotations

import os

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import time  # noqa: E402
from typing import Sequence  # noqa: E402

import numpy as np  # noqa: E402
from rclpy.clock import Clock, ClockType  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from fj_control.core.params import RobotConfig  # noqa: E402
from fj_control.progress import progress  # noqa: E402
from fj_msgs_py import qos, topics  # noqa: E402
from fj_msgs_py.convert import (NameIndex, fill_joint_state, joint_state_to_arrays,  # noqa: E402
                                make_joint_state, stamp_to_ns)
from fj_msgs_py.validate import validate_joint_state  # noqa: E402

from .experiment import RefusedError, Run, Settings  # noqa: E402

NS_PER_S = 1_000_000_000
#: Steady-time watchdog of a lockstep run [s]: the simulation may stall on a loaded
#: machine without anything being wrong (real time keeps ``IdentifierNode``'s 2 s).
LOCKSTEP_WATCHDOG_S = 60.0


class IdentifierNode(Node):
    """Holds every axis, excites one; records the run (``self.run``)."""

    def __init__(self, robot: RobotConfig, settings: Settings, offset=None,
                 watchdog_s: float = 2.0, gap_periods: int = 5, armed: bool = True,
                 **kwargs):
        super().__init__('identifier', **kwargs)
        self.robot = robot
        self.period = robot.controller.period
        self.run = Run(robot.joints, settings, offset=offset)
        self.prediction = self.run.prepare(self.period)   # may raise RefusedError
        self.watchdog_s = watchdog_s
        self.gap_ns = gap_periods * round(self.period * NS_PER_S)
        self._names = NameIndex(robot.names)
        self._torque_msg = make_joint_state(robot.names, 0, effort=np.zeros(len(robot.names)))
        self._last_stamp: int | None = None
        self._last_torque = np.zeros(len(robot.names))
        self._last_seen = time.monotonic()
        self.counters = dict(encoders=0, rejected=0, repeated=0, unarmed=0)
        #: encoders before arming are not answered (run_ros: the check for another
        #: controller comes first; a lockstep plant resends, a real-time one times out)
        self.armed = armed
        self._pub = self.create_publisher(JointState, topics.TORQUE_COMMAND, qos.CONTROL_STREAM)
        self.create_subscription(JointState, topics.MOTOR_ENCODERS, self._on_encoders,
                                 qos.CONTROL_STREAM)
        self.create_timer(0.05, self._watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def other_torque_publishers(self) -> int:
        """Publishers on the torque topic other than this node (a controller still running)."""
        return self.count_publishers(topics.TORQUE_COMMAND) - 1

    def _watchdog(self) -> None:
        if self._last_stamp is not None and not self.run.done and \
                time.monotonic() - self._last_seen > self.watchdog_s:
            self.run.abort(f'watchdog: no encoder message for {self.watchdog_s:g} s')

    def _on_encoders(self, msg: JointState) -> None:
        self._last_seen = time.monotonic()
        self.counters['encoders'] += 1
        if not self.armed:
            self.counters['unarmed'] += 1
            return
        stamp = stamp_to_ns(msg.header.stamp)
        if stamp == self._last_stamp:     # a lockstep resend: the same answer, no step
            self.counters['repeated'] += 1
            self._publish(stamp, self._last_torque)
            return
        reason = validate_joint_state(msg, self._names, need=('position',))
        if reason:
            self.counters['rejected'] += 1
            self.run.abort(f'encoder lost: {reason}')
            return
        if self._last_stamp is not None and stamp - self._last_stamp > self.gap_ns:
            self.run.abort(f'encoder lost: {(stamp - self._last_stamp) * 1e-6:.3g} ms '
                           f'between encoder messages')
        angles = joint_state_to_arrays(msg, self._names)[0]
        torque = self.run.step(angles)
        self._last_stamp, self._last_torque = stamp, torque
        self._publish(stamp, torque)

    def _publish(self, stamp: int, torque: np.ndarray) -> None:
        self._pub.publish(fill_joint_state(self._torque_msg, stamp, effort=torque))


def spin_until(executor, done, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            raise RuntimeError(f'timed out after {timeout:g} s waiting for {what}')
        executor.spin_once(timeout_sec=0.05)


def add_recorder(record, context, sim_time: bool):
    """A ``fj_control.recording.RecorderNode`` writing ``record`` (``/fj/*``,
    ``/diagnostics``, ``/clock``), stamped in sim time where the run is lockstep; None
    without ``record``."""
    if record is None:
        return None
    from rclpy.parameter import Parameter

    from fj_control.recording import RecorderNode
    return RecorderNode(file=record, context=context, start_parameter_services=False,
                        parameter_overrides=[Parameter('use_sim_time', value=sim_time)])


#: Topics whose recorder subscription must have matched before a recorded run starts.
RECORDED_FROM_THE_START = (topics.MOTOR_ENCODERS, topics.TORQUE_COMMAND)


def recorder_ready(recorder, wanted=RECORDED_FROM_THE_START) -> bool:
    """No recorder, or each of its ``wanted`` subscriptions matched to a publisher."""
    return recorder is None or all(recorder.recorded[t].get_publisher_count() > 0
                                   for t in wanted)


def drain_recorder(executor, recorder, ident, timeout: float = 10.0) -> None:
    """Spin until ``recorder`` holds every torque ``ident`` has published (at most
    ``timeout`` s): the last answers are still in flight when the run is done."""
    if recorder is None:
        return
    sent = ident.counters['encoders'] - ident.counters['rejected']
    deadline = time.monotonic() + timeout
    while recorder.recording.counts.get(topics.TORQUE_COMMAND, 0) < sent and \
            time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def spin_run(executor, run, timeout: float, what: str):
    """Spin until ``run`` is done, with a progress bar over its ticks (on a terminal only)."""
    with progress(total=run.length, desc=f'identify {run.joint.name}', unit='tick') as bar:
        def done() -> bool:
            bar.update(run.tick - bar.n)
            return run.done
        spin_until(executor, done, timeout, what)
    return run


def run_sim(true_robot: RobotConfig, config: RobotConfig, settings: Settings,
            plant_model: str = 'decoupled', pose: Sequence[float] | None = None,
            offset=None, timeout: float = 600.0, record=None) -> Run:
    """The run against the plant node (lockstep) with ``true_robot``'s parameters;
    ``record``: an MCAP file (or rosbag2 folder) of the run (``add_recorder``)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.parameter import Parameter

    from fj_control.nodes import robot_overrides
    from fj_control.nodes.plant_node import PlantNode
    context = rclpy.Context()
    rclpy.init(context=context)
    nodes = []
    executor = EventsExecutor(context=context)
    try:
        plant_params = robot_overrides(true_robot) + [
            Parameter('sim_mode', value='lockstep'), Parameter('autostart', value=False),
            Parameter('plant_model', value=plant_model)]
        if pose is not None:
            plant_params.append(Parameter('initial_position', value=[float(q) for q in pose]))
        plant = PlantNode(parameter_overrides=plant_params, context=context,
                          start_parameter_services=False)
        nodes.append(plant)
        ident = IdentifierNode(config, settings, offset=offset, context=context,
                               watchdog_s=LOCKSTEP_WATCHDOG_S, start_parameter_services=False)
        nodes.append(ident)
        recorder = add_recorder(record, context, sim_time=True)
        if recorder is not None:
            nodes.append(recorder)
        for node in nodes:
            executor.add_node(node)
        spin_until(executor, lambda: plant.encoders_subscribed and recorder_ready(recorder),
                   30.0, 'the identifier (and the recorder) to subscribe')
        plant.start()
        spin_run(executor, ident.run, timeout, 'the identification run')
        drain_recorder(executor, recorder, ident)
        return ident.run
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def run_ros(config: RobotConfig, settings: Settings, offset=None,
            timeout: float = 600.0, watchdog_s: float = 2.0, discovery_s: float = 2.0,
            wait_s: float = 30.0, record=None) -> Run:
    """The run against nodes already up (plant node in lockstep or real time, CAN bridge,
    drives): discovery for ``discovery_s``, refuse if another node publishes torques,
    then answer the encoders (waiting up to ``wait_s`` for the first); ``record`` as in
    ``run_sim`` (system time stamps)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = EventsExecutor(context=context)
    ident = recorder = None
    try:
        ident = IdentifierNode(config, settings, offset=offset, context=context,
                               watchdog_s=watchdog_s, armed=False)
        executor.add_node(ident)
        recorder = add_recorder(record, context, sim_time=False)
        if recorder is not None:
            executor.add_node(recorder)
        deadline = time.monotonic() + discovery_s
        while time.monotonic() < deadline:   # discovery
            executor.spin_once(timeout_sec=0.05)
        if ident.other_torque_publishers > 0:
            raise RefusedError(f'{ident.other_torque_publishers} other publisher(s) on '
                               f'{topics.TORQUE_COMMAND}: stop the controller first')
        ident.armed = True
        spin_until(executor, lambda: ident.run.tick > 0, wait_s,
                   f'encoder messages on {topics.MOTOR_ENCODERS} (is the plant or bridge up?)')
        spin_run(executor, ident.run, timeout, 'the identification run')
        drain_recorder(executor, recorder, ident)
        return ident.run
    finally:
        executor.shutdown()
        for node in (ident, recorder):
            if node is not None:
                node.destroy_node()
        rclpy.try_shutdown(context=context)
