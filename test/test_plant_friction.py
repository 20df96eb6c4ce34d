"""Implicit Coulomb friction of the simulated plants: stick below F_c, slip at F_c above it."""
import dataclasses

import numpy as np
import pytest

from fj_control.core.robot_model import POSES
from fj_plant_sim.coupled_plant import CoupledRobotPlant
from fj_plant_sim.joint_plant import JointPlant

T = 1e-3


@pytest.fixture(scope='module')
def axis1(robot):
    joint = robot.joints[0]
    assert joint.coulomb_friction > 0
    return joint


def test_a_torque_below_friction_leaves_the_motor_at_rest_exactly(axis1):
    plant = JointPlant([axis1], T)
    plant.reset(np.array([0.1]))
    start = plant.x.copy()
    for _ in range(2000):
        plant.step(np.array([0.5 * axis1.coulomb_friction]))
        assert abs(plant.x[0, 1]) < 1e-15        # the old explicit law chattered at ~1e-2
    np.testing.assert_allclose(plant.x, start, rtol=0, atol=1e-12)   # rounding of r q


def test_above_breakaway_friction_is_f_c_against_the_motion(axis1):
    """From rest with 3 F_c the motor moves forward all along, so the plant equals the
    frictionless one driven by 2 F_c."""
    plant = JointPlant([axis1], T)
    smooth = JointPlant([dataclasses.replace(axis1, coulomb_friction=0.0)], T)
    f_c = axis1.coulomb_friction
    for _ in range(300):
        plant.step(np.array([3 * f_c]))
        smooth.step(np.array([2 * f_c]))
        assert plant.x[0, 1] > 0
    np.testing.assert_allclose(plant.x, smooth.x, rtol=1e-9, atol=1e-15)
    assert plant.x[0, 0] > 1e-3


def test_a_coasting_motor_stops_and_stays_stopped(axis1):
    """Spinning at 1 rad/s with no torque: friction and the spring bring it to rest; once
    stuck (the spring torque on the motor below F_c) it stays exactly there."""
    plant = JointPlant([axis1], T)
    plant.x[0, 1] = 1.0
    for _ in range(3000):
        plant.step(np.array([0.0]))
    rest = plant.x.copy()
    assert abs(rest[0, 1]) < 1e-12
    twist = abs(rest[0, 0] / axis1.gear_ratio - rest[0, 2])
    assert axis1.stiffness * twist / axis1.gear_ratio <= axis1.coulomb_friction
    for _ in range(500):
        plant.step(np.array([0.0]))
        assert abs(plant.x[0, 1]) < 1e-12
    # stuck: only the in-step response to the ringing spring moves it (< 1e-3 encoder count)
    assert abs(plant.x[0, 0] - rest[0, 0]) < 1e-8


def test_the_coupled_plant_holds_the_pose_with_friction_on(robot, model):
    """Preloaded at pose iii and driven by g/r plus half the friction on every axis: the
    motors stay stuck, exactly; the links move < 5e-8 rad in 0.5 s (the frictionless motor
    inside each RK4 step tugs the spring by O(h^2)). The explicit smoothed law before it
    crept 2.9e-3 rad at the motor and 2.1e-5 rad at the link here."""
    plant = CoupledRobotPlant(robot.joints, model, T)
    q0 = POSES['iii']
    plant.reset(q0, preload=True)
    start = plant.x.copy()
    torque = plant.gravity_compensation(q0) + 0.5 * plant.friction
    for _ in range(500):
        plant.step(torque)
    np.testing.assert_array_equal(plant.x[:, :2], start[:, :2])
    np.testing.assert_allclose(plant.x[:, 2], start[:, 2], rtol=0, atol=5e-8)
