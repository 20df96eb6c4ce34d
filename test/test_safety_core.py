"""Issue 11 in the pure core: gains, encoders, reset, prepared trajectories, the worker.

One test per numbered finding where the core decides (1 gains, 4 encoders and reset), the
O(1) activation of a prepared plan (2), and the preparation worker's coalescing and
counting (6). Numbers, not logs; no wall clock.
"""
import math
import threading
import time

import numpy as np
import pytest

from fj_control.core import servo as servo_module
from fj_control.core.params import RobotConfig, load_robot
from fj_control.core.preparation import GAINS, TRAJECTORY, PreparationWorker
from fj_control.core.servo import GainUpdate, Servo, ServoSettings
from fj_control.core.trajectory import PreparedTrajectory, TrajectoryPoints, TrajectorySampler

ROBOT = load_robot()
TWO = RobotConfig(joints=(ROBOT.joints[0], ROBOT.joints[5]), controller=ROBOT.controller)
MS = 1_000_000


def servo(mode='conventional', **settings):
    return Servo(TWO, ServoSettings.from_controller(TWO.controller, mode=mode, **settings))


# ------------------------------------------------------------- finding 1: gains ---

@pytest.mark.parametrize('ratio', [1e300, 1e-300, 0.0, 2.0000001, 0.19999])
def test_gains_outside_the_inertia_range_are_rejected_and_change_nothing(ratio):
    s = servo('robust', robust_gain_override=(0.1,))
    controller, design = s.controller, s.design_ratio.copy()
    reason = s.set_gains(GainUpdate(np.array([ratio, 1.0]), np.array([0.1, 0.1])))
    assert 'axis1' in reason and 'inertia_range [0.2, 2]' in reason, reason
    assert s.controller is controller and np.array_equal(s.design_ratio, design)
    assert s.gains is None and s.counters['rejected_gains'] == 1
    assert s.counters['redesigns'] == 0


def test_gains_at_the_range_ends_are_designed_for():
    s = servo('robust', robust_gain_override=(0.1,))
    assert s.set_gains(GainUpdate(np.array([2.0, 0.5]), np.array([0.1, 0.1]))) == ''
    assert s.design_ratio.tolist() == [2.0, 0.5] and s.counters['redesigns'] == 1


def test_any_exception_in_a_redesign_is_a_rejection_with_the_old_loop_kept(monkeypatch):
    s = servo('robust', robust_gain_override=(0.1,))
    controller = s.controller

    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError('pole placement did not converge')
    monkeypatch.setattr(servo_module, 'design_joint', broken)
    update = GainUpdate(np.array([1.5, 1.0]), np.array([0.1, 0.1]))
    assert s.prepare_gains(update) == ('redesign failed: LinAlgError: pole placement did not '
                                       'converge')
    reason = s.set_gains(update)
    assert reason.startswith('redesign failed: LinAlgError')
    assert s.controller is controller and s.design_ratio.tolist() == [1.0, 1.0]
    assert s.gains is None and s.counters['rejected_gains'] == 1


def test_prepare_gains_designs_off_the_tick_so_set_gains_only_swaps(monkeypatch):
    s = servo('robust', robust_gain_override=(0.1,))
    update = GainUpdate(np.array([1.5, 0.7]), np.array([0.1, 0.1]))
    assert s.prepare_gains(update) == ''
    calls = []
    monkeypatch.setattr(servo_module, 'design_joint', lambda *a, **k: calls.append(a))
    assert s.set_gains(update) == '' and calls == []         # every design came from the cache
    assert s.design_ratio.tolist() == [1.5, 0.7]


# ---------------------------------------------------------- finding 4: encoders ---

def _run(s, ticks, start=0):
    out = None
    for k in range(start, start + ticks):
        out, _ = s.on_encoder(k * MS, np.zeros(2), k * 1e-3)
    return out


def test_an_encoder_outside_the_limits_trips_the_fault_in_the_same_tick():
    s = servo()
    _run(s, 5)
    out, reason = s.on_encoder(5 * MS, [1e300, 0.0], 5e-3)
    assert reason == '' and out.torque.tolist() == [0.0, 0.0]      # answered: zero torque
    assert s.faulted and 'axis1' in s.watchdog.reason and '5e+297' in s.watchdog.reason
    assert s.counters['implausible_encoders'] == 1
    # the reset refuses: the hold position would be 1e300 / r, outside the limits
    ok, message = s.reset(5e-3)
    assert not ok and 'outside its limits' in message and s.faulted
    assert s.counters['rejected_resets'] == 1
    s.on_encoder(6 * MS, [0.0, 0.0], 6e-3)          # a real reading again: reset works
    assert s.reset(6e-3)[0] and not s.faulted


def test_an_encoder_jump_beyond_the_velocity_limit_trips_the_fault():
    s = servo()
    _run(s, 3)
    axis1 = TWO.joints[0]
    # allowed per 1 ms: 1.5 x max_velocity x 1 ms x r (+4 counts), motor side
    allowed = 1.5 * axis1.max_velocity * 1e-3 * axis1.gear_ratio + 4 * axis1.encoder_step
    out, _ = s.on_encoder(3 * MS, [0.99 * allowed, 0.0], 3e-3)
    assert not s.faulted and np.any(out.torque != 0.0)
    out, _ = s.on_encoder(4 * MS, [0.99 * allowed + 1.01 * allowed, 0.0], 4e-3)
    assert s.faulted and out.torque.tolist() == [0.0, 0.0]
    assert 'jumped' in s.watchdog.reason and 'axis1' in s.watchdog.reason


def test_a_stamp_from_the_future_is_dropped_and_does_not_become_the_last_tick():
    s = servo()
    clock = 10 * MS
    for k in range(1, 11):
        s.on_encoder(k * MS, np.zeros(2), k * 1e-3, clock_ns=k * MS)
    out, reason = s.on_encoder(1000 * 10 ** 9, np.zeros(2), 0.011, clock_ns=clock)
    assert out is None and 'ahead of the clock' in reason
    assert s.last_stamp_ns == 10 * MS and s.counters['future_stamps'] == 1
    out, reason = s.on_encoder(11 * MS, np.zeros(2), 0.012, clock_ns=11 * MS)
    assert reason == '' and out.stamp_ns == 11 * MS and s.counters['stale'] == 0
    # within the tolerance (0.25 s) a stamp ahead of the clock is a normal tick
    out, reason = s.on_encoder(200 * MS, np.zeros(2), 0.013, clock_ns=11 * MS)
    assert reason == '' and s.last_stamp_ns == 200 * MS


def test_plausibility_settings_are_validated():
    with pytest.raises(ValueError, match='encoder_velocity_margin'):
        servo(encoder_velocity_margin=0.5)
    assert 'future_stamp_tolerance' in servo().update_settings(future_stamp_tolerance=math.nan)


# ------------------------------------------ finding 2: O(1) activation of a plan ---

def _points(kind, m=50, n=2, seed=3):
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(1e-3, 2e-2, m))
    fields = [times, 0.1 * rng.normal(size=(m, n))]
    if kind != 'spline':
        fields.append(rng.normal(size=(m, n)))
    if kind == 'quintic':
        fields.append(rng.normal(size=(m, n)))
    return TrajectoryPoints(*fields)


@pytest.mark.parametrize('kind', ['cubic', 'quintic'])
def test_a_plan_bound_to_any_start_samples_bit_identically_to_a_fresh_sampler(kind):
    points = _points(kind)
    start = (np.array([0.01, -0.02]), np.array([0.3, 0.1]), np.array([2.0, -1.0]))
    plan = PreparedTrajectory(points, np.array([5.0, 5.0]), np.array([9.0, 9.0]))  # wrong guess
    bound = TrajectorySampler.from_prepared(plan, 0.25, *start)
    fresh = TrajectorySampler(points, 0.25, *start)
    ts = np.concatenate([0.25 + points.times, np.linspace(0.2, 0.3 + points.times[-1], 997)])
    for t in ts:
        assert all(np.array_equal(a, b) for a, b in zip(bound.sample(t), fresh.sample(t)))
        assert np.array_equal(bound.jerk(t), fresh.jerk(t))
    assert all(np.array_equal(a, b) for a, b in zip(bound.sample_many(ts), fresh.sample_many(ts)))
    assert not bound.rebased


def test_a_spline_plan_is_exact_for_its_assumed_start_and_c1_when_rebased():
    points = _points('spline')
    p0, v0 = np.array([0.01, -0.02]), np.array([0.3, 0.1])
    plan = PreparedTrajectory(points, p0, v0)
    exact = TrajectorySampler.from_prepared(plan, 0.0, p0, v0)
    fresh = TrajectorySampler(points, 0.0, p0, v0)
    ts = np.linspace(0.0, points.times[-1], 501)
    assert all(np.array_equal(a, b) for a, b in zip(exact.sample_many(ts), fresh.sample_many(ts)))
    other = np.array([0.02, 0.0]), np.array([-0.2, 0.4])
    rebased = TrajectorySampler.from_prepared(plan, 0.0, *other)
    assert rebased.rebased
    t1 = points.times[0]
    left = [x[0] for x in rebased.sample_many([t1 * (1 - 1e-12)])]
    right = rebased.sample(t1)
    np.testing.assert_allclose(left[0], right[0], atol=1e-12)     # position continuous
    np.testing.assert_allclose(left[1], right[1], atol=1e-9)      # velocity continuous
    np.testing.assert_array_equal(rebased.sample(0.0)[0], other[0])
    np.testing.assert_array_equal(rebased.sample(0.0)[1], other[1])
    for t in ts[ts >= t1]:                                        # later segments untouched
        assert all(np.array_equal(a, b) for a, b in zip(rebased.sample(t), exact.sample(t)))


# ---------------------------------------------------- finding 6: the worker ---

def _until(condition, what):
    """Poll ``condition`` (a guard against a hang, not a timing assertion)."""
    for _ in range(20_000):
        if condition():
            return
        time.sleep(0.001)
    raise AssertionError(f'timed out waiting for {what}')


def _collect(worker, count):
    results = []
    _until(lambda: results.extend(worker.take()) or len(results) >= count, 'the results')
    return results


def test_worker_coalesces_gains_and_counts_every_message():
    gate = threading.Event()

    def prepare_gains(message):
        gate.wait(10.0)         # hold the worker on the first message
        return message, ''
    worker = PreparationWorker(lambda m: (m, ''), prepare_gains, lambda: None,
                               gains_interval=0.0)
    try:
        worker.submit_gains(0)
        _until(lambda: worker._busy, 'the worker to take the first gains')
        for k in range(1, 1001):
            worker.submit_gains(k)
        gate.set()
        results = _collect(worker, 2)
        _until(lambda: worker.idle, 'the worker to finish')
        assert [r.value for r in results] == [0, 1000]           # the first, then the newest
        assert all(r.kind == GAINS and r.reason == '' for r in results)
        assert worker.counters['gains_coalesced'] == 999          # 1..999 overwritten
    finally:
        worker.stop()


def test_worker_queue_is_bounded_and_a_failing_preparation_is_a_rejection():
    gate = threading.Event()

    def prepare(message):
        gate.wait(10.0)
        if message == 'boom':
            raise RuntimeError('bad bytes')
        return message, ''
    worker = PreparationWorker(prepare, lambda m: (m, ''), lambda: None, max_queue=3)
    try:
        reasons = [worker.submit_trajectory(m, 10) for m in ('a', 'boom', 'b', 'c', 'd', 'e')]
        # 'a' may already be in work: 3 queued behind it at most
        dropped = [r for r in reasons if r]
        assert len(dropped) in (2, 3) and all('queue full' in r for r in dropped)
        assert worker.counters['trajectories_dropped_queue_full'] == len(dropped)
        gate.set()
        results = _collect(worker, 6 - len(dropped))
        assert [r.kind for r in results] == [TRAJECTORY] * len(results)
        boom = [r for r in results if r.value is None]
        assert len(boom) == 1 and boom[0].reason == 'preparation failed: RuntimeError: bad bytes'
    finally:
        worker.stop()
