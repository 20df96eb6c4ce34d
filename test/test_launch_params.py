"""Launch arguments and ``-p`` overrides take effect over the YAML files (rclpy's own parsing).

The ``launch`` packages are not on PyPI, so the command lines that launch_ros builds for the
nodes of launch/sim.launch.py and launch/can.launch.py are written out here as launch_ros
(jazzy, launch_ros/actions/node.py) builds them: every entry of ``parameters=[...]`` in
order, a file as ``--params-file FILE``, a dict as ``--params-file`` of a temporary YAML
whose section is ``/**`` (the node's namespace is not given). rclpy then parses them
exactly as for a launched node; a probe node with the launched name reads the result.
Where launch_ros is importable (a ROS 2 installation), the launch files themselves are
also evaluated and their command lines compared with the ones written here.
"""
import os
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.node import Node

CONFIG = Path(__file__).resolve().parents[1] / 'config'
LAUNCH = Path(__file__).resolve().parents[1] / 'launch'
ROBOT, CONTROLLER, PLANT = (str(CONFIG / f) for f in ('robot.yaml', 'controller.yaml',
                                                     'plant.yaml'))


def launched_parameters(name: str, ros_args: list[str]) -> dict:
    """The parameters a node called ``name`` starts with, given these ``--ros-args``."""
    context = rclpy.Context()
    rclpy.init(args=['probe', '--ros-args', '-r', f'__node:={name}', *ros_args],
               context=context)
    try:
        node = Node('probe', context=context, start_parameter_services=False,
                    automatically_declare_parameters_from_overrides=True)
        values = {p.name: p.value for p in node._parameters.values()}
        node.destroy_node()
        return values
    finally:
        rclpy.shutdown(context=context)


def launch_args(tmp_path: Path, *parameters) -> list[str]:
    """``--ros-args`` as launch_ros builds them from ``Node(parameters=[...])``."""
    args = []
    for i, entry in enumerate(parameters):
        if isinstance(entry, dict):                # launch_ros: a temp file, section '/**'
            path = tmp_path / f'launch_params_{i}.yaml'
            path.write_text(yaml.dump({'/**': {'ros__parameters': entry}}), encoding='utf-8')
            entry = str(path)
        args += ['--params-file', entry]
    return args


def sim_launch(tmp_path, sim_mode='lockstep', mode='robust'):
    """(controller, plant) parameters of launch/sim.launch.py with these arguments."""
    controller = launched_parameters('controller', launch_args(
        tmp_path, ROBOT, CONTROLLER, {'use_sim_time': sim_mode == 'lockstep', 'mode': mode}))
    plant = launched_parameters('plant', launch_args(tmp_path, ROBOT, PLANT,
                                                     {'sim_mode': sim_mode}))
    return controller, plant


def test_defaults_come_from_the_yaml_files(tmp_path):
    controller, plant = sim_launch(tmp_path)
    assert plant['sim_mode'] == 'lockstep' and plant['plant_model'] == 'coupled'
    assert plant['joints'] == ['axis1', 'axis2', 'axis3', 'axis4', 'axis5', 'axis6']
    assert plant['axis2.gear_ratio'] == 220.0                       # robot.yaml
    assert controller['mode'] == 'robust' and controller['use_sim_time'] is True
    assert controller['watchdog_periods'] == 500                    # controller.yaml


def test_sim_launch_arguments_take_effect(tmp_path):
    controller, plant = sim_launch(tmp_path, sim_mode='realtime', mode='modified')
    assert plant['sim_mode'] == 'realtime'
    assert plant['plant_model'] == 'coupled'                        # the rest stays
    assert controller['mode'] == 'modified' and controller['use_sim_time'] is False
    assert controller['redesign_threshold'] == 0.02


def test_can_launch_arguments_take_effect(tmp_path):
    controller = launched_parameters('controller', launch_args(
        tmp_path, ROBOT, CONTROLLER, {'mode': 'conventional', 'transport_delay_periods': 1}))
    assert controller['mode'] == 'conventional'
    assert controller['transport_delay_periods'] == 1
    assert controller['axis1.torque_limit'] == 75.0


def test_command_line_p_overrides_the_files_before_it():
    files = ['--params-file', ROBOT, '--params-file', PLANT]
    assert launched_parameters('plant', files + ['-p', 'sim_mode:=realtime'])['sim_mode'] \
        == 'realtime'
    got = launched_parameters('plant', files + ['-p', 'substeps:=8', '-p', 'quantise:=false'])
    assert (got['substeps'], got['quantise']) == (8, False)
    # a file given after -p wins, as a later file does: the last word counts
    assert launched_parameters('plant', ['-p', 'sim_mode:=realtime'] + files)['sim_mode'] \
        == 'lockstep'


def test_robot_parameters_reach_a_namespaced_node():
    got = launched_parameters('plant', ['-r', '__ns:=/cell1', '--params-file', ROBOT])
    assert got['axis6.gear_ratio'] > 0 and len(got['joints']) == 6


def test_the_old_wildcard_header_loses_to_node_sections(tmp_path):
    """The trap this layout avoids: robot.yaml under "/**" puts "/**" first, and rclpy
    applies "/**" (where -p and launch dicts go) before the node-named sections."""
    text = Path(ROBOT).read_text(encoding='utf-8')
    assert '\n/**/*:\n' in text
    old = tmp_path / 'robot.yaml'
    old.write_text(text.replace('\n/**/*:\n', '\n/**:\n'), encoding='utf-8')
    trapped = launched_parameters('plant', ['--params-file', str(old), '--params-file', PLANT,
                                            '-p', 'sim_mode:=realtime'])
    assert trapped['sim_mode'] == 'lockstep'


def _launch_commands(launch_file: Path, arguments: dict) -> dict:
    """{node name: [argv...]} of a launch file's nodes, through launch_ros itself."""
    from launch import LaunchContext, LaunchDescription
    from launch.actions import DeclareLaunchArgument
    from launch.launch_description_sources import get_launch_description_from_python_launch_file
    from launch.utilities import perform_substitutions
    from launch_ros.actions import Node as LaunchNode
    description: LaunchDescription = get_launch_description_from_python_launch_file(
        str(launch_file))
    context = LaunchContext()
    context.launch_configurations.update(arguments)
    commands = {}
    for entity in description.entities:
        if isinstance(entity, DeclareLaunchArgument):
            entity.visit(context)
        elif isinstance(entity, LaunchNode):
            entity._perform_substitutions(context)
            command = []
            for part in entity.cmd:
                try:
                    command.append(perform_substitutions(context, part))
                except AttributeError:        # the name remap, filled in only at execute()
                    command.append('<ros_specific_argument>')
            commands[entity.node_name.split('/')[-1]] = command
    return commands


def test_launch_files_build_these_command_lines():
    pytest.importorskip('launch_ros', reason='the launch packages are not on PyPI')
    os.environ.setdefault('AMENT_PREFIX_PATH', '')
    commands = _launch_commands(LAUNCH / 'sim.launch.py', {'sim_mode': 'realtime',
                                                            'mode': 'modified'})
    plant = commands['plant']
    files = [plant[i + 1] for i, a in enumerate(plant) if a == '--params-file']
    assert [Path(f).name for f in files[:2]] == ['robot.yaml', 'plant.yaml']
    assert yaml.safe_load(Path(files[2]).read_text()) == {
        '/**': {'ros__parameters': {'sim_mode': 'realtime'}}}
    args = [a for a in plant[plant.index('--ros-args') + 1:] if a != '<ros_specific_argument>'
            and a != '-r']
    assert launched_parameters('plant', args)['sim_mode'] == 'realtime'
    controller = commands['controller']
    args = [a for a in controller[controller.index('--ros-args') + 1:]
            if a not in ('<ros_specific_argument>', '-r')]
    got = launched_parameters('controller', args)
    assert (got['mode'], got['use_sim_time']) == ('modified', False)
    recorder = commands['recorder']                    # record_file '' stays a string
    (params,) = [recorder[i + 1] for i, a in enumerate(recorder) if a == '--params-file']
    assert yaml.safe_load(Path(params).read_text()) == {
        '/**': {'ros__parameters': {'use_sim_time': False, 'file': ''}}}
