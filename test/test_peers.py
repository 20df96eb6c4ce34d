"""Peer methods: shaper closed forms, zero residual, exact shaping, P-PI stability and limits."""
import math

import numpy as np
import pytest

from fj_control.experiments import grid as ex
from fj_control.core import peers
from fj_control.core.closed_loop import closed_loop_matrix, damping_ratios
from fj_control.core.metrics import step_metrics
from fj_control.core.model import zoh
from fj_control.core.params import load_robot
from fj_control.core.reference import sample, smooth_step
from fj_plant_sim.joint_plant import JointPlant

ROBOT = load_robot()
AXIS1 = ROBOT.joints[0]
CTRL = ROBOT.controller
T = CTRL.period


# ---------------------------------------------------------------- shapers: closed forms

@pytest.mark.parametrize('zeta', [0.0, 0.1, 0.7])
def test_zv_shaper_matches_closed_form(zeta):
    omega = 25.0
    times, amps = peers.zv_shaper(omega, zeta)
    k = math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    assert amps.sum() == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(amps, [1 / (1 + k), k / (1 + k)], rtol=1e-14)
    wd = omega * math.sqrt(1 - zeta ** 2)
    np.testing.assert_allclose(times, [0.0, math.pi / wd], rtol=1e-14)


@pytest.mark.parametrize('zeta', [0.0, 0.1, 0.7])
def test_zvd_shaper_matches_closed_form(zeta):
    omega = 25.0
    times, amps = peers.zvd_shaper(omega, zeta)
    k = math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    wd = omega * math.sqrt(1 - zeta ** 2)
    assert amps.sum() == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(amps, np.array([1, 2 * k, k * k]) / (1 + k) ** 2, rtol=1e-14)
    np.testing.assert_allclose(times, [0.0, math.pi / wd, 2 * math.pi / wd], rtol=1e-14)


def test_shaper_rejects_bad_mode():
    with pytest.raises(ValueError, match='zeta must be in'):
        peers.zv_shaper(10.0, 1.0)
    with pytest.raises(ValueError, match='omega must be a positive'):
        peers.zvd_shaper(-1.0, 0.1)


def _second_order_step_residual(omega, zeta, times, amps, steps_per_impulse=400):
    """Exact ZOH simulation of w^2/(s^2 + 2 zeta w s + w^2) driven by the shaped unit step.

    The simulation step divides the impulse spacing, so the staircase input is exact.
    Returns max |y - 1| and max |y'|/w after the last impulse, over three periods.
    """
    h = times[1] / steps_per_impulse
    a = np.array([[0.0, 1.0], [-omega ** 2, -2 * zeta * omega]])
    b = np.array([[0.0], [omega ** 2]])
    phi, gam = zoh(a, b, h)
    onsets = np.rint(np.asarray(times) / h).astype(int)
    n = onsets[-1] + int(3 * 2 * math.pi / omega / h)
    x = np.zeros(2)
    worst = 0.0
    for k in range(n):
        u = amps[onsets <= k].sum()
        x = phi @ x + gam[:, 0] * u
        if k + 1 >= onsets[-1]:
            worst = max(worst, abs(x[0] - 1.0), abs(x[1]) / omega)
    return worst


@pytest.mark.parametrize('zeta', [0.0, 0.05, 0.3])
@pytest.mark.parametrize('shaper', [peers.zv_shaper, peers.zvd_shaper])
def test_shaped_step_leaves_no_residual_vibration(zeta, shaper):
    omega = 30.0
    times, amps = shaper(omega, zeta)
    assert _second_order_step_residual(omega, zeta, times, amps) < 1e-6
    # the unshaped step does ring at this mode
    unshaped = np.array([1.0] + [0.0] * (len(amps) - 1))
    assert _second_order_step_residual(omega, zeta, times, unshaped) > 0.1


# ---------------------------------------------------------------- shape_reference

def test_shape_reference_is_the_exact_sum_of_delayed_copies():
    ref = smooth_step(0.0, -0.2, 0.3, T, hold=1.0)
    times, amps = peers.zvd_shaper(37.0, 0.2)          # delays not multiples of T
    shaped = peers.shape_reference(ref, times, amps)
    # independent oracle: the quintic's closed form, delayed and summed
    def quintic(t):
        x = np.clip(t / 0.3, 0.0, 1.0)
        return -0.2 * (10 * x ** 3 - 15 * x ** 4 + 6 * x ** 5)
    expected = sum(a * quintic(shaped.t - ti) for ti, a in zip(times, amps))
    np.testing.assert_allclose(shaped.position, expected, atol=1e-14)
    assert shaped.duration == pytest.approx(0.3 + times[-1], rel=1e-12)
    assert len(shaped.t) == len(ref.t) and shaped.goal == ref.goal and shaped.start == ref.start


def test_shape_reference_keeps_goal_limits_and_derivative_relations():
    ref = ex.axis_reference(AXIS1, T, ex.DEFAULT_JERK)
    times, amps = peers.zv_shaper(25.0, 0.7)
    shaped = peers.shape_reference(ref, times, amps)
    assert shaped.goal == ref.goal
    assert np.all(shaped.velocity[shaped.t >= shaped.duration] == 0.0)
    assert np.max(np.abs(shaped.velocity)) <= np.max(np.abs(ref.velocity)) + 1e-12
    assert np.max(np.abs(shaped.acceleration)) <= AXIS1.max_acceleration + 1e-9
    # velocity, acceleration, jerk are the derivatives of position, velocity, acceleration:
    # integrate each on a fine grid (exact evaluator) and compare with the next one up
    t = np.linspace(0.0, shaped.duration, 20001)
    q = sample(shaped, t)
    # (trapezoid error: ~h^2 for the smooth ones; |jump| h / 2 per jerk switch, 12 switches)
    h = t[1] - t[0]
    jerk_tol = 12 * 2 * ex.DEFAULT_JERK * h / 2
    for lower, upper, tol in ((q.position, q.velocity, 1e-8), (q.velocity, q.acceleration, 1e-7),
                              (q.acceleration, q.jerk, jerk_tol)):
        integral = np.concatenate([[0.0], np.cumsum(0.5 * (upper[1:] + upper[:-1]) * np.diff(t))])
        np.testing.assert_allclose(lower - lower[0], integral, atol=tol)


def test_shape_reference_extends_the_grid_when_the_move_would_not_fit():
    ref = smooth_step(0.0, 1.0, 0.1, T, hold=0.05)
    shaped = peers.shape_reference(ref, np.array([0.0, 0.2]), np.array([0.5, 0.5]))
    assert shaped.duration == pytest.approx(0.3)
    assert shaped.t[-1] >= shaped.duration + 0.05 - 1e-9
    assert shaped.position[-1] == 1.0


def test_shape_reference_rejects_amplitudes_that_move_the_goal():
    ref = smooth_step(0.0, 1.0, 0.1, T)
    with pytest.raises(ValueError, match='sum to'):
        peers.shape_reference(ref, np.array([0.0, 0.1]), np.array([0.5, 0.6]))


# ---------------------------------------------------------------- scheduled shaper

@pytest.mark.parametrize('ratio', [0.2, 1.0, 2.0])
def test_dominant_mode_is_the_slow_closed_loop_pair(ratio):
    joint = AXIS1.at_inertia(ratio)
    modes = peers.closed_loop_modes(joint, CTRL)
    assert modes[0].frequency == pytest.approx(0.5 * joint.anti_resonance, rel=1e-6)
    assert modes[0].damping == pytest.approx(0.7, abs=1e-6)
    assert modes[1].frequency == pytest.approx(1.4 * joint.anti_resonance, rel=1e-6)
    assert modes[0].amplitude > 5 * modes[1].amplitude
    times, amps = peers.scheduled_shaper(joint, CTRL, 'zv')
    wd = 0.5 * joint.anti_resonance * math.sqrt(1 - 0.7 ** 2)
    np.testing.assert_allclose(times[1], math.pi / wd, rtol=1e-6)


def test_shaped_references_mix_shaped_and_plain_cases():
    ref = ex.axis_reference(AXIS1, T, ex.DEFAULT_JERK)
    cases = [ex.Case(1.0, 0.0, 0.0, 'conventional'), ex.Case(1.0, 0.2, 0.0, 'shaper_zv'),
             ex.Case(2.0, 0.0, 0.0, 'shaper_zvd')]
    batch = peers.shaped_references(cases, AXIS1, CTRL, ref)
    assert batch.position.shape == (len(ref.t), 3)
    np.testing.assert_array_equal(batch.position[:, 0], ref.position)
    zv = peers.shape_reference(ref, *peers.scheduled_shaper(AXIS1, CTRL, 'zv'))
    np.testing.assert_array_equal(batch.velocity[:, 1], zv.velocity)
    assert np.all(batch.position[-1] == ref.goal)


# ---------------------------------------------------------------- P-PI

def _ppi_zeta(joint, gains, true):
    ctrl = peers.PPIController([joint], T, [gains])
    rest = ctrl.get_state()

    def fresh():
        ctrl.set_state(rest)
        return ctrl
    return float(damping_ratios(closed_loop_matrix(fresh, true, T), T)[0].min())


def test_batched_loop_matrices_equal_closed_loop_matrix():
    joint = AXIS1.at_inertia(0.5)
    gains = [peers.ppi_rule(joint, c, 4, 4) for c in (0.5, 1.0, 1.5)]
    true = joint.scaled(1.2, 0.8)
    batch = peers.ppi_loop_matrices(joint, gains, true, T)
    for g, m in zip(gains, batch):
        ctrl = peers.PPIController([joint], T, [g])
        np.testing.assert_allclose(m, closed_loop_matrix(lambda: ctrl, true, T), atol=1e-12)


@pytest.mark.parametrize('ratio', np.geomspace(0.2, 2.0, 5))
def test_tuned_ppi_is_damped_over_the_uncertainty_box(ratio):
    joint = AXIS1.at_inertia(float(ratio))
    tuning = peers.tune_ppi(joint, T)
    assert tuning.damping >= peers.MIN_DAMPING
    for di in (-0.2, 0.0, 0.2):
        for dk in (-0.2, 0.0, 0.2):
            assert _ppi_zeta(joint, tuning.gains, joint.scaled(1 + di, 1 + dk)) >= 0.29
    assert 0.85 < tuning.velocity_ratio < 1.0      # the documented rule: just below w_a
    assert tuning.gains.velocity == pytest.approx(
        peers.rigid_inertia(joint) * tuning.velocity_ratio * joint.anti_resonance)


def test_tune_ppi_names_the_unreachable_damping():
    with pytest.raises(ValueError, match='no gain set reaches damping 0.99'):
        peers.tune_ppi(AXIS1, T, min_damping=0.99, velocity_ratios=(1.0,))


def test_ppi_torque_limit_and_anti_windup():
    joints = [AXIS1, AXIS1]
    gains = [peers.tune_ppi(AXIS1, T).gains] * 2
    ctrl = peers.PPIController(joints, T, gains)
    for _ in range(200):      # a 10 rad (motor) error each way: Kv Kp 10 = 180 N m
        tau = ctrl.step(np.array([10.0, -10.0]), np.zeros(2), np.zeros(2), np.zeros(2))
        assert np.all(np.abs(tau) <= AXIS1.torque_limit)
    np.testing.assert_array_equal(tau, [-AXIS1.torque_limit, AXIS1.torque_limit])
    np.testing.assert_array_equal(ctrl.iota, [0.0, 0.0])    # no winding while clipped
    for _ in range(50):       # a small error: unclipped, the integrator works again
        tau = ctrl.step(np.array([1e-4, -1e-4]), np.zeros(2), np.zeros(2), np.zeros(2))
    assert np.all(np.abs(tau) < AXIS1.torque_limit)
    assert np.all(ctrl.iota != 0.0)


def test_ppi_nan_input_gives_zero_torque_and_fault():
    ctrl = peers.PPIController([AXIS1, AXIS1], T, [peers.tune_ppi(AXIS1, T).gains] * 2)
    tau = ctrl.step(np.array([0.01, math.nan]), np.zeros(2), np.zeros(2), np.zeros(2))
    assert tau[1] == 0.0 and ctrl.fault.tolist() == [False, True]
    assert tau[0] != 0.0 and np.all(np.isfinite(ctrl.get_state()))
    tau = ctrl.step(np.array([0.01, 0.0]), np.zeros(2), np.zeros(2), np.zeros(2))
    assert tau[1] == 0.0                                  # latched until fault is cleared
    tau = ctrl.step(np.zeros(2), np.array([math.inf, 0.0]), np.zeros(2), np.zeros(2))
    assert tau[0] == 0.0 and ctrl.fault.all()


def test_ppi_state_round_trip_and_reset():
    ctrl = peers.PPIController([AXIS1], T, [peers.tune_ppi(AXIS1, T).gains])
    ctrl.step(np.array([0.01]), np.zeros(1), np.zeros(1), np.zeros(1))
    state = ctrl.get_state()
    a = ctrl.step(np.array([0.02]), np.zeros(1), np.zeros(1), np.zeros(1))
    ctrl.set_state(state)
    assert ctrl.step(np.array([0.02]), np.zeros(1), np.zeros(1), np.zeros(1)) == pytest.approx(a)
    ctrl.reset(np.array([0.5]))
    assert ctrl.get_state().tolist() == [[0.5, 0.0, 0.0]]


# ---------------------------------------------------------------- sec. 4.1 nominal move

@pytest.fixture(scope='module')
def nominal_runs():
    ref = ex.axis_reference(AXIS1, T, ex.DEFAULT_JERK)
    conv_case = ex.Case(1.0, 0.0, 0.0, 'conventional')
    link, torque = ex.simulate([conv_case], AXIS1, CTRL, ex.GainBook(AXIS1, CTRL), ref)
    runs = {'conventional': step_metrics(ref.t, ref.position, link[:, 0], torque[:, 0],
                                         ref.duration)}
    cases = [ex.Case(1.0, 0.0, 0.0, m) for m in peers.PEER_METHODS]
    refs = peers.shaped_references(cases, AXIS1, CTRL, ref)
    for k, case in enumerate(cases):
        ctrl = peers.build_ppi([case], AXIS1, CTRL) if case.method == 'ppi_ff' else \
            peers.conventional_controller(AXIS1, CTRL)
        plant = JointPlant([AXIS1], T)
        link, torque = np.empty(len(ref.t)), np.empty(len(ref.t))
        for i in range(len(ref.t)):
            tau = ctrl.step(plant.measured_motor_angle, refs.position[i, k:k + 1],
                            refs.velocity[i, k:k + 1], refs.acceleration[i, k:k + 1],
                            refs.jerk[i, k:k + 1])
            plant.step(tau)
            link[i], torque[i] = plant.link_angle[0], plant.applied_torque[0]
        # measured against the original, unshaped command
        runs[case.method] = step_metrics(ref.t, ref.position, link, torque, ref.duration)
    return runs


def test_ppi_ff_removes_the_conventional_servo_delay(nominal_runs):
    conv, ppi = nominal_runs['conventional'], nominal_runs['ppi_ff']
    assert conv.servo_delay_ms == pytest.approx(104.9, rel=0.02)
    assert abs(ppi.servo_delay_ms) < 3.0 < 90.0 < conv.servo_delay_ms
    assert ppi.max_error_deg < 0.5 < conv.max_error_deg
    assert ppi.settling_ms < conv.settling_ms
    assert ppi.peak_torque_nm < AXIS1.torque_limit


def test_shapers_remove_the_overshoot_at_the_price_of_delay(nominal_runs):
    conv = nominal_runs['conventional']
    zv, zvd = nominal_runs['shaper_zv'], nominal_runs['shaper_zvd']
    assert conv.servo_delay_ms < zv.servo_delay_ms < zvd.servo_delay_ms < conv.servo_delay_ms + 15
    assert max(zv.overshoot_deg, zvd.overshoot_deg) < 0.1 * conv.overshoot_deg
    assert zv.settling_ms < conv.settling_ms


# ---------------------------------------------------------------- the six-axis path

def test_reachable_tuning_is_tune_ppi_where_that_reaches_the_damping():
    joint = AXIS1.at_inertia(1.05)
    assert peers.tune_ppi_reachable(joint, T) == peers.tune_ppi(joint, T)


def test_reachable_tuning_lowers_the_floor_to_what_the_grid_reaches():
    axis6 = ROBOT.joints[5].at_inertia(1.03)      # motor twice the load: ~0.26 at best
    with pytest.raises(ValueError, match='no gain set reaches damping 0.3'):
        peers.tune_ppi(axis6, T)
    grid = peers.ppi_grid(axis6, T)
    tuning = peers.tune_ppi_reachable(axis6, T)
    best = grid.damping.max()
    floor = math.floor(best / 0.01) * 0.01
    assert 0.25 <= floor <= best < floor + 0.01 < peers.MIN_DAMPING
    assert tuning.damping >= floor
    admissible = grid.decay[grid.damping >= floor]
    assert tuning.decay == admissible.max()
    assert tuning == peers.tune_ppi(axis6, T, min_damping=floor)   # the same rule, lower floor


def test_build_ppi_axes_tunes_each_axis_at_its_own_inertia():
    assumed = [j.at_inertia(r) for j, r in zip(ROBOT.joints, (1.05, 0.53, 1.17, 0.94, 2.26, 1.03))]
    ctrl = peers.build_ppi_axes(assumed, T)
    assert ctrl.n == 6 and ctrl.joints == tuple(assumed)
    for joint, gains in zip(assumed, ctrl.gains):
        assert gains == peers.tune_ppi_reachable(joint, T).gains
    np.testing.assert_allclose(ctrl.limit, [j.torque_limit for j in ROBOT.joints])


def test_axis_shaper_is_the_cached_scheduled_shaper():
    joint = AXIS1.at_inertia(1.5)
    times, amps = peers.axis_shaper(joint, CTRL, 'zvd')
    expected = peers.scheduled_shaper(joint, CTRL, 'zvd')
    np.testing.assert_array_equal(times, expected[0])
    np.testing.assert_array_equal(amps, expected[1])
    assert peers.axis_shaper(joint, CTRL, 'zvd')[0] is times
    with pytest.raises(ValueError):
        times[0] = 1.0                            # shared: read-only
