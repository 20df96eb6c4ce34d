"""``fj-sim``: the simulated system in ONE process (no ``ros2 launch``), and the sec. 4.1 run.

``fj-sim run [--realtime]`` brings up the gain server, controller and plant (the nodes of
``launch/sim.launch.py``, same config files) in one single-threaded executor until
Ctrl-C. ``fj-sim joint-step --out DIR`` runs the sec. 4.1 step experiment through the ROS
nodes in lockstep and prints the same tables as ``fj-experiment joint-step``
(:func:`ros_joint_step`). ``fj-sim path --out DIR`` runs the sec. 4.2 path through the
nodes with the plant's coupled model and the controller's gravity feedforward, beside the
offline run of the same cases (:func:`ros_path`).

DDS stays on this machine: ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is set to ``LOCALHOST``
when unset, before rclpy is imported.
"""
from __future__ import annotations

import os

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Callable, Sequence  # noqa: E402

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rclpy.experimental import EventsExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from fj_control.experiments import grid as ex  # noqa: E402
from fj_control.core.params import RobotConfig, load_robot  # noqa: E402
from fj_control.nodes import (default_robot_file, robot_overrides,  # noqa: E402
                              spin_until_stopped, stop_on_signals)
from fj_control.nodes.controller_node import ControllerNode  # noqa: E402
from fj_control.nodes.gain_server_node import GainServerNode  # noqa: E402
from fj_control.nodes.plant_node import PlantNode  # noqa: E402
from fj_msgs_py import qos, topics  # noqa: E402
from fj_msgs_py.convert import (NameIndex, joint_state_to_arrays,  # noqa: E402
                                points_to_trajectory_msg, stamp_to_ns)

NS_PER_S = 1_000_000_000
#: Method of the experiment -> (controller mode, use the exact LMI gain as override).
METHOD_MODES = {
    'conventional': ('conventional', False),
    'modified': ('modified', False),
    'robust': ('robust', True),
    'robust_scheduled': ('robust', False),
    'robust_ff': ('robust_ff', False),
}
#: The experiment's methods the controller node runs (the peers of fj_control.core.peers
#: are offline only).
ROS_METHODS = tuple(METHOD_MODES)
#: robust_ff_coupled: mode robust_ff with the controller's ``coupled_feedforward`` option
#: (the six-axis inverse model; on the path only: it needs the robot model's six joints).
COUPLED_METHOD = 'robust_ff_coupled'
PATH_ROS_METHODS = ROS_METHODS + (COUPLED_METHOD,)
START_TICKS = 100            # the trajectory starts at tick 100 (t = 0.1 s at 1 kHz)
LOCKSTEP_WATCHDOG_S = 30.0   # steady-time watchdog in lockstep runs: outlasts process stalls (a cold
                             # numba compile held a fresh clone 3 s; identify uses 60 s)


def config_file(name: str) -> Path | None:
    """``config/<name>`` of the installed package (or the source tree)."""
    robot = default_robot_file()
    if robot is None:
        return None
    path = robot.parent / name
    return path if path.is_file() else None


# ------------------------------------------------------------------- spinning ---

def spin_until(executor, done: Callable[[], bool], timeout: float, what: str,
               ticks=None) -> None:
    """Spin ``executor`` until ``done()``; RuntimeError after ``timeout`` s of wall time.
    ``ticks``: a ``nodes.composed.TickTasks``, whose queued lockstep tick is posted before
    each turn (as ``spin_composed``)."""
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            raise RuntimeError(f'timed out after {timeout:g} s waiting for {what}')
        if ticks is not None:
            ticks.post()
        executor.spin_once(timeout_sec=0.05)
        if ticks is not None:
            ticks.check()


class Recorder(Node):
    """Publishes a trajectory; records LINK_STATE_TRUE and TORQUE_COMMAND by stamp."""

    def __init__(self, names: Sequence[str], **kwargs):
        super().__init__('recorder', **kwargs)
        self.names = NameIndex(names)
        self.link: dict[int, np.ndarray] = {}
        self.torque: dict[int, np.ndarray] = {}
        deep = QoSProfile(depth=100_000, reliability=qos.STATE.reliability,
                          durability=qos.STATE.durability)
        self.create_subscription(JointState, topics.LINK_STATE_TRUE, self._on_link, deep)
        self.create_subscription(JointState, topics.TORQUE_COMMAND, self._on_torque, deep)
        self.trajectory_pub = self.create_publisher(JointTrajectory, topics.JOINT_TRAJECTORY,
                                                    qos.TRAJECTORY)

    def _on_link(self, msg: JointState) -> None:
        self.link[stamp_to_ns(msg.header.stamp)] = joint_state_to_arrays(msg, self.names)[0]

    def _on_torque(self, msg: JointState) -> None:
        self.torque[stamp_to_ns(msg.header.stamp)] = joint_state_to_arrays(msg, self.names)[2]


# -------------------------------------------------------------- the system ---

def make_nodes(context, robot: RobotConfig, sim_mode: str = 'lockstep', mode: str | None = None,
               controller_params: Sequence[Parameter] = (),
               plant_params: Sequence[Parameter] = (),
               gain_params: Sequence[Parameter] = (), param_files: Sequence[Path] = (),
               services: bool = True):
    """(gain server, controller, plant) in ``context`` for ``robot``.

    Overrides win over ``param_files`` (``--params-file``); ``mode`` None keeps the
    controller's configured mode.
    """
    cli = ['--ros-args'] + [a for f in param_files for a in ('--params-file', str(f))]
    common = dict(context=context, cli_args=cli if param_files else None,
                  start_parameter_services=services)
    base = robot_overrides(robot)
    sim = [Parameter('use_sim_time', value=sim_mode == 'lockstep')]
    gain = GainServerNode(parameter_overrides=base + list(gain_params), **common)
    modes = [] if mode is None else [Parameter('mode', value=mode)]
    controller = ControllerNode(parameter_overrides=base + sim + modes + list(controller_params),
                                **common)
    plant = PlantNode(parameter_overrides=base + [Parameter('sim_mode', value=sim_mode)]
                      + list(plant_params), **common)
    return gain, controller, plant


# ------------------------------------------------------- sec. 4.1 through ROS ---

def virtual_robot(robot: RobotConfig, count: int) -> RobotConfig:
    """``count`` copies of axis 1 named ``c00, c01, ...`` (one per case)."""
    joint = robot.joints[0]
    joints = tuple(dataclasses.replace(joint, name=f'c{i:02d}') for i in range(count))
    return RobotConfig(joints=joints, controller=robot.controller)


def default_corners(ratios=ex.RATIOS, errors=ex.ERRORS) -> list[tuple[float, float, float]]:
    """(inertia ratio, inertia error, stiffness error) per virtual joint, in ``ex.grid`` order."""
    return [(r, ie, ke) for r in ratios for ie in errors for ke in errors]


def reference_message(names: Sequence[str], ref, start_ns: int) -> JointTrajectory:
    """The move as dense points every period (p, v, a) up to the first sample at rest."""
    n_move = max(1, math.ceil(ref.duration / ref.period - 1e-9))
    k = np.arange(n_move + 1)
    ones = np.ones((1, len(names)))
    return points_to_trajectory_msg(
        names, ref.t[k], ref.position[k, None] * ones, ref.velocity[k, None] * ones,
        ref.acceleration[k, None] * ones, start_time_ns=start_ns)


def lockstep_params(robot: RobotConfig, ratios, exact_gains, cache_file: Path | None
                    ) -> tuple[list[Parameter], list[Parameter]]:
    """Controller and gain-server parameters of a lockstep experiment run: the design
    ``ratios`` per joint, and ``exact_gains`` (per joint) as the controller's override, or
    None for the gain server's schedule."""
    controller_params = [Parameter('watchdog_periods', value=round(
        LOCKSTEP_WATCHDOG_S / robot.controller.period)),
        Parameter('redesign_threshold', value=0.0)]   # design at exactly ``ratios``
    if exact_gains is not None:
        controller_params.append(Parameter('robust_gain_override', value=[
            float(k) for k in exact_gains]))
    gain_params = [Parameter('inertia_ratio', value=[float(r) for r in ratios])]
    if cache_file is not None:
        gain_params.append(Parameter('cache_file', value=str(cache_file)))
    return controller_params, gain_params


def load_reference(executor, servo, recorder, trajectory: JointTrajectory, ratios) -> None:
    """Wait for the gains at ``ratios``, send ``trajectory``, wait until the servo took it."""
    want = np.asarray(ratios, dtype=float)
    spin_until(executor, lambda: servo.gains is not None
               and np.array_equal(servo.design_ratio, want), 30.0, 'the gains')
    spin_until(executor, lambda: recorder.trajectory_pub.get_subscription_count() > 0,
               30.0, 'the controller to subscribe to the trajectory')
    recorder.trajectory_pub.publish(trajectory)
    spin_until(executor, lambda: servo.reference.pending, 30.0, 'the trajectory')


def run_lockstep(robot: RobotConfig, mode: str, trajectory: JointTrajectory, steps: int,
                 start_ns: int, ratios, controller_params: Sequence[Parameter] = (),
                 plant_params: Sequence[Parameter] = (), gain_params: Sequence[Parameter] = (),
                 timeout: float = 300.0, what: str = 'the run',
                 direct: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Gain server, controller and plant (lockstep) in one process; send ``trajectory``
    once the gains for ``ratios`` are in, start the plant, record ``steps`` ticks from
    ``start_ns``. Returns (link (steps, N), torque (steps, N)) in the offline convention:
    row i is tick i: its torque and the link angles at its own time (the encoder instant).

    ``direct``: plant and controller coupled by ``nodes.composed.DirectLoop`` (as
    ``sim_composed``: no DDS hop in the loop, the same torques; the recorder still reads
    the published topics); False: over DDS, as two nodes."""
    names = robot.names
    period_ns = round(robot.controller.period * NS_PER_S)
    context = rclpy.Context()
    rclpy.init(context=context)
    nodes = []
    executor = EventsExecutor(context=context)   # 2.5x the lockstep rate of SingleThreaded (bench)
    ticks = None
    try:
        gain, controller, plant = make_nodes(
            context, robot, 'lockstep', mode, controller_params,
            [Parameter('autostart', value=False)] + list(plant_params), gain_params,
            services=False)
        recorder = Recorder(names, context=context, start_parameter_services=False)
        nodes = [gain, controller, plant, recorder]
        for node in nodes:
            executor.add_node(node)
        servo = controller.servo
        load_reference(executor, servo, recorder, trajectory, ratios)
        if direct:
            from fj_control.nodes.composed import DirectLoop, TickTasks
            ticks = TickTasks(DirectLoop(controller, plant), executor)
        else:
            spin_until(executor, lambda: plant.encoders_subscribed, 30.0,
                       'the controller to subscribe to the encoders')
        plant.start()
        last_link = start_ns + steps * period_ns
        last_torque = start_ns + (steps - 1) * period_ns
        spin_until(executor, lambda: last_link in recorder.link
                   and last_torque in recorder.torque, timeout, f'{what} to finish', ticks)
        if servo.faulted:
            raise RuntimeError(f'{what}: controller faulted: {servo.watchdog.reason}')
        link = np.array([recorder.link[start_ns + i * period_ns] for i in range(steps)])
        torque = np.array([recorder.torque[start_ns + i * period_ns] for i in range(steps)])
        return link, torque
    finally:
        if ticks is not None:
            ticks.close()
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def run_method(method: str, robot: RobotConfig, corners, ref, gains: ex.GainBook,
               cache_file: Path | None = None, timeout: float = 300.0) -> tuple:
    """One method of sec. 4.1 through the ROS nodes in lockstep, one virtual joint per
    corner; returns (link, torque), (steps, N)."""
    mode, exact = METHOD_MODES[method]
    vrobot = virtual_robot(robot, len(corners))
    ratios = [c[0] for c in corners]
    start_ns = START_TICKS * round(robot.controller.period * NS_PER_S)
    controller_params, gain_params = lockstep_params(
        robot, ratios, [gains.gain('exact', r) for r in ratios] if exact else None, cache_file)
    plant_params = [Parameter('inertia_ratio', value=[float(c[0]) for c in corners]),
                    Parameter('inertia_error', value=[float(c[1]) for c in corners]),
                    Parameter('stiffness_error', value=[float(c[2]) for c in corners])]
    return run_lockstep(vrobot, mode, reference_message(vrobot.names, ref, start_ns), len(ref.t),
                        start_ns, ratios, controller_params, plant_params, gain_params,
                        timeout, method)


def ros_joint_step(out: Path | None, robot: RobotConfig | None = None, methods=ROS_METHODS,
                   jerk: float = ex.DEFAULT_JERK, corners=None, damping: bool = True,
                   cache_file: Path | None = None) -> list[dict]:
    """Sec. 4.1 through the ROS nodes (lockstep): one row per case, as ``ex.joint_step``.

    Per method, one controller and one plant node of N virtual joints (copies of axis
    1, one per corner: assumed inertia ratio, true inertia and stiffness error); the
    jerk-limited reference of the offline run goes out as one dense JointTrajectory with
    an explicit start stamp; the true link angles come from LINK_STATE_TRUE, the torques
    from TORQUE_COMMAND. Writes ``out/joint_step_ros.csv`` when ``out`` is given.
    """
    robot = robot or load_robot()
    joint, controller = robot.joints[0], robot.controller
    ref = ex.axis_reference(joint, controller.period, jerk)
    gains = ex.GainBook(joint, controller)
    corners = default_corners() if corners is None else [tuple(c) for c in corners]
    if out is not None and cache_file is None:
        cache_file = Path(out) / 'gain_schedule_ros.json'
    rows = []
    for method in methods:
        link, torque = run_method(method, robot, corners, ref, gains, cache_file)
        rows += ex.corner_rows(method, corners, ref, link, torque, joint, controller, gains,
                               damping)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        ex.write_csv(Path(out) / 'joint_step_ros.csv', rows)
    return rows


# ------------------------------------------------------- sec. 4.2 through ROS ---

PATH_CSV_COLUMNS = ('method', 'max_path_error_mm', 'rms_path_error_mm', 'duration_s',
                    'offline_max_path_error_mm', 'offline_rms_path_error_mm',
                    'max_difference_pct', 'rms_difference_pct')


def path_message(names: Sequence[str], ref, start_ns: int) -> JointTrajectory:
    """The path's joint reference as dense points every period (p, v, a), up to the first
    sample at rest."""
    n_move = max(1, math.ceil(ref.duration / ref.period - 1e-9))
    k = np.arange(min(n_move + 1, len(ref.t)))
    return points_to_trajectory_msg(names, ref.t[k], ref.q[k], ref.qd[k], ref.qdd[k],
                                    start_time_ns=start_ns)


def ros_path(out: Path | None, robot: RobotConfig | None = None, methods=PATH_ROS_METHODS,
             offline: bool = True, cache_file: Path | None = None, path=None) -> list[dict]:
    """Sec. 4.2 through the ROS nodes (lockstep), beside the offline run of the same cases.

    Per method: the gain server at the start-pose design ratios ``M_ii(q_0)/link_inertia``
    (static, as ``experiments.path.simulate_path`` with ``pose_gain=False``), the controller
    with the gravity feedforward on every axis (``gravity_axes``: the offline
    ``gravity='drive'``), the plant node's coupled model starting in static equilibrium at
    the path's first pose; the path's joint reference goes out as one dense
    JointTrajectory, and the tool path error comes from the true link angles of
    LINK_STATE_TRUE, as offline. With ``offline`` each row also carries the offline errors
    and the relative differences [%]. Writes ``out/path_ros.csv`` when ``out`` is given.

    ``robust_ff_coupled``: the controller in mode robust_ff with ``coupled_feedforward``
    (``core.coupled_servo``), sent the dense points of its own C^4 reference of the path
    (``experiments.path.coupled.smooth_path_trajectory``, as ``fj-experiment path``); the
    node takes jerk and snap from the points' quintic segments, and so does its offline run
    here (``simulate_coupled(..., derivatives='trajectory')``); the row also carries
    ``offline_exact_max_path_error_mm`` / ``_rms_`` (the offline run with the reference's own
    jerk and snap, ``path.csv``'s row). ``path``: the path (default the sec. 4.2 rectangle).
    """
    from fj_control.experiments import path as pe
    from fj_control.core.gravity import GRAVITY_AXES
    from fj_control.core.robot_model import RobotModel
    robot = robot or load_robot()
    joints = robot.joints
    model = RobotModel()
    path = path or pe.RoundedRectangle()
    ref = pe.path_trajectory(model, joints, path, robot.controller.period)
    smooth = None
    ratios = pe.design_ratios(model, joints, ref.q[0])
    books = [ex.GainBook(j, robot.controller) for j in joints]
    distance = pe.PathDistance(path)
    start_ns = START_TICKS * round(robot.controller.period * NS_PER_S)
    if out is not None and cache_file is None:
        cache_file = Path(out) / 'gain_schedule_path_ros.json'
    rows = []
    for method in methods:
        coupled = method == COUPLED_METHOD
        mode, exact = ('robust_ff', False) if coupled else METHOD_MODES[method]
        exact_gains = [b.gain('exact', float(r)) for b, r in zip(books, ratios)] if exact else None
        controller_params, gain_params = lockstep_params(robot, ratios, exact_gains, cache_file)
        controller_params.append(Parameter('gravity_axes', value=list(GRAVITY_AXES)))
        method_ref = ref
        if coupled:       # its own C^4 reference of the same path, as fj-experiment path
            smooth = smooth or pe.smooth_path_trajectory(model, joints, path,
                                                         robot.controller.period)
            method_ref = smooth
            controller_params.append(Parameter('coupled_feedforward', value=True))
        plant_params = [Parameter('plant_model', value='coupled'),
                        Parameter('initial_position',
                                  value=[float(v) for v in method_ref.q[0]])]
        link, _ = run_lockstep(robot, mode, path_message(robot.names, method_ref, start_ns),
                               len(method_ref.t), start_ns, [float(r) for r in ratios],
                               controller_params, plant_params, gain_params, what=method)
        error = distance(pe.tool_points(model, link))
        row = {'method': method, 'max_path_error_mm': 1e3 * float(error.max()),
               'rms_path_error_mm': 1e3 * float(np.sqrt(np.mean(error ** 2))),
               'duration_s': method_ref.duration}
        if offline and coupled:
            link_off, _ = pe.simulate_coupled(smooth, model, joints, robot, ratios,
                                              derivatives='trajectory')
            error_off = distance(pe.tool_points(model, link_off))
            exact_link, _ = pe.simulate_coupled(smooth, model, joints, robot, ratios)
            exact_error = distance(pe.tool_points(model, exact_link))
            row['offline_exact_max_path_error_mm'] = 1e3 * float(exact_error.max())
            row['offline_exact_rms_path_error_mm'] = 1e3 * float(
                np.sqrt(np.mean(exact_error ** 2)))
        elif offline:
            link_off, _ = pe.simulate_path(method, ref, model, joints, robot, ratios, books,
                                           pose_gain=False)
            error_off = distance(pe.tool_points(model, link_off))
        if offline:
            row['offline_max_path_error_mm'] = 1e3 * float(error_off.max())
            row['offline_rms_path_error_mm'] = 1e3 * float(np.sqrt(np.mean(error_off ** 2)))
            for key in ('max', 'rms'):
                ros, off = row[f'{key}_path_error_mm'], row[f'offline_{key}_path_error_mm']
                row[f'{key}_difference_pct'] = 100.0 * (ros - off) / off
        rows.append(row)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        ex.write_csv(Path(out) / 'path_ros.csv', rows,
                     PATH_CSV_COLUMNS if offline else PATH_CSV_COLUMNS[:4])
    return rows


def path_table(rows: list[dict]) -> str:
    """Markdown table of :func:`ros_path` rows."""
    head = ['method', 'ROS max [mm]', 'ROS RMS [mm]', 'offline max [mm]', 'offline RMS [mm]',
            'max diff [%]', 'RMS diff [%]']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r in rows:
        cells = [r['method'], f"{r['max_path_error_mm']:.3f}", f"{r['rms_path_error_mm']:.3f}"]
        cells += ([f"{r['offline_max_path_error_mm']:.3f}", f"{r['offline_rms_path_error_mm']:.3f}",
                   f"{r['max_difference_pct']:+.2f}", f"{r['rms_difference_pct']:+.2f}"]
                  if 'offline_max_path_error_mm' in r else ['-'] * 4)
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


# ------------------------------------------------------------------------ CLI ---

def run(sim_mode: str, mode: str | None = None, record: str | None = None) -> int:
    """Bring the system up from the package config files and spin until Ctrl-C.

    The nodes' main idiom, with the three nodes in one executor (see
    ``fj_control.nodes.stop_on_signals`` for why Ctrl-C is handled by an event). The loop
    stays on DDS here, also in lockstep (unlike ``run_lockstep``): coupled directly
    (``nodes.composed.DirectLoop``) it could outrun a recorder in the same executor, whose
    messages (the encoders' queue keeps one) would then be overwritten or lost at Ctrl-C.
    """
    if record:
        from fj_control.recording import check_target
        check_target(record)
    stop = stop_on_signals()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    files = [f for f in (config_file('robot.yaml'), config_file('controller.yaml'),
                         config_file('plant.yaml')) if f is not None]
    robot = load_robot(files[0]) if files else load_robot()
    nodes = []
    try:
        nodes = list(make_nodes(None, robot, sim_mode, mode, param_files=files))
        if record:                       # fj_control.recording: /fj/*, /diagnostics, /clock
            from fj_control.recording import RecorderNode
            nodes.append(RecorderNode(file=record, parameter_overrides=[
                Parameter('use_sim_time', value=sim_mode == 'lockstep')]))
        nodes[1].get_logger().info(f'fj-sim up: {sim_mode}, mode '
                                   f'{nodes[1].servo.settings.mode}; Ctrl-C to stop')
        spin_until_stopped(stop, *nodes)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='fj-sim', description=__doc__.split('\n')[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n'
               '  fj-sim                                   # gain server, controller, plant; Ctrl-C stops\n'
               '  fj-sim run --realtime --record run.mcap\n'
               '  fj-sim joint-step --out results --methods conventional robust\n'
               '  fj-sim path --out results/path --no-offline\n\n'
               'exit status: 0 done, 1 failed, 2 bad usage')
    sub = parser.add_subparsers(dest='command')
    up = sub.add_parser('run', help='bring up gain server, controller and plant (default)')
    up.add_argument('--realtime', action='store_true', help='real-time plant (default lockstep)')
    up.add_argument('--mode', default=None, help='controller mode (default: controller.yaml)')
    up.add_argument('--record', metavar='FILE.mcap', default=None,
                    help='record /fj/*, /diagnostics and /clock to this MCAP file')
    step = sub.add_parser('joint-step', help='sec. 4.1 step experiment through the ROS nodes')
    step.add_argument('--out', type=Path, default=Path('results'), help='output folder')
    step.add_argument('--config', type=Path, default=None, help='robot YAML')
    step.add_argument('--jerk', type=float, default=ex.DEFAULT_JERK,
                      help='reference jerk limit [rad/s^3]')
    step.add_argument('--methods', nargs='+', default=list(ROS_METHODS),
                      choices=list(ROS_METHODS))
    path = sub.add_parser('path', help='sec. 4.2 path through the ROS nodes (coupled plant)')
    path.add_argument('--out', type=Path, default=Path('results'), help='output folder')
    path.add_argument('--config', type=Path, default=None, help='robot YAML')
    path.add_argument('--methods', nargs='+', default=list(PATH_ROS_METHODS),
                      choices=list(PATH_ROS_METHODS))
    path.add_argument('--no-offline', action='store_true',
                      help='skip the offline run of the same cases (no comparison)')
    args = parser.parse_args(argv)
    if args.command in (None, 'run'):
        return run('realtime' if getattr(args, 'realtime', False) else 'lockstep',
                   getattr(args, 'mode', None), getattr(args, 'record', None))
    robot = load_robot(args.config)
    start = time.perf_counter()
    if args.command == 'path':
        rows = ros_path(args.out, robot, methods=tuple(args.methods),
                        offline=not args.no_offline)
        print('# sec. 4.2 path through ROS (lockstep, coupled plant, gravity feedforward on '
              'every axis) against the offline run of the same cases (pose_gain off)\n')
        print(path_table(rows))
        for r in rows:
            if 'offline_exact_max_path_error_mm' in r:
                print(f"\n{r['method']}: offline with the reference's own jerk and snap "
                      f"(path.csv) max {r['offline_exact_max_path_error_mm']:.3f} mm, RMS "
                      f"{r['offline_exact_rms_path_error_mm']:.3f} mm; through ROS and in the "
                      f"offline run above both are taken from the trajectory's quintic segments")
        print(f'\n{len(rows)} methods in {time.perf_counter() - start:.1f} s; table in '
              f'{args.out / "path_ros.csv"}')
        return 0
    rows = ros_joint_step(args.out, robot, methods=tuple(args.methods), jerk=args.jerk)
    elapsed = time.perf_counter() - start
    print(f'# sec. 4.1 joint step through ROS (lockstep): axis 1, {ex.MOVE_DEG:g} deg, '
          f'jerk-limited at {args.jerk:g} rad/s^3\n')
    print(ex.summary_table(rows, robot.joints[0], tuple(args.methods)))
    print()
    print(ex.markdown_table(rows, tuple(args.methods)))
    print(f'\n{len(rows)} cases in {elapsed:.1f} s; table in {args.out / "joint_step_ros.csv"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
