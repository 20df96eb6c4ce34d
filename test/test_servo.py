"""The controller node's pure logic (fj_control.core.servo) on a synthetic clock."""
import dataclasses
import math

import numpy as np
import pytest

from fj_control.experiments import grid as ex
from fj_control.core.joint_controller import design_joint
from fj_control.core.params import RobotConfig, load_robot
from fj_control.core.schedule import GainSchedule
from fj_control.core.servo import (MODES, GainUpdate, ScheduleSet, Servo, ServoSettings,
                                   TrajectoryHandler, Watchdog, ff_controller, inertia_to_ratio,
                                   per_joint, sanitise_torque, validate_per_joint)
from fj_control.core.trajectory import TrajectoryPoints
from fj_plant_sim.joint_plant import JointPlant

ROBOT = load_robot()
AXIS1, AXIS6 = ROBOT.joints[0], ROBOT.joints[5]
CTRL = ROBOT.controller
TWO = RobotConfig(joints=(AXIS1, AXIS6), controller=CTRL)
MS = 1_000_000
S = 1_000_000_000


def quintic(goal=(1.0, 0.0), duration=1.0):
    """Rest-to-rest quintic 0 -> goal over ``duration``: x = 10u^3 - 15u^4 + 6u^5."""
    n = len(goal)
    return TrajectoryPoints(times=[duration], positions=[list(goal)], velocities=[[0.0] * n],
                            accelerations=[[0.0] * n])


@pytest.fixture(scope='module')
def schedules():
    return ScheduleSet.build(TWO)


def servo(mode='conventional', schedules=None, **changes):
    return Servo(TWO, ServoSettings.from_controller(CTRL, mode=mode, **changes), schedules)


# --------------------------------------------------------------- trajectories ---

def test_holds_until_a_trajectory_and_after_its_end():
    h = TrajectoryHandler(2)
    h.reset([0.5, -0.2])
    p, v, a, j = h.sample(0)
    assert p.tolist() == [0.5, -0.2] and not v.any() and not a.any() and not j.any()
    assert h.submit(quintic(), 0) == ''
    p, v, a, _ = h.sample(S // 2)            # started at the last tick (t = 0): u = 0.5
    assert p[0] == pytest.approx(0.5 + 0.5 * 0.5, abs=1e-12)   # 0.5 + (1 - 0.5) x(0.5)
    assert v[0] == pytest.approx(0.5 * 1.875, abs=1e-12)       # 30u^2 - 60u^3 + 30u^4
    p, v, a, _ = h.sample(S)                  # the last point's time: hold from here
    assert p.tolist() == [1.0, 0.0] and not v.any() and not a.any()
    assert h.holding


def test_future_start_holds_then_runs_from_its_stamp():
    h = TrajectoryHandler(2)
    h.reset([0.0, 0.0])
    h.sample(0)
    assert h.submit(quintic(), 2 * S) == ''
    assert h.pending and not h.active
    assert h.sample(3 * S // 2).position.tolist() == [0.0, 0.0]
    p, v, a, _ = h.sample(5 * S // 2)          # 0.5 s after the stamp
    assert (p[0], v[0], a[0]) == pytest.approx((0.5, 1.875, 0.0), abs=1e-12)
    assert h.active and not h.pending


def test_replacement_starts_from_the_reference_state_held_then():
    h = TrajectoryHandler(2)
    h.reset([0.0, 0.0])
    h.sample(0)
    h.submit(quintic(), 0)
    u = 0.25
    h.sample(S // 4)                            # active, at u = 0.25
    state = (10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4,
             60 * u - 180 * u**2 + 120 * u**3)
    assert h.submit(quintic(goal=(-1.0, 0.0)), 0) == ''   # start now = the last tick
    h.sample(S // 4 + MS)
    p0, v0, a0 = h.sampler.sample(0.0)                  # the new trajectory's start state
    assert (p0[0], v0[0], a0[0]) == pytest.approx(state, abs=1e-12)


def test_pending_trajectory_is_replaced_by_a_newer_one():
    h = TrajectoryHandler(2)
    h.reset([0.0, 0.0])
    h.sample(0)
    h.submit(quintic(goal=(1.0, 0.0)), 5 * S)
    h.submit(quintic(goal=(0.0, 1.0)), 4 * S)
    h.sample(6 * S)
    assert h.hold_position.tolist() == [0.0, 1.0]


@pytest.mark.parametrize('points, start, reason', [
    (TrajectoryPoints([0.5], [[math.nan, 0.0]]), 0, 'not finite'),
    (TrajectoryPoints([0.5, 0.5], [[0.1, 0.0], [0.2, 0.0]]), 0, 'strictly increasing'),
    (TrajectoryPoints([], np.zeros((0, 2))), 0, 'no points'),
    (TrajectoryPoints([0.5], [[0.1, 0.0, 0.3]]), 0, '3 joints'),
    (quintic(), S // 10, 'before the current time'),
])
def test_rejected_trajectory_leaves_the_active_motion_unchanged(points, start, reason):
    h = TrajectoryHandler(2)
    h.reset([0.0, 0.0])
    h.sample(0)
    h.submit(quintic(), 0)
    h.sample(S // 4)
    active = h.sampler
    assert reason in h.submit(points, start)
    assert h.sampler is active and not h.pending
    assert h.sample(S // 2).position[0] == pytest.approx(0.5, abs=1e-12)


def test_dense_points_are_reproduced_bit_exactly():
    ref = ex.axis_reference(AXIS1, CTRL.period, ex.DEFAULT_JERK)
    k = np.arange(401)
    points = TrajectoryPoints(k * MS / S, ref.position[k, None], ref.velocity[k, None],
                              ref.acceleration[k, None])
    h = TrajectoryHandler(1)
    h.reset([0.0])
    start = 100 * MS
    h.submit(points, start)
    for i in k:
        p, v, a, _ = h.sample(start + int(i) * MS)
        assert (p[0], v[0], a[0]) == (ref.position[i], ref.velocity[i], ref.acceleration[i])


def test_sample_before_reset_raises():
    with pytest.raises(RuntimeError, match='before reset'):
        TrajectoryHandler(1).sample(0)


# ----------------------------------------------------------------- watchdog ---

def test_watchdog_trips_latches_and_resets_only_when_fresh():
    w = Watchdog(0.05)
    assert not w.check(100.0) and w.state == Watchdog.WAITING   # not armed before a feed
    w.feed(1.0)
    assert w.state == Watchdog.RUNNING
    assert not w.check(1.04)
    assert w.check(1.06) and w.state == Watchdog.FAULT and 'no encoder message' in w.reason
    assert not w.check(1.07)                                    # trips once
    assert 'still stale' in w.reset(1.07)
    w.feed(1.08)
    assert w.state == Watchdog.FAULT                            # latched despite fresh data
    assert w.reset(1.09) == '' and w.state == Watchdog.RUNNING and w.trips == 1


def test_sanitise_torque_zeroes_non_finite_and_clips():
    torque, bad = sanitise_torque([math.nan, 100.0, -100.0, 1.0, math.inf], np.full(5, 75.0))
    assert torque.tolist() == [0.0, 75.0, -75.0, 1.0, 0.0]
    assert bad.tolist() == [True, False, False, False, True]


# -------------------------------------------------------------------- servo ---

def test_nan_encoder_is_dropped_and_counted():
    s = servo()
    out, reason = s.on_encoder(0, [math.nan, 0.0], 0.0)
    assert out is None and 'finite' in reason
    assert s.counters['dropped'] == 1 and s.counters['ticks'] == 0 and s.measured is None
    assert s.watchdog.state == Watchdog.WAITING


def test_torque_is_finite_and_within_the_limit_on_a_violent_command():
    s = servo()
    plant = JointPlant(TWO.joints, CTRL.period)
    s.submit(TrajectoryPoints([0.01], [[3.0, -6.0]]), 0)
    peak = 0.0
    for k in range(300):
        out, _ = s.on_encoder(k * MS, plant.measured_motor_angle, 0.0)
        assert np.all(np.isfinite(out.torque)) and np.all(np.abs(out.torque) <= s.limit)
        peak = max(peak, np.abs(out.torque).max())
        plant.step(out.torque)
    assert peak == pytest.approx(s.limit.max())    # saturated, never beyond


def test_repeated_stamp_answers_again_without_stepping_and_older_is_dropped():
    s = servo()
    s.on_encoder(0, [0.0, 0.0], 0.0)
    s.submit(TrajectoryPoints([0.1], [[0.1, 0.1]]), 0)
    first, _ = s.on_encoder(MS, [0.0, 0.0], 0.0)
    x_hat = s.controller.x_hat.copy()
    again, _ = s.on_encoder(MS, [0.0, 0.0], 0.0)
    assert again.repeated and again.torque.tolist() == first.torque.tolist()
    assert np.array_equal(s.controller.x_hat, x_hat) and s.counters['repeated'] == 1
    out, reason = s.on_encoder(0, [0.0, 0.0], 0.0)
    assert out is None and 'older' in reason and s.counters['stale'] == 1


def test_non_finite_controller_output_faults_to_zero_torque_until_reset():
    s = servo()
    s.on_encoder(0, [0.0, 0.0], 0.0)
    s.controller.k[0, 1] = math.nan           # a broken design
    out, _ = s.on_encoder(MS, [1e-3, 0.0], 0.0)
    assert s.faulted and 'non-finite' in s.watchdog.reason
    assert out.torque.tolist() == [0.0, 0.0]
    out, _ = s.on_encoder(2 * MS, [1e-3, 0.0], 0.0)
    assert out.torque.tolist() == [0.0, 0.0]


def test_watchdog_fault_then_reset_holds_at_the_measured_position():
    s = servo(watchdog_periods=10)             # 10 ms of steady time
    s.on_encoder(0, [0.2, -0.1], 0.0)
    assert not s.check_watchdog(0.005)
    assert s.check_watchdog(0.02) and s.faulted
    assert s.reset(0.02) == (False, 'encoder messages still stale (last 0.020 s ago)')
    out, _ = s.on_encoder(MS, [0.4, -0.1], 0.021)
    assert out.torque.tolist() == [0.0, 0.0]   # still faulted: zero torque
    ok, message = s.reset(0.022)
    assert ok and 'holding' in message and not s.faulted
    np.testing.assert_array_equal(s.reference.hold_position, np.array([0.4, -0.1]) / s.r)
    np.testing.assert_array_equal(s.controller.theta_m0, [0.4, -0.1])


def test_reset_follows_a_restarted_plant_whose_stamps_start_again():
    s = servo(watchdog_periods=10)
    for k in range(100, 105):
        s.on_encoder(k * MS, [0.1, 0.0], 0.0)
    out, reason = s.on_encoder(0, [0.3, 0.0], 0.001)      # the plant restarted at t = 0
    assert out is None and 'older' in reason
    assert s.check_watchdog(0.02)                        # stale stamps do not feed it
    s.on_encoder(MS, [0.3, 0.0], 0.021)
    ok, _ = s.reset(0.022)
    assert ok and s.reference.hold_position[0] == 0.3 / s.r[0]
    out, reason = s.on_encoder(2 * MS, [0.3, 0.0], 0.023)
    assert reason == '' and out.stamp_ns == 2 * MS


@pytest.mark.parametrize('mode', list(MODES))
def test_modes_set_the_experiment_numbers(mode, schedules):
    s = servo(mode, schedules)
    setup = MODES[mode]
    c = s.controller
    assert c.modification.tolist() == [setup.modification] * 2
    assert c.feedforward.tolist() == [setup.feedforward] * 2
    assert c.slope.tolist() == [getattr(CTRL, setup.slope_field)] * 2
    if setup.gain == 'none':
        assert c.robust_gain.tolist() == [0.0, 0.0] and s.gain_source == 'none'
    else:
        design = CTRL if setup.gain == 'scheduled' else ff_controller(CTRL)
        expected = [GainSchedule.build(j, design).gain(1.0) for j in TWO.joints]
        np.testing.assert_allclose(c.robust_gain, expected, rtol=1e-9)  # LMI solver tolerance
        assert s.gain_source == 'own_schedule'


def test_server_gains_replace_the_own_schedule_and_redesign_the_moved_joints(schedules):
    s = servo('robust', schedules)
    assert s.set_gains(GainUpdate(np.array([2.0, 1.0]), np.array([0.1, 0.2]),
                                  np.array([0.3, 0.4]))) == ''
    assert s.controller.robust_gain.tolist() == [0.1, 0.2] and s.gain_source == 'gain_server'
    assert s.design_ratio.tolist() == [2.0, 1.0] and s.counters['redesigns'] == 1
    np.testing.assert_array_equal(s.controller.k[0],
                                  design_joint(AXIS1.at_inertia(2.0), CTRL).feedback)
    assert s.set_gains(GainUpdate(np.array([1.99, 1.0]), np.array([0.1, 0.2]))) == ''
    assert s.design_ratio.tolist() == [2.0, 1.0] and s.counters['redesigns'] == 1  # < 2 %
    assert 'outside its inertia_range [0.2, 2]' in s.set_gains(
        GainUpdate(np.array([0.0, 1.0]), np.array([0.1, 0.2])))


def test_redesign_keeps_the_integral_torque():
    s = servo()
    plant = JointPlant(TWO.joints, CTRL.period)
    s.submit(TrajectoryPoints([0.3], [[0.05, 0.05]], [[0.0, 0.0]]), 0)
    for k in range(600):
        out, _ = s.on_encoder(k * MS, plant.measured_motor_angle, 0.0)
        plant.step(out.torque)
    before = s.controller.k[:, 0] * s.controller.iota
    assert np.abs(before).max() > 0
    s.set_gains(GainUpdate(np.array([1.5, 0.7]), np.zeros(2)))
    np.testing.assert_allclose(s.controller.k[:, 0] * s.controller.iota, before, rtol=1e-12)


def test_settings_change_all_or_nothing(schedules):
    s = servo('robust', schedules)
    slope = s.controller.slope.copy()
    assert 'robust_gain_override' in s.update_settings(slope=55.0, robust_gain_override=(-1.0,))
    assert s.settings.slope == CTRL.slope and np.array_equal(s.controller.slope, slope)
    assert 'mode must be' in s.update_settings(slope=55.0, mode='fast')
    assert s.settings.slope == CTRL.slope
    assert s.update_settings(slope=55.0, robust_gain_override=(0.07,)) == ''
    assert s.controller.slope.tolist() == [55.0, 55.0]
    assert s.controller.robust_gain.tolist() == [0.07, 0.07] and s.gain_source == 'override'


def test_mode_changes_only_while_holding(schedules):
    s = servo('robust', schedules)
    s.on_encoder(0, [0.0, 0.0], 0.0)
    s.submit(TrajectoryPoints([0.5], [[0.1, 0.1]]), 0)
    s.on_encoder(MS, [0.0, 0.0], 0.0)
    assert 'only while holding' in s.update_settings(mode='robust_ff')
    assert s.settings.mode == 'robust' and s.controller.feedforward.tolist() == [0.0, 0.0]
    s.reference.reset([0.0, 0.0])
    assert s.update_settings(mode='robust_ff') == ''
    assert s.controller.feedforward.tolist() == [1.0, 1.0]
    assert s.controller.disturbance.tolist() == [1.0, 1.0]   # robust_ff's own observer


def test_servo_reproduces_the_offline_experiment_bit_exactly():
    cases = [ex.Case(1.0, 0.0, 0.0, 'conventional'), ex.Case(2.0, 0.2, -0.2, 'conventional')]
    ref = ex.axis_reference(AXIS1, CTRL.period, ex.DEFAULT_JERK)
    link, _ = ex.simulate(cases, AXIS1, CTRL, ex.GainBook(AXIS1, CTRL), ref)
    robot = RobotConfig(joints=tuple(dataclasses.replace(AXIS1, name=f'c{i}') for i in range(2)),
                        controller=CTRL)
    s = Servo(robot, ServoSettings.from_controller(CTRL, mode='conventional'))
    s.set_gains(GainUpdate(np.array([1.0, 2.0]), np.zeros(2)))
    k = np.arange(401)
    s.submit(TrajectoryPoints(k * MS / S, ref.position[k, None] * np.ones(2),
                              ref.velocity[k, None] * np.ones(2),
                              ref.acceleration[k, None] * np.ones(2)), 0)
    plant = JointPlant([ex.true_joint(AXIS1, c) for c in cases], CTRL.period)
    for i in range(len(ref.t)):
        assert plant.link_angle.tolist() == link[i].tolist()      # the link at t_i
        out, _ = s.on_encoder(i * MS, plant.measured_motor_angle, 0.0)
        plant.step(out.torque)


# ------------------------------------------------------------ schedules, helpers ---

def test_schedule_set_shares_solves_round_trips_and_checks_the_design():
    twin = RobotConfig(joints=(dataclasses.replace(AXIS1, name='a'),
                               dataclasses.replace(AXIS1, name='b'), AXIS6), controller=CTRL)
    sched = ScheduleSet.build(twin)
    assert (sched.robust['a'].joint_name, sched.robust['b'].joint_name) == ('a', 'b')
    assert sched.robust['a'].p_grid == sched.robust['b'].p_grid
    assert sched.robust_ff['a'].weight_d == CTRL.ff_weight_d
    table = sched.table(twin.names, [2.0, 1.0, 0.5])
    assert table[0, 1] == pytest.approx(GainSchedule.build(AXIS1, CTRL).gain(2.0), rel=1e-12)
    back = ScheduleSet.from_dict(sched.to_dict())
    assert np.array_equal(back.table(twin.names, [2.0, 1.0, 0.5]), table)
    assert back.matches(twin)
    other = dataclasses.replace(twin, controller=dataclasses.replace(CTRL, robust_weight_d=50.0))
    assert not back.matches(other)
    reused = ScheduleSet.build(twin, back)
    assert reused.robust['a'] is back.robust['a']
    with pytest.raises(ValueError, match='format'):
        ScheduleSet.from_dict({'format': 'something else'})


def test_per_joint_arrays_and_inertia_ratio():
    assert per_joint([], 3, 1.0, 'x').tolist() == [1.0, 1.0, 1.0]
    assert per_joint([2.0], 3, 1.0, 'x').tolist() == [2.0, 2.0, 2.0]
    with pytest.raises(ValueError, match='give 0, 1 or 3'):
        per_joint([1.0, 2.0], 3, 1.0, 'x')
    assert validate_per_joint([0.5, 1.0], 2, 'r', low=0.0, low_inclusive=False) == ''
    assert '> 0' in validate_per_joint([0.0, 1.0], 2, 'r', low=0.0, low_inclusive=False)
    assert 'finite' in validate_per_joint([math.inf], 2, 'r')
    assert inertia_to_ratio(TWO.joints, [2000.0, 0.5 * AXIS6.link_inertia]).tolist() == [2.0, 0.5]
