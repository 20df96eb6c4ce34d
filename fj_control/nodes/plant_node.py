"""Plant simulator node: a simulated robot behind the controller's topics.

Two plant models (``plant_model``, read-only):

* ``decoupled``: ``fj_plant_sim.JointPlant``, N independent elastic joints. The true joints
  are the nominal ones (robot parameters) at a load inertia, with an error on inertia and
  stiffness, per joint::

      true = nominal.at_inertia(inertia_ratio).scaled(1 + inertia_error, 1 + stiffness_error)

  (``inertia_ratio`` stands for the pose). The three are live parameters (arrays: [] =
  default, one value = every joint, or one per joint).
* ``coupled``: ``fj_plant_sim.CoupledRobotPlant``, the six axes on the rigid-body model of
  ``urdf_file`` with ``payload_mass``: ``M(q)``, Coriolis and (``gravity``) ``g(q)``. The
  joints must be the URDF's ``axis1..axis6`` in order. The inertia is the model's, so
  ``inertia_ratio`` and ``inertia_error`` must stay at their defaults (1, 0); the true
  stiffness is ``K (1 + stiffness_error)``, live. With ``preload`` the robot starts in
  static equilibrium at ``initial_position`` (spring twisted by ``g(q)/K``, held by a motor
  torque ``g(q)/r``); without, the spring is unloaded and the arm sags from rest.

Two modes (``sim_mode``, read-only):

* ``lockstep``: tick k is ``/clock`` t_k, then MOTOR_ENCODERS and LINK_STATE_TRUE stamped
  t_k = k T. When the TORQUE_COMMAND stamped t_k arrives, the plant advances one period
  with it and publishes tick k + 1. A torque with another stamp is ignored (counted).
  Nothing depends on the machine's speed: the sequence of states is deterministic. The
  first tick goes out when a subscriber to the encoders is matched (``autostart``) or on
  :meth:`PlantNode.start`; if no answer comes for ``resend_timeout`` s of steady time the
  tick's messages are sent again (the controller answers a repeated stamp with the same
  torque without stepping, so a resend never changes the result).
* ``realtime``: a timer at the period on the node's clock; each tick advances with the
  latest torque (zero-order hold) and publishes the new encoders stamped now. A torque
  for tick k that has not arrived before tick k + 1 counts as late. When no torque has
  arrived for ``command_timeout_periods`` ticks the plant applies zero torque (as a drive
  whose command stream stopped; counted, WARN on /diagnostics) until commands return.
"""
from __future__ import annotations

import time
from typing import Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from fj_control.core.params import JointParams
from fj_control.core.robot_model import JOINTS as URDF_JOINTS
from fj_control.core.servo import NS_PER_S, per_joint, validate_per_joint
from fj_control.nodes import declare_robot, declare_robot_model, descriptor, run_node
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import (NameIndex, joint_state_to_arrays, make_clock,
                                make_diagnostic, make_diagnostic_array, make_joint_state,
                                stamp_to_ns)
from fj_msgs_py.raw import SerializedTemplate
from fj_msgs_py.validate import validate_joint_state
from fj_plant_sim.coupled_plant import CoupledRobotPlant
from fj_plant_sim.joint_plant import JointPlant

SIM_MODES = ('lockstep', 'realtime')
PLANT_MODELS = ('decoupled', 'coupled')
#: True parameters the coupled model takes from the rigid-body model instead (at default).
MODEL_INERTIA_PARAMS = ('inertia_ratio', 'inertia_error')
DIAGNOSTIC_NAME = 'fj_control: plant'
_TRUE_PARAMS = {'inertia_ratio': (1.0, 0.0, False), 'inertia_error': (0.0, -1.0, False),
                'stiffness_error': (0.0, -1.0, False)}   # default, lower bound (exclusive)


def true_joints(nominal: Sequence[JointParams], inertia_ratio, inertia_error,
                stiffness_error) -> list[JointParams]:
    """The simulated joints: nominal at the pose's inertia, with the error corner applied."""
    return [j.at_inertia(float(r)).scaled(1.0 + float(ie), 1.0 + float(ke))
            for j, r, ie, ke in zip(nominal, inertia_ratio, inertia_error, stiffness_error)]


class PlantNode(Node):
    """Simulated elastic joints (decoupled or the coupled robot), lockstep or real time."""

    NODE_NAME = 'plant'
    #: ``callable(stamp_ns, position)`` given every encoder sample published (composed)
    encoder_sink = None

    def __init__(self, **kwargs):
        super().__init__('plant', **kwargs)
        self.robot = declare_robot(self)
        n = len(self.robot.joints)
        self.sim_mode = self.declare_parameter('sim_mode', 'lockstep', descriptor(
            'lockstep (publishes /clock, steps on each torque) or realtime (timer, ZOH)',
            read_only=True, constraints=f'one of {list(SIM_MODES)}')).value
        if self.sim_mode not in SIM_MODES:
            raise ValueError(f'sim_mode must be one of {SIM_MODES}, got {self.sim_mode!r}')
        self.plant_model = self.declare_parameter('plant_model', 'decoupled', descriptor(
            'decoupled (independent joints at inertia_ratio) or coupled (the six-axis robot '
            'on the URDF model)', read_only=True, constraints=f'one of {list(PLANT_MODELS)}')
        ).value
        if self.plant_model not in PLANT_MODELS:
            raise ValueError(f'plant_model must be one of {PLANT_MODELS}, '
                             f'got {self.plant_model!r}')
        if self.plant_model == 'coupled' and tuple(self.robot.names) != URDF_JOINTS:
            raise ValueError(f"plant_model 'coupled' needs the URDF's joints {list(URDF_JOINTS)}"
                             f' in that order, got {list(self.robot.names)}')
        self._true = {}
        for name, (default, _, _) in _TRUE_PARAMS.items():
            value = self.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, descriptor(
                f'true {name.replace("_", " ")} per joint ([] = {default:g}, [x] = every joint)'
            )).value or ()
            reason = self._validate_true(name, value)
            if reason:
                raise ValueError(reason)
            self._true[name] = per_joint(value, n, default, name)
        substeps = self.declare_parameter('substeps', 4, descriptor(
            'fine steps per period (exact transition / coupled: RK4; friction implicit in each)',
            read_only=True, low=1, high=1000, integer=True)).value
        quantise = self.declare_parameter('quantise', True, descriptor(
            'floor the encoder angle to the encoder count', read_only=True)).value
        initial = self.declare_parameter('initial_position', Parameter.Type.DOUBLE_ARRAY,
                                         descriptor('initial link angles [rad] ([] = 0)',
                                                    read_only=True)).value or ()
        self.autostart = self.declare_parameter('autostart', True, descriptor(
            'lockstep: send the first tick once the encoders have a subscriber',
            read_only=True)).value
        self.resend_timeout = self.declare_parameter('resend_timeout', 1.0, descriptor(
            'lockstep: resend the current tick after this long without its torque [s steady '
            'time]; 0 = never', read_only=True, low=0.0, high=3600.0)).value
        self.command_timeout_periods = self.declare_parameter(
            'command_timeout_periods', 10, descriptor(
                'realtime: apply zero torque after this many ticks without a torque command '
                '(0 = hold the last one for ever)', read_only=True, low=0, high=1_000_000,
                integer=True)).value
        diag_period = self.declare_parameter('diagnostics_period', 1.0, descriptor(
            '/diagnostics publishing period [s] (steady time)', read_only=True,
            low=0.01, high=60.0)).value
        build_model = declare_robot_model(self)    # urdf_file, payload_mass (coupled only)
        gravity = self.declare_parameter('gravity', True, descriptor(
            'coupled: gravity acts on the links', read_only=True)).value
        preload = self.declare_parameter('preload', True, descriptor(
            'coupled: start in static equilibrium (spring twisted by g(q)/K); false = spring '
            'unloaded', read_only=True)).value

        reason = validate_per_joint(initial, n, 'initial_position')
        if reason:
            raise ValueError(reason)
        period = self.robot.controller.period
        self.period_ns = round(period * NS_PER_S)
        start = per_joint(initial, n, 0.0, 'initial_position')
        if self.plant_model == 'coupled':
            self.plant = CoupledRobotPlant(self._joints(), build_model(), period, substeps,
                                           quantise, gravity=gravity)
            self.plant.reset(start, preload=preload)
        else:
            self.plant = JointPlant(self._joints(), period, substeps=substeps,
                                    quantise=quantise)
            self.plant.reset(start)
        names = self.robot.names
        self._names = NameIndex(names)
        self._encoder_msg = make_joint_state(names, 0, position=np.zeros(n),
                                             velocity=np.zeros(n))
        self._link_msg = make_joint_state(names, 0, position=np.zeros(n), velocity=np.zeros(n))
        # per tick only the stamp and the values change: published as patched CDR bytes
        # (fj_msgs_py/raw.py: the bytes of the messages fill_joint_state would give)
        self._encoder_raw = SerializedTemplate(self._encoder_msg, ('position', 'velocity'))
        self._link_raw = SerializedTemplate(self._link_msg, ('position', 'velocity'))
        self._clock_raw = SerializedTemplate(make_clock(0), stamp='clock')
        self.tick = 0
        self.tick_ns = 0
        self.started = False
        self._torque = np.zeros(n)
        self._torque_stamp: int | None = None
        self._torque_tick = 0                    # realtime: the tick the last torque came in
        self.timed_out = False
        self._last_publish = 0.0
        self.counters = dict(ticks=0, late_torques=0, stale_torques=0, rejected_torques=0,
                             resends=0, command_timeouts=0)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

        self._encoder_pub = self.create_publisher(JointState, topics.MOTOR_ENCODERS,
                                                  qos.CONTROL_STREAM)
        self._link_pub = self.create_publisher(JointState, topics.LINK_STATE_TRUE, qos.STATE)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               qos.DIAGNOSTICS)
        self.create_subscription(JointState, topics.TORQUE_COMMAND, self._on_torque,
                                 qos.CONTROL_STREAM)
        if self.sim_mode == 'lockstep':
            self._clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, qos.CLOCK_PUBLISHER)
            self.create_timer(0.01, self._lockstep_supervise, clock=self._steady)
        else:
            self.create_timer(period, self._realtime_tick)
        self.create_timer(diag_period, self.publish_diagnostics, clock=self._steady)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.get_logger().info(f'plant up: {n} joints, {self.plant_model}, {self.sim_mode}, '
                               f'period {period * 1e3:g} ms')

    # --- true parameters --------------------------------------------------------------

    def _joints(self) -> list[JointParams]:
        return true_joints(self.robot.joints, self._true['inertia_ratio'],
                           self._true['inertia_error'], self._true['stiffness_error'])

    def _validate_true(self, name: str, value) -> str:
        default, low, _ = _TRUE_PARAMS[name]
        n = len(self.robot.joints)
        reason = validate_per_joint(value, n, name, low=low, low_inclusive=False)
        if not reason and self.plant_model == 'coupled' and name in MODEL_INERTIA_PARAMS \
                and np.any(per_joint(value, n, default, name) != default):
            reason = (f"{name}: must be {default:g} with plant_model 'coupled' (the inertia "
                      f'comes from the robot model), got {list(value)}')
        return reason

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        new = dict(self._true)
        changed = False
        for p in params:
            if p.name in _TRUE_PARAMS:
                value = p.value or ()
                reason = self._validate_true(p.name, value)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
                new[p.name] = per_joint(value, len(self.robot.joints), _TRUE_PARAMS[p.name][0],
                                        p.name)
                changed = True
        if changed:   # all validated: apply together
            joints = true_joints(self.robot.joints, new['inertia_ratio'], new['inertia_error'],
                                 new['stiffness_error'])
            self.plant.set_joints(joints)
            self._true = new
            self.get_logger().info('true plant parameters changed')
        return SetParametersResult(successful=True)

    # --- ticks ------------------------------------------------------------------------

    def _publish_tick(self) -> None:
        stamp = self.tick_ns
        p = self.plant
        if self.sim_mode == 'lockstep':
            self._clock_raw.set_stamp(stamp)
            self._clock_pub.publish(self._clock_raw.data())
        # the encoders first: the controller's tick starts while the link state goes out
        angle = p.measured_motor_angle
        raw = self._encoder_raw
        raw.set_stamp(stamp)
        raw.set('position', angle)
        raw.set('velocity', p.motor_velocity)
        self._encoder_pub.publish(raw.data())
        if self.encoder_sink is not None:    # composed process (nodes/composed.py)
            self.encoder_sink(stamp, angle)
        raw = self._link_raw
        raw.set_stamp(stamp)
        raw.set('position', p.link_angle)
        raw.set('velocity', p.link_velocity)
        self._link_pub.publish(raw.data())
        self._last_publish = time.monotonic()   # = steady_seconds(self._steady), cheaper

    @property
    def encoders_subscribed(self) -> bool:
        """Whether a subscriber (the controller) is matched to the encoder topic."""
        return self._encoder_pub.get_subscription_count() > 0

    def start(self) -> None:
        """Lockstep: send tick 0 (idempotent). Called by the supervisor with ``autostart``."""
        if not self.started:
            self.started = True
            self.counters['ticks'] = 1
            self._publish_tick()

    def _lockstep_supervise(self) -> None:
        if not self.started:
            if self.autostart and self.encoders_subscribed:
                self.start()
            return
        if self.resend_timeout > 0 and \
                time.monotonic() - self._last_publish > self.resend_timeout:
            self.counters['resends'] += 1
            self._publish_tick()

    def _realtime_tick(self) -> None:
        if self.started:
            if self._torque_stamp != self.tick_ns:
                self.counters['late_torques'] += 1
            silent = self.tick - self._torque_tick
            timeout = self.command_timeout_periods
            if timeout and silent >= timeout and not self.timed_out:
                self.timed_out = True
                self.counters['command_timeouts'] += 1
                self.get_logger().error(f'no torque command for {silent} periods: zero torque')
            self.plant.step(np.zeros_like(self._torque) if self.timed_out else self._torque)
            self.tick += 1
        self.started = True
        self.tick_ns = self.get_clock().now().nanoseconds
        self.counters['ticks'] += 1
        self._publish_tick()

    def _on_torque(self, msg: JointState) -> None:
        reason = validate_joint_state(msg, self._names, need=('effort',))
        if reason:
            self.counters['rejected_torques'] += 1
            self.get_logger().warning(f'torque rejected: {reason}', throttle_duration_sec=1.0)
            return
        _, _, effort = joint_state_to_arrays(msg, self._names)
        self.apply_torque(stamp_to_ns(msg.header.stamp), effort)

    def apply_torque(self, stamp: int, effort: np.ndarray) -> None:
        """A torque (the node's joint order) stamped ``stamp`` [ns]: the torque callback
        without its message, which the composed process's controller calls directly
        (``nodes/composed.py``)."""
        if self.sim_mode == 'realtime':
            self._torque, self._torque_stamp = effort, stamp
            self._torque_tick, self.timed_out = self.tick, False
            return
        if not self.started or stamp != self.tick_ns:
            self.counters['stale_torques'] += 1
            return
        self.plant.step(effort)
        self.tick += 1
        self.tick_ns = self.tick * self.period_ns
        self.counters['ticks'] += 1
        self._publish_tick()

    def publish_diagnostics(self) -> None:
        """Tick and late-torque counts on /diagnostics."""
        late = self.counters['late_torques']
        level = DiagnosticStatus.WARN if late or self.timed_out else DiagnosticStatus.OK
        timeout = ', commands timed out: zero torque' if self.timed_out else ''
        status = make_diagnostic(DIAGNOSTIC_NAME, level,
                                 f'{self.sim_mode}, tick {self.tick}, {late} late torques'
                                 f'{timeout}',
                                 {'sim_mode': self.sim_mode, 'plant_model': self.plant_model,
                                  'time': self.tick_ns * 1e-9,
                                  **self.counters},
                                 hardware_id=self.get_fully_qualified_name())
        self._diag_pub.publish(make_diagnostic_array(self.get_clock().now().to_msg(), [status]))


def main(args=None):
    from fj_control.nodes.realtime_params import start_realtime
    run_node(PlantNode, args, events=True, on_ready=start_realtime)


if __name__ == '__main__':
    main()
