"""The coupled flexible-joint plant: decoupled limit, energy, gravity balance, interface."""
import dataclasses
import math

import numpy as np
import pytest

from fj_control.core.params import load_robot
from fj_control.core.robot_model import POSES, RobotModel
from fj_plant_sim.coupled_plant import CoupledRobotPlant, gravity_compensation
from fj_plant_sim.joint_plant import JointPlant

Q0 = POSES['iii']


@pytest.fixture(scope='module')
def joints():
    return load_robot().joints


@pytest.fixture(scope='module')
def model():
    return RobotModel()


def lossless(joints):
    return [dataclasses.replace(j, motor_damping=0.0, spring_damping=0.0, link_damping=0.0,
                                coulomb_friction=0.0) for j in joints]


def _largest_difference(joints, model, substeps=4):
    """Largest |coupled(coupling=False) - JointPlant| per state column over 0.5 s of random
    torques up to 30 % of the limits (RK4 against the exact transition, same fine step)."""
    tau = np.random.default_rng(1).uniform(-0.3, 0.3, (500, 6)) * [j.torque_limit for j in joints]
    coupled = CoupledRobotPlant(joints, model, coupling=False, substeps=substeps)
    plant = JointPlant(joints, substeps=substeps)
    coupled.reset(Q0)
    plant.reset(Q0)
    worst = np.zeros(4)
    for u in tau:
        coupled.step(u)
        plant.step(u)
        worst = np.maximum(worst, np.abs(coupled.x - plant.x).max(axis=0))
    np.testing.assert_allclose(coupled.applied_torque, plant.applied_torque)
    assert np.abs(plant.x[:, 0]).max() > 50 and np.abs(plant.x[:, 2]).max() > 0.5   # moved
    return worst


def test_without_coupling_it_is_the_decoupled_joint_plant(joints, model):
    worst = _largest_difference([dataclasses.replace(j, coulomb_friction=0.0) for j in joints],
                                model)
    assert worst[2] < 1e-8                           # link angle [rad]
    assert worst[3] < 1e-6                           # link velocity [rad/s]
    assert worst[0] < 1e-6 and worst[1] < 1e-4       # motor angle, velocity


def test_with_friction_the_two_plants_converge_together(joints, model):
    """Stick and slip make either friction step first order; the plants' friction responses
    differ (``Gamma_h f`` exact vs ``f h / J_m`` after RK4), so they agree to O(h): 2e-6
    rad of link angle at h = 0.25 ms, 4x less at 4x the substeps."""
    coarse = _largest_difference(joints, model, 4)
    fine = _largest_difference(joints, model, 16)
    assert coarse[2] < 5e-6
    assert fine[2] < coarse[2] / 3 and fine[0] < coarse[0] / 3


def test_decoupled_plant_uses_the_given_link_inertia(joints, model):
    # a constant spring twist accelerates the link at K th_s / J_L
    scaled = [j.at_inertia(2.0) for j in joints]
    plant = CoupledRobotPlant(scaled, model, coupling=False, quantise=False)
    plant.reset(np.zeros(6))
    th_m, w_m, q, qd = plant.x.T
    _, _, _, qdd = plant._derivative(th_m + plant.r * 1e-4, w_m, q, qd, np.zeros(6))
    np.testing.assert_allclose(qdd, [j.stiffness * 1e-4 / j.link_inertia for j in scaled])


def test_lossless_coupled_robot_conserves_energy(joints, model):
    plant = CoupledRobotPlant(lossless(joints), model, gravity=False, quantise=False)
    plant.reset(Q0)
    plant.x[:, 3] = [0.5, -0.4, 0.6, 1.0, -1.0, 2.0]          # link velocities
    plant.x[:, 1] = plant.r * plant.x[:, 3] * 1.01            # motors 1 % faster: springs ring
    plant.x[:, 0] += plant.r * 1e-4                           # and start twisted
    start = plant.energy()
    energies = []
    for _ in range(500):                                      # 0.5 s, tau = 0
        plant.step(np.zeros(6))
        energies.append(plant.energy())
    assert np.abs(plant.x[:, 2] - Q0).max() > 0.1             # large motion: M(q) changed
    assert max(abs(e / start - 1.0) for e in energies) < 1e-8


def test_gravity_is_carried_by_the_spring_in_equilibrium(joints, model):
    plant = CoupledRobotPlant(joints, model)
    plant.reset(Q0, preload=True)
    th_s = plant.motor_angle / plant.r - plant.link_angle
    np.testing.assert_allclose(plant.k * th_s, model.gravity(Q0), atol=1e-6)
    assert model.gravity(Q0)[1] < -4000                       # axis 2 really carries load


def test_gravity_compensation_holds_the_pose(joints, model):
    smooth = [dataclasses.replace(j, coulomb_friction=0.0) for j in joints]
    plant = CoupledRobotPlant(smooth, model)
    plant.reset(Q0, preload=True)
    tau = plant.gravity_compensation(Q0, axes=None)
    for _ in range(500):
        plant.step(tau)
    assert np.abs(plant.link_angle - Q0).max() < 1e-9
    # without it the arm falls: axis 2 sags by degrees within 0.5 s
    plant.reset(Q0, preload=True)
    for _ in range(500):
        plant.step(np.zeros(6))
    assert abs(plant.link_angle[1] - Q0[1]) > math.radians(1.0)


def test_gravity_compensation_is_g_over_r_on_the_gravity_axes(joints, model):
    r = np.array([j.gear_ratio for j in joints])
    tau = gravity_compensation(model, Q0, r, (1, 2))
    g = model.gravity(Q0)
    np.testing.assert_allclose(tau[[1, 2]], g[[1, 2]] / r[[1, 2]])
    assert np.all(tau[[0, 3, 4, 5]] == 0.0)
    plant = CoupledRobotPlant(joints, model)
    np.testing.assert_allclose(plant.gravity_compensation(Q0, (1, 2)), tau)
    np.testing.assert_allclose(plant.gravity_compensation(Q0), g / r)       # default: all
    assert np.all(CoupledRobotPlant(joints, model, gravity=False).gravity_compensation(Q0) == 0)


def test_interface_matches_joint_plant(joints, model):
    plant = CoupledRobotPlant(joints, model)
    plant.reset(Q0)
    plant.step(np.full(6, 1e6))                                # saturates
    np.testing.assert_allclose(plant.applied_torque, [j.torque_limit for j in joints])
    plant.step(np.full(6, np.nan))                             # NaN read as zero
    assert np.all(plant.applied_torque == 0.0)
    steps = np.array([j.encoder_step for j in joints])
    counts = plant.measured_motor_angle / steps
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.all(plant.motor_angle - plant.measured_motor_angle < steps)
    for name in ('motor_velocity', 'link_angle', 'link_velocity'):
        assert getattr(plant, name).shape == (6,)
    assert plant.time == pytest.approx(2e-3)
    with pytest.raises(ValueError, match='expected 6 joints'):
        CoupledRobotPlant(joints[:3], model)
