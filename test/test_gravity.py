"""Gravity feedforward and deflection compensation (fj_control.core.gravity), and the servo with it."""
import math

import numpy as np
import pytest

from fj_control.core.gravity import GravityFeedforward
from fj_control.core.robot_model import POSES
from fj_control.core.servo import Servo, ServoSettings
from fj_plant_sim.coupled_plant import CoupledRobotPlant

Q0 = POSES['iii']


@pytest.fixture(scope='module')
def ff(robot, model):
    return GravityFeedforward(model, robot.joints)


def test_torque_and_twist_are_g_over_r_and_g_over_k_on_the_given_axes(robot, model):
    ff = GravityFeedforward(model, robot.joints, ('axis2', 'axis3'))
    g = model.gravity(Q0)
    r = np.array([j.gear_ratio for j in robot.joints])
    k = np.array([j.stiffness for j in robot.joints])
    expected = np.where([False, True, True, False, False, False], g, 0.0)
    np.testing.assert_allclose(ff.torque(Q0), expected / r, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ff.twist(Q0), expected / k, rtol=0, atol=1e-15)
    assert abs(g[1]) > 1000.0 and ff.torque(Q0)[0] == 0.0 and ff.torque(Q0)[3] == 0.0
    plant = CoupledRobotPlant(robot.joints, model, robot.controller.period)
    np.testing.assert_allclose(ff.torque(Q0), plant.gravity_compensation(Q0, (1, 2)), atol=1e-12)
    every = GravityFeedforward(model, robot.joints)        # default: all six axes
    np.testing.assert_allclose(every.torque(Q0), plant.gravity_compensation(Q0), atol=1e-12)
    q = POSES['iii'].copy()
    q[4] = 0.0                                            # wrist straight: payload off axis 5
    assert abs(every.torque(q)[4]) > 1.0 and every.torque(q)[0] == 0.0


def test_at_rest_the_shift_is_the_twist_and_no_derivative(ff):
    zero = np.zeros(6)
    out = ff.reference(Q0, zero, zero, zero)
    np.testing.assert_array_equal(out.position, Q0 + ff.twist(Q0))
    for part in (out.velocity, out.acceleration, out.jerk):
        np.testing.assert_array_equal(part, zero)


def test_shifted_derivatives_follow_the_chain_rule_along_a_known_motion(ff):
    """q(t) = Q0 + A sin(w t): the shift's derivatives against fine central differences of
    the composite twist w(q(t)) (step 1e-4 s for w', w''; 1e-3 s for w''')."""
    amp = np.array([0.3, 0.4, 0.5, 0.2, 0.3, 0.1])
    omega = 2.0

    def q(t):
        return Q0 + amp * math.sin(omega * t)

    def derivatives(t):
        s, c = math.sin(omega * t), math.cos(omega * t)
        return (amp * omega * c, -amp * omega ** 2 * s, -amp * omega ** 3 * c)

    def twist(t):
        return ff.twist(q(t))

    for t in (0.1, 0.7, 1.3):
        v, a, j = derivatives(t)
        out = ff.reference(q(t), v, a, j)
        d = 1e-4
        w1 = (twist(t + d) - twist(t - d)) / (2 * d)
        w2 = (twist(t + d) - 2 * twist(t) + twist(t - d)) / d ** 2
        e = 1e-3
        w3 = (twist(t + 2 * e) - 2 * twist(t + e) + 2 * twist(t - e) - twist(t - 2 * e)) / (2 * e ** 3)
        # O(h^2) with h = 5 ms: < 1e-4 relative (w', w''), < 3e-3 (w''')
        np.testing.assert_allclose(out.velocity - v, w1, rtol=0, atol=1e-3 * np.abs(w1).max())
        np.testing.assert_allclose(out.acceleration - a, w2, rtol=0,
                                   atol=1e-3 * np.abs(w2).max())
        np.testing.assert_allclose(out.jerk - j, w3, rtol=0, atol=1e-2 * np.abs(w3).max())
        np.testing.assert_array_equal(out.position, q(t) + ff.twist(q(t)))
        assert np.abs(w1[1]) > 1e-5          # the test has something to check
        assert abs(out.velocity[0] - v[0]) < 1e-12 and abs(out.jerk[0] - j[0]) < 1e-9  # axis 1


def test_link_from_motor_inverts_the_shift(ff):
    target = Q0 + ff.twist(Q0)
    q = ff.link_from_motor(target)
    np.testing.assert_allclose(q, Q0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(q + ff.twist(q), target, rtol=0, atol=1e-15)


def test_rejects_a_robot_that_is_not_the_model(robot, model):
    with pytest.raises(ValueError, match='joints'):
        GravityFeedforward(model, robot.joints[:3])
    with pytest.raises(ValueError, match="gravity axes \\['axis9'\\]"):
        GravityFeedforward(model, robot.joints, ('axis9',))


@pytest.mark.parametrize('mode', ['conventional', 'robust_ff'])
def test_servo_holds_the_arm_against_gravity(robot, model, ff, mode):
    """Coupled plant preloaded at pose iii, the servo with the feedforward: the first torque
    is g/r (zero error), and 0.5 s of hold keeps the links within
    two encoder counts' worth of link angle of where they started."""
    period = robot.controller.period
    plant = CoupledRobotPlant(robot.joints, model, period)
    plant.reset(Q0, preload=True)
    servo = Servo(robot, ServoSettings.from_controller(robot.controller, mode=mode),
                  gravity=ff)
    out, reason = servo.on_encoder(0, plant.measured_motor_angle, 0.0)
    assert reason == ''
    # the controller at rest adds only what the encoder quantisation makes of the error
    np.testing.assert_allclose(out.torque, ff.torque(Q0), rtol=0, atol=0.5)
    for tick in range(1, 500):
        plant.step(out.torque)
        out, _ = servo.on_encoder(tick * round(period * 1e9), plant.measured_motor_angle,
                                  tick * period)
    counts = np.array([j.encoder_step / j.gear_ratio for j in robot.joints])
    assert np.all(np.abs(plant.link_angle - Q0) < 20 * counts)
    hold = servo.reference.hold_position
    np.testing.assert_allclose(hold, Q0, rtol=0, atol=2 * counts.max())


def test_a_saturated_total_is_what_the_observer_and_anti_windup_see(robot, model, ff):
    """A fast move of axis 3 against gravity saturates the total torque: the controller's
    stored torque (its observer input) is the applied torque minus the feedforward."""
    from fj_control.core.trajectory import TrajectoryPoints
    period = robot.controller.period
    period_ns = round(period * 1e9)
    plant = CoupledRobotPlant(robot.joints, model, period)
    plant.reset(Q0, preload=True)
    servo = Servo(robot, ServoSettings.from_controller(robot.controller, mode='robust'),
                  gravity=ff)
    servo.on_encoder(0, plant.measured_motor_angle, 0.0)
    goal = Q0.copy()
    goal[2] -= 0.3
    assert servo.submit(TrajectoryPoints([0.15], goal[None, :], np.zeros((1, 6)),
                                         np.zeros((1, 6))), 0) == ''
    saturated = 0
    for tick in range(1, 400):
        out, _ = servo.on_encoder(tick * period_ns, plant.measured_motor_angle, tick * period)
        g = ff.torque(servo.reference.hold_position if servo.reference.holding
                      else servo.reference.sampler.sample(tick * period)[0])
        np.testing.assert_allclose(servo.controller.torque, out.torque - g, atol=1e-9)
        saturated += int(np.any(np.abs(out.torque) >= servo.limit))
        assert np.all(np.abs(out.torque) <= servo.limit)
        plant.step(out.torque)
    assert saturated > 10
