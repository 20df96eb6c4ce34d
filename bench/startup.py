"""Start-up of the gain server: wall time from ``Popen`` to its first gains on the topic.

The node (``python -m fj_control.nodes.gain_server_node``, the shipped configuration) is
started in a fresh process of its own ROS domain, three ways: ``cold`` (its schedule cache,
``schedule_cache_dir``, an empty directory: every LMI solved, then the cache written),
``warm`` (the same directory again: a hit) and ``cache_file`` (the node's ``cache_file``
parameter, filled by a previous start). A subscriber in this process (latched QoS) notes
when the first ``ROBUST_GAINS`` message arrives; the node's own log line (seconds from
its process start to the first publish, and the source of the schedules) is kept too.
Also: the import time of the modules the node needs, each in a fresh interpreter.

``python -m bench.startup`` prints the figures.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODULES = ('rclpy', 'numba', 'cvxpy', 'scipy.signal', 'fj_control.core.servo',
           'fj_control.nodes.gain_server_node')


_UP = re.compile(r'gains \((\w+)\) published ([0-9.]+) s after the process started')


def _first_gains(env: dict, args: list[str], timeout: float) -> dict:
    """Seconds from Popen to the first gains message (nan on timeout), and the node's own
    figure (process start to publish) with the source it names."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from fj_msgs_py import qos, topics

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('startup_probe', context=context)
    got: list[float] = []
    node.create_subscription(Float64MultiArray, topics.ROBUST_GAINS,
                             lambda msg: got.append(time.perf_counter()), qos.LATCHED)
    from rclpy.executors import SingleThreadedExecutor
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    log = tempfile.TemporaryFile('w+')
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, '-m', 'fj_control.nodes.gain_server_node',
                             '--ros-args', *args], env=env, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=log, text=True)
    try:
        while not got and time.perf_counter() - t0 < timeout and proc.poll() is None:
            executor.spin_once(timeout_sec=0.01)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        log.seek(0)
        text = log.read()
        log.close()
    found = _UP.search(text)
    return {'first_gains_s': got[0] - t0 if got else float('nan'),
            'node_reported_s': float(found.group(2)) if found else float('nan'),
            'source': found.group(1) if found else 'unknown',
            'cache_hit': 'schedule cache hit' in text}


def gain_server(domain: int = 160, timeout: float = 300.0) -> dict:
    """Popen to first gains: cold (empty schedule cache: solved and written), warm (that
    cache: a hit), and from the node's cache_file (its first start, which writes the file,
    is not counted). Each a dict of :func:`_first_gains`."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               PYTHONDONTWRITEBYTECODE='1', FJ_SCHEDULE_CACHE='off')
    with tempfile.TemporaryDirectory() as tmp:
        cache_dir = ['-p', f'schedule_cache_dir:={Path(tmp) / "cache"}']
        cache_file = ['-p', f'cache_file:={Path(tmp) / "gains.json"}']
        out = {'cold': _first_gains(env, cache_dir, timeout)}
        out['warm'] = _first_gains(env, cache_dir, timeout)
        _first_gains(env, cache_file, timeout)              # writes the cache file
        out['cache_file'] = _first_gains(env, cache_file, timeout)
    return out


def import_times() -> dict:
    """Seconds to import each of ``MODULES`` in a fresh interpreter (minus a bare start)."""
    def run(statement: str) -> float:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, '-c', statement], cwd=ROOT, check=True)
        return time.perf_counter() - t0
    bare = run('pass')
    return {m: run(f'import {m}') - bare for m in MODULES}


if __name__ == '__main__':
    print(json.dumps({'gain_server_first_gains_s': gain_server(), 'import_s': import_times()},
                     indent=1))
