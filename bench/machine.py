"""The machine a benchmark ran on, and its floor: how often the OS takes the CPU away.

A 1 kHz loop cannot be better than the machine under it. Two figures bound it here:

* **vCPU stalls**: a busy loop on each CPU at once (as the two loop processes are) notes
  every gap between two clock reads longer than 50 us; on a virtual machine those are
  the host running something else (``/proc/stat`` steal time may not show them).
* **1 ms sleep loop**: a bare Python loop sleeping 1 ms at a time, the lateness of each
  wake-up: what a timer-driven Python process gets before any ROS.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ENV_KEYS = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS',
            'OPENBLAS_CORETYPE', 'RMW_IMPLEMENTATION', 'FASTDDS_BUILTIN_TRANSPORTS')


def cpu_model() -> str:
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def _version(dist: str) -> str:
    from importlib import metadata
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return 'n/a'


def describe() -> dict:
    """Cores, CPU model, Python, numpy, BLAS and thread environment as set."""
    import numpy
    blas = 'unknown'
    try:
        info = numpy.show_config(mode='dicts')['Build Dependencies']['blas']
        blas = f"{info.get('name', '?')} {info.get('version', '')}".strip()
    except Exception:  # noqa: BLE001 - older numpy: no dict mode
        pass
    return {
        'cores': os.cpu_count(),
        'cores_usable': len(os.sched_getaffinity(0)),
        'cpu_model': cpu_model(),
        'kernel': platform.release(),
        'python': platform.python_version(),
        'numpy': numpy.__version__,
        'blas': blas,
        'rclpy': _version('ros-jazzy-rclpy'),
        'env': {key: os.environ.get(key, '(unset)') for key in ENV_KEYS},
    }


# ------------------------------------------------------------------------ floor ---

def _busy(seconds: float, cpu: int) -> dict:
    os.sched_setaffinity(0, {cpu})
    gaps = []
    now = time.perf_counter_ns
    end = now() + int(seconds * 1e9)
    last = now()
    while last < end:
        t = now()
        if t - last > 50_000:
            gaps.append(t - last)
        last = t
    g = np.asarray(gaps, dtype=float) / 1e6
    return {'cpu': cpu, 'seconds': seconds,
            'gaps_over_0.5ms_per_s': float((g > 0.5).sum() / seconds),
            'lost_percent': float(100.0 * g.sum() / (seconds * 1e3)),
            'longest_ms': float(g.max()) if g.size else 0.0}


def vcpu_stalls(seconds: float = 3.0) -> list[dict]:
    """Busy loops on every usable CPU at once; gaps > 0.5 ms per second, time lost, longest."""
    cpus = sorted(os.sched_getaffinity(0))
    procs = [subprocess.Popen([sys.executable, '-m', 'bench.machine', '--busy', str(seconds),
                               str(cpu)], stdout=subprocess.PIPE, text=True,
                              cwd=Path(__file__).resolve().parent.parent) for cpu in cpus]
    out = []
    for proc in procs:
        stdout, _ = proc.communicate(timeout=seconds + 30)
        out.append(json.loads(stdout))
    return out


def sleep_loop(seconds: float = 3.0, period: float = 1e-3) -> dict:
    """Wake-up lateness of a Python loop that sleeps ``period`` at a time (each wake-up alone)."""
    n = int(seconds / period)
    late = np.empty(n)
    now = time.perf_counter
    for i in range(n):
        t0 = now()
        time.sleep(period)
        late[i] = now() - t0 - period
    late *= 1e3
    return {'periods': n, 'p50_ms': float(np.percentile(late, 50)),
            'p99_ms': float(np.percentile(late, 99)), 'max_ms': float(late.max()),
            'over_0.5ms': int((late > 0.5).sum())}


if __name__ == '__main__':
    if sys.argv[1:2] == ['--busy']:
        print(json.dumps(_busy(float(sys.argv[2]), int(sys.argv[3]))))
    else:
        print(describe())
        print(vcpu_stalls())
        print(sleep_loop())
