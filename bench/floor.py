"""The machine's floor for a 1 kHz loop: a bare rclpy timer, nothing else, same layout.

The loops of ``ros_loop`` and ``can_loop`` are clocked by an rclpy timer at the period
(the plant node's real-time tick, the CAN bridge's cycle) spun by the EventsExecutor in a
``spin_once`` loop, at normal priority, beside one or two other ROS processes. The floor
is exactly that with an empty callback: process 0 runs the timer (the callback only notes
``perf_counter_ns``), the others (``processes - 1``) spin an executor with an idle node,
as the controller and gain server processes do between messages.

Lateness of a callback: how much more than one period after the previous callback it
starts, ``L_k = t_k - t_(k-1) - T`` (the wake-up lateness of a sleep loop; the timer of
the EventsExecutor is not anchored to a grid, so a late tick shifts the later ones). A
**late period** is a callback more than half a period late (``L_k > T/2``; a skipped
period shows as ``L_k ~ T``): the measure of the issue's bare sleep loop ("> 0.5 ms late").
Also reported: periods lost (the window over T minus the callbacks).

``python -m bench.floor --processes 3 --duration 10`` prints one run.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _child(args) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from fj_control.nodes import stop_on_signals

    from .ros_loop import _GcTimer, _make_executor
    stop = stop_on_signals()
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(f'floor_{args.role}', context=context)
    capacity = int((args.warmup + args.duration + 30) / args.period)
    ticks = np.zeros(capacity, dtype=np.int64)
    count = [0]
    if args.role == 'timer':
        def tick():
            if count[0] < capacity:
                ticks[count[0]] = time.perf_counter_ns()
                count[0] += 1
        node.create_timer(args.period, tick)
    if args.realtime:
        from fj_control.nodes.realtime import RealtimeOptions, apply_realtime
        apply_realtime(RealtimeOptions(gc_freeze=True, fifo_priority=args.realtime),
                       node.get_logger())
    executor = _make_executor(args.executor, context)
    executor.add_node(node)
    collector = _GcTimer()
    print('READY', flush=True)
    end = time.monotonic() + args.warmup + args.duration
    start_count = None
    try:
        while not stop.is_set() and context.ok():
            executor.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            if start_count is None and now >= end - args.duration:
                start_count = count[0]
            if args.role == 'timer' and now >= end:
                break
    finally:
        if args.role == 'timer':
            Path(args.result).write_text(json.dumps({
                'ticks_ns': ticks[start_count or 0:count[0]].tolist(), 'period_s': args.period,
                'gc': collector.report()}))
            print('DONE', flush=True)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return 0


def lateness(ticks_ns, period_s: float) -> dict:
    """Wake-up lateness ``L_k = t_k - t_(k-1) - T`` [ms] and late periods (``L_k > T/2``)."""
    t = np.asarray(ticks_ns, dtype=np.int64)
    if t.size < 2:
        return {'periods': int(t.size), 'late': 0, 'lost': 0, 'p50_ms': math.nan,
                'p99_ms': math.nan, 'max_ms': math.nan}
    late_ms = np.diff(t) / 1e6 - period_s * 1e3
    window = (t[-1] - t[0]) / 1e9
    return {'periods': int(late_ms.size), 'late': int((late_ms > 0.5 * period_s * 1e3).sum()),
            'lost': int(round(window / period_s)) - int(late_ms.size),
            'p50_ms': float(np.percentile(late_ms, 50)),
            'p99_ms': float(np.percentile(late_ms, 99)), 'max_ms': float(late_ms.max())}


def run(processes: int = 2, duration: float = 20.0, warmup: float = 2.0, period: float = 1e-3,
        executor: str = 'events', domain: int = 150, realtime: int = 0) -> dict:
    """One floor run: the timer process plus ``processes - 1`` idle ones (own ROS domain)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               PYTHONDONTWRITEBYTECODE='1')
    with tempfile.TemporaryDirectory(prefix='fj_floor_') as tmp:
        result = str(Path(tmp) / 'floor.json')
        procs = []
        try:
            for i in range(processes):
                role = 'timer' if i == processes - 1 else 'idle'
                cmd = [sys.executable, '-m', 'bench.floor', '--child', '--role', role,
                       '--duration', str(duration), '--warmup', str(warmup), '--period',
                       str(period), '--executor', executor, '--result', result,
                       '--realtime', str(realtime)]
                procs.append(subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                                              text=True))
                while not procs[-1].stdout.readline().startswith('READY'):
                    if procs[-1].poll() is not None:
                        raise RuntimeError('floor child exited before READY')
            procs[-1].wait(timeout=warmup + duration + 120)
        finally:
            for p in procs:
                if p.poll() is None:
                    p.terminate()
                    p.wait(timeout=10)
        data = json.loads(Path(result).read_text())
    out = lateness(data['ticks_ns'], data['period_s'])
    out.update(processes=processes, duration_s=duration, executor=executor, gc=data['gc'],
               realtime=realtime)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--child', action='store_true')
    parser.add_argument('--role', default='timer')
    parser.add_argument('--processes', type=int, default=2)
    parser.add_argument('--duration', type=float, default=10.0)
    parser.add_argument('--warmup', type=float, default=2.0)
    parser.add_argument('--period', type=float, default=1e-3)
    parser.add_argument('--executor', default='events')
    parser.add_argument('--result', default='')
    parser.add_argument('--realtime', type=int, default=0,
                        help='SCHED_FIFO priority and gc.freeze() (0: off)')
    parser.add_argument('--domain', type=int, default=int(os.environ.get('ROS_DOMAIN_ID', 150)))
    args = parser.parse_args(argv)
    if args.child:
        return _child(args)
    print(json.dumps(run(args.processes, args.duration, args.warmup, args.period,
                         args.executor, args.domain, args.realtime), indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
