"""Issue 16, deliverable 2: the composed process (controller + CAN bridge, controller + plant)
in one executor with the direct coupling of ``nodes/composed.py``.

* Lockstep, simulated CiA 402 drives on two virtual buses (config/can_bridge.yaml): the
  composed pair gives exactly the torque sequence (and the same drive-side plant) as the two
  nodes talking over DDS, for the same encoder sequence; the same for controller + plant.
* Timer mode as a process (``run_composed``, as the ``can_composed`` executable): every
  encoder sample is answered within its own cycle, nothing is applied twice; SIGINT ends
  with zero torque (published and handed to the bridge) and every drive in quick stop;
  refused real-time options are logged with the cause, accepted ones applied.

The wall clock appears only as guards against a hang.
"""
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from fj_control.bringup import can as bringup_can
from fj_control.core.params import load_robot
from fj_control.core.trajectory import TrajectoryPoints
from fj_control.nodes import robot_overrides
from fj_control.nodes.composed import DirectLoop, _permutation, spin_composed

ROBOT = load_robot()
N = len(ROBOT.joints)
TICKS = 400


def sine(n: int, seconds: float = 5.0) -> TrajectoryPoints:
    """0.05 rad, 1 Hz on every joint, points every 10 ms (a trajectory that needs torque)."""
    t = np.arange(0.0, seconds, 0.01)
    w = 2 * np.pi
    phase = np.arange(n) * 0.3
    arg = w * t[:, None] + phase
    return TrajectoryPoints(t, 0.05 * (np.sin(arg) - np.sin(phase)), 0.05 * w * np.cos(arg),
                            -0.05 * w * w * np.sin(arg))


class Taps:
    """Every torque the controller hands on, by stamp (wrapping whatever sink is set)."""

    def __init__(self, controller):
        self.torque = {}
        inner = controller.torque_sink

        def sink(stamp, torque):
            self.torque.setdefault(stamp, np.array(torque))
            if inner is not None:
                inner(stamp, torque)
        controller.torque_sink = sink


def can_nodes(context, sync_mode: str, controller_params=(), autostart: bool = False,
              bridge_params=()):
    """Controller + bridge over simulated drives on the buses of config/can_bridge.yaml, as
    ``bringup_can.make_can_nodes`` without the gain server (mode conventional; its schedule
    build took minutes on a loaded machine)."""
    from fj_control.can.settings import ManualClock
    from fj_control.nodes.can_bridge_node import CanBridgeNode
    from fj_control.nodes.controller_node import ControllerNode
    joints, channels = bringup_can.bridge_joints(ROBOT)
    lockstep = sync_mode == 'lockstep'
    manual = ManualClock()
    clock, sleep = (manual, manual.sleep) if lockstep else (time.monotonic, time.sleep)
    period = ROBOT.controller.period
    buses = {}
    for channel in dict.fromkeys(channels):
        index = [i for i, c in enumerate(channels) if c == channel]
        buses[channel] = bringup_can.SimulatedBus([joints[i] for i in index],
                                                  [ROBOT.joints[i] for i in index], period,
                                                  clock)
    controller = ControllerNode(context=context, start_parameter_services=False,
                                parameter_overrides=robot_overrides(ROBOT) + [
        Parameter('mode', value='conventional'), Parameter('use_sim_time', value=lockstep),
        Parameter('transport_delay_periods', value=1),
        Parameter('watchdog_periods', value=100_000)] + list(controller_params))
    relaxed = [] if lockstep else [Parameter('drive_rpdo_timeout', value=0.1),
                                   Parameter('drive_consumer_time', value=0.2),
                                   Parameter('producer_heartbeat_period', value=0.02)]
    bridge = CanBridgeNode(buses={c: b.bus for c, b in buses.items()}, clock=clock,
                           sleep=sleep, context=context, start_parameter_services=False,
                           parameter_overrides=bringup_can.bridge_overrides(
                               joints, channels, period, sync_mode, autostart) + relaxed
                           + list(bridge_params))
    return controller, bridge, buses


def _can_run(composed: bool):
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    controller, bridge, buses = can_nodes(context, 'lockstep')
    try:
        assert not controller.servo.submit(sine(N))
        for node in (controller, bridge):
            executor.add_node(node)
        if composed:
            loop = DirectLoop(controller, bridge)
            taps = Taps(controller)
            assert bridge.start(), bridge.fault    # autostart off here: started by hand
            spin_composed(threading.Event(), loop, (controller, bridge), executor,
                          until=lambda: bridge.tick >= TICKS, start=False)
        else:
            taps = Taps(controller)
            deadline = time.monotonic() + 60
            while executor.spin_once(timeout_sec=0.1) or True:
                if not bridge.started and bridge._encoder_pub.get_subscription_count() > 0:
                    assert bridge.start(), bridge.fault
                if bridge.tick >= TICKS:
                    break
                assert time.monotonic() < deadline, 'two-process lockstep hung'
        link = {c: np.array(b.plant.link) for c, b in buses.items()}
        return taps.torque, link, dict(bridge.counters), controller.servo.counters['ticks']
    finally:
        executor.shutdown()
        for node in (controller, bridge):
            node.destroy_node()
        for bus in buses.values():
            bus.close()
        rclpy.try_shutdown(context=context)


@pytest.fixture(scope='module')
def can_runs():
    return _can_run(False), _can_run(True)


def test_composed_can_gives_the_torques_of_two_nodes_over_dds(can_runs):
    (sep_torque, sep_link, sep_counters, _), (com_torque, com_link, com_counters, ticks) = \
        can_runs
    period_ns = round(ROBOT.controller.period * 1e9)
    stamps = [k * period_ns for k in range(TICKS)]
    sep = np.array([sep_torque[s] for s in stamps])
    com = np.array([com_torque[s] for s in stamps])
    assert np.abs(sep).max() > 1.0            # the sine needs torque: not a zero sequence
    np.testing.assert_array_equal(com, sep)   # bit for bit
    for channel in sep_link:                  # two buses (config/can_bridge.yaml)
        m = min(len(sep_link[channel]), len(com_link[channel]))
        assert m >= TICKS - 2
        np.testing.assert_array_equal(com_link[channel][:m], sep_link[channel][:m])
    assert len(sep_link) == 2
    # one controller tick per published sample (the last one still queued when the run
    # stopped), one torque per tick, none stale or repeated (nothing came twice over DDS)
    assert com_counters['stale_torques'] == 0 and com_counters['rejected_torques'] == 0
    assert com_counters['torques'] == ticks == com_counters['ticks'] - 1 == TICKS
    assert sep_counters['torques'] == TICKS


def _sim_run(composed: bool, ticks: int = 300):
    from fj_control.nodes.controller_node import ControllerNode
    from fj_control.nodes.plant_node import PlantNode
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    base = robot_overrides(ROBOT)
    plant = PlantNode(context=context, start_parameter_services=False,
                      parameter_overrides=base + [Parameter('sim_mode', value='lockstep'),
                                                  Parameter('autostart', value=False)])
    controller = ControllerNode(context=context, start_parameter_services=False,
                                parameter_overrides=base + [
                                    Parameter('mode', value='conventional'),
                                    Parameter('watchdog_periods', value=100_000),
                                    Parameter('use_sim_time', value=True)])
    try:
        assert not controller.servo.submit(sine(N))
        for node in (controller, plant):
            executor.add_node(node)
        if composed:
            loop = DirectLoop(controller, plant)
            taps = Taps(controller)
            plant.start()                           # autostart off here: started by hand
            spin_composed(threading.Event(), loop, (controller, plant), executor,
                          until=lambda: plant.tick >= ticks, start=False)
        else:
            taps = Taps(controller)
            deadline = time.monotonic() + 60
            while True:
                executor.spin_once(timeout_sec=0.1)
                if not plant.started and plant.encoders_subscribed:
                    plant.start()
                if plant.tick >= ticks:
                    break
                assert time.monotonic() < deadline, 'two-process lockstep hung'
        return taps.torque, plant.plant.link_angle.copy(), dict(plant.counters)
    finally:
        executor.shutdown()
        for node in (controller, plant):
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_composed_sim_gives_the_torques_of_two_nodes_over_dds():
    sep, sep_link, _ = _sim_run(False)
    com, com_link, counters = _sim_run(True)
    period_ns = round(ROBOT.controller.period * 1e9)
    a = np.array([sep[k * period_ns] for k in range(300)])
    b = np.array([com[k * period_ns] for k in range(300)])
    assert np.abs(a).max() > 1.0
    np.testing.assert_array_equal(b, a)
    np.testing.assert_array_equal(com_link, sep_link)
    assert counters['stale_torques'] == 0 and counters['rejected_torques'] == 0


def test_permutation_maps_by_name_and_rejects_other_joints():
    assert _permutation(['a', 'b'], ['a', 'b'], 'x') is None
    np.testing.assert_array_equal(_permutation(['b', 'a', 'c'], ['a', 'b', 'c'], 'x'),
                                  [1, 0, 2])
    with pytest.raises(ValueError, match='joints differ'):
        _permutation(['a', 'b'], ['a', 'c'], 'encoders')


SCRIPT = textwrap.dedent('''
    import json, sys
    from rclpy.parameter import Parameter
    from fj_control.nodes.composed import run_composed
    sys.path.insert(0, {test_dir!r})
    from test_composed import can_nodes, sine

    held = {{}}

    def build(context):
        # a loaded shared machine stalls a 1 kHz Python loop for 100s of ms: deadlines for
        # a liveness test (the drives' own RPDO deadline not written, 5 s heartbeat
        # consumer, torque commands fresh for 2 s)
        controller, bridge, buses = can_nodes(
            context, 'timer', autostart=True,
            bridge_params=[Parameter('drive_rpdo_timeout', value=0.0),
                           Parameter('drive_consumer_time', value=5.0),
                           Parameter('heartbeat_timeout', value=5.0),
                           Parameter('command_timeout_periods', value=2000)],
            controller_params=[Parameter('realtime.gc_freeze', value=True),
                               Parameter('realtime.switch_interval', value=0.0005),
                               Parameter('realtime.gc_collect_period', value=0.05),
                               Parameter('realtime.cpus', value=[4096])])
        assert not controller.servo.submit(sine(len(controller.robot.joints), 120.0))
        held.update(controller=controller, bridge=bridge, buses=buses)
        return controller, bridge

    run_composed(build, 'can_composed_test', sys.argv)
    buses = held['buses']
    drives = [d for b in buses.values() for d in b.drives.drives]
    print('RESULT ' + json.dumps({{
        'counters': held['bridge'].counters,
        'controller_ticks': held['controller'].servo.counters['ticks'],
        'statuswords': [d.statusword for d in drives],
        'drive_torques': [float(d.torque) for d in drives],
        'applied': [float(x) for b in buses.values() for x in b.drives.applied_torque],
    }}), flush=True)
    for b in buses.values():
        b.close()
''')


def test_composed_process_answers_in_the_cycle_and_stops_safely_on_sigint():
    from sensor_msgs.msg import JointState
    from rclpy.qos import QoSProfile

    from fj_control.can import cia402
    from fj_msgs_py import topics
    script = SCRIPT.format(test_dir=os.path.dirname(__file__))
    process = subprocess.Popen([sys.executable, '-c', script], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('observer', context=context)
    torques = []
    node.create_subscription(JointState, topics.TORQUE_COMMAND,
                             lambda m: torques.append(np.array(m.effort)),
                             QoSProfile(depth=10_000))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 240
        while sum(bool(np.any(t)) for t in torques) < 300:
            assert process.poll() is None, process.stderr.read()
            assert time.monotonic() < deadline, 'no motion torque from the composed process'
            executor.spin_once(timeout_sec=0.05)
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=60)
        # drain: one message per spin_once, and at 1 kHz the observer may be behind by
        # more than a few dozen; done when nothing arrived for 0.5 s
        quiet_since, seen = time.monotonic(), len(torques)
        while time.monotonic() - quiet_since < 0.5 and time.monotonic() < deadline + 60:
            executor.spin_once(timeout_sec=0.01)
            if len(torques) != seen:
                quiet_since, seen = time.monotonic(), len(torques)
    finally:
        if process.poll() is None:
            process.kill()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert process.returncode == 0, err
    result = json.loads(next(line for line in out.splitlines()
                             if line.startswith('RESULT '))[7:])
    c = result['counters']
    # every published sample answered directly: no old, stale or rejected torque; the
    # bridge took one torque per controller tick plus safe_stop's three zero torques
    assert c['old_torques'] == c['stale_torques'] == c['rejected_torques'] == 0
    assert result['controller_ticks'] > 300
    assert c['torques'] == result['controller_ticks'] + 3
    # exit: the last three published torques are zero (safe_stop), the drives hold
    # quick stop (or are disabled) with zero torque on the wire
    assert all(np.all(t == 0.0) for t in torques[-3:])
    assert result['drive_torques'] == [0.0] * len(result['drive_torques'])
    for word in result['statuswords']:
        assert cia402.decode_state(word) not in (cia402.State.OPERATION_ENABLED,), hex(word)
    # real-time options: applied ones at info, the impossible CPU refused with its cause
    assert 'real-time option gc_freeze applied' in err
    assert 'real-time option switch_interval applied' in err
    assert 'real-time option gc_collect_period applied' in err
    assert 'real-time option cpus' in err and 'refused by the system' in err


def test_tick_tasks_post_one_task_at_a_time_and_none_runs_after_close():
    """TickTasks: the queued tick as one executor task; a task left in the queue after
    close() does nothing; an exception of the tick comes out of check()."""
    from fj_control.nodes.composed import TickTasks

    class Loop:
        pending, ran, fail = False, 0, False

        def run_pending(self):
            self.ran += 1
            self.pending = False
            if self.fail:
                raise RuntimeError('tick failed')

    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    try:
        loop = Loop()
        tasks = TickTasks(loop, executor)
        tasks.post()                           # nothing queued: nothing posted
        executor.spin_once(timeout_sec=0.05)
        assert loop.ran == 0
        loop.pending = True
        tasks.post()
        tasks.post()                           # already posted: not twice
        for _ in range(3):
            executor.spin_once(timeout_sec=0.05)
        assert loop.ran == 1
        loop.pending, loop.fail = True, True
        tasks.post()
        executor.spin_once(timeout_sec=0.05)
        with pytest.raises(RuntimeError, match='tick failed'):
            tasks.check()
        tasks.check()                          # raised once
        loop.pending, loop.fail = True, False
        tasks.post()
        tasks.close()
        executor.spin_once(timeout_sec=0.05)
        assert loop.ran == 2 and loop.pending  # the stale task did nothing
    finally:
        executor.shutdown()
        rclpy.try_shutdown(context=context)
