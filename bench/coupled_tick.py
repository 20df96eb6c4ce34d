"""Cost of one controller tick with the coupled feedforward (``robust_ff_coupled``), beside robust_ff.

``python -m bench.coupled_tick [--ticks N]``: the controller node's servo
(``Servo.on_encoder``: reference sample, control law, torque sanitising, state table) runs
the closed loop on the coupled six-axis plant along the dense points of the C^4 path
reference (a short path, 0.3 m x 0.4 m), the plant step not timed. Rows:

* ``robust_ff``: the plain servo in mode robust_ff with the gravity feedforward on every
  joint (the compiled tick when numba is there, loaded before timing), as ``fj-sim path``
  runs it;
* ``robust_ff_coupled``: :class:`~fj_control.core.coupled_servo.CoupledServo` (the node's
  ``coupled_feedforward``), and its two parts timed alone on the same inputs: the inverse
  model (``FlatFeedforward.controller_reference``: five RNEA and five gravity evaluations)
  and the tracking loop (``CoupledTrackingController.track``, numpy).

Prints one markdown table (median, 99th percentile and largest of ``perf_counter_ns``
around each call, in microseconds) and the budget share of the 1 ms period. Not a test:
the numbers depend on the machine and its load.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from fj_control.core import kernels
from fj_control.core.coupled_servo import CoupledServo
from fj_control.core.gravity import GRAVITY_AXES, GravityFeedforward
from fj_control.core.params import load_robot
from fj_control.core.robot_model import RobotModel
from fj_control.core.servo import GainUpdate, Servo, ServoSettings
from fj_control.core.trajectory_handler import prepare_points
from fj_control.experiments import path as pe
from fj_control.experiments.path import coupled as cp
from fj_plant_sim.coupled_plant import CoupledRobotPlant

SHORT = pe.RoundedRectangle(centre=(2.1, 0.0, 0.5), size=(0.3, 0.4), radius=0.08)
START = 50           # ticks of hold before the trajectory starts (not timed)


def _stats(ns: np.ndarray) -> tuple[float, float, float]:
    us = ns / 1e3
    return float(np.median(us)), float(np.percentile(us, 99)), float(us.max())


def run(ticks: int | None = None) -> list[tuple[str, float, float, float]]:
    """The rows (name, median, p99, max [us])."""
    robot, model = load_robot(), RobotModel()
    joints = robot.joints
    smooth = cp.smooth_path_trajectory(model, joints, SHORT, robot.controller.period)
    ratios = pe.design_ratios(model, joints, smooth.q[0])
    steps = len(smooth.t) if ticks is None else min(int(ticks), len(smooth.t))
    settings = ServoSettings.from_controller(robot.controller, mode='robust_ff',
                                             redesign_threshold=0.0)
    gravity = GravityFeedforward(model, joints, GRAVITY_AXES)
    plan, reason = prepare_points(cp.move_points(smooth), len(joints))
    if reason:
        raise RuntimeError(reason)
    period_ns = round(robot.controller.period * 1e9)
    if kernels.choose_kernel() == 'numba':       # robust_ff's compiled tick, loaded first
        kernels.CONTROLLER_TICK.start()
        kernels.CONTROLLER_TICK.get(wait=True)
    rows = []
    parts = {}
    for name in ('robust_ff', 'robust_ff_coupled'):
        servo = (CoupledServo(robot, model, settings, gravity=gravity) if name != 'robust_ff'
                 else Servo(robot, settings, gravity=gravity))
        reason = servo.set_gains(GainUpdate(ratios, np.zeros(6), np.zeros(6)))
        if reason:
            raise RuntimeError(reason)
        plant = CoupledRobotPlant(joints, model, robot.controller.period)
        plant.reset(smooth.q[0], preload=True)
        cost = np.empty(steps)
        clock = time.perf_counter_ns
        recorded = []
        for i in range(START + steps):
            if i == 1:
                servo.submit(plan, START * period_ns)
            angle = plant.measured_motor_angle
            t0 = clock()
            out, _ = servo.on_encoder(i * period_ns, angle, 1e-3 * i)
            spent = clock() - t0
            if i >= START:
                cost[i - START] = spent
                if name != 'robust_ff':
                    recorded.append((i * period_ns, angle.copy()))
            plant.step(out.torque)
        rows.append((name, *_stats(cost)))
        if name != 'robust_ff':
            parts['servo'], parts['inputs'] = servo, recorded
    # the coupled tick's two parts alone, on the same reference samples
    servo = parts['servo']
    flat, ctrl = servo.flat, servo.controller
    sampler = cp.trajectory_reference(smooth)
    model_cost, track_cost = np.empty(steps), np.empty(steps)
    clock = time.perf_counter_ns
    for i in range(steps):
        args = (sampler.q[i], sampler.qd[i], sampler.qdd[i], sampler.qddd[i], sampler.qdddd[i])
        t0 = clock()
        target = flat.controller_reference(*args)
        t1 = clock()
        ctrl.track(parts['inputs'][i][1], target)
        t2 = clock()
        model_cost[i], track_cost[i] = t1 - t0, t2 - t1
    rows.append(('  inverse model (controller_reference)', *_stats(model_cost)))
    rows.append(('  tracking loop (track)', *_stats(track_cost)))
    return rows


def table(rows) -> str:
    lines = ['| tick | median [us] | p99 [us] | max [us] | median share of 1 ms |',
             '|---|---|---|---|---|']
    for name, median, p99, worst in rows:
        lines.append(f'| {name} | {median:.0f} | {p99:.0f} | {worst:.0f} | '
                     f'{median / 10:.0f} % |')
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='python -m bench.coupled_tick',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--ticks', type=int, default=None,
                        help='timed ticks (default: the whole short path, ~1.8 s)')
    args = parser.parse_args(argv)
    print(table(run(args.ticks)))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
