"""The sec. 4.1 experiment: key numbers pinned (deterministic), CSV layout, ideal-motor bound."""
import csv
import math

import numpy as np
import pytest

from fj_control import experiment as ex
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
    ff = _row(result, 1.0, 0.0, 0.0, 'robust_ff')
    # (each link sample scored at its own time: 1 ms more delay than before that fix)
    assert conv['servo_delay_ms'] == pytest.approx(105.9, rel=0.01)
    assert conv['settling_ms'] == pytest.approx(248.0, rel=0.01)
    assert robust['servo_delay_ms'] == pytest.approx(48.96, rel=0.01)
    assert abs(ff['servo_delay_ms']) < 2.0
    assert ff['max_error_deg'] < 0.1 < conv['max_error_deg']
    assert conv['zeta_min'] == pytest.approx(0.70, abs=0.01)


def test_paper_method_about_halves_the_delay_everywhere_and_robust_ff_removes_it(rows):
    """robust: >= 49 % everywhere (49.8 % in the worst corner, J 2x +20 %, K -20 %)."""
    result, _ = rows
    for r in result:
        if r['method'] not in ('robust', 'robust_scheduled', 'robust_ff'):
            continue
        conv = _row(result, r['inertia_ratio'], r['inertia_error'], r['stiffness_error'],
                    'conventional')
        reduction = 1 - r['servo_delay_ms'] / conv['servo_delay_ms']
        assert reduction >= (0.95 if r['method'] == 'robust_ff' else 0.49), r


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
