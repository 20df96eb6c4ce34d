"""A drive that applies each torque one period late, and the controller's predictor for it.

On the exact plant (the observer's own model: no friction, no quantisation, no parameter
error) the predictive controller behind a one-period transport delay, fed the reference
one period ahead, runs the undelayed loop tick for tick; the plain controller behind the
same delay loses damping (robust_ff: peak torque up by half).
"""
import dataclasses

import numpy as np
import pytest

from fj_control.experiments import grid as ex
from fj_plant_sim.joint_plant import JointPlant

CASE = (1.0, 0.0, 0.0)


@pytest.fixture(scope='module')
def setting(robot):
    joint = dataclasses.replace(robot.joints[0], coulomb_friction=0.0)
    controller = robot.controller
    ref = ex.axis_reference(joint, controller.period, ex.DEFAULT_JERK)
    return joint, controller, ref, ex.GainBook(joint, controller)


def run(method, setting, delay_in_plant: int, delay_in_controller: int):
    """Link angles (steps,) and torques applied, with the torque applied ``delay_in_plant``
    periods late and the controller told ``delay_in_controller``."""
    joint, controller, ref, gains = setting
    ctrl = ex.build_controller([ex.Case(*CASE, method)], joint, controller, gains,
                               transport_delay=delay_in_controller)
    plant = JointPlant([joint], controller.period, quantise=False)
    queue = [np.zeros(1)] * delay_in_plant
    lead = 5                          # ticks at rest before the move (as the ROS runs hold)
    n = len(ref.t) + lead
    link, applied = np.empty(n), np.empty(n)
    for i in range(n):
        # the reference at the time the torque acts
        k = min(i + delay_in_controller - lead, len(ref.t) - 1)
        if k < 0:                     # holding still before the move
            sample = (ref.position[0], 0.0, 0.0, 0.0)
        else:
            sample = (ref.position[k], ref.velocity[k], ref.acceleration[k], ref.jerk[k])
        tau = ctrl.step(plant.measured_motor_angle, *sample)
        queue.append(tau)
        u = queue.pop(0)
        plant.step(u)
        link[i], applied[i] = plant.link_angle[0], u[0]
    return link, applied


@pytest.mark.parametrize('method', ['conventional', 'robust', 'robust_ff'])
def test_the_predictor_behind_a_one_period_delay_is_the_undelayed_loop(setting, method):
    undelayed, tau0 = run(method, setting, 0, 0)
    predicted, tau1 = run(method, setting, 1, 1)
    assert np.abs(undelayed).max() > 0.1                       # the joint moved (10 deg)
    np.testing.assert_allclose(predicted, undelayed, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tau1[1:-1], tau0[1:-1], rtol=0, atol=1e-7)


def test_without_the_predictor_the_delay_costs_robust_ff_its_damping(setting):
    _, tau0 = run('robust_ff', setting, 0, 0)
    _, plain = run('robust_ff', setting, 1, 0)
    _, predicted = run('robust_ff', setting, 1, 1)
    assert np.abs(plain).max() > 1.3 * np.abs(tau0).max()
    assert np.abs(predicted).max() == pytest.approx(np.abs(tau0).max(), rel=1e-6)


def test_state_round_trip_keeps_the_pending_command(setting):
    joint, controller, ref, gains = setting
    ctrl = ex.build_controller([ex.Case(*CASE, 'robust_ff')], joint, controller, gains,
                               transport_delay=1)
    for i in range(50):
        ctrl.step(np.array([1e-4 * i]), ref.position[i + 1], ref.velocity[i + 1],
                  ref.acceleration[i + 1], ref.jerk[i + 1])
    state = ctrl.get_state()
    assert state.shape == (1, 8) and state[0, 7] == ctrl.pending[0] != 0.0
    ctrl.pending = np.zeros(1)
    ctrl.set_state(state)
    assert ctrl.pending[0] == state[0, 7]
    with pytest.raises(ValueError, match='transport_delay must be 0 or 1'):
        ex.build_controller([ex.Case(*CASE, 'robust')], joint, controller, gains,
                            transport_delay=2)


def test_the_servo_samples_the_reference_when_its_torque_acts(robot):
    """transport_delay 1: the tick stamped t takes the reference of t + T (the state table's
    reference column), so a trajectory starting at S shows up in the tick stamped S - T."""
    from fj_control.core.servo import Servo, ServoSettings
    from fj_control.core.trajectory import TrajectoryPoints
    period_ns = round(robot.controller.period * 1e9)
    servos = {d: Servo(robot, ServoSettings.from_controller(robot.controller,
                                                            mode='conventional'),
                       transport_delay=d) for d in (0, 1)}
    goal = np.zeros((1, 6))
    goal[0, 0] = 0.1
    points = TrajectoryPoints(times=[0.5], positions=goal, velocities=np.zeros((1, 6)),
                              accelerations=np.zeros((1, 6)))
    start = 10 * period_ns
    tables = {}
    for d, s in servos.items():
        s.on_encoder(0, np.zeros(6), 0.0)
        assert s.submit(points, start) == ''
        tables[d] = [s.on_encoder(k * period_ns, np.zeros(6), 1e-3 * k)[0].state[0, 0]
                     for k in range(1, 40)]
    np.testing.assert_array_equal(tables[1][:-1], tables[0][1:])
    assert tables[0][9] == 0.0 and tables[0][10] > 0.0      # the move starts after S
    with pytest.raises(ValueError, match='transport_delay must be 0 or 1'):
        Servo(robot, transport_delay=3)


def test_with_delay_a_trajectory_stamped_at_the_last_tick_starts_at_the_reference_time(robot):
    from fj_control.core.servo import Servo, ServoSettings
    from fj_control.core.trajectory import TrajectoryPoints
    period_ns = round(robot.controller.period * 1e9)
    servo = Servo(robot, ServoSettings.from_controller(robot.controller, mode='conventional'),
                  transport_delay=1)
    for k in range(5):
        servo.on_encoder(k * period_ns, np.zeros(6), 1e-3 * k)
    points = TrajectoryPoints(times=[0.5], positions=np.full((1, 6), 0.01),
                              velocities=np.zeros((1, 6)), accelerations=np.zeros((1, 6)))
    assert servo.submit(points, 4 * period_ns) == ''          # the last tick: accepted
    reason = servo.submit(points, 3 * period_ns)
    assert 'before the current time 0.004000000 s' in reason
