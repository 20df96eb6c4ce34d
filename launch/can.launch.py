"""fj_control on a robot PC with CiA 402 drives on SocketCAN: gain server, controller, CAN bridge.

    ros2 launch fj_control can.launch.py [mode:=robust] [bridge_config:=/path/can_bridge.yaml]
        [recorder:=true] [record_file:=run.mcap] [composed:=true|false]

Bring the interfaces up first (the bitrate is set on the link, not by the node)::

    sudo ip link set can0 type can bitrate 1000000 && sudo ip link set can0 up
    sudo ip link set can1 type can bitrate 1000000 && sudo ip link set can1 up

config/can_bridge.yaml puts axes 1-3 on can0 and axes 4-6 on can1 (six drives at 1 kHz
do not fit on one 1 Mbit/s bus). One bridge node drives both buses: it publishes one
encoder message with all six joints, as the controller expects. Wall-clock time
throughout (no /clock): the bridge's 1 kHz timer is the control clock. The bridge brings
the drives up once the controller is matched; after any fault it holds every drive in
quick stop until ``ros2 service call /can_bridge/reset std_srvs/srv/Trigger`` (reset the
controller too: ``/controller/reset``). ``fj-can run`` brings up the same nodes over
simulated drives where there is no CAN hardware. ``composed:=true`` runs controller and
bridge as one process (``can_composed``): the bridge's cycle calls the controller's tick
directly and the torque goes straight back, no DDS hop in the 1 kHz path (the topics are
still published); ``realtime.*`` parameters (SCHED_FIFO, mlockall, CPUs, GC) in
controller.yaml apply to that process (docs/performance.md). ``recorder:=true`` adds the recorder node:
/fj/* and /diagnostics into an MCAP file, in system time (docs/recording.md). Arguments
override the YAML files (docs/launch.md says why robot.yaml's section is "/**/*").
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
#: composed:= default, chosen by measurement (docs/performance.md)
COMPOSED_DEFAULT = 'true'


def generate_launch_description():
    config = os.path.join(get_package_share_directory(PACKAGE), 'config')
    robot = os.path.join(config, 'robot.yaml')
    controller = os.path.join(config, 'controller.yaml')
    bridge = LaunchConfiguration('bridge_config')
    composed = IfCondition(LaunchConfiguration('composed'))
    separate = IfCondition(PythonExpression(["'", LaunchConfiguration('composed'),
                                             "' != 'true'"]))
    return LaunchDescription([
        DeclareLaunchArgument('mode', default_value='robust',
                              choices=['conventional', 'modified', 'robust', 'robust_ff'],
                              description='controller mode'),
        DeclareLaunchArgument('bridge_config',
                              default_value=os.path.join(config, 'can_bridge.yaml'),
                              description='CAN bridge parameters (buses, node ids, scaling)'),
        DeclareLaunchArgument('recorder', default_value='false', choices=['true', 'false'],
                              description='record /fj/*, /diagnostics to MCAP'),
        DeclareLaunchArgument('record_file', default_value='',
                              description='recording file ("" = fj_<date>_<time>.mcap)'),
        Node(package=PACKAGE, executable='gain_server_node', name='gain_server',
             output='screen', parameters=[robot, controller]),
        DeclareLaunchArgument('composed', default_value=COMPOSED_DEFAULT,
                              choices=['true', 'false'],
                              description='controller and CAN bridge in one process, the '
                                          '1 kHz path a direct call (docs/performance.md)'),
        Node(package=PACKAGE, executable='controller_node', name='controller', output='screen',
             condition=separate,
             # CST: the torque sent after SYNC k acts from SYNC k + 1
             parameters=[robot, controller, {'mode': LaunchConfiguration('mode'),
                                             'transport_delay_periods': 1}]),
        Node(package=PACKAGE, executable='can_bridge_node', name='can_bridge', output='screen',
             condition=separate, parameters=[bridge]),
        # one process, nodes 'controller' and 'can_bridge' (no name remap: it would rename
        # both); each reads its own section of the files, the dict reaches both (/**)
        Node(package=PACKAGE, executable='can_composed', output='screen', condition=composed,
             parameters=[robot, controller, bridge, {'mode': LaunchConfiguration('mode'),
                                                     'transport_delay_periods': 1}]),
        Node(package=PACKAGE, executable='recorder_node', name='recorder', output='screen',
             condition=IfCondition(LaunchConfiguration('recorder')),
             parameters=[{'file': ParameterValue(LaunchConfiguration('record_file'),
                                                  value_type=str)}]),
    ])
