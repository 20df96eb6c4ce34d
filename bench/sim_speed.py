"""Offline simulation speed (no ROS): simulated seconds per wall second.

* **6 joints**: ``JointController`` (mode robust) on ``JointPlant`` (4 exact substeps,
  friction, quantisation) following a slow sine, one tick at a time as a robot's
  controller would run, with the default (compiled, numba) kernels, with the numpy
  kernels (the reference), and with the steps of before the benchmark issue; and the same
  loop as one compiled call (``fj_plant_sim.closed_loop.run_closed_loop``, ``fused``).
* **batched sec. 4.1**: the joint-step grid of ``fj-experiment`` (every pose, corner and
  method as one batch of virtual joints, ``experiment.simulate``): joints x simulated
  seconds per wall second; and the grid but ``ppi_ff`` through ``run_closed_loop``.
* **the six-axis robot**: the same controller with the gravity feedforward
  (``core.gravity``, every axis) on the coupled plant (``CoupledRobotPlant``, RK4 at T/4),
  around pose iii: the whole loop compiled (``fj_plant_sim.robot_loop``, the
  articulated-body algorithm and gravity compiled), beside the previous path tick by tick
  (pinocchio ``aba``) with the cost of each part per tick (gravity feedforward, controller
  step, plant step) timed inside the loop, and beside the decoupled loop.
* a cProfile summary of the 6-joint loop (where the time goes).
"""
from __future__ import annotations

import cProfile
import io
import pstats
import time
from pathlib import Path

from fj_control.experiments import grid as ex
from fj_control.core.params import RobotConfig, load_robot
import numpy as np

from fj_plant_sim.closed_loop import run_closed_loop
from fj_plant_sim.coupled_plant import CoupledRobotPlant
from fj_plant_sim.joint_plant import JointPlant

from .core_step import make_controller, sine_inputs
from .reference_step import previous_controller_step, previous_plant_step

ROOT_DIR = Path(__file__).resolve().parent.parent   # stripped from profile paths


def _loop(ctrl_step, plant_step, plant, inputs) -> float:
    t0 = time.perf_counter()
    for p, v, a, j in inputs:
        plant_step(ctrl_step(plant.measured_motor_angle, p, v, a, j))
    return time.perf_counter() - t0


def offline(robot: RobotConfig | None = None, seconds: float = 2.0, repeats: int = 3) -> dict:
    """Real-time factor of the 6-joint loop per repeat: default (compiled) kernels,
    ``numpy`` kernels, the ``fused`` compiled loop, and the ``previous`` steps."""
    robot = robot or load_robot()
    period = robot.controller.period
    n = len(robot.joints)
    inputs = sine_inputs(n, int(round(seconds / period)), period)
    out = {'today': [], 'numpy': [], 'fused': [], 'previous': []}
    columns = [np.array([row[i] for row in inputs]) for i in range(4)]
    run_closed_loop(make_controller(robot, n, 'robust'), JointPlant(robot.joints, period),
                    *(c[:10] for c in columns))     # load the compiled loop before timing
    for _ in range(repeats):
        ctrl, plant = make_controller(robot, n, 'robust'), JointPlant(robot.joints, period)
        out['today'].append(seconds / _loop(ctrl.step, plant.step, plant, inputs))
        ctrl, plant = make_controller(robot, n, 'robust'), JointPlant(robot.joints, period)
        t0 = time.perf_counter()
        run_closed_loop(ctrl, plant, *columns)
        out['fused'].append(seconds / (time.perf_counter() - t0))
        ctrl = make_controller(robot, n, 'robust')
        ctrl.kernel = 'numpy'
        plant = JointPlant(robot.joints, period, kernel='numpy')
        out['numpy'].append(seconds / _loop(ctrl.step, plant.step, plant, inputs))
        ctrl, plant = make_controller(robot, n, 'robust'), JointPlant(robot.joints, period)
        out['previous'].append(seconds / _loop(
            lambda *a: previous_controller_step(ctrl, *a),
            lambda tau: previous_plant_step(plant, tau), plant, inputs))
    return out


def profile(robot: RobotConfig | None = None, seconds: float = 1.0, top: int = 8) -> str:
    """cProfile of the 6-joint loop: the ``top`` entries by own time, as text."""
    robot = robot or load_robot()
    period = robot.controller.period
    n = len(robot.joints)
    inputs = sine_inputs(n, int(round(seconds / period)), period)
    ctrl, plant = make_controller(robot, n, 'robust'), JointPlant(robot.joints, period)
    prof = cProfile.Profile()
    prof.enable()
    _loop(ctrl.step, plant.step, plant, inputs)
    prof.disable()
    stream = io.StringIO()
    pstats.Stats(prof, stream=stream).sort_stats('tottime').print_stats(top)
    lines = [line for line in stream.getvalue().splitlines() if line.strip()]
    start = next(i for i, line in enumerate(lines) if line.lstrip().startswith('ncalls'))
    head = [line for line in lines[:start] if 'function calls' in line]
    return '\n'.join(head + lines[start:start + top + 1]).replace(str(ROOT_DIR) + '/', '')


def batched(robot: RobotConfig | None = None, repeats: int = 2) -> dict:
    """The sec. 4.1 grid as one batch: cases, simulated seconds, wall seconds per repeat."""
    robot = robot or load_robot()
    joint, controller = robot.joints[0], robot.controller
    ref = ex.axis_reference(joint, controller.period, ex.DEFAULT_JERK)
    gains = ex.GainBook(joint, controller)
    cases = ex.grid()
    ex.simulate(cases[:8], joint, controller, gains, ref)   # designs and gains cached
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ex.simulate(cases, joint, controller, gains, ref)
        walls.append(time.perf_counter() - t0)
    sim = len(ref.t) * controller.period
    # the same grid (all but the ppi_ff cascade) as one compiled loop per batch
    rest = [c for c in cases if c.method != 'ppi_ff']
    fused = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        ctrl = ex.build_controller(rest, joint, controller, gains)
        refs = ex.peers.shaped_references(rest, joint, controller, ref)
        plant = JointPlant([ex.true_joint(joint, c) for c in rest], controller.period)
        run_closed_loop(ctrl, plant, refs.position, refs.velocity, refs.acceleration, refs.jerk)
        fused.append(time.perf_counter() - t0)
    return {'cases': len(cases), 'sim_s': sim, 'wall_s': walls,
            'joint_sim_s_per_wall_s': [len(cases) * sim / w for w in walls],
            'fused_cases': len(rest), 'fused_wall_s': fused,
            'fused_joint_sim_s_per_wall_s': [len(rest) * sim / w for w in fused]}


def robot_loop(robot: RobotConfig | None = None, seconds: float = 1.0,
               plant_kernel: str | None = None) -> dict:
    """Six-axis robot offline: gravity feedforward + controller on the coupled plant.

    ``rtf``: the real-time factor of the compiled loop
    (``fj_plant_sim.robot_loop.run_robot_loop``: gravity feedforward, controller tick and
    the coupled plant with its articulated-body algorithm compiled, one call for the run).
    ``aba_rtf``: the previous path in the same run, tick by tick:
    ``GravityFeedforward.reference``, ``JointController.step`` and
    ``CoupledRobotPlant.step`` (pinocchio ``aba`` 16 times; its ``kernel`` ``plant_kernel``:
    default compiled arithmetic, ``'numpy'`` the reference step), with per tick [us]
    ``gravity``, ``controller`` and ``plant``. ``max_link_difference_rad`` /
    ``max_motor_difference_rad``: the largest difference between the two paths' link and
    motor angles over the run (``test_rigid_body_kernels`` holds them to 1e-9 rad).
    ``decoupled_rtf``: the same controller on ``JointPlant`` without gravity.
    """
    from fj_control.core.gravity import GravityFeedforward
    from fj_control.core.robot_model import POSES, RobotModel
    from fj_plant_sim.coupled_plant import RIGID_BODY_KERNELS
    from fj_plant_sim.robot_loop import run_robot_loop
    robot = robot or load_robot()
    period = robot.controller.period
    n = len(robot.joints)
    inputs = sine_inputs(n, int(round(seconds / period)), period)
    model = RobotModel()
    q0 = POSES['iii']
    feedforward = GravityFeedforward(model, robot.joints)
    plant = CoupledRobotPlant(robot.joints, model, period, kernel=plant_kernel)
    if plant.kernel == 'numba':
        from fj_plant_sim.coupled_plant import COUPLED_KERNELS
        COUPLED_KERNELS.get(wait=True)          # compiled before timing
    RIGID_BODY_KERNELS.get(wait=True)
    plant.reset(q0, preload=True)
    ctrl = make_controller(robot, n, 'robust')
    ctrl.reset(plant.measured_motor_angle)
    parts = {'gravity': [], 'controller': [], 'plant': []}
    link, motor = np.empty((len(inputs), n)), np.empty((len(inputs), n))
    clock = time.perf_counter_ns
    start = time.perf_counter()
    for t, (p, v, a, j) in enumerate(inputs):
        t0 = clock()
        g = feedforward.reference(q0 + p, v, a, j)
        t1 = clock()
        tau = ctrl.step(plant.measured_motor_angle, g.position, g.velocity, g.acceleration,
                        g.jerk, torque_offset=g.torque)
        t2 = clock()
        plant.step(tau)
        t3 = clock()
        parts['gravity'].append((t1 - t0) / 1e3)
        parts['controller'].append((t2 - t1) / 1e3)
        parts['plant'].append((t3 - t2) / 1e3)
        link[t], motor[t] = plant.link_angle, plant.motor_angle
    wall = time.perf_counter() - start
    # the compiled loop, same inputs, from the same start (loaded before timing)
    columns = [np.array([row[i] for row in inputs]) for i in range(4)]
    run_robot_loop(make_controller(robot, n, 'robust'), CoupledRobotPlant(robot.joints, model),
                   feedforward, *(c[:2] for c in columns))
    plant = CoupledRobotPlant(robot.joints, model, period)
    plant.reset(q0, preload=True)
    ctrl = make_controller(robot, n, 'robust')
    ctrl.reset(plant.measured_motor_angle)
    start = time.perf_counter()
    fast_link, fast_motor, _ = run_robot_loop(ctrl, plant, feedforward, q0 + columns[0],
                                              *columns[1:])
    fast_wall = time.perf_counter() - start
    ctrl, decoupled = make_controller(robot, n, 'robust'), JointPlant(robot.joints, period)
    decoupled_wall = _loop(ctrl.step, decoupled.step, decoupled, inputs)
    return {**parts, 'rtf': seconds / fast_wall, 'aba_rtf': seconds / wall,
            'max_link_difference_rad': float(np.max(np.abs(fast_link - link))),
            'max_motor_difference_rad': float(np.max(np.abs(fast_motor - motor))),
            'decoupled_rtf': seconds / decoupled_wall}


if __name__ == '__main__':
    print(robot_loop())
    print(offline())
    print(batched())
    print(profile())
