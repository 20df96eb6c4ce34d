"""The 1 kHz control loop over ROS: encoder-to-torque latency, late periods, CPU, memory.

A 6-joint plant node in real-time mode (timer at the period, zero-order hold) and the
controller node (mode ``robust``, following a slow dense quintic trajectory) run in
subprocesses, or both in one process (``combined``), each with its own ROS domain on
loopback, or in one process coupled by ``nodes.composed.DirectLoop`` (``composed_direct``,
as ``sim_composed`` and fj-sim's sec. 4.1/4.2 runs: the torque is a direct call, the topics are
still published). The plant is instrumented, not changed: the encoder publisher is wrapped
to note the time just before each ``publish`` and the torque callback (``composed_direct``:
``apply_torque``) notes the time it runs; the pair with the same stamp gives the
encoder-to-torque latency *at the plant*.
A period is late when its torque had not arrived when the next tick's timer callback
started (then the plant steps with the previous torque; the node's own
``late_torques`` counter must agree). CPU of each process over the measured window
comes from ``/proc/<pid>/stat`` (all threads, incl. DDS), peak RSS from ``VmHWM``, and
each process reports its garbage-collector passes (``gc.callbacks``).

Also here: :func:`lockstep` (the plant in lockstep mode: simulated seconds per wall
second) and :func:`idle_cpu` (a controller process spinning with no traffic).

``python -m bench.ros_loop --config events --duration 10`` runs one configuration and
prints its figures (``--lockstep``, ``--idle`` for the others; ``--breakdown --duration
5000``: the parts of a composed lockstep tick, :func:`tick_breakdown`); ``bench.run_all`` calls
:func:`run`, :func:`lockstep` and :func:`idle_cpu`.
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CLK_TCK = os.sysconf('SC_CLK_TCK')


@dataclass(frozen=True)
class Config:
    """One way to run the loop."""

    name: str
    executor: str            # 'single' (SingleThreadedExecutor) or 'events' (EventsExecutor)
    combined: bool = False   # plant and controller in one process, one executor
    pin: bool = False        # plant on CPU 0, controller on CPU 1 (sched_setaffinity)
    description: str = ''
    realtime: int = 0        # SCHED_FIFO priority + gc.freeze() in every process (0: off)
    direct: bool = False     # combined, coupled by nodes.composed.DirectLoop (no DDS hop)


#: CPU of each process when a configuration pins them.
PIN = {'plant': 0, 'controller': 1}

CONFIGS = {c.name: c for c in (
    Config('single', 'single', description='two processes, SingleThreadedExecutor each '
           '(the nodes\' main() before this issue)'),
    Config('events', 'events', description='two processes, EventsExecutor each (the nodes\' '
           'main() now)'),
    Config('combined_single', 'single', True, description='one process, both nodes in one '
           'SingleThreadedExecutor'),
    Config('combined_events', 'events', True, description='one process, both nodes in one '
           'EventsExecutor'),
    Config('events_fifo', 'events', realtime=50, description='as events, every process at '
           'SCHED_FIFO 50 with gc.freeze() after start-up (fj_control.nodes.realtime)'),
    Config('composed_direct', 'events', True, direct=True, description='one process, '
           'EventsExecutor, plant and controller coupled by nodes.composed.DirectLoop '
           '(sim_composed: no DDS hop in the loop; the topics are still published)'),
    Config('events_pinned', 'events', pin=True, description='as events, plant pinned to CPU 0 '
           'and the controller to CPU 1 (not run by make bench: no gain seen here)'),
)}
#: The configurations ``make bench`` runs, and the one its headline figures come from.
BENCH_CONFIGS = ('single', 'events', 'combined_single', 'combined_events', 'events_fifo',
                 'composed_direct')
HEADLINE = 'events'


# ------------------------------------------------------------------- children ---

def _ros_env(domain: int) -> dict:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               PYTHONDONTWRITEBYTECODE='1')
    return env


def _make_executor(kind: str, context):
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


def _trajectory(n: int, seconds: float):
    """A slow sine on every joint (0.05 rad, 0.5 Hz), dense quintic points every 10 ms."""
    from fj_control.core.trajectory import TrajectoryPoints
    t = np.arange(0.0, seconds, 0.01)
    w = 2 * math.pi * 0.5
    phase = np.arange(n) * 0.3
    arg = w * t[:, None] + phase
    amp = 0.05
    return TrajectoryPoints(t, amp * (np.sin(arg) - np.sin(phase)), amp * w * np.cos(arg),
                            -amp * w * w * np.sin(arg))


class _TimedPublisher:
    """Wraps a publisher: notes ``perf_counter_ns`` just before each publish."""

    def __init__(self, publisher, on_publish):
        self._publisher, self._on_publish = publisher, on_publish

    def publish(self, msg) -> None:
        self._on_publish(msg)
        self._publisher.publish(msg)

    def __getattr__(self, name):
        return getattr(self._publisher, name)


def _timed_plant(context, robot, capacity: int, sim_mode: str = 'realtime'):
    """A PlantNode that records tick, publish and torque-arrival times per tick."""
    from rclpy.parameter import Parameter

    from fj_control.nodes import robot_overrides
    from fj_control.nodes.plant_node import PlantNode
    from fj_msgs_py.convert import stamp_to_ns

    class TimedPlant(PlantNode):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            self.t_tick = np.zeros(capacity, dtype=np.int64)
            self.t_pub = np.zeros(capacity, dtype=np.int64)
            self.t_recv = np.zeros(capacity, dtype=np.int64)     # 0: never arrived
            self.count = 0
            self.index: dict[int, int] = {}
            self.first_torque = False
            self.direct = False     # set when a DirectLoop hands torques to apply_torque
            self._encoder_pub = _TimedPublisher(self._encoder_pub, self._noted_publish)

        def _realtime_tick(self) -> None:
            if self.count < capacity:
                self.t_tick[self.count] = time.perf_counter_ns()
            super()._realtime_tick()

        def _noted_publish(self, msg) -> None:
            if self.count < capacity:
                self.index[self.tick_ns] = self.count      # the stamp being published
                self.t_pub[self.count] = time.perf_counter_ns()
                self.count += 1

        def _note_torque(self, stamp_ns: int, now: int) -> None:
            k = self.index.pop(stamp_ns, None)
            if k is not None:
                self.t_recv[k] = now
                self.first_torque = True

        def _on_torque(self, msg) -> None:
            self._note_torque(stamp_to_ns(msg.header.stamp), time.perf_counter_ns())
            super()._on_torque(msg)

        def apply_torque(self, stamp, effort) -> None:
            if self.direct:          # no torque message: the controller calls this directly
                self._note_torque(int(stamp), time.perf_counter_ns())
            super().apply_torque(stamp, effort)

    overrides = robot_overrides(robot) + [Parameter('sim_mode', value=sim_mode)]
    return TimedPlant(context=context, parameter_overrides=overrides)


def _controller(context, robot, seconds: float, sim_mode: str = 'realtime'):
    from rclpy.parameter import Parameter

    from fj_control.nodes import robot_overrides
    from fj_control.nodes.controller_node import ControllerNode
    overrides = robot_overrides(robot)
    if sim_mode == 'lockstep':   # as the bring-up: sim time, a watchdog longer than any tick
        overrides += [Parameter('use_sim_time', value=True),
                      Parameter('watchdog_periods', value=2000)]
    node = ControllerNode(context=context, parameter_overrides=overrides)
    reason = node.servo.submit(_trajectory(len(robot.joints), seconds))
    assert not reason, reason
    return node


class _GcTimer:
    """Wall time of the garbage collector's passes (via ``gc.callbacks``), per generation."""

    def __init__(self):
        self.count, self.total, self.longest, self._start = [0, 0, 0], [0.0] * 3, [0.0] * 3, 0
        gc.callbacks.append(self)

    def __call__(self, phase, info) -> None:
        if phase == 'start':
            self._start = time.perf_counter_ns()
            return
        gen, ms = info['generation'], (time.perf_counter_ns() - self._start) / 1e6
        self.count[gen] += 1
        self.total[gen] += ms
        self.longest[gen] = max(self.longest[gen], ms)

    def report(self) -> dict:
        return {'count': list(self.count), 'total_ms': self.total, 'max_ms': self.longest}


def _callbacks(ticks: int) -> dict:
    """In one process, no executor: the cost of the controller's encoder callback and the
    plant's real-time tick (step + publishes), called directly, and of a torque callback."""
    import rclpy

    from fj_control.core.params import load_robot
    from fj_msgs_py.convert import make_joint_state

    robot = load_robot()
    context = rclpy.Context()
    rclpy.init(context=context)
    controller = _controller(context, robot, ticks * robot.controller.period + 10.0)
    plant = _timed_plant(context, robot, ticks + 10)
    msg = make_joint_state(robot.names, 0, position=np.zeros(len(robot.names)),
                           velocity=np.zeros(len(robot.names)))
    torque = make_joint_state(robot.names, 0, effort=np.full(len(robot.names), 0.1))
    clock = time.perf_counter_ns
    out = {name: np.empty(ticks) for name in ('controller', 'plant_tick', 'plant_torque')}
    try:
        for i in range(ticks):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod((i + 1) * 1_000_000,
                                                                    1_000_000_000)
            t0 = clock()
            controller._on_encoders(msg)
            t1 = clock()
            plant._realtime_tick()
            t2 = clock()
            torque.header.stamp = msg.header.stamp
            plant._on_torque(torque)
            t3 = clock()
            out['controller'][i], out['plant_tick'][i], out['plant_torque'][i] = \
                t1 - t0, t2 - t1, t3 - t2
    finally:
        controller.destroy_node()
        plant.destroy_node()
        rclpy.try_shutdown(context=context)
    return {name: _stats(v / 1e3) for name, v in out.items()}    # us


def callback_cost(ticks: int = 5000, domain: int = 169) -> dict:
    """:func:`_callbacks` in a fresh process of its own: {name: {p50, p99, ...}} [us]."""
    cmd = [sys.executable, '-m', 'bench.ros_loop', '--child', 'callbacks', '--duration',
           str(ticks)]
    done = subprocess.run(cmd, env=_ros_env(domain), capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parent.parent, timeout=300, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _breakdown(ticks: int) -> dict:
    """In one process: the composed lockstep loop (``DirectLoop``, EventsExecutor, tick
    tasks, as ``sim_composed``) run for ``ticks`` ticks with its parts timed by wrappers
    (inclusive wall times, so nested entries overlap; the wrappers add ~15 %).
    {'us_per_tick': ..., 'parts': {name: median us}}."""
    import functools

    import rclpy
    from rclpy.experimental import EventsExecutor

    from fj_control.core.params import load_robot
    from fj_control.nodes import composed

    robot = load_robot()
    context = rclpy.Context()
    rclpy.init(context=context)
    controller = _controller(context, robot, 20 * ticks * robot.controller.period + 60.0,
                             'lockstep')
    plant = _timed_plant(context, robot, 10, 'lockstep')
    loop = composed.DirectLoop(controller, plant)
    clock = time.perf_counter_ns
    parts: dict[str, list] = {}

    def timed(obj, attribute: str, label: str) -> None:
        inner = getattr(obj, attribute)
        parts[label] = []

        @functools.wraps(inner)
        def call(*a, **k):
            t0 = clock()
            try:
                return inner(*a, **k)
            finally:
                parts[label].append(clock() - t0)
        setattr(obj, attribute, call)

    timed(controller.servo, 'on_encoder', 'Servo.on_encoder')
    timed(controller.jtc_state, 'on_tick', '~/controller_state (fill + publish)')
    timed(controller.follow_joint_trajectory, 'on_tick', 'FollowJointTrajectory on_tick')
    timed(plant.plant, 'step', 'plant step')
    if loop._time_source is not None:
        timed(loop._time_source, 'clock_callback', 'TimeSource.clock_callback')
    for node, attribute, label in ((controller, '_torque_pub', 'publish torque'),
                                   (controller, '_state_pub', 'publish controller state'),
                                   (plant, '_clock_pub', 'publish /clock'),
                                   (plant, '_encoder_pub', 'publish encoders'),
                                   (plant, '_link_pub', 'publish link state')):
        timed(getattr(node, attribute), 'publish', label)
    timed(controller, 'on_encoder_sample', 'on_encoder_sample (incl. the plant via the sink)')
    timed(plant, '_publish_tick', 'plant _publish_tick (incl. queueing the next sample)')
    timed(loop, 'run_pending', 'one tick: DirectLoop.run_pending')
    executor = EventsExecutor(context=context)
    for node in (controller, plant):
        executor.add_node(node)
    tasks = composed.TickTasks(loop, executor)
    parts['executor turn: spin_once (incl. the tick task)'] = turns = []

    def run(n: int) -> float:
        first, t0 = plant.tick, time.perf_counter()
        while plant.tick - first < n:
            tasks.post()
            a = clock()
            executor.spin_once(timeout_sec=0.1)
            turns.append(clock() - a)
            tasks.check()
        return time.perf_counter() - t0
    try:
        loop.start()
        run(1000)                    # warm (compiled kernels, caches)
        for values in parts.values():
            values.clear()
        wall = run(ticks)
    finally:
        tasks.close()
        executor.shutdown()
        controller.destroy_node()
        plant.destroy_node()
        rclpy.try_shutdown(context=context)
    return {'us_per_tick': wall / ticks * 1e6,
            'realtime_factor': ticks * robot.controller.period / wall,
            'parts': {name: {'us': float(np.median(v)) / 1e3, 'per_tick': len(v) / ticks}
                      for name, v in parts.items() if v}}


def tick_breakdown(ticks: int = 5000, domain: int = 168) -> dict:
    """:func:`_breakdown` in a fresh process of its own."""
    cmd = [sys.executable, '-m', 'bench.ros_loop', '--child', 'breakdown', '--duration',
           str(ticks)]
    done = subprocess.run(cmd, env=_ros_env(domain), capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parent.parent, timeout=300, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _child(args) -> int:
    """One benchmark process: ``plant``, ``controller`` or ``both`` (combined).

    Prints READY once spinning; the plant prints ``WINDOW start`` / ``WINDOW end`` around
    the measured window and writes its records to ``args.result``; every child writes its
    garbage-collector figures to ``args.result + '.<role>.gc'`` when it stops (SIGTERM).
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from fj_control.core.params import load_robot
    from fj_control.nodes import stop_on_signals

    stop = stop_on_signals()
    robot = load_robot()
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    total = args.warmup + args.duration
    capacity = int((total + 30.0) / robot.controller.period) + 1000
    nodes = []
    lockstep = args.sim == 'lockstep'
    if lockstep:   # ticks come as fast as the loop goes: record as many
        capacity *= 20
    if args.child in ('controller', 'both'):
        # a trajectory longer than the run (lockstep may run up to ~20x real time)
        nodes.append(_controller(context, robot, (20 if lockstep else 1) * total + 60.0,
                                 args.sim))
    plant = None
    if args.child in ('plant', 'both'):
        plant = _timed_plant(context, robot, capacity, args.sim)
        nodes.append(plant)
    loop = tasks = None
    executor = _make_executor(args.executor, context)
    if args.direct:   # sim_composed's coupling (nodes/composed.py)
        from fj_control.nodes import composed
        loop = composed.DirectLoop(nodes[0], plant)
        plant.direct = True
        tasks = composed.TickTasks(loop, executor) if hasattr(composed, 'TickTasks') else None
    for node in nodes:
        executor.add_node(node)
    if args.realtime:
        from fj_control.nodes.realtime import RealtimeOptions, apply_realtime
        apply_realtime(RealtimeOptions(gc_freeze=True, fifo_priority=args.realtime),
                       nodes[0].get_logger())
    collector = _GcTimer()
    print('READY', flush=True)
    if args.spin == 'blocking':   # executor.spin(): for the idle figure only (it never returns)
        executor.spin()
    deadline = time.monotonic() + args.startup_timeout + total
    phase, start, counters0, t_start = 'waiting', 0, {}, 0.0
    if loop is not None:
        loop.start()
    try:
        while not stop.is_set() and context.ok():
            if tasks is not None:     # as nodes.composed.spin_composed
                tasks.post()
                executor.spin_once(timeout_sec=0.1)
                tasks.check()
            elif loop is not None:     # spin_composed before TickTasks (for comparisons)
                executor.spin_once(timeout_sec=0.0 if loop.pending else 0.1)
                loop.run_pending()
            else:
                executor.spin_once(timeout_sec=0.1)
            if plant is None or phase == 'done':
                continue
            now = time.monotonic()
            if phase == 'waiting' and plant.first_torque:
                phase, t_start = 'warmup', now + args.warmup
            elif phase == 'warmup' and now >= t_start:
                phase, counters0 = 'window', dict(plant.counters)
                start = plant.tick if lockstep else plant.count
                t_start = time.monotonic()
                print('WINDOW start', flush=True)
            elif phase == 'window' and now >= t_start + args.duration:
                phase = 'done'
                if lockstep:
                    Path(args.result).write_text(json.dumps({
                        'ticks': plant.tick - start, 'wall_s': time.monotonic() - t_start,
                        'resends': plant.counters['resends'] - counters0['resends'],
                        'period_s': robot.controller.period}))
                else:
                    _write_plant_result(args.result, plant, start, plant.count, counters0)
                print('WINDOW end', flush=True)
            if phase != 'done' and now > deadline:
                print('TIMEOUT', flush=True)
                return 2
    finally:
        Path(f'{args.result}.{args.child}.gc').write_text(json.dumps(collector.report()))
        executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    return 0


def _write_plant_result(path: str, plant, start: int, end: int, counters0: dict) -> None:
    # period k is judged at tick k + 1: use periods start .. end - 2 (all have a next tick)
    k = np.arange(start, end - 1)
    arrived = plant.t_recv[k] != 0
    latency = (plant.t_recv[k] - plant.t_pub[k])[arrived] / 1e6          # ms
    tick_to_torque = (plant.t_recv[k] - plant.t_tick[k])[arrived] / 1e6
    late = ~arrived | (plant.t_recv[k] > plant.t_tick[k + 1])
    ticks = np.diff(plant.t_tick[start:end]) / 1e6
    result = {
        'periods': int(k.size),
        'late': int(late.sum()),
        'missing': int((~arrived).sum()),
        'node_late_torques': plant.counters['late_torques'] - counters0['late_torques'],
        'latency_ms': latency.tolist(),
        'tick_to_torque_ms': tick_to_torque.tolist(),
        'tick_interval_ms': ticks.tolist(),
    }
    Path(path).write_text(json.dumps(result))


# --------------------------------------------------------------------- parent ---

def _cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` (all threads) [s]."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _peak_rss_mb(pid: int) -> float:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmHWM:'):
            return int(line.split()[1]) / 1024.0
    return math.nan


def _spawn(role: str, config: Config, domain: int, duration: float, warmup: float,
           result: str, spin: str = 'once', sim: str = 'realtime') -> subprocess.Popen:
    cmd = [sys.executable, '-m', 'bench.ros_loop', '--child', role, '--executor',
           config.executor, '--duration', str(duration), '--warmup', str(warmup), '--result',
           result, '--spin', spin, '--sim', sim]
    if config.pin and role in PIN:
        cmd += ['--cpu', str(PIN[role])]
    if config.realtime:
        cmd += ['--realtime', str(config.realtime)]
    if config.direct:
        cmd += ['--direct']
    return subprocess.Popen(cmd, env=_ros_env(domain), stdout=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parent.parent)


def _wait_for(proc: subprocess.Popen, word: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f'benchmark child exited (rc {proc.poll()}) before {word!r}')
        if line.startswith(word):
            return
        if line.startswith('TIMEOUT'):
            raise RuntimeError(f'benchmark child timed out before {word!r}')
    raise RuntimeError(f'no {word!r} from the benchmark child within {timeout:g} s')


def _stop(proc: subprocess.Popen, grace: float = 10.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _stats(values) -> dict:
    a = np.asarray(values, dtype=float)
    if a.size == 0:
        return {'p50': math.nan, 'p99': math.nan, 'p999': math.nan, 'max': math.nan}
    p50, p99, p999 = np.percentile(a, [50, 99, 99.9])
    return {'p50': float(p50), 'p99': float(p99), 'p999': float(p999), 'max': float(a.max())}


def _measure(config: Config, duration: float, warmup: float, domain: int, sim: str):
    """Start the processes of ``config``, measure the window; (plant data, per-process figures)."""
    with tempfile.TemporaryDirectory(prefix='fj_bench_') as tmp:
        result_file = str(Path(tmp) / 'plant.json')
        procs: dict[str, subprocess.Popen] = {}
        try:
            if config.combined:
                procs['both'] = _spawn('both', config, domain, duration, warmup, result_file,
                                       sim=sim)
                plant = procs['both']
            else:
                procs['controller'] = _spawn('controller', config, domain, duration, warmup,
                                             result_file, sim=sim)
                _wait_for(procs['controller'], 'READY', 60.0)
                procs['plant'] = _spawn('plant', config, domain, duration, warmup, result_file,
                                        sim=sim)
                plant = procs['plant']
            _wait_for(plant, 'WINDOW start', 120.0)
            cpu0 = {role: _cpu_seconds(p.pid) for role, p in procs.items()}
            t0 = time.monotonic()
            _wait_for(plant, 'WINDOW end', duration + 60.0)
            wall = time.monotonic() - t0
            cpu = {role: (_cpu_seconds(p.pid) - cpu0[role]) / wall for role, p in procs.items()}
            rss = {role: _peak_rss_mb(p.pid) for role, p in procs.items()}
        finally:
            for proc in procs.values():
                _stop(proc)
        data = json.loads(Path(result_file).read_text())
        collector = {role: json.loads(Path(f'{result_file}.{role}.gc').read_text())
                     for role in procs if Path(f'{result_file}.{role}.gc').is_file()}
    figures = {'cpu_percent': {role: 100.0 * v for role, v in cpu.items()},
               'peak_rss_mb': rss, 'gc': collector}
    return data, figures


def run(config: Config | str, duration: float = 60.0, warmup: float = 2.0,
        domain: int = 171) -> dict:
    """Run one configuration in real time for ``duration`` s (after ``warmup`` s of loop)."""
    config = CONFIGS[config] if isinstance(config, str) else config
    data, figures = _measure(config, duration, warmup, domain, 'realtime')
    return {
        'config': config.name, 'description': config.description, 'duration_s': duration,
        'periods': data['periods'], 'late': data['late'], 'missing': data['missing'],
        'node_late_torques': data['node_late_torques'],
        'latency_ms': _stats(data['latency_ms']),
        'tick_to_torque_ms': _stats(data['tick_to_torque_ms']),
        'tick_interval_ms': _stats(data['tick_interval_ms']),
        **figures,
    }


def lockstep(config: Config | str, duration: float = 5.0, warmup: float = 1.0,
             domain: int = 172) -> dict:
    """Lockstep simulation speed of ``config``: simulated seconds per wall second."""
    config = CONFIGS[config] if isinstance(config, str) else config
    data, figures = _measure(config, duration, warmup, domain, 'lockstep')
    return {'config': config.name, 'description': config.description,
            'ticks': data['ticks'], 'wall_s': data['wall_s'], 'resends': data['resends'],
            'ticks_per_s': data['ticks'] / data['wall_s'],
            'realtime_factor': data['ticks'] * data['period_s'] / data['wall_s'], **figures}


def idle_cpu(executor: str, spin: str = 'once', seconds: float = 5.0, domain: int = 170) -> float:
    """CPU [% of one core] of a controller process spinning with no traffic at all.

    ``spin`` 'once': the nodes' loop (``spin_once(timeout_sec=0.1)`` until stopped);
    'blocking': ``executor.spin()``.
    """
    config = Config('idle', executor)
    with tempfile.TemporaryDirectory(prefix='fj_bench_') as tmp:
        proc = _spawn('controller', config, domain, seconds, 0.0, str(Path(tmp) / 'idle'), spin)
        try:
            _wait_for(proc, 'READY', 60.0)
            time.sleep(2.0)     # past start-up and DDS discovery
            cpu0, t0 = _cpu_seconds(proc.pid), time.monotonic()
            time.sleep(seconds)
            return 100.0 * (_cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - t0)
        finally:
            _stop(proc, grace=2.0)   # a blocking spin() does not see SIGTERM: killed


IDLE_CASES = (('single', 'once'), ('events', 'once'), ('single', 'blocking'),
              ('events', 'blocking'))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--config', default='single', choices=list(CONFIGS))
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--warmup', type=float, default=2.0)
    parser.add_argument('--domain', type=int, default=171)
    parser.add_argument('--idle', action='store_true', help='idle CPU of each executor instead')
    parser.add_argument('--lockstep', action='store_true', help='lockstep speed instead')
    parser.add_argument('--breakdown', action='store_true',
                        help='the parts of a composed lockstep tick instead')
    parser.add_argument('--child', choices=('plant', 'controller', 'both', 'callbacks',
                                            'breakdown'),
                        help=argparse.SUPPRESS)
    parser.add_argument('--executor', default='single', help=argparse.SUPPRESS)
    parser.add_argument('--spin', default='once', help=argparse.SUPPRESS)
    parser.add_argument('--sim', default='realtime', help=argparse.SUPPRESS)
    parser.add_argument('--cpu', type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument('--realtime', type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument('--direct', action='store_true', help=argparse.SUPPRESS)
    parser.add_argument('--result', help=argparse.SUPPRESS)
    parser.add_argument('--startup-timeout', type=float, default=60.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child == 'callbacks':
        print(json.dumps(_callbacks(int(args.duration))))
        return 0
    if args.child == 'breakdown':
        print(json.dumps(_breakdown(int(args.duration))))
        return 0
    if args.breakdown:
        print(json.dumps(tick_breakdown(int(args.duration), args.domain), indent=2))
        return 0
    if args.child:
        if args.cpu is not None:
            os.sched_setaffinity(0, {args.cpu})
        return _child(args)
    if args.idle:
        print({f'{ex} {spin}': round(idle_cpu(ex, spin, args.duration, args.domain), 1)
               for ex, spin in IDLE_CASES})
        return 0
    measure = lockstep if args.lockstep else run
    print(json.dumps(measure(args.config, args.duration, args.warmup, args.domain), indent=2))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
