"""Benchmarks (not tests): control-core step cost, offline simulation speed, gain synthesis.

Run with ``make bench``. Prints one markdown table, writes ``bench/RESULTS.md`` (with the
machine) and ``bench/results.json``. Each figure is measured beside its baseline in the
same run; medians and p99 over repeated timings. The ROS-loop figures of the benchmark
issue need the ROS nodes and are not measured here yet.
"""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from fj_control.core.joint_controller import JointController, design_joint
from fj_control.core.params import load_robot
from fj_control.core.robust_gain import robust_design
from fj_control.core.schedule import GainSchedule, build_schedules
from fj_plant_sim.joint_plant import JointPlant

HERE = Path(__file__).resolve().parent


def _times(fn, repeats: int) -> np.ndarray:
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = (time.perf_counter_ns() - t0) / 1e3
    return out  # microseconds


def baseline_step(designs):
    """A straightforward per-joint Python loop over numpy: the same maths, one joint at a time."""
    state = [dict(x=np.zeros(5), tau=0.0, iota=0.0) for _ in designs]

    def step(y, qd, vd, ad):
        out = np.empty(len(designs))
        for i, d in enumerate(designs):
            s = state[i]
            x = d.phi @ s['x'] + d.gamma * s['tau']
            x = x + d.observer_gain * (y[i] - x[0])
            j = d.joint
            th_l = x[0] / j.gear_ratio - x[2]
            e = th_l - qd[i]
            wr = vd[i] - d.slope * e
            ar = ad[i] - d.slope * (x[3] - vd[i])
            sv = x[3] - wr
            th_f = j.gear_ratio * ((j.link_inertia * ar + j.link_damping * wr) / j.stiffness + th_l) \
                - j.gear_ratio * 0.05 * sv
            k = d.feedback
            tau = -(k[0] * s['iota'] + k[1] * y[i] + k[2] * x[1] + k[3] * x[2] + k[4] * x[3])
            tau = min(max(tau, -j.torque_limit), j.torque_limit)
            s['iota'] += d.period * (th_f - y[i])
            s['x'], s['tau'] = x, tau
            out[i] = tau
        return out
    return step


def bench_core(repeats=20000):
    robot = load_robot()
    rows = {}
    for n in (1, 6):
        designs = [design_joint(j, robot.controller) for j in robot.joints[:n]]
        ctrl = JointController(designs, np.ones(n), np.full(n, 0.05))
        base = baseline_step(designs)
        y, z = np.zeros(n), np.zeros(n)
        vec = _times(lambda: ctrl.step(y, z, z, z), repeats)
        ref = _times(lambda: base(y, z, z, z), repeats)
        rows[n] = (vec, ref)
    return rows


def bench_offline(seconds=2.0):
    robot = load_robot()
    designs = [design_joint(j, robot.controller) for j in robot.joints]
    ctrl = JointController(designs, np.ones(6), np.full(6, 0.05))
    plant = JointPlant(robot.joints, robot.controller.period)
    steps = int(seconds / robot.controller.period)
    z = np.zeros(6)
    t0 = time.perf_counter()
    for _ in range(steps):
        plant.step(ctrl.step(plant.measured_motor_angle, z, z, z))
    return seconds / (time.perf_counter() - t0)


def bench_synthesis():
    robot = load_robot()
    j, c = robot.joints[0], robot.controller
    robust_design(j, 1.0, c)  # compile once
    lmi = _times(lambda: robust_design(j, 1.3, c), 50) / 1e3
    t0 = time.perf_counter()
    build_schedules(robot)
    build = time.perf_counter() - t0
    sched = GainSchedule.build(j, c)
    lookup = _times(lambda: sched.gain(0.77), 20000)
    return lmi, build, lookup


def main() -> int:
    core = bench_core()
    rtf = [bench_offline() for _ in range(3)]
    lmi, build, lookup = bench_synthesis()
    med = lambda a: float(np.median(a))
    p99 = lambda a: float(np.percentile(a, 99))
    lines = ['| figure | median | p99 | baseline median | ratio |', '|---|---|---|---|---|']
    for n, (vec, ref) in core.items():
        lines.append(f'| core step, {n} joint(s) [us] | {med(vec):.1f} | {p99(vec):.1f} | '
                     f'{med(ref):.1f} (per-joint loop) | {med(ref) / med(vec):.2f}x |')
    lines.append(f'| offline sim 6 joints at 1 kHz [x real time] | {np.median(rtf):.1f} '
                 f'(min {min(rtf):.1f}, max {max(rtf):.1f}) | - | - | - |')
    lines.append(f'| LMI solve (robust_design, 2 solves) [ms] | {med(lmi):.2f} | {p99(lmi):.2f} | - | - |')
    lines.append(f'| schedule build, 6 joints [s] | {build:.2f} | - | - | - |')
    lines.append(f'| scheduled-gain lookup [us] | {med(lookup):.2f} | {p99(lookup):.2f} | - | - |')
    table = '\n'.join(lines)
    machine = f'{platform.node()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}'
    print(table)
    (HERE / 'RESULTS.md').write_text(f'# Benchmark results\n\nMachine: {machine}\nCommand: `make bench`\n\n{table}\n')
    results = {
        'core_step_6j_us_median': med(core[6][0]),
        'core_step_6j_baseline_us_median': med(core[6][1]),
        'offline_realtime_factor': float(np.median(rtf)),
        'schedule_build_6j_s': build,
    }
    (HERE / 'results.json').write_text(json.dumps(results, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
