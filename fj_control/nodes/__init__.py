"""ROS 2 nodes of fj_control (thin adapters over ``fj_control.core``) and their shared plumbing.

Every node reads the robot from ROS parameters laid out like ``config/robot.yaml``
(``joints: [names]``, ``<joint>.<field>``, ``controller.<field>``); the defaults are the
package's installed ``config/robot.yaml``, so ``ros2 run fj_control <node>`` works with
no parameter file. Robot parameters are read-only (structural): a different robot is a
restart. :func:`robot_overrides` turns a ``RobotConfig`` back into parameters (bring-up,
tests).
"""
from __future__ import annotations

import dataclasses
import signal
import threading
from pathlib import Path
from typing import Iterable

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from fj_control.core.params import (CONFIG_DIR, ControllerParams, JointParams, ParameterError,
                                    RobotConfig, load_robot, robot_from_parameters)

PACKAGE = 'fj_control'

_JOINT_DOC = {
    'gear_ratio': 'r, motor angle / link angle',
    'motor_inertia': 'J_m [kg m^2], motor side',
    'motor_damping': 'B_m [N m s/rad], motor side',
    'stiffness': 'K [N m/rad], link side',
    'spring_damping': 'D_s [N m s/rad] across the spring, link side',
    'link_damping': 'B_L [N m s/rad], link side',
    'link_inertia': 'J_L [kg m^2] at the nominal pose (the gain server ratio is relative to it)',
    'inertia_range': '[low, high] load-inertia ratios the pose can reach',
    'torque_limit': 'peak motor torque [N m]; the controller never commands more',
    'coulomb_friction': 'motor Coulomb friction [N m] (plant only)',
    'max_velocity': 'link velocity limit [rad/s]',
    'max_acceleration': 'link acceleration limit [rad/s^2]',
    'max_jerk': 'link jerk limit [rad/s^3] of accepted trajectories (feasibility check)',
    'position_limits': '[low, high] link position limits [rad]; trajectories outside are rejected',
    'encoder_bits': 'motor encoder resolution [bits per motor revolution]',
}
_CONTROLLER_DOC = {
    'period': 'control period T [s] (one encoder message per period)',
    'feedback_poles': 'state-feedback poles, flat [w/w_a, zeta, ...]',
    'observer_poles': 'observer poles, flat [w/w_res, zeta, ...]',
    'slope': 'lambda of s = de + lambda e [1/s] (paper method)',
    'robust_weight_h': 'H, weight on s in the L2-gain design',
    'robust_weight_d': 'D, weight on theta_fr in the L2-gain design',
    'ff_slope': 'lambda for robust_ff [1/s]',
    'ff_weight_d': 'D for the robust_ff schedule',
    'disturbance_pole': 'robust_ff torque-disturbance observer pole, x resonance',
    'ff_feedback_poles': 'robust_ff state-feedback poles, flat [w/w_a, zeta, ...]',
    'ff_observer_poles': 'robust_ff observer poles, flat [w/w_res, zeta, ...]',
    'gamma': 'L2-gain bound (0 = 1.5 x the minimum)',
    'uncertainty': '+- relative uncertainty of J_L and K in the LMI',
    'schedule_points': 'LMI grid points over the inertia range',
}


def default_robot_file() -> Path | None:
    """The package's ``config/robot.yaml``: installed share directory, else the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        path = Path(get_package_share_directory(PACKAGE)) / 'config' / 'robot.yaml'
        if path.is_file():
            return path
    except Exception:  # noqa: BLE001 - not installed / no AMENT_PREFIX_PATH
        pass
    path = CONFIG_DIR / 'robot.yaml'
    return path if path.is_file() else None


def _param_type(annotation: str) -> Parameter.Type:
    """ROS parameter type of a dataclass field from its annotation (a string here)."""
    if 'tuple' in annotation:
        return Parameter.Type.DOUBLE_ARRAY
    if annotation.startswith('int'):
        return Parameter.Type.INTEGER
    if annotation.startswith('str'):
        return Parameter.Type.STRING
    if annotation.startswith('bool'):
        return Parameter.Type.BOOL
    return Parameter.Type.DOUBLE


def _to_param_value(value):
    """A field value as a ROS parameter value; pole pairs flatten to [w, zeta, w, zeta...]."""
    if isinstance(value, tuple):
        if value and isinstance(value[0], tuple):
            return [float(x) for pair in value for x in pair]
        return [float(x) for x in value]
    if isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return int(value)
    return float(value)


def descriptor(description: str, read_only: bool = False, low: float | None = None,
               high: float | None = None, integer: bool = False,
               constraints: str = '') -> ParameterDescriptor:
    """A ParameterDescriptor with an optional inclusive range."""
    d = ParameterDescriptor(description=description, read_only=read_only,
                            additional_constraints=constraints)
    if low is not None and high is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                         to_value=float(high), step=0.0)]
    return d


#: Controller-design fields a controller node may change live, with their ranges.
LIVE_RANGES = {'controller.slope': (0.1, 1000.0), 'controller.ff_slope': (0.1, 1000.0)}


def declare_robot(node: Node, live: Iterable[str] = ()) -> RobotConfig:
    """Declare the robot parameters on ``node`` and build the ``RobotConfig``.

    ``live`` names ``controller.<field>`` parameters that stay writable (the node then
    handles their changes); all others are read-only. Raises ``ParameterError`` with the
    reason when the parameters do not describe a valid robot.
    """
    live = set(live)
    path = default_robot_file()
    default = load_robot(path) if path is not None else None
    names = node.declare_parameter(
        'joints', list(default.names) if default else Parameter.Type.STRING_ARRAY,
        descriptor('joint names in command order', read_only=True)).value
    if not names:
        raise ParameterError("parameter 'joints' is not set (no robot.yaml found either)")
    mapping: dict = {'joints': list(names)}
    defaults = {j.name: j for j in default.joints} if default else {}
    for name in names:
        values = {}
        base = defaults.get(name)
        for field in dataclasses.fields(JointParams):
            if field.name == 'name':
                continue
            if base is not None:
                value = getattr(base, field.name)
            elif field.default is not dataclasses.MISSING:
                value = field.default
            else:
                value = None
            initial = (_to_param_value(value) if value is not None
                       else _param_type(str(field.type)))
            got = node.declare_parameter(
                f'{name}.{field.name}', initial,
                descriptor(f'{name}: {_JOINT_DOC.get(field.name, field.name)}',
                           read_only=True)).value
            if got is not None:
                values[field.name] = got
        mapping[name] = values
    base_controller = default.controller if default else ControllerParams()
    controller = {}
    for field in dataclasses.fields(ControllerParams):
        key = f'controller.{field.name}'
        low, high = LIVE_RANGES.get(key, (None, None))
        got = node.declare_parameter(
            key, _to_param_value(getattr(base_controller, field.name)),
            descriptor(_CONTROLLER_DOC.get(field.name, field.name), read_only=key not in live,
                       low=low, high=high)).value
        controller[field.name] = got
    mapping['controller'] = controller
    return robot_from_parameters(mapping)


def declare_robot_model(node: Node):
    """Declare ``urdf_file`` ('' = the package's ``urdf/fj165.urdf``) and ``payload_mass``
    (< 0 = the URDF's) on ``node``; returns a function building that
    ``fj_control.core.robot_model.RobotModel`` (pinocchio is imported only when called)."""
    urdf = node.declare_parameter('urdf_file', '', descriptor(
        'URDF of the six-axis rigid-body model ("" = the package\'s urdf/fj165.urdf)',
        read_only=True)).value
    payload = node.declare_parameter('payload_mass', -1.0, descriptor(
        'payload mass of the model [kg] (< 0 = the URDF\'s)', read_only=True)).value

    def build():
        from fj_control.core.robot_model import RobotModel
        return RobotModel(urdf or None, None if payload < 0 else payload)
    return build


def robot_overrides(robot: RobotConfig) -> list[Parameter]:
    """Parameters that make :func:`declare_robot` return ``robot``."""
    params = [Parameter('joints', Parameter.Type.STRING_ARRAY, list(robot.names))]
    for joint in robot.joints:
        for field in dataclasses.fields(JointParams):
            if field.name != 'name':
                params.append(Parameter(f'{joint.name}.{field.name}',
                                        value=_to_param_value(getattr(joint, field.name))))
    for field in dataclasses.fields(ControllerParams):
        params.append(Parameter(f'controller.{field.name}',
                                value=_to_param_value(getattr(robot.controller, field.name))))
    return params


def steady_seconds(clock) -> float:
    """Seconds of a steady ``rclpy.clock.Clock`` (for watchdogs and resend timers)."""
    return clock.now().nanoseconds * 1e-9



def stop_on_signals() -> threading.Event:
    """An event set by SIGINT/SIGTERM; call before ``rclpy.init(..., SignalHandlerOptions.NO)``.

    Why not rclpy's own handler: it shuts the context down from its signal thread while
    the main thread may be inside a callback, and chains to Python's handler, which raises
    KeyboardInterrupt wherever the main thread is. In a busy (lockstep) executor both
    were seen here at Ctrl-C: ``RCLError: publisher's context is invalid``, ``RuntimeError:
    Unable to convert call argument`` from a pybind call, a KeyboardInterrupt inside
    ``destroy_node``. With this event the executor stops between callbacks and the main
    idiom's ``finally`` (destroy_node, try_shutdown) runs undisturbed.
    """
    stop = threading.Event()

    def handler(signum, frame) -> None:
        stop.set()
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return stop


def spin_until_stopped(stop: threading.Event, *nodes: Node, executor=None) -> None:
    """Spin ``nodes`` (one single-threaded executor) until ``stop`` is set or shutdown."""
    executor = executor or SingleThreadedExecutor(context=nodes[0].context)
    for node in nodes:
        executor.add_node(node)
    try:
        while not stop.is_set() and executor.context.ok():
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown(timeout_sec=1.0)


def parameter_files(args) -> list[str]:
    """The ``--params-file`` paths in a ROS argument list."""
    args = list(args or ())
    return [args[i + 1] for i, a in enumerate(args[:-1]) if a == '--params-file']


def startup_error(node_name: str, exc: BaseException, args) -> str:
    """One line for a failed start: the node, the parameter files, the reason (flattened)."""
    reason = ' '.join(str(exc).split()) or type(exc).__name__
    files = parameter_files(args)
    where = f' (parameter file {", ".join(files)})' if files else ''
    return f'{node_name}: start-up failed{where}: {type(exc).__name__}: {reason}'


def _fail_startup(node_name: str, exc: BaseException, args, debug: bool) -> None:
    import sys
    import traceback
    if debug:
        traceback.print_exception(exc)
    print(startup_error(node_name, exc, args), file=sys.stderr, flush=True)
    raise SystemExit(2)


def node_help(node_class, program: str) -> str:
    """``--help`` of a node's console command: what it is, how to start it, exit status."""
    import os
    name = getattr(node_class, 'NODE_NAME', node_class.__name__)
    summary = (node_class.__doc__ or '').strip().split('\n')[0]
    program = os.path.basename(program) or name
    return (f'usage: {program} [--debug] [--ros-args --params-file FILE -p NAME:=VALUE ...]\n\n'
            f'{summary}\n\n'
            f'examples:\n'
            f'  ros2 run fj_control {program} --ros-args --params-file config/robot.yaml\n'
            f'  ros2 launch fj_control sim.launch.py      # every node of the simulated robot\n\n'
            f'--debug prints the traceback of a failed start. Parameters: `ros2 param describe '
            f'/{name} NAME` while it runs (docs/commands.md).\n'
            f'exit status: 0 stopped (Ctrl-C, SIGTERM), 1 failed while running, '
            f'2 bad start (parameters, robot file)\n')


def run_node(node_class, args=None, events: bool = False, on_ready=None) -> None:
    """The Jazzy ``main()`` idiom for one node, with the signal handling of this module.

    ``rclpy.init``; build the node; spin until SIGINT/SIGTERM or shutdown; ``finally``
    the node's ``safe_stop()`` if it has one (the controller: zero torque), then
    ``destroy_node`` and ``try_shutdown``. ``events`` spins an EventsExecutor (the 1 kHz
    nodes: about half the CPU of the SingleThreadedExecutor and far fewer late periods,
    bench/RESULTS.md; spun by ``spin_once`` with a timeout, which idles at ~2 % where its
    blocking ``spin()`` keeps a core busy).

    A failed start (bad parameter file, value or robot: rclpy.init or the node's
    constructor raising) prints one line naming the node, the parameter file(s) and the
    reason, and exits with status 2; ``--debug`` (removed before rclpy sees the arguments)
    prints the traceback too; ``-h``/``--help`` (before ``--ros-args``) prints
    :func:`node_help` and exits 0 without starting anything. An uncaught exception while
    spinning still runs ``safe_stop`` before it propagates. ``on_ready(node)`` runs after
    the node is built, before spinning (the real-time options, ``nodes/realtime_params.py``);
    if it raises, the start fails as a bad parameter does.
    """
    import sys

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions
    argv = list(sys.argv if args is None else args)
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    if '-h' in own or '--help' in own:
        print(node_help(node_class, argv[0] if argv else ''), end='')
        raise SystemExit(0)
    debug = '--debug' in argv
    argv = [a for a in argv if a != '--debug']
    name = getattr(node_class, 'NODE_NAME', node_class.__name__)
    stop = stop_on_signals()
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - e.g. an unreadable parameter file
        _fail_startup(name, exc, argv, debug)
    node = None
    try:
        node = node_class()
        if on_ready is not None:
            on_ready(node)
    except Exception as exc:  # noqa: BLE001 - a bad parameter: one line, rc 2
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        _fail_startup(name, exc, argv, debug)
    except BaseException:
        rclpy.try_shutdown()
        raise
    try:
        executor = None
        if events:
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor(context=node.context)
        spin_until_stopped(stop, node, executor=executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        safe_stop = getattr(node, 'safe_stop', None)
        if safe_stop is not None:
            try:
                safe_stop()
            except Exception as exc:  # noqa: BLE001 - never hide the original exit
                print(f'{name}: safe_stop failed: {exc}', file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
