"""robust_ff_coupled in the controller's servo (``core.coupled_servo``), without ROS.

The quintic segments' snap against closed forms; the servo driven tick by tick on the
coupled plant reproduces ``simulate_coupled(..., derivatives='trajectory')``; bad
configurations are refused with a reason and a mode change while it runs is rejected.
"""
import numpy as np
import pytest

from fj_control.core.coupled_servo import CoupledServo
from fj_control.core.gravity import GRAVITY_AXES, GravityFeedforward
from fj_control.core.servo import GainUpdate, ServoSettings
from fj_control.core.trajectory import TrajectoryPoints, TrajectorySampler
from fj_control.core.trajectory_handler import TrajectoryHandler, prepare_points
from fj_control.experiments import path as pe
from fj_control.experiments.path import coupled as cp
from fj_plant_sim.coupled_plant import CoupledRobotPlant

SHORT = pe.RoundedRectangle(centre=(2.1, 0.0, 0.5), size=(0.3, 0.4), radius=0.08)
NS = 1_000_000_000


def test_quintic_segment_snap_is_the_polynomials_fourth_derivative():
    """Points sampled from one quintic polynomial p(t) (p, v, a at each point) give
    segments equal to p, so their snap is ``p''''`` = 24 c4 + 120 c5 t exactly; zero before
    the start, from the end on, and for cubic points; the handler's snap is the active
    trajectory's at the tick, zero while holding."""
    c = np.array([0.1, -0.2, 0.3, 0.5, -0.7, 0.4])          # ascending coefficients
    poly = np.polynomial.Polynomial(c)
    times = np.linspace(0.0, 1.0, 6)
    d = [poly.deriv(n) for n in range(5)]
    points = TrajectoryPoints(times, d[0](times)[:, None], d[1](times)[:, None],
                              d[2](times)[:, None])
    sampler = TrajectorySampler(points, 2.0, [d[0](0.0)])
    for t in (0.0, 0.13, 0.5, 0.61, 0.999):
        assert sampler.snap(2.0 + t)[0] == pytest.approx(24 * c[4] + 120 * c[5] * t, abs=1e-7)
        assert sampler.jerk(2.0 + t)[0] == pytest.approx(d[3](t), abs=1e-8)
    assert sampler.snap(1.9)[0] == 0.0 and sampler.snap(3.0)[0] == 0.0
    cubic = TrajectorySampler(TrajectoryPoints(times, d[0](times)[:, None],
                                               d[1](times)[:, None]), 0.0, [d[0](0.0)])
    assert cubic.snap(0.5)[0] == 0.0
    handler = TrajectoryHandler(1)
    handler.reset([d[0](0.0)])
    assert handler.snap(0)[0] == 0.0
    assert handler.submit(points, NS) == ''
    handler.sample(NS + NS // 2)
    assert handler.snap(NS + NS // 2)[0] == pytest.approx(24 * c[4] + 60 * c[5], abs=1e-7)


@pytest.fixture(scope='module')
def short_run(model, robot):
    """The servo on the coupled plant along the short path's C^4 reference: 100 ticks of
    hold, then the dense points (as the node gets them) from tick 100."""
    joints = robot.joints
    smooth = cp.smooth_path_trajectory(model, joints, SHORT, robot.controller.period)
    ratios = pe.design_ratios(model, joints, smooth.q[0])
    settings = ServoSettings.from_controller(robot.controller, mode='robust_ff',
                                             redesign_threshold=0.0)
    servo = CoupledServo(robot, model, settings,
                         gravity=GravityFeedforward(model, joints, GRAVITY_AXES))
    assert servo.set_gains(GainUpdate(ratios, np.zeros(6), np.zeros(6))) == ''
    plan, reason = prepare_points(cp.move_points(smooth), 6)
    assert reason == ''
    plant = CoupledRobotPlant(joints, model, robot.controller.period)
    plant.reset(smooth.q[0], preload=True)
    period_ns, start = round(robot.controller.period * NS), 100
    link, torque = [], []
    for i in range(start + len(smooth.t)):
        if i == 1:
            assert servo.submit(plan, start * period_ns) == ''
        if i >= start:
            link.append(plant.link_angle.copy())
        out, reason = servo.on_encoder(i * period_ns, plant.measured_motor_angle, 1e-3 * i)
        assert out is not None, reason
        assert np.all(np.abs(out.torque) <= servo.limit)
        if i >= start:
            torque.append(out.torque)
        plant.step(out.torque)
    return servo, smooth, ratios, np.array(link), np.array(torque)


def test_servo_reproduces_the_offline_run_on_the_same_derivatives(short_run, model, robot):
    """Path errors within 0.1 % of ``simulate_coupled(derivatives='trajectory')`` (measured
    0.002 %: the servo holds 100 ticks first, at the quantised encoder's pose), and the
    bars of the issue on the short path; the peak torque within 1 %."""
    servo, smooth, ratios, link, torque = short_run
    distance = pe.PathDistance(SHORT)
    offline, offline_torque = cp.simulate_coupled(smooth, model, robot.joints, robot, ratios,
                                                  derivatives='trajectory')
    ros = cp.path_row('servo', smooth, link, torque, model, robot.joints, distance)
    off = cp.path_row('offline', smooth, offline, offline_torque, model, robot.joints,
                      distance)
    for key in ('max_path_error_mm', 'rms_path_error_mm'):
        assert ros[key] == pytest.approx(off[key], rel=1e-3), key
    assert ros['max_path_error_mm'] < 1.0 and ros['rms_path_error_mm'] < 0.4
    assert ros['hold_error_mm'] < 0.05 and ros['peak_torque_ratio'] < 1.0
    assert ros['peak_torque_ratio'] == pytest.approx(off['peak_torque_ratio'], rel=1e-2)
    assert servo.gain_source == 'coupled_design' and servo.counters['redesigns'] == 1


def test_trajectory_derivatives_are_the_points_own_on_the_grid(model, robot):
    """``trajectory_reference``: p, v, a of the dense points exactly; jerk within 1 % and
    snap within 20 % of the C^4 reference's peak (the snap steps at the turn ends)."""
    smooth = cp.smooth_path_trajectory(model, robot.joints, SHORT, robot.controller.period)
    seen = cp.trajectory_reference(smooth)
    for name in ('q', 'qd', 'qdd'):
        np.testing.assert_array_equal(getattr(seen, name), getattr(smooth, name))
    jerk_error = np.abs(seen.qddd - smooth.qddd).max() / np.abs(smooth.qddd).max()
    snap_error = np.abs(seen.qdddd - smooth.qdddd).max() / np.abs(smooth.qdddd).max()
    assert 0.0 < jerk_error < 0.01 and 0.0 < snap_error < 0.2
    with pytest.raises(ValueError, match='derivatives'):
        cp.simulate_coupled(smooth, model, robot.joints, robot, np.ones(6), derivatives='x')


def test_bad_configurations_are_refused(model, robot):
    settings = ServoSettings.from_controller(robot.controller, mode='robust_ff')
    gravity = GravityFeedforward(model, robot.joints, GRAVITY_AXES)
    with pytest.raises(ValueError, match="mode 'robust_ff'"):
        CoupledServo(robot, model, ServoSettings.from_controller(robot.controller,
                                                                 mode='robust'))
    with pytest.raises(ValueError, match='transport delay'):
        CoupledServo(robot, model, settings, gravity=gravity, transport_delay=1)
    with pytest.raises(ValueError, match=r"lacks \['axis1'"):
        CoupledServo(robot, model, settings,
                     gravity=GravityFeedforward(model, robot.joints, ('axis2', 'axis3')))
    swapped = type(robot)(joints=robot.joints[::-1], controller=robot.controller)
    with pytest.raises(ValueError, match='joints'):
        CoupledServo(swapped, model, settings)


def test_mode_change_is_rejected_and_nothing_changes(model, robot):
    servo = CoupledServo(robot, model, ServoSettings.from_controller(robot.controller,
                                                                     mode='robust_ff'))
    before = servo.controller
    reason = servo.update_settings(mode='conventional')
    assert 'coupled feedforward' in reason
    assert servo.settings.mode == 'robust_ff' and servo.controller is before
    assert servo.update_settings(watchdog_periods=80) == ''
    assert servo.watchdog.timeout == pytest.approx(80 * servo.period)
