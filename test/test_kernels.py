"""The compiled kernels (numba) against the numpy reference path.

The §4.1 grid (every pose, corner and method of ``fj-experiment joint-step``) is run with
the numpy controller and plant, with the compiled per-tick kernels, and as one compiled
closed loop; link angles and torques agree to 1e-9 (they are in fact bit for bit equal:
the kernels sum in numpy's order). Corner cases: transport delay, non-finite input, edited
designs, broadcasting, the plant's friction and torque clipping, the switch itself.
"""
from __future__ import annotations

import numpy as np
import pytest

from fj_control.experiments import grid as ex
from fj_control.core import kernels
from fj_control.core.joint_controller import DESIGN_FIELDS, JointController, design_joint
from fj_control.core.params import load_robot
from fj_plant_sim.closed_loop import run_closed_loop
from fj_plant_sim.joint_plant import PLANT_STEP, JointPlant

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason='numba not installed')
TOL = 1e-9


@pytest.fixture(scope='module', autouse=True)
def compiled():
    """Wait for the background compile: the tests below must run the compiled code."""
    assert kernels.CONTROLLER_TICK.get(wait=True) is not None, kernels.CONTROLLER_TICK.error
    assert PLANT_STEP.get(wait=True) is not None, PLANT_STEP.error


@pytest.fixture(scope='module')
def robot():
    return load_robot()


def _grid_numpy_and_compiled(robot):
    joint, controller = robot.joints[0], robot.controller
    ref = ex.axis_reference(joint, controller.period, ex.DEFAULT_JERK)
    gains = ex.GainBook(joint, controller)
    cases = [c for c in ex.grid() if c.method != 'ppi_ff']   # ppi_ff is not a JointController
    runs = {}
    for kernel in ('numpy', 'numba', 'fused'):
        ctrl = ex.build_controller(cases, joint, controller, gains)
        ctrl.kernel = 'numpy' if kernel == 'numpy' else 'numba'
        refs = ex.peers.shaped_references(cases, joint, controller, ref)
        plant = JointPlant([ex.true_joint(joint, c) for c in cases], controller.period,
                           kernel=ctrl.kernel)
        if kernel == 'fused':
            runs[kernel] = run_closed_loop(ctrl, plant, refs.position, refs.velocity,
                                           refs.acceleration, refs.jerk)
            continue
        link, torque = np.empty((len(ref.t), len(cases))), np.empty((len(ref.t), len(cases)))
        for i in range(len(ref.t)):
            plant.step(ctrl.step(plant.measured_motor_angle, refs.position[i],
                                 refs.velocity[i], refs.acceleration[i], refs.jerk[i]))
            link[i], torque[i] = plant.link_angle, plant.applied_torque
        runs[kernel] = (link, torque)
    return cases, runs


def test_grid_agrees_with_numpy(robot):
    cases, runs = _grid_numpy_and_compiled(robot)
    link, torque = runs['numpy']
    assert len({c.method for c in cases}) >= 5 and link.shape[1] == len(cases)
    assert np.median(np.ptp(link, axis=0)) > 0.17 and np.ptp(link, axis=0).min() > 0.01
    for kernel in ('numba', 'fused'):
        np.testing.assert_allclose(runs[kernel][0], link, rtol=0, atol=TOL)
        np.testing.assert_allclose(runs[kernel][1], torque, rtol=0, atol=1e-9 * 1e3)


def _pair(robot, n=3, mode='robust_ff', delay=0):
    c = robot.controller.tracking() if mode == 'robust_ff' else robot.controller
    designs = [design_joint(j, c, disturbance=mode == 'robust_ff') for j in robot.joints[:n]]
    ff = 1.0 if mode == 'robust_ff' else 0.0
    return tuple(JointController(designs, np.ones(n), np.full(n, 0.05), ff, transport_delay=delay,
                                 kernel=k) for k in ('numpy', 'numba'))


def _run_pair(robot, ctrls, ticks=400, n=3, offset=0.0, jerk_scalar=False):
    plants = [JointPlant(robot.joints[:n], robot.controller.period, kernel=c.kernel) for c in ctrls]
    t = np.arange(ticks)[:, None] * 1e-3 + np.arange(n) * 0.1
    p, v, a = 0.2 * np.sin(3 * t), 0.6 * np.cos(3 * t), -1.8 * np.sin(3 * t)
    j = -5.4 * np.cos(3 * t)
    out = [[], []]
    for k in range(ticks):
        for side, (c, plant) in enumerate(zip(ctrls, plants)):
            jerk = float(j[k, 0]) if jerk_scalar else j[k]
            tau = c.step(plant.measured_motor_angle, p[k], v[k], a[k], jerk, offset)
            plant.step(tau)
            out[side].append(np.concatenate([tau, plant.x.ravel(), c.get_state().ravel()]))
    return np.array(out[0]), np.array(out[1])


@pytest.mark.parametrize('mode,delay', [('robust', 0), ('robust_ff', 0), ('robust', 1),
                                        ('robust_ff', 1)])
def test_tick_agrees_with_numpy(robot, mode, delay):
    ref, fast = _run_pair(robot, _pair(robot, mode=mode, delay=delay),
                          offset=np.array([0.5, -0.2, 0.0]))
    assert np.abs(ref[:, :3]).max() > 0.1             # torques of a real motion
    np.testing.assert_allclose(fast, ref, rtol=0, atol=TOL)


def test_scalar_jerk_and_saturation(robot):
    ctrls = _pair(robot)
    for c in ctrls:
        c.limit = c.limit * 0.02                         # saturate often: anti-windup runs
    ref, fast = _run_pair(robot, ctrls, jerk_scalar=True)
    limit = ctrls[0].limit
    assert (np.abs(ref[:, :3]) >= limit - 1e-12).sum() > 50
    assert np.abs(fast[:, :3]).max() <= limit.max() + 1e-12
    np.testing.assert_allclose(fast, ref, rtol=0, atol=TOL)


def test_non_finite_input_faults_like_numpy(robot):
    ctrls = _pair(robot, mode='robust')
    y = np.zeros(3)
    outs = [c.step(y, np.array([0.1, np.nan, 0.0]), np.zeros(3), np.array([0, 0, np.inf]), 0.0)
            for c in ctrls]
    np.testing.assert_array_equal(outs[1], outs[0])
    assert outs[1][1] == 0.0 and outs[1][2] == 0.0 and np.all(np.isfinite(outs[1]))
    np.testing.assert_array_equal(ctrls[1].fault, ctrls[0].fault)
    assert ctrls[1].fault.tolist() == [False, True, True]


def test_edited_design_is_used(robot):
    ctrls = _pair(robot, mode='robust')
    for c in ctrls:
        c.k[1, 1] *= 1.5            # in place
        c.slope = c.slope * 0.5     # replaced
    ref, fast = _run_pair(robot, ctrls, ticks=200)
    base, _ = _run_pair(robot, _pair(robot, mode='robust'), ticks=200)
    assert np.abs(base - ref).max() > 1e-6          # the edit changed the numbers ...
    np.testing.assert_allclose(fast, ref, rtol=0, atol=TOL)   # ... on both paths alike


def test_assigned_state_is_copied_not_written(robot):
    ctrl = _pair(robot, mode='robust')[1]
    mine = np.zeros((3, 5))
    ctrl.x_hat = mine
    ctrl.step(np.full(3, 0.01), np.zeros(3), np.zeros(3), np.zeros(3))
    assert not mine.any() and np.abs(ctrl.x_hat).max() > 0


def test_bad_width_takes_numpy_path_and_errors(robot):
    ctrl = _pair(robot, mode='robust')[1]
    with pytest.raises(ValueError):
        ctrl.step(np.zeros(3), np.zeros(2), np.zeros(3), np.zeros(3))


def test_plant_clipping_friction_and_nan(robot):
    joints = robot.joints[:3]
    plants = [JointPlant(joints, 1e-3, kernel=k) for k in ('numpy', 'numba')]
    rng = np.random.default_rng(1)
    torques = [np.array([np.nan, np.inf, -np.inf])] + list(rng.normal(0, 0.3, (300, 3)))
    torques += [np.zeros(3)] * 300      # coast down: friction sticks the motors
    for tau in torques:
        for p in plants:
            p.step(tau)
        np.testing.assert_allclose(plants[1].x, plants[0].x, rtol=0, atol=TOL)
        np.testing.assert_array_equal(plants[1].applied_torque, plants[0].applied_torque)
    assert (plants[1].x[:, 1] == 0.0).all()             # stuck at rest
    assert plants[1].time == pytest.approx(len(torques) * 1e-3)


def test_design_offsets_match_fields():
    col, offsets = 0, {}
    for name, shape in DESIGN_FIELDS:
        offsets[name] = col
        col += int(np.prod(shape))
    assert col == kernels.DESIGN_WIDTH
    assert (offsets['phi'], offsets['gamma'], offsets['obs_gain'], offsets['k']) == \
        (kernels.PHI, kernels.GAMMA, kernels.OBS_GAIN, kernels.K)
    for name in ('r', 'stiffness', 'inertia', 'damping', 'motor_inertia', 'motor_damping',
                 'spring_damping', 'feedforward', 'disturbance', 'slope', 'modification',
                 'robust_gain', 'limit'):
        assert offsets[name] == getattr(kernels, name.upper()), name


def test_numpy_path_until_the_kernel_is_ready(robot, monkeypatch):
    """While the compiled tick loads, the numba controller takes the numpy path."""
    ctrls = _pair(robot, mode='robust')
    monkeypatch.setattr(kernels.CONTROLLER_TICK, 'get', lambda wait=False: None)
    calls = []
    monkeypatch.setattr(ctrls[1], '_compiled_tick', lambda *a: calls.append(a))
    ref, fast = _run_pair(robot, ctrls, ticks=50)
    assert not calls
    np.testing.assert_array_equal(fast, ref)


def test_switch(monkeypatch):
    monkeypatch.delenv('FJ_KERNEL', raising=False)
    assert kernels.choose_kernel() == 'numba'
    monkeypatch.setenv('FJ_KERNEL', 'numpy')
    assert kernels.choose_kernel() == 'numpy'
    assert kernels.choose_kernel('numba') == 'numba'
    with pytest.raises(ValueError, match='kernel must be'):
        kernels.choose_kernel('cuda')
    monkeypatch.setenv('FJ_KERNEL', 'fortran')
    with pytest.raises(ValueError):
        JointPlant(load_robot().joints[:1])
