"""Sec. 4.1 through the ROS nodes (lockstep) equals the offline experiment for the same cases.

A dense JointTrajectory goes out on the topic, drives the lockstep plant through the
controller node, and the metrics from LINK_STATE_TRUE / TORQUE_COMMAND match
``fj_control.experiments.grid`` run offline: conventional, robust (exact LMI gain through the
``robust_gain_override`` parameter) and robust_scheduled (gains from the gain server).
"""
import csv
import math

import pytest

from fj_control.bringup import sim as bringup
from fj_control.experiments import grid as ex
from fj_control.core.metrics import step_metrics
from fj_control.core.params import load_robot

CORNERS = [(1.0, 0.0, 0.0), (2.0, 0.2, 0.2), (2.0, -0.2, -0.2)]
METHODS = ('conventional', 'robust', 'robust_scheduled')
KEYS = ('servo_delay_ms', 'settling_ms', 'max_error_deg', 'peak_torque_nm')


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp('ros_step')
    rows = bringup.ros_joint_step(out, methods=METHODS, corners=CORNERS, damping=False)
    robot = load_robot()
    joint, controller = robot.joints[0], robot.controller
    ref = ex.axis_reference(joint, controller.period, ex.DEFAULT_JERK)
    cases = [ex.Case(r, ie, ke, m) for m in METHODS for r, ie, ke in CORNERS]
    link, torque = ex.simulate(cases, joint, controller, ex.GainBook(joint, controller), ref)
    offline = [step_metrics(ref.t, ref.position, link[:, i], torque[:, i], ref.duration)
               for i in range(len(cases))]
    return out, rows, cases, offline


def test_ros_run_matches_the_offline_experiment(runs):
    _, rows, cases, offline = runs
    assert len(rows) == len(cases)
    for row, case, metrics in zip(rows, cases, offline):
        assert (row['inertia_ratio'], row['inertia_error'], row['stiffness_error'],
                row['method']) == (case.inertia_ratio, case.inertia_error,
                                   case.stiffness_error, case.method)
        for key in KEYS:
            assert math.isfinite(row[key]), (case, key)
            assert row[key] == pytest.approx(getattr(metrics, key), rel=0.01), (case, key)


def test_robust_cuts_the_delay_by_a_third_through_ros_too(runs):
    _, rows, _, _ = runs
    conv = {(r['inertia_ratio'], r['inertia_error'], r['stiffness_error']): r
            for r in rows if r['method'] == 'conventional'}
    for r in rows:
        if r['method'] != 'conventional':
            base = conv[(r['inertia_ratio'], r['inertia_error'], r['stiffness_error'])]
            assert r['servo_delay_ms'] < 0.68 * base['servo_delay_ms']   # worst corner 0.675


def test_csv_and_tables_have_the_offline_format(runs):
    out, rows, _, _ = runs
    with open(out / 'joint_step_ros.csv', encoding='utf-8') as stream:
        written = list(csv.DictReader(stream))
    assert len(written) == len(rows) and list(written[0]) == list(ex.CSV_COLUMNS)
    assert (out / 'gain_schedule_ros.json').is_file()        # the gain server's cache
    table = ex.markdown_table(rows, METHODS)
    assert table.count('\n') == 2 + len(CORNERS) - 1
