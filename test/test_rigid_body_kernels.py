"""The compiled rigid-body dynamics (fj_plant_sim.rigid_body_kernels) against pinocchio, the
reference: ABA and gravity at random states to 1e-12 relative, the coupled plant's period
and the closed loop of gravity feedforward, controller and plant (fj_plant_sim.robot_loop)
along the sec. 4.2 path to 1e-9 rad on link and motor angles."""
from __future__ import annotations

import numpy as np
import pinocchio
import pytest

pytest.importorskip('numba')

from fj_control.core.gravity import GravityFeedforward  # noqa: E402
from fj_control.core.joint_controller import JointController, design_joint  # noqa: E402
from fj_control.core.robot_model import POSES, RobotModel  # noqa: E402
from fj_plant_sim import rigid_body_kernels as rb  # noqa: E402
from fj_plant_sim.coupled_plant import (COUPLED_KERNELS, RIGID_BODY_KERNELS,  # noqa: E402
                                        CoupledRobotPlant)
from fj_plant_sim.robot_loop import run_robot_loop  # noqa: E402
from test_coupled_kernels import _torques  # noqa: E402  (the same torque sequence)


def _rotated(model: pinocchio.Model, seed: int = 5) -> pinocchio.Model:
    """A copy with random rotations in every joint placement and two unaligned axes (the
    general case the URDF, all placements unrotated and axes along x, y or z, lacks)."""
    rng = np.random.default_rng(seed)
    out = pinocchio.Model()
    for i in range(1, model.njoints):
        axis = rng.normal(size=3)
        joint = (pinocchio.JointModelRevoluteUnaligned(axis / np.linalg.norm(axis))
                 if i in (2, 5) else model.joints[i])
        rotation = pinocchio.Quaternion(rng.normal(size=4)).normalized().matrix()
        placement = pinocchio.SE3(rotation, model.jointPlacements[i].translation)
        index = out.addJoint(i - 1, joint, placement, model.names[i])
        out.appendBodyToJoint(index, model.inertias[i], pinocchio.SE3.Identity())
    return out


def _models():
    base = RobotModel().model
    light = RobotModel(payload_mass=20.0).model
    weightless = pinocchio.Model(base)
    weightless.gravity = pinocchio.Motion.Zero()
    return {'urdf': base, 'payload 20 kg': light, 'no gravity': weightless,
            'rotated placements, unaligned axes': _rotated(base)}


@pytest.mark.parametrize('name', list(_models()))
def test_aba_and_gravity_equal_pinocchio_at_random_states(name):
    model = _models()[name]
    data = model.createData()
    chain = rb.chain_arrays(model)
    work = rb.make_work(model.nv)
    rng = np.random.default_rng(11)
    worst_aba = worst_gravity = 0.0
    for _ in range(300):
        q = rng.uniform(-np.pi, np.pi, model.nq)
        qd = rng.uniform(-3.0, 3.0, model.nv)
        tau = rng.uniform(-5e3, 5e3, model.nv)
        expected = pinocchio.aba(model, data, q, qd, tau).copy()
        got = np.empty(model.nv)
        rb.aba(*chain, q, qd, tau, got, *work)
        worst_aba = max(worst_aba, np.max(np.abs(got - expected)) / np.max(np.abs(expected)))
        gravity = pinocchio.computeGeneralizedGravity(model, data, q).copy()
        rb.gravity_torque(*chain, q, got, work[0], work[8], work[2])
        scale = max(np.max(np.abs(gravity)), 1.0)     # 'no gravity': exactly zero
        worst_gravity = max(worst_gravity, np.max(np.abs(got - gravity)) / scale)
    assert worst_aba <= 1e-12
    assert worst_gravity <= 1e-12


def test_a_joint_that_is_not_revolute_is_refused():
    model = pinocchio.Model()
    model.addJoint(0, pinocchio.JointModelPX(), pinocchio.SE3.Identity(), 'slide')
    with pytest.raises(ValueError, match='not revolute'):
        rb.chain_arrays(model)




@pytest.mark.parametrize('coupling', [True, False])
def test_compiled_period_equals_the_pinocchio_step(model, robot, coupling):
    assert RIGID_BODY_KERNELS.get(wait=True) is not None, RIGID_BODY_KERNELS.error
    COUPLED_KERNELS.get(wait=True)
    plants = [CoupledRobotPlant(robot.joints, model, robot.controller.period,
                                coupling=coupling, rigid_body=body)
              for body in ('pinocchio', 'compiled')]
    for plant in plants:
        plant.reset(POSES['iii'], preload=True)
    reference, compiled = plants
    worst = 0.0
    for tau in _torques(reference, 400):
        reference.step(tau)
        compiled.step(tau)
        worst = max(worst, float(np.max(np.abs(compiled.x - reference.x))))
        np.testing.assert_array_equal(compiled.applied_torque, reference.applied_torque)
    assert worst <= 1e-9
    if not coupling:             # no rigid-body call: the same arithmetic, bit for bit
        np.testing.assert_array_equal(compiled.x, reference.x)
    assert compiled.time == reference.time
    with pytest.raises(ValueError, match='rigid_body'):
        CoupledRobotPlant(robot.joints, model, rigid_body='fast')


def _controller(robot) -> JointController:
    designs = [design_joint(j, robot.controller) for j in robot.joints]
    return JointController(designs, np.ones(6), np.full(6, 0.05), 0.0)


def test_closed_loop_along_the_path_equals_the_pinocchio_loop(model, robot):
    """1.5 s of the sec. 4.2 short path (robust controller, gravity feedforward 'drive'
    way, plant with friction and quantisation): the compiled loop against the loop of
    ``feedforward.reference``, ``ctrl.step`` and ``plant.step`` on pinocchio."""
    from fj_control.experiments import path as pe
    short = pe.RoundedRectangle(centre=(2.1, 0.0, 0.5), size=(0.3, 0.4), radius=0.08)
    ref = pe.path_trajectory(model, robot.joints, short, robot.controller.period)
    ticks = 1500
    runs = []
    for compiled in (False, True):
        plant = CoupledRobotPlant(robot.joints, model, robot.controller.period)
        plant.reset(ref.q[0], preload=True)
        ctrl = _controller(robot)
        ctrl.reset(plant.measured_motor_angle)
        out = run_robot_loop(ctrl, plant, GravityFeedforward(model, robot.joints),
                             ref.q[:ticks], ref.qd[:ticks], ref.qdd[:ticks], ref.qddd[:ticks],
                             compiled=compiled)
        runs.append((out, plant, ctrl))
    (link, motor, torque), plant, ctrl = runs[0]
    (fast_link, fast_motor, fast_torque), fast_plant, fast_ctrl = runs[1]
    assert np.ptp(link, axis=0).max() > 0.1           # it moved
    assert np.max(np.abs(fast_link - link)) <= 1e-9
    assert np.max(np.abs(fast_motor - motor)) <= 1e-9
    assert np.max(np.abs(fast_torque - torque)) <= 1e-6
    assert np.max(np.abs(fast_plant.x - plant.x)) <= 1e-9
    assert np.max(np.abs(fast_ctrl.x_hat - ctrl.x_hat)) <= 1e-9
    assert fast_plant.time == pytest.approx(plant.time)


@pytest.mark.parametrize('method', ['robust_ff', 'conventional_posesched'])
def test_path_experiment_with_the_compiled_plant_equals_the_pinocchio_one(model, robot, method):
    """``simulate_path`` (fj-experiment path) on the compiled plant against the pinocchio
    plant, the short path: link angles to 1e-9 rad, torques to 1e-6 N m (in fact the
    encoder counts never differ, so the controllers see the same inputs)."""
    from fj_control.experiments import path as pe
    from fj_control.experiments.grid import GainBook
    from fj_control.experiments.path.control import design_ratios
    short = pe.RoundedRectangle(centre=(2.1, 0.0, 0.5), size=(0.3, 0.4), radius=0.08)
    ref = pe.path_trajectory(model, robot.joints, short, robot.controller.period)
    ratios = design_ratios(model, robot.joints, ref.q[0])
    books = [GainBook(j, robot.controller) for j in robot.joints]
    (link, torque), (fast_link, fast_torque) = (
        pe.simulate_path(method, ref, model, robot.joints, robot, ratios, books,
                         rigid_body=body) for body in ('pinocchio', 'compiled'))
    assert np.max(np.abs(fast_link - link)) <= 1e-9
    assert np.max(np.abs(fast_torque - torque)) <= 1e-6
