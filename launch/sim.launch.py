"""Simulated fj_control system on a robot PC: gain server, controller and plant simulator.

    ros2 launch fj_control sim.launch.py [sim_mode:=lockstep|realtime] [mode:=robust]
        [recorder:=true] [record_file:=run.mcap] [composed:=true|false]

Every node reads config/robot.yaml (the robot), then its own file (controller.yaml for
the controller and gain server, plant.yaml for the plant). In lockstep the plant
publishes /clock and the other nodes use sim time. ``fj-sim run`` brings up the same
three nodes in one process where ``ros2 launch`` is not available. ``recorder:=true`` adds
the recorder node: /fj/*, /diagnostics and /clock into an MCAP file (docs/recording.md).
``composed:=true`` runs controller and plant as one process (``sim_composed``, no DDS hop
in the 1 kHz path; docs/performance.md). Arguments override the YAML files (docs/launch.md says why robot.yaml's section is "/**/*").
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = 'fj_control'
#: composed:= default: false until measured (bench.loops measures the CAN layout only)
COMPOSED_DEFAULT = 'false'


def generate_launch_description():
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    robot = os.path.join(config, 'robot.yaml')
    controller = os.path.join(config, 'controller.yaml')
    plant = os.path.join(config, 'plant.yaml')
    sim_mode = LaunchConfiguration('sim_mode')
    use_sim_time = PythonExpression(["'", sim_mode, "' == 'lockstep'"])
    composed = IfCondition(LaunchConfiguration('composed'))
    separate = IfCondition(PythonExpression(["'", LaunchConfiguration('composed'),
                                             "' != 'true'"]))
    return LaunchDescription([
        DeclareLaunchArgument('sim_mode', default_value='lockstep',
                              choices=['lockstep', 'realtime'],
                              description='plant: lockstep (publishes /clock) or realtime'),
        DeclareLaunchArgument('mode', default_value='robust',
                              choices=['conventional', 'modified', 'robust', 'robust_ff'],
                              description='controller mode'),
        DeclareLaunchArgument('recorder', default_value='false', choices=['true', 'false'],
                              description='record /fj/*, /diagnostics, /clock to MCAP'),
        DeclareLaunchArgument('record_file', default_value='',
                              description='recording file ("" = fj_<date>_<time>.mcap)'),
        Node(package=PACKAGE, executable='gain_server_node', name='gain_server',
             output='screen', parameters=[robot, controller]),
        DeclareLaunchArgument('composed', default_value=COMPOSED_DEFAULT,
                              choices=['true', 'false'],
                              description='controller and plant in one process, the 1 kHz '
                                          'path a direct call (docs/performance.md)'),
        Node(package=PACKAGE, executable='controller_node', name='controller', output='screen',
             condition=separate,
             parameters=[robot, controller, {'use_sim_time': use_sim_time,
                                             'mode': LaunchConfiguration('mode')}]),
        Node(package=PACKAGE, executable='plant_node', name='plant', output='screen',
             condition=separate, parameters=[robot, plant, {'sim_mode': sim_mode}]),
        # one process, nodes 'controller' and 'plant' (no name remap: it would rename both);
        # the controller's use_sim_time follows the plant's sim_mode there
        Node(package=PACKAGE, executable='sim_composed', output='screen', condition=composed,
             parameters=[robot, controller, plant, {'sim_mode': sim_mode,
                                                    'mode': LaunchConfiguration('mode')}]),
        Node(package=PACKAGE, executable='recorder_node', name='recorder', output='screen',
             condition=IfCondition(LaunchConfiguration('recorder')),
             parameters=[{'use_sim_time': use_sim_time,
                          'file': ParameterValue(LaunchConfiguration('record_file'),
                                                  value_type=str)}]),
    ])
