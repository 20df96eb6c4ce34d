"""The CAN layout in real time, as shipped: gain server, controller, CAN bridge processes.

``launch/can.launch.py`` runs three processes; here the bridge's CAN buses are python-can
``virtual`` buses with the simulated CiA 402 drives in the bridge's process
(``bringup.can.SimulatedBus``, as ``fj-can run --realtime``), the bridge in ``timer``
mode (its 1 kHz timer is the control clock), the controller in mode ``robust`` with
``transport_delay_periods`` 1 (CST) following a slow sine, each process with the
EventsExecutor in a ``spin_once`` loop (the nodes' ``main()``).

The bridge is instrumented, not changed: its timer callback, its encoder publish and its
torque callback note ``perf_counter_ns``; encoder publish to torque arrival (matched by
stamp) is the latency, and a period is **late** when its torque had not arrived when the
next timer callback started. Beside it, the floor in the same layout (``bench.floor``,
three processes, the timer in one) and the ratios.

``python -m bench.can_loop --duration 20`` prints one run.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import floor
from .ros_loop import (_GcTimer, _cpu_seconds, _make_executor, _peak_rss_mb,
                       _stats, _stop, _wait_for)

ROOT = Path(__file__).resolve().parent.parent


def _timed_bridge(context, robot, capacity: int):
    from fj_control.bringup.can import SimulatedBus, bridge_joints, bridge_overrides
    from fj_control.nodes.can_bridge_node import CanBridgeNode
    from fj_msgs_py.convert import stamp_to_ns
    from rclpy.parameter import Parameter

    joints, channels = bridge_joints(robot)
    period = robot.controller.period
    buses = {}
    for channel in dict.fromkeys(channels):
        index = [i for i, c in enumerate(channels) if c == channel]
        buses[channel] = SimulatedBus([joints[i] for i in index],
                                      [robot.joints[i] for i in index], period, time.monotonic)

    class TimedBridge(CanBridgeNode):
        def __init__(self, **kwargs):
            self.t_tick = np.zeros(capacity, dtype=np.int64)
            self.t_pub = np.zeros(capacity, dtype=np.int64)
            self.t_recv = np.zeros(capacity, dtype=np.int64)
            self.count, self.ticks, self.index, self.first_torque = 0, 0, {}, False
            super().__init__(**kwargs)

        def _on_timer(self) -> None:
            if self.ticks < capacity:
                self.t_tick[self.ticks] = time.perf_counter_ns()
                self.ticks += 1
            super()._on_timer()

        def _publish_encoders(self, stamp_ns: int) -> None:
            if self.count < capacity:
                self.index[stamp_ns] = self.count
                self.t_pub[self.count] = time.perf_counter_ns()
                # the tick this publish belongs to (the timer callback just noted)
                self.tick_of[self.count] = self.ticks - 1
                self.count += 1
            super()._publish_encoders(stamp_ns)

        def _on_torque(self, msg) -> None:
            now = time.perf_counter_ns()
            k = self.index.pop(stamp_to_ns(msg.header.stamp), None)
            if k is not None:
                self.t_recv[k] = now
                self.first_torque = True
            super()._on_torque(msg)

    TimedBridge.tick_of = np.zeros(capacity, dtype=np.int64)
    relaxed = [Parameter('drive_rpdo_timeout', value=0.1),
               Parameter('drive_consumer_time', value=0.2),
               Parameter('producer_heartbeat_period', value=0.02)]
    return TimedBridge(buses={c: b.bus for c, b in buses.items()}, clock=time.monotonic,
                       sleep=time.sleep, context=context,
                       parameter_overrides=bridge_overrides(joints, channels, period, 'timer',
                                                            True) + relaxed), buses


def _child(args) -> int:
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from fj_control.core.params import load_robot
    from fj_control.nodes import robot_overrides, stop_on_signals

    stop = stop_on_signals()
    robot = load_robot()
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    total = args.warmup + args.duration
    capacity = int((total + 60.0) / robot.controller.period)
    bridge, buses = None, {}
    if args.role == 'controller':
        from fj_control.nodes.controller_node import ControllerNode
        node = ControllerNode(context=context, parameter_overrides=robot_overrides(robot) + [
            Parameter('transport_delay_periods', value=1)])
        from .ros_loop import _trajectory
        reason = node.servo.submit(_trajectory(len(robot.joints), total + 120.0))
        assert not reason, reason
    elif args.role == 'gain':
        from fj_control.nodes.gain_server_node import GainServerNode
        node = GainServerNode(context=context, parameter_overrides=robot_overrides(robot))
    else:
        node, buses = _timed_bridge(context, robot, capacity)
        bridge = node
    if args.realtime:
        from fj_control.nodes.realtime import RealtimeOptions, apply_realtime
        apply_realtime(RealtimeOptions(gc_freeze=True, fifo_priority=args.realtime),
                       node.get_logger())
    executor = _make_executor('events', context)
    executor.add_node(node)
    collector = _GcTimer()
    print('READY', flush=True)
    phase, start, t_start = 'waiting', 0, 0.0
    deadline = time.monotonic() + 120.0 + total
    try:
        while not stop.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.1)
            if bridge is None or phase == 'done':
                continue
            now = time.monotonic()
            if phase == 'waiting' and bridge.first_torque:
                phase, t_start = 'warmup', now + args.warmup
            elif phase == 'warmup' and now >= t_start:
                phase, start, t_start = 'window', bridge.count, now
                counters0 = dict(bridge.counters)
                print('WINDOW start', flush=True)
            elif phase == 'window' and now >= t_start + args.duration:
                phase = 'done'
                _write(args.result, bridge, start, bridge.count, counters0)
                print('WINDOW end', flush=True)
            if phase != 'done' and now > deadline:
                print('TIMEOUT', flush=True)
                return 2
    finally:
        Path(f'{args.result}.{args.role}.gc').write_text(json.dumps(collector.report()))
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        for bus in buses.values():
            bus.close()
        rclpy.try_shutdown(context=context)
    return 0


def _write(path: str, b, start: int, end: int, counters0: dict) -> None:
    k = np.arange(start, end - 1)
    tick = b.tick_of[k]
    ok = tick + 1 < b.ticks
    k, tick = k[ok], tick[ok]
    if k.size == 0:
        Path(path).write_text(json.dumps({'periods': 0, 'late': 0, 'missing': 0,
                                          'latency_ms': [], 'tick_interval_ms': [],
                                          'counters': dict(b.counters)}))
        return
    arrived = b.t_recv[k] != 0
    latency = (b.t_recv[k] - b.t_pub[k])[arrived] / 1e6
    late = ~arrived | (b.t_recv[k] > b.t_tick[tick + 1])
    Path(path).write_text(json.dumps({
        'periods': int(k.size), 'late': int(late.sum()), 'missing': int((~arrived).sum()),
        'latency_ms': latency.tolist(),
        'tick_interval_ms': (np.diff(b.t_tick[tick[0]:tick[-1] + 1]) / 1e6).tolist(),
        'counters': {key: b.counters[key] - counters0.get(key, 0) for key in b.counters}}))


def run(duration: float = 30.0, warmup: float = 3.0, domain: int = 155, realtime: int = 0
        ) -> dict:
    """The CAN layout for ``duration`` s: latency, late periods, CPU, GC, the counters."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               PYTHONDONTWRITEBYTECODE='1')
    with tempfile.TemporaryDirectory(prefix='fj_can_') as tmp:
        result = str(Path(tmp) / 'bridge.json')
        procs: dict[str, subprocess.Popen] = {}
        try:
            for role in ('gain', 'controller', 'bridge'):
                procs[role] = subprocess.Popen(
                    [sys.executable, '-m', 'bench.can_loop', '--child', role, '--duration',
                     str(duration), '--warmup', str(warmup), '--result', result,
                     '--realtime', str(realtime)], env=env, cwd=ROOT, stdout=subprocess.PIPE,
                    text=True)
                _wait_for(procs[role], 'READY', 120.0)
            _wait_for(procs['bridge'], 'WINDOW start', 120.0)
            cpu0 = {r: _cpu_seconds(p.pid) for r, p in procs.items()}
            t0 = time.monotonic()
            _wait_for(procs['bridge'], 'WINDOW end', duration + 60.0)
            wall = time.monotonic() - t0
            cpu = {r: 100 * (_cpu_seconds(p.pid) - cpu0[r]) / wall for r, p in procs.items()}
            rss = {r: _peak_rss_mb(p.pid) for r, p in procs.items()}
        finally:
            for p in procs.values():
                _stop(p)
        data = json.loads(Path(result).read_text())
        gc = {r: json.loads(Path(f'{result}.{r}.gc').read_text()) for r in procs
              if Path(f'{result}.{r}.gc').exists()}
    return {'periods': data['periods'], 'late': data['late'], 'missing': data['missing'],
            'latency_ms': _stats(data['latency_ms']),
            'tick_lateness': floor.lateness(np.cumsum([0] + [int(v * 1e6) for v in
                                                             data['tick_interval_ms']]), 1e-3),
            'counters': data['counters'], 'cpu_percent': cpu, 'peak_rss_mb': rss, 'gc': gc,
            'duration_s': duration, 'realtime': realtime}


def cycle_cost(cycles: int = 500, top: int = 8) -> dict:
    """The bridge's cycle (``_cycle``: SYNC, RPDOs, the simulated drives, TPDOs) called
    directly in this process, no executor: p50/p99 [us] and a cProfile by own time."""
    import cProfile
    import io
    import pstats

    import rclpy

    from fj_control.core.params import load_robot
    robot = load_robot()
    context = rclpy.Context()
    rclpy.init(context=context)
    bridge, buses = _timed_bridge(context, robot, 10)
    try:
        costs = np.empty(cycles)
        for i in range(cycles):
            t0 = time.perf_counter_ns()
            bridge._cycle(time.monotonic())
            costs[i] = (time.perf_counter_ns() - t0) / 1e3
        prof = cProfile.Profile()
        prof.enable()
        for _ in range(200):
            bridge._cycle(time.monotonic())
        prof.disable()
    finally:
        bridge.destroy_node()
        for bus in buses.values():
            bus.close()
        rclpy.try_shutdown(context=context)
    stream = io.StringIO()
    pstats.Stats(prof, stream=stream).sort_stats('tottime').print_stats(top)
    lines = [line for line in stream.getvalue().splitlines() if line.strip()]
    first = next(i for i, line in enumerate(lines) if line.lstrip().startswith('ncalls'))
    text = '\n'.join(lines[first:first + top + 1]).replace(str(ROOT) + '/', '')
    return {'p50_us': float(np.median(costs)), 'p99_us': float(np.percentile(costs, 99)),
            'profile': text}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--child', default='')
    parser.add_argument('--duration', type=float, default=20.0)
    parser.add_argument('--warmup', type=float, default=3.0)
    parser.add_argument('--result', default='')
    parser.add_argument('--realtime', type=int, default=0)
    parser.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', 155)))
    args = parser.parse_args(argv)
    if args.child:
        args.role = args.child
        return _child(args)
    loop = run(args.duration, args.warmup, args.domain, args.realtime)
    base = floor.run(3, args.duration, 2.0, domain=args.domain, realtime=args.realtime)
    print(json.dumps({'can_loop': {k: v for k, v in loop.items() if k != 'gc'},
                      'floor': {k: v for k, v in base.items() if k != 'gc'}}, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
