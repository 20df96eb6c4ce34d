"""robust_ff_coupled on the sec. 4.2 path: the C^4 reference and the bars on a short path."""
import csv

import numpy as np
import pytest

from fj_control.experiments.path import coupled as cp
from fj_control.experiments import path as pe

SHORT = pe.RoundedRectangle(centre=(2.1, 0.0, 0.5), size=(0.3, 0.4), radius=0.08)


@pytest.fixture(scope='module')
def smooth(model, robot):
    return cp.smooth_path_trajectory(model, robot.joints, SHORT, robot.controller.period)


def test_c4_reference_is_consistent_and_keeps_the_limits(robot, smooth):
    """Each derivative is the time derivative of the one before (central differences of
    the exact evaluation, h = 10 us; the snap against 1 ms differences of the jerk away from
    the steps the turn ends put in it, see the module docstring); rest to rest; limits kept."""
    v = np.array([j.max_velocity for j in robot.joints])
    a = np.array([j.max_acceleration for j in robot.joints])
    assert np.all(np.abs(smooth.qd) <= v * (1 + 1e-6))
    assert np.all(np.abs(smooth.qdd) <= a * (1 + 1e-6))
    h = 1e-5
    when = smooth.t[(smooth.t > 2 * h) & (smooth.t < smooth.duration - 2 * h)][::7]
    ahead, at, behind = smooth.sample(when + h), smooth.sample(when), smooth.sample(when - h)
    for name, rate in (('q', 'qd'), ('qd', 'qdd'), ('qdd', 'qddd')):
        scale = np.abs(getattr(at, rate)).max()
        difference = (getattr(ahead, name) - getattr(behind, name)) / (2 * h)
        assert np.abs(difference - getattr(at, rate)).max() < 1e-4 * scale, name
    series = (smooth.q, smooth.qd, smooth.qdd, smooth.qddd, smooth.qdddd)
    snap = smooth.qdddd
    mismatch = np.abs(np.gradient(smooth.qddd, smooth.period, axis=0) - snap)[2:-2].max(axis=1)
    assert np.percentile(mismatch, 95) < 0.01 * np.abs(snap).max()
    for y in series[1:4]:
        assert np.abs(y[0]).max() < 1e-6 * np.abs(y).max() and np.all(y[-1] == 0.0)
    # the splines are at rest to the third derivative: the snap starts near, not at, zero
    assert np.abs(snap[0]).max() < 1e-4 * np.abs(snap).max() and np.all(snap[-1] == 0.0)
    assert np.abs(snap).max() < 6e4
    np.testing.assert_allclose(smooth.q[-1], smooth.q[0], atol=1e-9)


@pytest.mark.timeout(900)
def test_robust_ff_coupled_meets_the_bars_on_the_short_path(tmp_path):
    """Through ``run_path`` (as ``fj-experiment path``): max <= 1 mm, RMS <= 0.4 mm, hold
    error <= 0.05 mm, no saturation; far below robust_ff on the same path; path.csv carries
    ``hold_error_mm`` and ``peak_torque_ratio`` for every method."""
    rows = pe.run_path(tmp_path, methods=['robust_ff', 'robust_ff_coupled'], path=SHORT,
                       figures=False, damping=False)
    with open(tmp_path / 'path.csv', encoding='utf-8') as stream:
        written = {r['method']: r for r in csv.DictReader(stream)}
    rows = {r['method']: r for r in rows}
    print(rows)
    row, base = rows['robust_ff_coupled'], rows['robust_ff']
    assert row['max_path_error_mm'] <= 1.0 and row['rms_path_error_mm'] <= 0.4
    assert row['hold_error_mm'] <= 0.05 and row['peak_torque_ratio'] < 1.0
    assert row['max_path_error_mm'] < 0.5 * base['max_path_error_mm']
    assert base['hold_error_mm'] > 5 * row['hold_error_mm']
    for method, r in rows.items():
        for column in ('hold_error_mm', 'peak_torque_ratio'):
            assert float(written[method][column]) == pytest.approx(r[column], rel=1e-5)
