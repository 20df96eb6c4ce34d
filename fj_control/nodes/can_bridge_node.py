"""CAN bridge node: TORQUE_COMMAND -> CiA 402 drives (CST) -> MOTOR_ENCODERS, over python-can.

A thin adapter over :class:`fj_control.can.bridge_core.BridgeCore`, one core per bus: a
joint names its bus with ``<joint>.channel`` (default: the node's ``channel``), so one
node drives a six-axis arm split over two buses and still publishes ONE encoder message
per period with every joint (the controller takes exactly that). Parameters:
``config/can_bridge.yaml`` (its ``can_bridge`` section is the default).

Cycles (``sync_mode``, read-only):

* ``timer`` (real drives): a timer at ``period`` on a steady clock (the node's clock when
  ``use_sim_time``) runs one cycle per tick: the RPDOs and one SYNC on every bus, then
  the TPDOs; MOTOR_ENCODERS is stamped with the node's clock at the cycle. The latest
  torque command is sent (zero-order hold); the core's watchdog zeroes a command older
  than ``command_timeout_periods`` and quick-stops at twice that.
* ``lockstep`` (simulated drives on a python-can ``virtual`` bus polled through
  ``SimulatedDriveBus.lockstep``): like the lockstep plant node. Tick k is ``/clock``
  t_k = k T and MOTOR_ENCODERS stamped t_k; the TORQUE_COMMAND stamped t_k runs the next
  cycle (bridge time advances by T) and publishes tick k + 1; other stamps are ignored
  and counted. After ``resend_timeout`` s of steady time without an answer the tick is
  sent again. The drives apply a torque at the SYNC after the one whose position it
  answers, as real CST drives do: one period of transport delay that the plant node does
  not have.

Bring-up (drive protection and settings by SDO, NMT start, walk to SWITCHED_ON) runs
once a controller is matched on both topics (``autostart``) or on ``~/reset``, every bus
in one cycle loop (``bring_up_all``). When every drive on every bus is SWITCHED_ON the
node publishes encoders, and the controller's first torque command (timer mode: stamped
at or after the bring-up, at most ``command_timeout_periods`` old; lockstep: the tick's)
enables every drive in one cycle with that torque (``enable_all``). Any fault trips every
bus into quick stop with torque 0, latched; encoders are published only while operational
or ready (so a controller does not integrate against stopped drives). ``~/reset``
(std_srvs/Trigger) zeroes the torque, clears drive faults and walks every drive back to
SWITCHED_ON; a bring-up that fails names the drive and the state it is stuck in (or the
object that differs), and the node stays up in the fault state. In timer mode a torque
command older than ``command_timeout_periods`` periods is not applied (counted in
``old_torques``).
Every diagnostic of the core goes to /diagnostics at its onset (``<node>: <drive>``), a
status of each drive and of the node every ``diagnostics_period``.
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Callable, Mapping

import can
import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from fj_control.can.bridge_core import (BUS, BRIDGE, BridgeCore, BringUpError, Diagnostic,
                                        Level, bring_up_all, enable_all)
from fj_control.can.settings import SYNC_MODES, VIRTUAL, BridgeSettings, ManualClock, \
    bridge_settings
from fj_control.nodes import (default_robot_file, descriptor, steady_seconds,
                              run_node)
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import (NameIndex, fill_joint_state, joint_state_to_arrays, make_clock,
                                make_diagnostic, make_diagnostic_array, make_joint_state,
                                stamp_to_ns)
from fj_msgs_py.validate import validate_joint_state

NODE_NAME = 'can_bridge'
NS_PER_S = 1_000_000_000
_SCALARS = {   # name: (type, description, read_only, low, high)
    'interface': (str, 'python-can interface: socketcan on a robot PC, virtual in tests', True,
                  None, None),
    'channel': (str, 'CAN channel of every joint without its own <joint>.channel', True,
                None, None),
    'bitrate': (int, 'bus bitrate [bit/s] (socketcan: set with ip link; used for the load '
                'check)', True, 10_000, 8_000_000),
    'period': (float, 'control period [s]: one SYNC per bus per period', True, 1e-4, 1.0),
    'heartbeat_timeout': (float, 'heartbeat consumer time per drive [s]', True, 1e-3, 10.0),
    'command_timeout_periods': (int, 'torque command older than this many periods: torque 0; '
                                'twice as old: quick stop', True, 1, 100_000),
    'feedback_timeout_periods': (int, 'cycles without a drive\'s TPDOs before a trip', True,
                                 0, 100_000),
    'rx_timeout': (float, 'longest wait for a cycle\'s TPDOs [s]; 0 = derived from the frame '
                   'schedule (worst-case stuffing + drive_latency)', True, 0.0, 1.0),
    'bring_up_timeout': (float, 'bring-up and reset: NMT start + SDO + walk to '
                         'OPERATION_ENABLED [s]', False, 0.01, 600.0),
    'sync_mode': (str, 'timer (real drives, a cycle per period) or lockstep (simulated drives, '
                  'a cycle per torque, publishes /clock)', True, None, None),
}
_OPTIONAL = {   # name: (type, description, low, high); defaults: BridgeSettings
    'drive_latency': (float, 'time from SYNC to a drive\'s first TPDO [s] (wire schedule)',
                      0.0, 0.01),
    'heartbeat_node_id': (int, 'node id of the bridge\'s own heartbeat (COB-ID 0x700 + id)',
                          1, 127),
    'producer_heartbeat_period': (float, 'the bridge\'s heartbeat period [s]', 1e-3, 10.0),
    'drive_consumer_time': (float, 'written to each drive\'s 0x1016:01: quick stop when the '
                            'bridge\'s heartbeat is older [s]', 1e-3, 65.0),
    'drive_rpdo_timeout': (float, 'written to each drive\'s 0x1400:05 (RPDO1 deadline) [s]; '
                           '0 = not written', 0.0, 65.0),
    'abort_connection_option': (int, 'written to 0x6007: 1 fault, 2 disable voltage, 3 quick '
                                'stop', 1, 3),
    'quick_stop_option': (int, 'expected 0x605A (1..4: quick stop ends in SWITCH_ON_DISABLED)',
                          1, 4),
    'check_drive_settings': (bool, 'read and check 0x6076, 0x6072, 0x605A, 0x1017 and the PDO '
                             'records at bring-up', None, None),
    'configure_pdos': (bool, 'write the PDO records (CiA 301 procedure) before checking them',
                       None, None),
    'error_frame_limit': (int, 'error frames per error_frame_window before a trip', 0, 100_000),
    'error_frame_window': (float, 'window of error_frame_limit [s]', 1e-3, 3600.0),
}
_JOINT = {   # name: (type, description, low, high)
    'node_id': (int, 'CANopen node id', 1, 127),
    'counts_per_rev': (int, 'encoder counts per motor revolution', 1, 2 ** 31 - 1),
    'rated_torque': (float, 'rated motor torque [N m], the 1000 per mille of 0x6071', None, None),
    'direction': (int, '+1 or -1: drive sense -> joint sense (torque, position, velocity)',
                  -1, 1),
    'torque_limit': (float, 'commands are clamped to +- this [N m]', None, None),
    'channel': (str, 'CAN channel of this drive ("" = the node\'s channel)', None, None),
}
_TYPES = {str: Parameter.Type.STRING, int: Parameter.Type.INTEGER,
          float: Parameter.Type.DOUBLE, bool: Parameter.Type.BOOL}


def config_defaults(node_name: str) -> dict:
    """The parameters of ``node_name`` (else of ``can_bridge``) in the package's
    ``config/can_bridge.yaml``, flattened to ``'<joint>.<key>'``; {} if there is none."""
    robot = default_robot_file()
    path = robot.parent / 'can_bridge.yaml' if robot is not None else None
    if path is None or not Path(path).is_file():
        return {}
    sections = yaml.safe_load(Path(path).read_text(encoding='utf-8')) or {}
    section = sections.get(node_name) or sections.get(NODE_NAME) or {}
    flat = {}
    for key, value in (section.get('ros__parameters') or {}).items():
        if isinstance(value, Mapping):
            flat.update({f'{key}.{k}': v for k, v in value.items()})
        else:
            flat[key] = value
    return flat


class _Bus:
    """One CAN channel: its python-can bus, its BridgeCore, the indices of its joints."""

    def __init__(self, channel: str, index) -> None:
        self.channel = channel
        self.index = np.asarray(index, dtype=np.intp)
        self.bus: can.BusABC | None = None
        self.owned = False          # opened here: shut down with the node
        self.core: BridgeCore | None = None


class CanBridgeNode(Node):
    """CiA 402 torque drives on one or more CAN buses behind the controller's topics.

    ``buses`` (channel -> open python-can bus, not shut down by the node) replaces
    opening the configured interface; ``clock`` and ``sleep`` are the bridge time [s] and
    its wait (default: ``time.monotonic`` / ``time.sleep`` in timer mode, a
    :class:`ManualClock` in lockstep). Simulated drives must share the clock.
    """

    #: ``callable(stamp_ns, position)`` given every encoder sample published (composed)
    encoder_sink = None

    def __init__(self, *, buses: Mapping[str, can.BusABC] | None = None,
                 clock: Callable[[], float] | None = None,
                 sleep: Callable[[float], None] | None = None, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.settings = self._declare_settings()
        s = self.settings
        self.autostart = self.declare_parameter('autostart', True, descriptor(
            'bring the drives up once a controller is matched on the torque and encoder '
            'topics (else only on ~/reset)', read_only=True)).value
        self.resend_timeout = self.declare_parameter('resend_timeout', 1.0, descriptor(
            'lockstep: resend the current tick after this long without its torque [s steady '
            'time]; 0 = never', read_only=True, low=0.0, high=3600.0)).value
        diag_period = self.declare_parameter('diagnostics_period', 1.0, descriptor(
            '/diagnostics status period [s] (steady time)', read_only=True, low=0.01,
            high=60.0)).value
        self.lockstep = s.sync_mode == 'lockstep'
        if clock is None:
            manual = ManualClock()
            clock, sleep = (manual, manual.sleep) if self.lockstep else (time.monotonic,
                                                                         time.sleep)
        self._bridge_now, self._bridge_sleep = clock, sleep or time.sleep
        self._injected = dict(buses) if buses is not None else None
        if self._injected is not None:
            missing = [c for c in s.channels if c not in self._injected]
            if missing:
                raise ValueError(f'no bus given for channel(s) {missing}')
        self._buses = [_Bus(c, s.bus_joints(c)) for c in s.channels]
        n = len(s.joints)
        self._names = NameIndex(s.names)
        self._position, self._velocity = np.zeros(n), np.zeros(n)
        self._encoder_msg = make_joint_state(s.names, 0, position=self._position,
                                             velocity=self._velocity)
        self.period_ns = round(s.period * NS_PER_S)
        self.counters = dict(cycles=0, ticks=0, torques=0, rejected_torques=0, stale_torques=0,
                             old_torques=0, cycle_errors=0, late_cycles=0, resends=0)
        self.valid_from_ns = 0      # timer mode: torques stamped before this are not applied
        self.started = False        # bring-up attempted
        self.bus_error = ''         # why a bus could not be opened
        self.last_rejection = ''
        self.tick, self.tick_ns = -1, 0   # lockstep: the tick published last
        self.awaiting = False       # lockstep: waiting for the torque of tick_ns
        self._last_publish = 0.0
        self._last_cycle: float | None = None
        self._timer = None
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer_clock = self.get_clock() if self.get_parameter('use_sim_time').value \
            else self._steady

        self._encoder_pub = self.create_publisher(JointState, topics.MOTOR_ENCODERS,
                                                  qos.CONTROL_STREAM)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                               qos.DIAGNOSTICS)
        self._clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, qos.CLOCK_PUBLISHER) \
            if self.lockstep else None
        self.create_subscription(JointState, topics.TORQUE_COMMAND, self._on_torque,
                                 qos.CONTROL_STREAM)
        self.create_service(Trigger, topics.RESET_SERVICE, self._on_reset)
        self.create_timer(0.01, self._supervise, clock=self._steady)
        self.create_timer(diag_period, self.publish_status, clock=self._steady)
        self._open_buses()
        buses = ', '.join(f'{b.channel} ({len(b.index)})' for b in self._buses)
        self.get_logger().info(
            f'can bridge up: {n} drives on {s.interface} {buses}, {s.sync_mode} at '
            f'{1 / s.period:g} Hz; ' + (self.bus_error or
                                        ('waiting for the controller' if self.autostart
                                         else 'bring-up on ~/reset')))

    # --- parameters -------------------------------------------------------------------

    def _declare_settings(self) -> BridgeSettings:
        defaults = config_defaults(self.get_name())
        values = {}
        for name, (kind, text, read_only, low, high) in _SCALARS.items():
            extra = f' (one of {list(SYNC_MODES)})' if name == 'sync_mode' else ''
            values[name] = self.declare_parameter(
                name, kind(defaults[name]) if name in defaults else _TYPES[kind], descriptor(
                    text + extra, read_only=read_only, low=low, high=high,
                    integer=kind is int)).value
        dataclass_defaults = {f.name: f.default for f in dataclasses.fields(BridgeSettings)}
        for name, (kind, text, low, high) in _OPTIONAL.items():
            default = kind(defaults[name]) if name in defaults else dataclass_defaults[name]
            values[name] = self.declare_parameter(name, default, descriptor(
                text, read_only=True, low=low, high=high,
                integer=kind is int)).value
        names = self.declare_parameter(
            'joints', defaults.get('joints', Parameter.Type.STRING_ARRAY),
            descriptor('joint names, in message order', read_only=True)).value or []
        values['joints'] = list(names)
        for joint in names:
            for key, (kind, text, low, high) in _JOINT.items():
                key_name = f'{joint}.{key}'
                default = kind(defaults[key_name]) if key_name in defaults else \
                    '' if kind is str else _TYPES[kind]
                value = self.declare_parameter(key_name, default, descriptor(
                    f'{joint}: {text}', read_only=True, low=low, high=high,
                    integer=kind is int)).value
                if value is not None:
                    values[key_name] = value
        missing = [k for k, v in values.items() if v is None]
        if missing:
            raise ValueError(f'parameter {missing[0]!r} is not set')
        return bridge_settings(values)

    # --- buses and bring-up -----------------------------------------------------------

    def _open_buses(self) -> bool:
        """Open (or take) every bus and build its core; False with ``bus_error`` set."""
        s = self.settings
        for b in self._buses:
            if b.core is not None:
                continue
            if self._injected is not None:
                b.bus = self._injected[b.channel]
            else:
                try:
                    b.bus = can.Bus(interface=s.interface, channel=b.channel, bitrate=s.bitrate)
                except Exception as exc:  # noqa: BLE001 - OSError, CanError, ImportError ...
                    self.bus_error = f'cannot open {s.interface} bus {b.channel}: {exc}'
                    self.get_logger().error(f'{self.bus_error}; ~/reset retries')
                    self._publish([self._status(Level.ERROR, b.channel, self.bus_error,
                                                hardware_id=b.channel)])
                    return False
                b.owned = True
            b.core = BridgeCore(
                b.bus, [s.joints[i] for i in b.index], s.period, s.heartbeat_timeout,
                s.command_timeout_periods, self._bridge_now, sleep=self._bridge_sleep,
                rx_timeout=s.receive_timeout(), feedback_timeout_periods=s.feedback_timeout_periods,
                protection=s.protection, error_frame_limit=s.error_frame_limit,
                error_frame_window=s.error_frame_window)
            if s.interface != VIRTUAL:
                nominal, worst = s.bus_load(b.channel)
                text = (f'bus {b.channel}: {len(b.index)} drives, cyclic load '
                        f'{100 * nominal:.1f} % of {s.bitrate / 1e6:g} Mbit/s '
                        f'({100 * worst:.1f} % with worst-case bit stuffing)')
                if worst > 1.0:
                    self.get_logger().warning(text)
                else:
                    self.get_logger().info(text)
        self.bus_error = ''
        return True

    @property
    def cores(self) -> list[BridgeCore]:
        """The BridgeCores, one per bus (empty until the buses are open)."""
        return [b.core for b in self._buses if b.core is not None]

    @property
    def operational(self) -> bool:
        """Every bus brought up and not tripped: torque commands reach the drives."""
        cores = self.cores
        return len(cores) == len(self._buses) and all(c.operational for c in cores)

    @property
    def fault(self) -> str:
        """Why the node is not operational ('' when it is, or before the bring-up)."""
        if self.bus_error:
            return self.bus_error
        return '; '.join(f'{b.channel}: {b.core.fault}' for b in self._buses
                         if b.core is not None and b.core.fault)

    @property
    def ready(self) -> bool:
        """Every drive on every bus SWITCHED_ON: the next fresh torque enables them all."""
        cores = self.cores
        return len(cores) == len(self._buses) and all(c.ready for c in cores)

    def start(self) -> bool:
        """Bring the drives up to SWITCHED_ON (once; afterwards only ~/reset) and start
        cycling; the controller's first torque command then enables every drive at once."""
        if self.started:
            return self.ready or self.operational
        self.started = True
        return self._walk('bring-up', False)

    def reset(self) -> tuple[bool, str]:
        """Torque 0, clear faults, walk every drive back to SWITCHED_ON; the first torque
        stamped after this enables them."""
        self.started = True
        ok = self._walk('reset', True)
        if ok:
            return True, (f'{len(self.settings.joints)} drives in SWITCHED_ON: enabled by the '
                          f'first torque command stamped after the reset')
        return False, self.fault

    def _walk(self, what: str, clear_faults: bool) -> bool:
        """Every bus in one cycle loop to SWITCHED_ON (:func:`bring_up_all`); none is
        enabled unless all got there."""
        if not self._open_buses():
            return False
        error = ''
        try:
            bring_up_all(self.cores, self.get_parameter('bring_up_timeout').value,
                         clear_faults, self._bridge_now, self._bridge_sleep, what)
        except BringUpError as exc:
            error = str(exc)
        except Exception as exc:  # noqa: BLE001 - a service must not kill the node
            error = f'{what} failed: {type(exc).__name__}: {exc}'
            for core in self.cores:
                if not core.tripped:
                    core.stop(error, self._bridge_now())
        self.valid_from_ns = self.get_clock().now().nanoseconds
        if error:
            self.get_logger().error(f'{what} failed: {error}; the drives hold quick stop, '
                                    f'~/reset retries')
        self._flush_diagnostics()
        self._begin_cycling()
        return not error

    def _begin_cycling(self) -> None:
        if not self.lockstep:
            if self._timer is None:
                self._timer = self.create_timer(self.settings.period, self._on_timer,
                                                clock=self._timer_clock)
        elif self.operational or self.ready:
            self.tick += 1
            self.tick_ns = self.tick * self.period_ns
            self._lockstep_cycle()

    # --- cycles -----------------------------------------------------------------------

    def _cycle(self, now: float) -> bool:
        """One period on every bus; True if operational (the encoders are valid)."""
        self.counters['cycles'] += 1
        try:
            for b in self._buses:
                b.core.send_cycle(now)
            results = [b.core.receive_cycle(now) for b in self._buses]
        except Exception as exc:  # noqa: BLE001 - never let the loop die: trip instead
            self.counters['cycle_errors'] += 1
            reason = f'cycle failed: {type(exc).__name__}: {exc}'
            self.get_logger().error(reason, throttle_duration_sec=1.0)
            for core in self.cores:
                if not core.tripped:
                    core.stop(reason, now)
            self._flush_diagnostics()
            return False
        tripped = [(b, r.fault) for b, r in zip(self._buses, results) if r.fault]
        for b in self._buses:      # a fault on one bus stops the whole arm
            if tripped and not b.core.tripped:
                other, fault = tripped[0]
                b.core.stop(f'fault on bus {other.channel}: {fault}', now)
        for b, r in zip(self._buses, results):
            self._position[b.index] = r.position
            self._velocity[b.index] = r.velocity
        self._flush_diagnostics()
        return not tripped and (all(r.operational for r in results) or self.ready)

    def _on_timer(self) -> None:
        steady = steady_seconds(self._steady)
        if self._timer_clock is self._steady and self._last_cycle is not None \
                and steady - self._last_cycle > 1.5 * self.settings.period:
            self.counters['late_cycles'] += 1
        self._last_cycle = steady
        stamp = self.get_clock().now().nanoseconds
        if self._cycle(self._bridge_now()):
            self._publish_encoders(stamp)

    def _lockstep_cycle(self) -> None:
        self.awaiting = self._cycle(self._bridge_now())
        if self.awaiting:
            self.counters['ticks'] += 1
            self._publish_tick()

    def _publish_tick(self) -> None:
        self._clock_pub.publish(make_clock(self.tick_ns))
        self._publish_encoders(self.tick_ns)

    def _publish_encoders(self, stamp_ns: int) -> None:
        self._encoder_pub.publish(fill_joint_state(self._encoder_msg, stamp_ns,
                                                   position=self._position,
                                                   velocity=self._velocity))
        self._last_publish = steady_seconds(self._steady)
        if self.encoder_sink is not None:    # composed process (nodes/composed.py)
            self.encoder_sink(stamp_ns, self._position)

    def _supervise(self) -> None:
        if not self.started:
            if self.autostart and self._encoder_pub.get_subscription_count() > 0 \
                    and self.count_publishers(topics.TORQUE_COMMAND) > 0:
                self.start()
            return
        if self.lockstep and self.awaiting and self.resend_timeout > 0 and \
                steady_seconds(self._steady) - self._last_publish > self.resend_timeout:
            self.counters['resends'] += 1
            self._publish_tick()

    # --- callbacks --------------------------------------------------------------------

    def _on_torque(self, msg: JointState) -> None:
        reason = validate_joint_state(msg, self._names, need=('effort',))
        if reason:
            self.counters['rejected_torques'] += 1
            self.last_rejection = reason
            self.get_logger().warning(f'torque rejected: {reason}', throttle_duration_sec=1.0)
            return
        _, _, effort = joint_state_to_arrays(msg, self._names)
        self.apply_torque(stamp_to_ns(msg.header.stamp), effort)

    def apply_torque(self, stamp: int, effort: np.ndarray) -> None:
        """A torque command (the node's joint order) stamped ``stamp`` [ns]: the torque
        callback without its message, which the composed process's controller calls
        directly (``nodes/composed.py``). Same checks: stale/old stamps are counted, not
        applied; the first one after a bring-up enables the drives."""
        if self.lockstep and (not self.awaiting or stamp != self.tick_ns):
            self.counters['stale_torques'] += 1
            return
        if not self.lockstep and not self._fresh(stamp):
            self.counters['old_torques'] += 1
            self.get_logger().warning(
                f'torque stamped {stamp * 1e-9:.6f} s not applied: older than '
                f'{self.settings.command_timeout_periods} periods or before the last '
                f'bring-up/reset', throttle_duration_sec=1.0)
            return
        now = self._bridge_now()
        if self.ready:      # the first command after a bring-up: enable every bus with it
            try:
                enable_all(self.cores, [effort[b.index] for b in self._buses], now)
            except ValueError as exc:
                self.get_logger().error(f'enable failed: {exc}')
                return
        else:
            for b in self._buses:
                if b.core is not None:
                    b.core.set_torque(effort[b.index], now)
        self.counters['torques'] += 1
        if self.lockstep:
            self._bridge_sleep(self.settings.period)
            self.tick += 1
            self.tick_ns = self.tick * self.period_ns
            self._lockstep_cycle()

    def _fresh(self, stamp_ns: int) -> bool:
        """Timer mode: a torque stamped at or after the last bring-up/reset and at most
        ``command_timeout_periods`` periods old on the node's clock."""
        age = self.get_clock().now().nanoseconds - stamp_ns
        return stamp_ns >= self.valid_from_ns and \
            age <= self.settings.command_timeout_periods * self.period_ns

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        ok, message = self.reset()
        response.success, response.message = ok, message
        if ok:     # a failure is logged where it happens
            self.get_logger().info(f'reset: {message}')
        self.publish_status()
        return response

    # --- diagnostics ------------------------------------------------------------------

    def _status(self, level, name: str, message: str, values: Mapping | None = None,
                hardware_id: str = ''):
        return make_diagnostic(f'{self.get_name()}: {name}', int(level), message, values,
                               hardware_id=hardware_id)

    def _event(self, b: _Bus, d: Diagnostic):
        drive = next((j for j in b.core.joints if j.name == d.name), None)
        values = {'channel': b.channel, 'bridge_time': d.time}
        if drive is not None:
            values['node_id'] = drive.node_id
            return self._status(d.level, d.name, d.message, values,
                                f'{b.channel} node {drive.node_id}')
        name = b.channel if d.name in (BUS, BRIDGE) else d.name
        return self._status(d.level, name, d.message, values, b.channel)

    def _flush_diagnostics(self) -> None:
        statuses = []
        logger = self.get_logger()
        for b in self._buses:
            if b.core is None:
                continue
            for d in b.core.drain_diagnostics():
                text = f'{b.channel} {d.name}: {d.message}'
                if d.level is Level.ERROR:     # one call site per severity (rclpy's rule)
                    logger.error(text)
                elif d.level is Level.OK:
                    logger.info(text)
                else:
                    logger.warning(text)
                statuses.append(self._event(b, d))
        self._publish(statuses)

    def _publish(self, statuses) -> None:
        if statuses:
            self._diag_pub.publish(make_diagnostic_array(self.get_clock().now().to_msg(),
                                                         statuses))

    def publish_status(self) -> None:
        """Each drive's state and the node's summary on /diagnostics (also on a timer)."""
        statuses = []
        for b in self._buses:
            if b.core is None:
                continue
            for d in b.core.status():
                state = d.state.name if d.state is not None else 'UNKNOWN'
                nmt = d.nmt_state.name if d.nmt_state is not None else 'UNKNOWN'
                statuses.append(self._status(
                    d.level, d.name, d.fault or f'{state}, NMT {nmt}',
                    {'channel': b.channel, 'node_id': d.node_id, 'state': state, 'nmt': nmt,
                     'statusword': f'0x{d.statusword:04X}' if d.statusword is not None else '',
                     'fresh': d.fresh, 'malformed_frames': d.malformed},
                    f'{b.channel} node {d.node_id}'))
            kinds = ', '.join(f'{k}: {v}' for k, v in sorted(b.core.error_kinds.items()))
            statuses.append(self._status(
                Level.ERROR if b.core.tripped else Level.OK, b.channel,
                f'{b.core.error_frames} error frames' + (f' ({kinds})' if kinds else ''),
                {'error_frames': b.core.error_frames, 'error_kinds': kinds,
                 'malformed_frames': b.core.malformed_frames}, b.channel))
        fault = self.fault
        if fault:
            level, message = Level.ERROR, fault
        elif not self.started:
            level, message = Level.WARN, 'waiting for the controller'
        elif self.ready:
            level, message = Level.WARN, 'drives SWITCHED_ON: waiting for the first torque'
        else:
            level, message = Level.OK, 'operational'
        statuses.append(make_diagnostic(
            self.get_name(), int(level), message,
            {'sync_mode': self.settings.sync_mode, 'operational': self.operational,
             'last_rejection': self.last_rejection, **self.counters},
            hardware_id=self.get_fully_qualified_name()))
        self._publish(statuses)

    def destroy_node(self):
        """Quick stop with torque 0 on every bus (one last cycle), then close owned buses."""
        now = self._bridge_now()
        for b in self._buses:
            if b.core is None:
                continue
            try:
                if not b.core.tripped:
                    b.core.stop('bridge node shutting down', now)
                b.core.cycle(now)
            except Exception as exc:  # noqa: BLE001 - best effort on the way out
                self.get_logger().warning(f'{b.channel}: last quick stop failed: {exc}')
            if b.owned:
                b.bus.shutdown()
        return super().destroy_node()


def main(args=None):
    from fj_control.nodes.realtime_params import start_realtime
    run_node(CanBridgeNode, args, events=True, on_ready=start_realtime)


if __name__ == '__main__':
    main()
