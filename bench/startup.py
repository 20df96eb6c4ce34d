"""Start-up of the gain server: wall time from ``Popen`` to its first gains on the topic.

The node (``python -m fj_control.nodes.gain_server_node``, the shipped configuration) is
started in a fresh process of its own ROS domain, three ways: ``cold`` (schedule cache off:
``FJ_SCHEDULE_CACHE=off``, every LMI solved), ``store`` (the core's schedule store filled
by a previous start: ``schedule.ScheduleStore``) and ``cache_file`` (the node's own
``cache_file`` parameter, store off). A subscriber in this process (latched QoS) notes
when the first ``ROBUST_GAINS`` message arrives. Also: the import time of the modules the
node needs, each in a fresh interpreter.

``python -m bench.startup`` prints the figures.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MODULES = ('rclpy', 'numba', 'cvxpy', 'scipy.signal', 'fj_control.core.servo',
           'fj_control.nodes.gain_server_node')


def _first_gains(env: dict, args: list[str], timeout: float) -> float:
    """Seconds from Popen to the first gains message (nan on timeout)."""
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
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, '-m', 'fj_control.nodes.gain_server_node',
                             '--ros-args', *args], env=env, cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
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
    return got[0] - t0 if got else float('nan')


def gain_server(domain: int = 160, timeout: float = 120.0) -> dict:
    """Seconds to first gains: cold, from the store, from the node's cache_file (the
    first start of the two warm ones fills its cache and is not counted)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain),
               PYTHONDONTWRITEBYTECODE='1')
    with tempfile.TemporaryDirectory() as tmp:
        store = dict(env, FJ_SCHEDULE_CACHE=str(Path(tmp) / 'store'))
        off = dict(env, FJ_SCHEDULE_CACHE='off')
        cache_file = ['-p', f'cache_file:={Path(tmp) / "gains.json"}']
        out = {'cold': _first_gains(off, [], timeout)}
        _first_gains(store, [], timeout)                    # fills the store
        out['store'] = _first_gains(store, [], timeout)
        _first_gains(off, cache_file, timeout)              # writes the cache file
        out['cache_file'] = _first_gains(off, cache_file, timeout)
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
