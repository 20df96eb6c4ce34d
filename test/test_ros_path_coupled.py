"""robust_ff_coupled through the ROS nodes (lockstep) on a short path matches its offline run.

``bringup.ros_path`` with the controller's ``coupled_feedforward`` option: the dense points
of the C^4 reference as one JointTrajectory, jerk and snap from their quintic segments in
the node; the offline run takes the same derivatives (``simulate_coupled(...,
derivatives='trajectory')``) and the row also carries the run on the reference's own ones.
"""
import csv

import pytest

from fj_control.bringup import sim as bringup
from fj_control.experiments import path as pe

SHORT = pe.RoundedRectangle(centre=(2.1, 0.0, 0.5), size=(0.3, 0.4), radius=0.08)


@pytest.mark.timeout(900)
def test_ros_robust_ff_coupled_matches_the_offline_run(tmp_path):
    rows = bringup.ros_path(tmp_path, methods=(bringup.COUPLED_METHOD,), path=SHORT)
    row, = rows
    assert row['method'] == 'robust_ff_coupled'
    for key in ('max', 'rms'):
        ros, off = row[f'{key}_path_error_mm'], row[f'offline_{key}_path_error_mm']
        exact = row[f'offline_exact_{key}_path_error_mm']
        assert off > 0.05, (key, off)                      # a real error to compare
        assert abs(ros - off) <= 0.01 * off, (key, ros, off)      # the 1 %
        # the reference's own jerk and snap: nearly the same on this path. 0.35 % (max) was
        # seen in one run, 1.0 % in another of the same code: robust_ff's loop turns a
        # rounding-level difference into a few flipped encoder counts (docs/performance.md,
        # the compiled coupled robot), and a few counts are ~1 % of a 0.5 mm error
        assert abs(exact - off) <= 0.02 * off, (key, exact, off)
    # the bars hold through ROS on this path (0.50 mm, 0.115 mm)
    assert row['max_path_error_mm'] < 1.0 and row['rms_path_error_mm'] < 0.4
    with open(tmp_path / 'path_ros.csv', newline='', encoding='utf-8') as stream:
        table = list(csv.DictReader(stream))
    assert [t['method'] for t in table] == ['robust_ff_coupled']
    assert float(table[0]['max_path_error_mm']) == pytest.approx(row['max_path_error_mm'],
                                                                 rel=1e-5)


def test_coupled_option_is_refused_with_a_reason_outside_its_scope(robot):
    """The node does not start with coupled_feedforward in another mode, with gravity on
    only some joints, or on joints that are not the robot model's."""
    import rclpy
    from rclpy.parameter import Parameter
    from fj_control.nodes import robot_overrides
    from fj_control.nodes.controller_node import ControllerNode
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        base = robot_overrides(robot) + [Parameter('coupled_feedforward', value=True)]
        for extra, match in (([Parameter('mode', value='robust')], "mode 'robust_ff'"),
                             ([Parameter('mode', value='robust_ff'),
                               Parameter('gravity_axes', value=['axis2'])], 'lacks')):
            with pytest.raises(ValueError, match=match):
                ControllerNode(context=context, parameter_overrides=base + extra,
                               start_parameter_services=False)
        node = ControllerNode(context=context, start_parameter_services=False,
                              parameter_overrides=base + [Parameter('mode', value='robust_ff')])
        try:
            assert type(node.servo).__name__ == 'CoupledServo'
            assert node.servo.gain_source == 'coupled_design'
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
