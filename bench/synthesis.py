"""Gain synthesis: LMI solves, the schedules for 6 joints, the closed form, the lookup.

* one LMI solve at a fixed gamma (what each schedule grid point costs, after the
  minimum-gamma solve per point that picks the one gamma of the schedule);
* ``robust_design`` (minimum gamma, then the gain: two solves), what the experiment's
  exact gains cost;
* the closed form of the one-vertex problem (``riccati_closed_form``), its baseline;
* the full schedule build of the 6 joints: ``build_schedules`` (the paper's method) and
  ``ScheduleSet.build`` (that plus robust_ff's, what a controller builds at start-up);
  the first build in the process (cold) apart from the repeats, with the schedule store
  off (the solves); and the 6 schedules read from a warm store;
* a scheduled-gain lookup (one joint, one ratio) and the 6-joint gain table.
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np

from fj_control.core.params import RobotConfig, load_robot
from fj_control.core.robust_gain import (AUTO_GAMMA_FACTOR, joint_vertices, riccati_closed_form,
                                         robust_design, s_dynamics, solve_robust_lmi)
from fj_control.core.schedule import CACHE_ENV, GainSchedule, ScheduleStore, build_schedules
from fj_control.core.servo import ScheduleSet


def _times_us(fn, repeats: int) -> np.ndarray:
    out = np.empty(repeats)
    clock = time.perf_counter_ns
    for i in range(repeats):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out / 1e3


def bench(robot: RobotConfig | None = None, builds: int = 3) -> dict:
    robot = robot or load_robot()
    j, c = robot.joints[0], robot.controller
    h, d, u = c.robust_weight_h, c.robust_weight_d, c.uncertainty
    vertices = joint_vertices(j.link_inertia, j.stiffness, j.link_damping, u)
    nominal = s_dynamics(j.link_inertia, j.stiffness, j.link_damping)
    gamma = AUTO_GAMMA_FACTOR * solve_robust_lmi(vertices, h, d, None).gamma   # also compiles
    robust_design(j, 1.0, c)
    a, b1, b2 = nominal
    out = {
        'lmi_solve_us': _times_us(lambda: solve_robust_lmi(vertices, h, d, gamma,
                                                           nominal=nominal), 50),
        'robust_design_us': _times_us(lambda: robust_design(j, 1.3, c), 30),
        'closed_form_us': _times_us(lambda: b2 * riccati_closed_form(a, b1, b2, h, d, gamma)
                                    / d ** 2, 20_000),
    }
    schedule, full = [], []
    saved = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = 'off'    # the solves themselves, not the schedule store
    try:
        for _ in range(builds + 1):      # the first build of a process is cold (cvxpy caches)
            t0 = time.perf_counter()
            build_schedules(robot)
            schedule.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            table = ScheduleSet.build(robot)
            full.append(time.perf_counter() - t0)
    finally:
        if saved is None:
            os.environ.pop(CACHE_ENV)
        else:
            os.environ[CACHE_ENV] = saved
    with tempfile.TemporaryDirectory() as tmp:     # and from a warm store
        store = ScheduleStore(tmp)
        for joint in robot.joints:
            GainSchedule.build(joint, c, store=store)
        t0 = time.perf_counter()
        for joint in robot.joints:
            GainSchedule.build(joint, c, store=store)
        out['schedule_store_hit_6j_s'] = time.perf_counter() - t0
    out['schedule_build_6j_cold_s'] = schedule[0]
    out['schedule_build_6j_s'] = np.asarray(schedule[1:])
    out['schedule_set_build_6j_s'] = np.asarray(full[1:])
    out['grid_points'] = c.schedule_points
    sched = GainSchedule.build(j, c)
    out['lookup_us'] = _times_us(lambda: sched.gain(0.77), 20_000)
    ratios = np.linspace(0.5, 1.5, len(robot.joints))
    out['table_6j_us'] = _times_us(lambda: table.table(robot.names, ratios), 5_000)
    return out


if __name__ == '__main__':
    for key, value in bench().items():
        print(key, np.round(np.median(value), 3))
