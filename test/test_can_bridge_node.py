"""The CAN bridge node in process: faults, the safe state, diagnostics and the reset service.

Simulated CiA 402 drives (``fj_plant_sim.cia402_drive``) on a python-can ``virtual`` bus,
polled on each receive of the bridge (``SimulatedDriveBus.lockstep``), so one thread runs
both ends. Bridge and drives share a :class:`ManualClock`; in timer mode the node's cycle
timer runs on sim time, and the test publishes /clock one period at a time: every
``Rig.cycle`` is exactly one bridge cycle. Wall-clock deadlines only guard against hangs.
"""
import math
import time
import types
import uuid
from pathlib import Path
from types import SimpleNamespace

import can
import numpy as np
import pytest
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from fj_control.bringup.can import bridge_overrides
from fj_control.can.bridge_core import JointConfig
from fj_control.can.cia402 import State
from fj_control.can.settings import ManualClock, bridge_settings
from fj_control.nodes.can_bridge_node import CanBridgeNode
from fj_msgs_py import qos, topics
from fj_msgs_py.convert import make_clock, make_joint_state, stamp_to_ns
from fj_plant_sim.cia402_drive import SimulatedDriveBus

REPO = Path(__file__).resolve().parents[1]
PERIOD = 1e-3
MS = 1_000_000
HEARTBEAT_TIMEOUT = 0.03         # bridge: 30 periods; drives beat every 10 ms
COMMAND_TIMEOUT = 5              # periods: then torque 0; 2x: quick stop
PEAKS = [75.0, 120.0, 50.0]
S = State
NO_TORQUE = {S.QUICK_STOP_ACTIVE, S.FAULT, S.SWITCH_ON_DISABLED}   # states without torque


class DoubleIntegrator:
    """Tiny plant with the JointPlant interface: J q'' = torque."""

    def __init__(self, n: int, inertia: float = 0.01) -> None:
        self.measured_motor_angle = np.zeros(n)
        self.motor_velocity = np.zeros(n)
        self.inertia = inertia
        self.torques: list[np.ndarray] = []

    def step(self, torque) -> None:
        self.torques.append(np.array(torque))
        self.motor_velocity = self.motor_velocity + np.asarray(torque) / self.inertia * PERIOD
        self.measured_motor_angle = self.measured_motor_angle + self.motor_velocity * PERIOD


class FlakyBus(can.BusABC):
    """Wrapper whose send / recv fail like a real interface (or with a bug: RuntimeError)."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.fail_sends = 0
        self.recv_error: Exception | None = None
        super().__init__(channel='flaky')

    def send(self, msg, timeout=None):
        if self.fail_sends:
            self.fail_sends -= 1
            raise can.CanOperationError('Failed to transmit: No buffer space available')
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        if self.recv_error is not None:
            raise self.recv_error
        return self.inner.recv(timeout), False


class Probe(Node):
    """The controller's side: publishes torques and /clock, records what the bridge says."""

    def __init__(self, **kwargs):
        super().__init__('probe', **kwargs)
        deep = QoSProfile(depth=10_000)
        self.torque = self.create_publisher(JointState, topics.TORQUE_COMMAND,
                                            qos.CONTROL_STREAM)
        self.clock = self.create_publisher(Clock, topics.CLOCK, qos.CLOCK_PUBLISHER)
        self.encoders, self.diagnostics, self.clocks = [], [], []
        self.create_subscription(JointState, topics.MOTOR_ENCODERS, self.encoders.append, deep)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.diagnostics.append,
                                 deep)
        self.create_subscription(Clock, topics.CLOCK, self.clocks.append, deep)
        self.reset = self.create_client(Trigger, '/can_bridge/reset')

    def statuses(self, level=None, name=None):
        """Every DiagnosticStatus so far (optionally of one level and name)."""
        return [s for a in self.diagnostics for s in a.status
                if (level is None or s.level == bytes([level]))
                and (name is None or s.name == name)]


@pytest.fixture
def ros():
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes, closers = [], []

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node

    def spin_until(condition, what='condition', timeout=10.0):
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            executor.spin_once(timeout_sec=0.01)

    yield SimpleNamespace(context=context, add=add, spin_until=spin_until, closers=closers)
    executor.shutdown()
    for node in nodes:
        node.destroy_node()          # the bridge sends its last quick stop here
    for close in closers:
        close()
    rclpy.try_shutdown(context=context)


class Rig:
    """Bridge node (timer mode on sim time, or lockstep) + simulated drives + a probe."""

    def __init__(self, ros, n=3, channels=None, sync_mode='timer', autostart=False,
                 bring_up_timeout=0.2, setup=None):
        self.ros = ros
        channels = channels or ['can0'] * n
        self.joints = [JointConfig(f'axis{i + 1}', i + 1, 2 ** 20, PEAKS[i % 3] / 3, 1,
                                   PEAKS[i % 3]) for i in range(n)]
        self.names = [j.name for j in self.joints]
        self.clock = ManualClock()
        self.sims, self.flaky, self.plants, buses = {}, {}, {}, {}
        for channel in dict.fromkeys(channels):
            index = [i for i, c in enumerate(channels) if c == channel]
            name = f'fjtest-{uuid.uuid4().hex}'
            ends = [can.Bus(interface='virtual', channel=name) for _ in range(2)]
            self.plants[channel] = DoubleIntegrator(len(index))
            sim = SimulatedDriveBus(ends[1], [self.joints[i] for i in index],
                                    self.plants[channel], clock=self.clock)
            lockstep = sim.lockstep(ends[0])
            self.flaky[channel] = FlakyBus(lockstep)
            self.sims[channel] = sim
            buses[channel] = self.flaky[channel]
            ros.closers.append(lambda b=[self.flaky[channel], lockstep, *ends]:
                               [x.shutdown() for x in b])
        if setup:
            setup(self)
        params = bridge_overrides(self.joints, channels, PERIOD, sync_mode, autostart) + [
            Parameter('use_sim_time', value=sync_mode == 'timer'),
            Parameter('heartbeat_timeout', value=HEARTBEAT_TIMEOUT),
            Parameter('command_timeout_periods', value=COMMAND_TIMEOUT),
            Parameter('bring_up_timeout', value=bring_up_timeout),
            Parameter('diagnostics_period', value=60.0)]
        self.node = ros.add(CanBridgeNode(buses=buses, clock=self.clock, sleep=self.clock.sleep,
                                          context=ros.context, parameter_overrides=params))
        self.probe = ros.add(Probe(context=ros.context))
        clocks = 2 if sync_mode == 'timer' else 1       # the node's TimeSource and the probe
        ros.spin_until(lambda: self.probe.torque.get_subscription_count() > 0
                       and self.node._encoder_pub.get_subscription_count() > 0
                       and self.probe.clock.get_subscription_count() >= clocks, 'matching')
        self.ros_ns = 0

    @property
    def sim(self) -> SimulatedDriveBus:
        return next(iter(self.sims.values()))

    def states(self) -> set:
        return {d.state for sim in self.sims.values() for d in sim.drives}

    def applied(self) -> np.ndarray:
        return np.concatenate([sim.applied_torque for sim in self.sims.values()])

    def send_torque(self, torque, stamp_ns=None, names=None):
        """Publish a torque stamped ``stamp_ns`` (default: the current /clock)."""
        before = dict(self.node.counters)
        stamp_ns = self.ros_ns if stamp_ns is None else stamp_ns
        self.probe.torque.publish(make_joint_state(names or self.names, stamp_ns,
                                                   effort=torque))
        self.ros.spin_until(lambda: any(self.node.counters[k] > before[k] for k in (
            'torques', 'rejected_torques', 'stale_torques', 'old_torques')), 'the torque')

    def enable(self, torque=None):
        """The controller's first command after a bring-up: it enables every drive in the
        cycle that follows (timer mode)."""
        assert self.node.ready and self.states() == {S.SWITCHED_ON}
        self.cycle(1, torque if torque is not None else [0.0] * len(self.joints))
        assert self.node.operational, self.node.fault

    def cycle(self, count=1, torque=None):
        """``count`` bridge cycles (timer mode), each after a fresh torque if given."""
        for _ in range(count):
            if torque is not None:
                self.send_torque(torque)
            self.clock.sleep(PERIOD)
            self.ros_ns += MS
            cycles = self.node.counters['cycles']
            self.probe.clock.publish(make_clock(self.ros_ns))
            self.ros.spin_until(lambda: self.node.counters['cycles'] > cycles, 'a cycle')

    def cycles_until_tripped(self, limit, torque=None) -> int:
        for k in range(1, limit + 1):
            self.cycle(1, torque)
            if not self.node.operational:
                return k
        raise AssertionError(f'no trip within {limit} cycles')

    def reset(self) -> Trigger.Response:
        assert self.probe.reset.wait_for_service(timeout_sec=10.0)
        future = self.probe.reset.call_async(Trigger.Request())
        self.ros.spin_until(future.done, 'the reset')
        return future.result()

    def statuses(self, level, name):
        """The statuses of ``level`` for ``can_bridge: <name>``, once at least one arrived."""
        self.ros.spin_until(lambda: self.probe.statuses(level, f'can_bridge: {name}'),
                            f'a level-{level} diagnostic of {name}')
        return self.probe.statuses(level, f'can_bridge: {name}')

    def errors(self, name):
        return [s.message for s in self.statuses(2, name)]

    def assert_stopped(self):
        """From the cycle after the trip on: quick stop (or fault) on every drive, no torque
        reaches a plant, no encoders. (A fault seen in a cycle's receive phase, EMCY or
        statusword, stops from the next cycle's RPDOs; a watchdog in the same cycle.)"""
        published = len(self.probe.encoders)
        self.cycle(1, [1.0] * len(self.joints))
        assert self.states() <= NO_TORQUE
        assert np.all(self.applied() == 0.0)
        self.cycle(3, [1.0] * len(self.joints))         # alive: it keeps cycling
        self.ros.spin_until(lambda: True)
        assert len(self.probe.encoders) == published    # no encoders while tripped
        assert self.states() <= NO_TORQUE
        assert np.all(self.applied() == 0.0)

    def assert_recovers(self, torque):
        response = self.reset()
        assert response.success, response.message
        self.enable()
        assert self.node.operational and self.states() == {S.OPERATION_ENABLED}
        published = len(self.probe.encoders)
        self.cycle(2, torque)
        rated = np.array([j.rated_torque for j in self.joints])
        assert np.all(np.abs(self.applied() - torque) <= 0.5e-3 * rated)   # half a step
        self.ros.spin_until(lambda: len(self.probe.encoders) >= published + 2, 'encoders')


@pytest.fixture
def rig(ros):
    def make(**kwargs) -> Rig:
        r = Rig(ros, **kwargs)
        if not kwargs.get('autostart') and not kwargs.get('setup'):
            assert r.node.start()
            if kwargs.get('sync_mode', 'timer') == 'timer':
                r.enable()
        return r
    return make


TORQUE = [1.0, -2.0, 0.5]


# -- the normal cycle ----------------------------------------------------------------------

def test_one_sync_per_cycle_and_one_encoder_message_for_all_joints(rig):
    r = rig()
    assert r.states() == {S.OPERATION_ENABLED}
    syncs = r.sim.sync_count
    r.cycle(4, TORQUE)
    assert r.sim.sync_count == syncs + 4
    np.testing.assert_allclose(r.applied(), TORQUE, atol=1e-3)
    r.ros.spin_until(lambda: len(r.probe.encoders) >= 5, 'the encoders')
    msg = r.probe.encoders[-1]
    assert list(msg.name) == r.names and len(msg.position) == len(msg.velocity) == 3
    # the enable cycle published 1 ms (drives SWITCHED_ON -> OPERATION_ENABLED)
    assert [stamp_to_ns(m.header.stamp) for m in r.probe.encoders] == [k * MS
                                                                       for k in range(1, 6)]
    # motor angle [rad] sampled at the SYNC, in the joints' sense: torque 1 N m -> positive
    assert np.all(np.sign(msg.position) == np.sign(TORQUE))
    assert np.all(np.sign(msg.velocity) == np.sign(TORQUE))


def test_nan_and_unknown_torques_are_rejected_counted_and_change_nothing(rig):
    r = rig()
    r.cycle(1, TORQUE)
    r.send_torque([1.0, math.nan, 0.0])
    r.send_torque([1.0, 1.0, 1.0, 1.0], names=['axis1', 'axis2', 'axis3', 'axis9'])
    assert 'unknown joint names' in r.node.last_rejection
    r.send_torque([1.0, 1.0], names=['axis1', 'axis2'])     # axis3 missing
    assert r.node.counters['rejected_torques'] == 3
    assert 'lacks configured joints' in r.node.last_rejection
    r.cycle(1)
    np.testing.assert_allclose(r.applied(), TORQUE, atol=1e-3)   # the last good command
    assert r.node.operational


# -- faults: each ends in a quick stop of every drive, a diagnostic, and a reset -----------

def test_lost_heartbeat(rig):
    r = rig()
    r.cycle(3, TORQUE)
    r.sim.stop_heartbeat('axis2')
    cycles = r.cycles_until_tripped(50, TORQUE)
    assert cycles <= round(HEARTBEAT_TIMEOUT / PERIOD) + 1
    r.assert_stopped()
    assert any('axis2 (node 2) heartbeat lost' in m for m in r.errors('axis2'))
    response = r.reset()                                   # still silent: refused
    assert not response.success and 'axis2 (node 2) lost its heartbeat' in response.message
    assert r.node.fault
    r.sim.start_heartbeat('axis2')
    r.assert_recovers(TORQUE)


def test_emcy(rig):
    r = rig()
    r.cycle(3, TORQUE)
    r.sim.send_emcy('axis1', 0x2310, register=0x03, fault=True)   # over-current, output side
    assert r.cycles_until_tripped(3, TORQUE) == 1
    r.assert_stopped()
    assert r.errors('axis1')[0] == ('axis1 (node 1) EMCY Current: device output side '
                                    '(0x2310), error register 0x03')
    status = r.statuses(2, 'axis1')[0]
    assert status.hardware_id == 'can0 node 1'
    assert r.sim.drive('axis1').state is S.FAULT
    r.assert_recovers(TORQUE)
    assert r.statuses(0, 'axis1')                             # 'EMCY error reset'


def test_fault_bit(rig):
    r = rig()
    r.cycle(3, TORQUE)
    r.sim.set_fault('axis3', persistent=True)
    assert r.cycles_until_tripped(3, TORQUE) == 1
    r.assert_stopped()
    assert r.errors('axis3') == ['axis3 (node 3) in FAULT (statusword 0x0208, fault bit set)']
    assert any('quick stop: axis3' in s.message for s in r.statuses(1, 'axis1'))
    response = r.reset()
    assert not response.success and 'axis3 (node 3) stuck in FAULT' in response.message
    r.sim.clear_fault('axis3')
    r.assert_recovers(TORQUE)


def test_stale_torque_commands_zero_then_quick_stop(rig):
    r = rig()
    r.cycle(1, TORQUE)
    applied = []
    for _ in range(2 * COMMAND_TIMEOUT + 1):                 # no new command from here on
        r.cycle(1)
        applied.append((bool(np.any(r.applied() != 0.0)), r.node.operational))
    # torque held for COMMAND_TIMEOUT periods, then 0, then the quick stop
    assert applied[:COMMAND_TIMEOUT - 1] == [(True, True)] * (COMMAND_TIMEOUT - 1)
    assert (False, True) in applied and applied[-1] == (False, False)
    assert applied.index((False, False)) <= 2 * COMMAND_TIMEOUT
    r.assert_stopped()
    (stale,) = r.statuses(1, 'torque_command')
    assert 'torque 0' in stale.message
    assert 'no torque command for' in r.errors('torque_command')[0]
    r.assert_recovers(TORQUE)


def test_bus_errors_and_an_unexpected_exception(rig):
    r = rig()
    r.cycle(3, TORQUE)
    flaky = r.flaky['can0']
    flaky.fail_sends = 1          # TX buffer full once: the quick stop goes out next cycle
    assert r.cycles_until_tripped(1, TORQUE) == 1
    r.assert_stopped()
    assert r.errors('can0') == ['send of 0x201 failed: Failed to transmit: No buffer space '
                                'available']
    assert all(any(s.message.startswith('quick stop: send') for s in
                   r.statuses(1, name)) for name in r.names)
    r.assert_recovers(TORQUE)

    flaky.recv_error = RuntimeError('driver bug')             # not a CanError: still caught
    r.cycle(1, TORQUE)
    flaky.recv_error = None
    assert not r.node.operational and r.node.counters['cycle_errors'] == 1
    assert 'cycle failed: RuntimeError: driver bug' in r.node.fault
    r.assert_stopped()
    r.assert_recovers(TORQUE)


def test_drive_that_will_not_enable(rig):
    r = rig(setup=lambda rr: rr.sim.refuse_enable('axis2'))
    assert not r.node.start()
    assert r.node.fault.startswith('can0: axis2 (node 2) stuck in SWITCH_ON_DISABLED after 0.2')
    assert r.errors('axis2')[0].startswith('bring-up failed: axis2 (node 2) stuck in '
                                           'SWITCH_ON_DISABLED')
    assert r.sim.drive('axis1').state is S.SWITCH_ON_DISABLED  # never enabled, now stopped
    r.assert_stopped()
    response = r.reset()
    assert not response.success and 'axis2 (node 2) stuck in SWITCH_ON_DISABLED' in \
        response.message
    r.sim.refuse_enable('axis2', False)
    r.assert_recovers(TORQUE)


def test_a_fault_on_one_bus_stops_both(rig):
    r = rig(channels=['can0', 'can0', 'can1'])
    syncs = {c: sim.sync_count for c, sim in r.sims.items()}
    r.cycle(1)      # can0 waited for can1's bring-up: its watchdogs start after both
    assert r.node.operational
    r.cycle(2, TORQUE)
    assert {c: sim.sync_count - syncs[c] for c, sim in r.sims.items()} == {'can0': 3, 'can1': 3}
    np.testing.assert_allclose(r.applied(), TORQUE, atol=1e-3)
    r.ros.spin_until(lambda: len(r.probe.encoders) >= 3, 'encoders')
    assert list(r.probe.encoders[-1].name) == r.names         # one message, both buses
    r.sims['can1'].send_emcy('axis3', 0x4210)                 # device temperature
    r.cycles_until_tripped(2, TORQUE)
    r.assert_stopped()
    assert r.sims['can0'].drive('axis1').state is S.SWITCH_ON_DISABLED   # 0x605A = 2
    assert any('fault on bus can1' in m for m in r.errors('can0'))
    r.assert_recovers(TORQUE)


# -- lockstep -------------------------------------------------------------------------------

def test_lockstep_ticks_on_each_torque_with_clock_and_ignores_other_stamps(rig):
    r = rig(sync_mode='lockstep', autostart=True)   # starts once a controller is matched
    r.ros.spin_until(lambda: r.node.awaiting, 'the bring-up and tick 0')
    r.ros.spin_until(lambda: r.probe.encoders and r.probe.clocks, 'tick 0')
    assert stamp_to_ns(r.probe.encoders[0].header.stamp) == 0
    syncs = r.sim.sync_count
    for k in range(5):
        r.send_torque(TORQUE, stamp_ns=k * MS)
    r.send_torque(TORQUE, stamp_ns=2 * MS)                 # an old stamp: ignored
    r.ros.spin_until(lambda: len(r.probe.encoders) == 6, 'the ticks')
    assert r.sim.sync_count == syncs + 5 and r.node.counters['stale_torques'] == 1
    assert [stamp_to_ns(m.header.stamp) for m in r.probe.encoders] == [k * MS for k in range(6)]
    r.ros.spin_until(lambda: len(r.probe.clocks) >= 6, '/clock')
    assert [stamp_to_ns(c.clock) for c in r.probe.clocks][:6] == [k * MS for k in range(6)]
    np.testing.assert_allclose(r.applied(), TORQUE, atol=1e-3)
    # a fault halts the lockstep; the reset resumes it with the next tick
    r.sim.send_emcy('axis2', 0x3210)                        # DC link over-voltage
    r.send_torque(TORQUE, stamp_ns=5 * MS)
    assert not r.node.operational and not r.node.awaiting
    assert r.errors('axis2')[0].startswith('axis2 (node 2) EMCY Voltage')
    assert r.reset().success
    r.ros.spin_until(lambda: len(r.probe.encoders) == 7, 'the next tick')
    assert stamp_to_ns(r.probe.encoders[-1].header.stamp) == 7 * MS


# -- configuration and launch ---------------------------------------------------------------

def test_config_splits_six_drives_over_two_buses_that_fit():
    params = yaml.safe_load((REPO / 'config' / 'can_bridge.yaml').read_text())
    s = bridge_settings(params['can_bridge']['ros__parameters'])
    assert s.channels == ('can0', 'can1')
    assert [s.joints[i].name for i in s.bus_joints('can1')] == ['axis4', 'axis5', 'axis6']
    for channel in s.channels:
        nominal, worst = s.bus_load(channel)
        assert nominal == pytest.approx((47 + 3 * 253) / 1000)   # 81 % of 1 Mbit/s
        assert worst < 1.0
    one_bus = dict(params['can_bridge']['ros__parameters'])
    for name in ('axis4', 'axis5', 'axis6'):
        one_bus[name] = {k: v for k, v in one_bus[name].items() if k != 'channel'}
    with pytest.raises(ValueError, match=r'bus can0: 6 drives at 1 Mbit/s need up to 1905 us '
                                         r'per cycle .* does not fit the 1000 us period'):
        bridge_settings(one_bus)
    bridge_settings(dict(one_bus, interface='virtual'))       # no bitrate limit in process


def test_unopenable_bus_leaves_the_node_alive_in_a_fault(ros):
    node = ros.add(CanBridgeNode(context=ros.context, parameter_overrides=[
        Parameter('interface', value='no_such_interface')]))
    assert node.bus_error.startswith('cannot open no_such_interface bus can0')
    assert not node.start() and node.fault == node.bus_error
    ok, message = node.reset()
    assert not ok and message.startswith('cannot open')


def test_launch_file_starts_controller_gain_server_and_bridge(monkeypatch):
    """launch/launch_ros are not installed here: stand-ins record what the file asks for."""
    class Action:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    modules = {name: types.ModuleType(name) for name in (
        'launch', 'launch.actions', 'launch.conditions', 'launch.substitutions', 'launch_ros',
        'launch_ros.actions', 'launch_ros.parameter_descriptions')}
    modules['launch'].LaunchDescription = lambda actions: list(actions)
    for module, name in (('launch.actions', 'DeclareLaunchArgument'),
                         ('launch.conditions', 'IfCondition'),
                         ('launch.substitutions', 'LaunchConfiguration'),
                         ('launch_ros.actions', 'Node'),
                         ('launch_ros.parameter_descriptions', 'ParameterValue')):
        setattr(modules[module], name, type(name, (Action,), {}))
    for name, module in modules.items():
        monkeypatch.setitem(__import__('sys').modules, name, module)
    import ament_index_python.packages as packages
    monkeypatch.setattr(packages, 'get_package_share_directory', lambda package: str(REPO))
    path = REPO / 'launch' / 'can.launch.py'
    namespace: dict = {}
    exec(compile(path.read_text(), str(path), 'exec'), namespace)
    actions = namespace['generate_launch_description']()
    nodes = {a.kwargs['name']: a for a in actions if type(a).__name__ == 'Node'}
    assert set(nodes) == {'controller', 'gain_server', 'can_bridge', 'recorder'}
    assert nodes['can_bridge'].kwargs['executable'] == 'can_bridge_node'
    for name in ('controller', 'gain_server'):
        files = [p for p in nodes[name].kwargs['parameters'] if isinstance(p, str)]
        assert files[0].endswith('robot.yaml') and all(Path(f).is_file() for f in files)
    arguments = {a.args[0]: a.kwargs for a in actions
                 if type(a).__name__ == 'DeclareLaunchArgument'}
    assert set(arguments) == {'mode', 'bridge_config', 'recorder', 'record_file'}
    (bridge,) = nodes['can_bridge'].kwargs['parameters']
    assert bridge.args == ('bridge_config',)
    assert Path(arguments['bridge_config']['default_value']) == REPO / 'config' / 'can_bridge.yaml'
    assert 'use_sim_time' not in str(nodes['controller'].kwargs['parameters'])   # wall clock


# -- fresh commands only (issue 12, finding 6) ------------------------------------------------

def test_an_old_torque_command_is_not_applied(rig):
    r = rig()
    r.cycle(20, TORQUE)
    old = r.node.counters['old_torques']
    r.send_torque([30.0, 30.0, 30.0], stamp_ns=r.ros_ns - (COMMAND_TIMEOUT + 1) * MS)
    r.send_torque([30.0, 30.0, 30.0], stamp_ns=0)            # 20 ms old
    assert r.node.counters['old_torques'] == old + 2
    r.cycle(1)
    np.testing.assert_allclose(r.applied(), TORQUE, atol=1e-3)  # the last fresh command
    r.send_torque([3.0, 3.0, 3.0], stamp_ns=r.ros_ns - COMMAND_TIMEOUT * MS)   # just fresh
    r.cycle(1)
    np.testing.assert_allclose(r.applied(), [3.0, 3.0, 3.0], atol=1e-3)


def test_after_a_reset_only_a_command_stamped_after_it_enables(rig):
    r = rig()
    r.cycle(3, TORQUE)
    r.sim.send_emcy('axis1', 0x4210)
    r.cycles_until_tripped(3, TORQUE)
    r.cycle(2)
    assert r.reset().success
    assert r.node.ready and r.states() == {S.SWITCHED_ON}
    r.send_torque([5.0, 5.0, 5.0], stamp_ns=r.ros_ns - MS)    # from before the reset
    r.cycle(3)
    assert r.node.ready and not r.node.operational            # still SWITCHED_ON, torque 0
    assert r.states() == {S.SWITCHED_ON} and np.all(r.applied() == 0.0)
    r.cycle(1, [2.0, -2.0, 1.0])                              # stamped now: enables
    assert r.node.operational and r.states() == {S.OPERATION_ENABLED}
    np.testing.assert_allclose(r.applied(), [2.0, -2.0, 1.0], atol=1e-3)


def test_a_hung_bridge_node_is_caught_by_the_drives_it_configured(rig):
    """The node (config/can_bridge.yaml's drive protection) stops sending mid-motion: every
    drive quick-stops by itself, from its RPDO1 deadline (10 ms)."""
    r = rig(channels=['can0', 'can0', 'can1'])
    r.cycle(20, TORQUE)
    assert np.all(r.applied() != 0.0)
    stopped = None
    for k in range(1, 100):                          # the node is hung: no cycle, no frame
        r.clock.sleep(PERIOD)
        for sim in r.sims.values():
            sim.free_step()
        if stopped is None and np.all(r.applied() == 0.0):
            stopped = k
    assert stopped == 11
    assert r.states() == {S.SWITCH_ON_DISABLED}
    assert {code for sim in r.sims.values() for d in sim.drives
            for _, code in d.connection_lost[:1]} == {0x8250}
