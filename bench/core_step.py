"""Cost of one control tick of the core (``JointController.step``), beside its baselines.

Each step is timed on its own (``perf_counter_ns`` around the call) while it runs the
closed loop on a ``JointPlant`` following a slow sine (so saturation, friction and every
term occur as in use; the plant step is not timed). Three implementations, same inputs:

* ``vectorised``: today's ``JointController.step``;
* ``previous``: the step before the benchmark issue (``reference_step``), also vectorised;
* ``per-joint``: a straightforward per-joint Python loop over numpy, the same maths.

Two controller modes: ``robust`` (the node's default: observer, state feedback,
modification, robust term k; no feedforward) and ``robust_ff`` (tracking form, torque
feedforward, disturbance observer). Before timing, today's step is checked bit for bit
against the previous one and the per-joint loop against it to 1e-9.
"""
from __future__ import annotations

import time

import numpy as np

from fj_control.core.joint_controller import JointController, design_joint
from fj_control.core.params import RobotConfig, load_robot
from fj_plant_sim.joint_plant import JointPlant

from .reference_step import (check_baseline, check_identical, per_joint_baseline,
                             previous_controller_step)

ROBUST_GAIN = 0.05     # k of th_fr = -k s; its value does not change the cost
MODES = ('robust', 'robust_ff')


def make_controller(robot: RobotConfig, n: int, mode: str) -> JointController:
    """The batched controller of the first ``n`` axes in ``mode``."""
    joints, c = robot.joints[:n], robot.controller
    if mode == 'robust_ff':
        designs = [design_joint(j, c.tracking(), disturbance=True) for j in joints]
        return JointController(designs, np.ones(n), np.full(n, ROBUST_GAIN), 1.0)
    designs = [design_joint(j, c) for j in joints]
    return JointController(designs, np.ones(n), np.full(n, ROBUST_GAIN), 0.0)


def sine_inputs(n: int, ticks: int, period: float) -> list[tuple[np.ndarray, ...]]:
    """``(p, v, a, j)`` per tick: 0.05 rad at 0.5 Hz on every joint, phases apart."""
    t = np.arange(ticks)[:, None] * period
    w, amp, phase = 2 * np.pi * 0.5, 0.05, np.arange(n) * 0.3
    arg = w * t + phase
    p = amp * (np.sin(arg) - np.sin(phase))
    v, a, j = amp * w * np.cos(arg), -amp * w ** 2 * np.sin(arg), -amp * w ** 3 * np.cos(arg)
    return [(p[k], v[k], a[k], j[k]) for k in range(ticks)]


def _time_closed_loop(step, plant: JointPlant, inputs) -> np.ndarray:
    out = np.empty(len(inputs))
    clock = time.perf_counter_ns
    for i, (p, v, a, j) in enumerate(inputs):
        y = plant.measured_motor_angle
        t0 = clock()
        tau = step(y, p, v, a, j)
        out[i] = clock() - t0
        plant.step(tau)
    return out / 1e3     # us


def bench(robot: RobotConfig | None = None, ticks: int = 20_000,
          sizes=(1, 6)) -> dict:
    """``{(n, mode): {'vectorised': us array, 'previous': ..., 'per_joint': ...}}``."""
    robot = robot or load_robot()
    period = robot.controller.period
    results = {}
    for n in sizes:
        inputs = sine_inputs(n, ticks, period)
        for mode in MODES:
            def fresh(n=n, mode=mode):
                return make_controller(robot, n, mode)

            def plant(n=n):
                return JointPlant(robot.joints[:n], period)
            check_identical(fresh, plant, inputs[:2000])
            check_baseline(fresh, plant, inputs[:2000])
            today, before = fresh(), fresh()
            loop = per_joint_baseline(fresh())
            results[(n, mode)] = {
                'vectorised': _time_closed_loop(today.step, plant(), inputs),
                'previous': _time_closed_loop(
                    lambda *args, c=before: previous_controller_step(c, *args), plant(), inputs),
                'per_joint': _time_closed_loop(loop, plant(), inputs),
            }
    return results


if __name__ == '__main__':
    for key, rows in bench(ticks=5000).items():
        print(key, {name: (round(float(np.median(v)), 1), round(float(np.percentile(v, 99)), 1))
                    for name, v in rows.items()})
