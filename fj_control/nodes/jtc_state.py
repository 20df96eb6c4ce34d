"""``~/controller_state``: control_msgs/msg/JointTrajectoryControllerState of the controller.

The state joint_trajectory_controller publishes, so JTC tools (rqt_joint_trajectory_controller,
PlotJuggler layouts, MoveIt's execution monitors) read this controller the same way. Filled
from the tick's state table (fj_msgs_py.convert.CONTROLLER_STATE_FIELDS), link side:

* ``header.stamp`` = the tick's time (the encoder stamp the torque answers);
* ``joint_names`` = the controller's joints, in the table's order;
* ``reference`` = (reference, reference_velocity) [rad, rad/s];
* ``feedback`` = the observer's (link_angle_estimate, link_velocity_estimate): the link
  side is not measured on a flexible joint, the estimate is what the controller feeds back;
* ``error`` = reference - feedback, element by element (so it equals the difference of
  the two fields bit for bit);
* ``output.effort`` = the motor torque published on /fj/torque_command for that tick [N m];
* ``speed_scaling_factor`` = 1 (no speed scaling).

Published every ``controller_state_decimation``-th tick (default 1: every tick), counting
the ticks that produced a new torque (a repeated lockstep stamp is not a new tick), from
the first. The labelled /fj/controller_state keeps the full table (modified reference, s).
"""
from __future__ import annotations

import numpy as np
from trajectory_msgs.msg import JointTrajectoryPoint

from control_msgs.msg import JointTrajectoryControllerState
from fj_control.nodes import descriptor
from fj_msgs_py import qos
from fj_msgs_py.raw import SerializedTemplate

#: Name of the topic (private: /controller/controller_state).
TOPIC = '~/controller_state'
NS_PER_S = 1_000_000_000
#: The arrays of the message a tick writes (``SerializedTemplate`` paths).
ARRAYS = ('reference.positions', 'reference.velocities', 'feedback.positions',
          'feedback.velocities', 'error.positions', 'error.velocities', 'output.effort')


def fill_state(msg: JointTrajectoryControllerState, stamp_ns: int, state: np.ndarray,
               torque: np.ndarray) -> JointTrajectoryControllerState:
    """Fill ``msg`` in place from one tick: ``state`` (N, 7) table, ``torque`` (N,)."""
    reference, reference_velocity = state[:, 0], state[:, 1]
    estimate, estimate_velocity = state[:, 3], state[:, 4]
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), NS_PER_S)
    msg.reference.positions = reference.tolist()
    msg.reference.velocities = reference_velocity.tolist()
    msg.feedback.positions = estimate.tolist()
    msg.feedback.velocities = estimate_velocity.tolist()
    msg.error.positions = (reference - estimate).tolist()
    msg.error.velocities = (reference_velocity - estimate_velocity).tolist()
    msg.output.effort = np.asarray(torque, dtype=float).tolist()
    return msg


def fill_raw(raw: SerializedTemplate, stamp_ns: int, state: np.ndarray,
             torque: np.ndarray) -> bytes:
    """As :func:`fill_state`, into ``raw`` (a template of ``ARRAYS``): the serialized message."""
    views = raw.views
    raw.set_stamp(stamp_ns)
    views['reference.positions'][:] = state[:, 0]
    views['reference.velocities'][:] = state[:, 1]
    views['feedback.positions'][:] = state[:, 3]
    views['feedback.velocities'][:] = state[:, 4]
    np.subtract(state[:, 0], state[:, 3], out=views['error.positions'])
    np.subtract(state[:, 1], state[:, 4], out=views['error.velocities'])
    raw.set('output.effort', torque)
    return raw.data()


class JtcStatePublisher:
    """Declares ``controller_state_decimation`` on ``node`` and publishes ``TOPIC``."""

    def __init__(self, node, joint_names) -> None:
        self.decimation = node.declare_parameter('controller_state_decimation', 1, descriptor(
            f'publish {TOPIC} (control_msgs/JointTrajectoryControllerState) every this many '
            'ticks (1 = every tick)', read_only=True, low=1, high=1_000_000,
            integer=True)).value
        self._publisher = node.create_publisher(JointTrajectoryControllerState, TOPIC,
                                                qos.STATE)
        self._msg = JointTrajectoryControllerState(
            joint_names=list(joint_names), reference=JointTrajectoryPoint(),
            feedback=JointTrajectoryPoint(), error=JointTrajectoryPoint(),
            output=JointTrajectoryPoint())
        if hasattr(self._msg, 'speed_scaling_factor'):     # control_msgs >= 5.3
            self._msg.speed_scaling_factor = 1.0
        n = len(self._msg.joint_names)
        fill_state(self._msg, 0, np.zeros((n, 7)), np.zeros(n))   # the layout of every tick
        # published as patched CDR bytes (fj_msgs_py/raw.py): the bytes fill_state's message
        # serializes to, without converting the nested points at each publish (25 us)
        self._raw = SerializedTemplate(self._msg, ARRAYS)
        self._ticks = 0
        self.published = 0

    def on_tick(self, out) -> None:
        """After a new tick's torque is out (``out``: the servo's TickOutput)."""
        due = self._ticks % self.decimation == 0
        self._ticks += 1
        if due:
            self._publisher.publish(fill_raw(self._raw, out.stamp_ns, out.state, out.torque))
            self.published += 1
