"""The sec. 4.1 experiment: key numbers pinned (deterministic), CSV layout, ideal-motor bound."""
import csv
import math

import numpy as np
import pytest

from fj_control.experiments import grid as ex
from fj_control.core.metrics import servo_delay_50


@pytest.fixture(scope='module')
def rows(tmp_path_factory):
    out = tmp_path_factory.mktemp('joint_step')
    result = ex.joint_step(out, figures=False)
    with open(out / 'joint_step.csv', encoding='utf-8') as stream:
        written = list(csv.DictReader(stream))
    return result, written


def _row(rows, ratio, ie, ke, method):
    return next(r for r in rows if (r['inertia_ratio'], r['inertia_error'], r['stiffness_error'],
                                    r['method']) == (ratio, ie, ke, method))


def test_csv_has_one_row_per_case_with_the_issue_columns(rows):
    result, written = rows
    assert len(written) == len(result) == 5 * 9 * len(ex.METHODS)
    assert list(written[0]) == list(ex.CSV_COLUMNS)
    assert {r['method'] for r in written} == set(ex.METHODS)


def test_key_numbers_at_nominal_pose_are_stable(rows):
    result, _ = rows
    # values of this deterministic run, pinned to 1 %: a change here is a change of behaviour
    conv = _row(result, 1.0, 0.0, 0.0, 'conventional')
    robust = _row(result, 1.0, 0.0, 0.0, 'robust')
    aggressive = _row(result, 1.0, 0.0, 0.0, 'robust_aggressive')
    ff = _row(result, 1.0, 0.0, 0.0, 'robust_ff')
    # (each link sample scored at its own time: 1 ms more delay than before that fix)
    assert conv['servo_delay_ms'] == pytest.approx(105.9, rel=0.01)
    assert conv['settling_ms'] == pytest.approx(248.0, rel=0.01)
    assert robust['servo_delay_ms'] == pytest.approx(67.17, rel=0.01)
    assert aggressive['servo_delay_ms'] == pytest.approx(48.96, rel=0.01)
    assert abs(ff['servo_delay_ms']) < 2.0
    assert ff['max_error_deg'] < 0.1 < conv['max_error_deg']
    assert conv['zeta_min'] == pytest.approx(0.70, abs=0.01)


BARS = {'robust': 0.32, 'robust_scheduled': 0.32, 'robust_aggressive': 0.49, 'robust_ff': 0.95}


def test_delay_reductions_everywhere(rows):
    """Worst corner of each method against conventional in the same case: robust 32.5 %
    (within its constraints), robust_aggressive 49.8 % (J 2x, +20 %, K -20 %), robust_ff 97 %."""
    result, _ = rows
    for r in result:
        if r['method'] not in BARS:
            continue
        conv = _row(result, r['inertia_ratio'], r['inertia_error'], r['stiffness_error'],
                    'conventional')
        reduction = 1 - r['servo_delay_ms'] / conv['servo_delay_ms']
        assert reduction >= BARS[r['method']], r


def test_the_robust_row_keeps_its_constraints_in_every_case_and_the_aggressive_does_not(robot, rows):
    """No saturation, overshoot <= 0.05 deg, zeta_min >= 0.2 (fj_control.experiments.tuning's bars)."""
    from fj_control.experiments import tuning
    result, _ = rows
    limit = robot.joints[0].torque_limit
    robust = [r for r in result if r['method'] == 'robust']
    assert len(robust) == 45
    assert max(r['peak_torque_nm'] for r in robust) < tuning.SATURATION * limit
    assert max(r['overshoot_deg'] for r in robust) <= tuning.MAX_OVERSHOOT_DEG
    assert min(r['zeta_min'] for r in robust) >= tuning.MIN_DAMPING
    aggressive = [r for r in result if r['method'] == 'robust_aggressive']
    assert max(r['overshoot_deg'] for r in aggressive) > 0.5          # 0.675 deg
    assert min(r['zeta_min'] for r in aggressive) < 0.1               # 0.085


def test_scheduled_gain_reproduces_the_exact_lmi_gain(rows):
    result, _ = rows
    for r in result:
        if r['method'] == 'robust_scheduled':
            exact = _row(result, r['inertia_ratio'], r['inertia_error'], r['stiffness_error'], 'robust')
            assert r['servo_delay_ms'] == pytest.approx(exact['servo_delay_ms'], rel=1e-6)


def test_ideal_motor_loop_bounds_the_paper_method():
    robot = ex.load_robot()
    joint, controller = robot.joints[0], robot.controller
    ref = ex.axis_reference(joint, controller.period, ex.DEFAULT_JERK)
    gains = ex.GainBook(joint, controller)
    case = ex.Case(1.0, 0.0, 0.0, 'robust')
    ideal = ex.ideal_motor_run(joint, case, controller, gains.gain('exact', 1.0), ref)
    assert abs(servo_delay_50(ref.t, ref.position, ideal)) < 1e-3    # < 1 ms: no servo delay left
    assert np.max(np.abs(ideal - ref.position)) < math.radians(0.05)


def test_summary_without_conventional_rows_says_n_a_instead_of_failing():
    """``fj-sim joint-step --methods robust_ff``: no baseline to reduce against."""
    joint = ex.load_robot().joints[0]
    row = dict(inertia_ratio=1.0, inertia_error=0.0, stiffness_error=0.0, method='robust_ff',
               servo_delay_ms=1.0, settling_ms=50.0, peak_torque_nm=40.0, residual_deg=0.01,
               residual_oscillation_deg=0.002, overshoot_deg=0.0, zeta_min=0.3)
    table = ex.summary_table([row], joint, ('robust_ff',))
    line = table.splitlines()[-1]
    assert line.startswith('| robust_ff | n/a | n/a | 50 | 40.0 (limit 75)')


def test_tuning_best_is_the_feasible_row_with_the_largest_delay_reduction():
    from fj_control.experiments.tuning import TuningRow, best
    def row(d, red, feasible):
        return TuningRow(40.0, d, 2.0 / d, red, red - 3, -10.0, 0.0, 60.0, 0.3, feasible)
    rows = [row(40, 54.0, False), row(60, 35.0, True), row(70, 26.0, True)]
    assert best(rows).weight_d == 60
    assert best([row(40, 54.0, False)]) is None
