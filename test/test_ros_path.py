"""Sec. 4.2 through the ROS nodes (lockstep) gives the offline path errors within 2 %.

``bringup.ros_path``: the path's joint reference as one dense JointTrajectory, the
controller node with its gravity feedforward on every axis (``gravity_axes``), the gain
server at the start-pose design ratios, and the plant node's coupled six-axis model
starting in static equilibrium; the tool path error from LINK_STATE_TRUE against
``experiments.path.simulate_path`` on the same cases (``pose_gain=False``: the gain server
here holds the start pose's gains).
"""
import csv

import pytest

from fj_control.bringup import sim as bringup

METHODS = ('conventional', 'robust', 'robust_ff')


@pytest.fixture(scope='module')
def rows_and_out(tmp_path_factory):
    out = tmp_path_factory.mktemp('ros_path')
    return bringup.ros_path(out, methods=METHODS), out


def test_ros_path_errors_match_the_offline_run_within_2_percent(rows_and_out):
    rows, _ = rows_and_out
    assert [r['method'] for r in rows] == list(METHODS)
    for row in rows:
        for key in ('max', 'rms'):
            ros, off = row[f'{key}_path_error_mm'], row[f'offline_{key}_path_error_mm']
            assert off > 0.5, (row['method'], key, off)        # a real error to compare
            assert abs(ros - off) <= 0.02 * off, (row['method'], key, ros, off)
            assert abs(row[f'{key}_difference_pct'] - 100 * (ros - off) / off) < 1e-9


def test_the_paper_ranking_holds_through_ros(rows_and_out):
    rows, _ = rows_and_out
    by = {r['method']: r for r in rows}
    # robust within its sec. 4.1 constraints: lower RMS than conventional (offline 6.47 vs
    # 7.15 mm), though a larger max error (19.7 vs 14.3 mm; README)
    assert by['robust']['rms_path_error_mm'] < 0.95 * by['conventional']['rms_path_error_mm']
    assert by['robust_ff']['max_path_error_mm'] < 0.3 * by['conventional']['max_path_error_mm']


def test_path_ros_csv_has_the_issue_columns_first(rows_and_out):
    rows, out = rows_and_out
    with open(out / 'path_ros.csv', newline='', encoding='utf-8') as stream:
        table = list(csv.DictReader(stream))
    assert list(table[0])[:4] == ['method', 'max_path_error_mm', 'rms_path_error_mm',
                                  'duration_s']
    assert [t['method'] for t in table] == list(METHODS)
    for line, row in zip(table, rows):
        assert float(line['max_path_error_mm']) == pytest.approx(row['max_path_error_mm'],
                                                                 rel=1e-5)
