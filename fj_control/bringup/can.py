"""``fj-can``: the CAN path in ONE process: gain server, controller, CAN bridge, simulated drives.

The bridge node talks CANopen to simulated CiA 402 drives (``fj_plant_sim.cia402_drive``)
over python-can's in-process ``virtual`` bus; the drives step a ``JointPlant`` on each
SYNC. One :class:`SimulatedBus` per CAN channel of ``config/can_bridge.yaml`` (axes 1-3
on can0, 4-6 on can1), each with the plant of its joints.

``fj-can run [--realtime]`` brings the system up until Ctrl-C (lockstep by default: the
bridge cycles on each torque command and publishes /clock; ``--realtime``: the bridge's
1 kHz timer). ``fj-can joint-step --out DIR`` runs the sec. 4.1 step through it in
lockstep and prints the metrics beside the offline run's (:func:`can_joint_step`).

What differs from the plant-node path (``fj-sim joint-step``): the target torque is
quantised to 1 per mille of the rated torque (0.025 N m for axis 1), positions travel as
encoder counts (exact: the plant's encoder has 2^20 counts per revolution like the
drive), and a drive applies a torque at the SYNC after the one whose position it
answers (CST: one period of transport delay, as on real drives).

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
import uuid  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Callable, Sequence  # noqa: E402

import can  # noqa: E402
import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402

from fj_control.experiments import grid as ex  # noqa: E402
from fj_control.bringup.sim import (METHOD_MODES, ROS_METHODS, START_TICKS,  # noqa: E402
                                    Recorder, config_file, load_reference, lockstep_params,
                                    reference_message, spin_until, virtual_robot)
from fj_control.can import codec  # noqa: E402
from fj_control.can.bridge_core import JointConfig  # noqa: E402
from fj_control.can.settings import ManualClock  # noqa: E402
from fj_control.core.metrics import step_metrics  # noqa: E402
from fj_control.core.params import JointParams, RobotConfig, load_robot  # noqa: E402
from fj_control.nodes import robot_overrides, spin_until_stopped, stop_on_signals  # noqa: E402
from fj_control.nodes.can_bridge_node import CanBridgeNode, config_defaults  # noqa: E402
from fj_control.nodes.controller_node import ControllerNode  # noqa: E402
from fj_control.nodes.gain_server_node import GainServerNode  # noqa: E402
from fj_control.nodes.plant_node import true_joints  # noqa: E402
from fj_plant_sim.cia402_drive import SimulatedDriveBus  # noqa: E402
from fj_plant_sim.joint_plant import JointPlant  # noqa: E402
from fj_plant_sim.loopback_bus import LoopbackChannel  # noqa: E402

NS_PER_S = 1_000_000_000
SIM_CHANNEL = 'sim0'          # the one channel of the joint-step's virtual joints
_JOINT_KEYS = ('node_id', 'counts_per_rev', 'rated_torque', 'direction', 'torque_limit')


# -------------------------------------------------------------- the drive side ---

class RecordingPlant:
    """A JointPlant that keeps the link angle and the applied torque after every step."""

    def __init__(self, plant: JointPlant) -> None:
        self.plant = plant
        self.link: list[np.ndarray] = []       # after step m (= SYNC m + 1, 1-based)
        self.applied: list[np.ndarray] = []    # held over step m

    @property
    def measured_motor_angle(self) -> np.ndarray:
        return self.plant.measured_motor_angle

    @property
    def motor_velocity(self) -> np.ndarray:
        return self.plant.motor_velocity

    def step(self, torque: np.ndarray) -> None:
        self.plant.step(torque)
        self.link.append(self.plant.link_angle.copy())
        self.applied.append(self.plant.applied_torque.copy())


class SimulatedBus:
    """One CAN channel in this process: the drives, their plant, the bridge's end.

    ``bus`` is the bridge's end (drives polled on each receive: one thread runs both);
    with ``tap`` a third bus records every frame on the channel (:meth:`frames`). The
    channel is a :class:`fj_plant_sim.loopback_bus.LoopbackChannel` (frames passed by
    reference; python-can's ``virtual`` deep-copies each one, ~40 % of the 1 kHz cycle).
    """

    def __init__(self, joints: Sequence[JointConfig], plant_joints: Sequence[JointParams],
                 period: float, clock: Callable[[], float], tap: bool = False) -> None:
        channel = LoopbackChannel(f'fj-can-{uuid.uuid4().hex}')
        self._bridge_end = channel.open()
        self._drive_end = channel.open()
        self._tap = channel.open() if tap else None
        self.plant = RecordingPlant(JointPlant(plant_joints, period))
        self.drives = SimulatedDriveBus(self._drive_end, joints, self.plant, clock=clock)
        self.bus = self.drives.lockstep(self._bridge_end)

    def frames(self) -> list[can.Message]:
        """Every frame seen on the channel since the last call (needs ``tap``)."""
        out = []
        while (msg := self._tap.recv(0.0)) is not None:
            out.append(msg)
        return out

    def close(self) -> None:
        for bus in (self.bus, self._bridge_end, self._drive_end, self._tap):
            if bus is not None:
                bus.shutdown()


def rpdo_permille_by_sync(frames: Sequence[can.Message], node_ids: Sequence[int]) -> np.ndarray:
    """Target torque [per mille] of each node's RPDO1 sent before SYNC m (row m - 1).

    Rows are SYNCs in bus order (the first SYNC on the bus is row 0); a node without an
    RPDO1 before that SYNC repeats its previous value.
    """
    column = {codec.RPDO1_BASE + node: i for i, node in enumerate(node_ids)}
    current = np.zeros(len(node_ids), dtype=np.int64)
    rows = []
    for msg in frames:
        if msg.arbitration_id == codec.SYNC_COB_ID:
            rows.append(current.copy())
        elif msg.arbitration_id in column:
            current[column[msg.arbitration_id]] = codec.unpack_rpdo1(bytes(msg.data))[1]
    return np.array(rows).reshape(-1, len(node_ids))


# ---------------------------------------------------------------- the system ---

def bridge_joints(robot: RobotConfig, defaults: dict | None = None,
                  channel: str = SIM_CHANNEL) -> tuple[list[JointConfig], list[str]]:
    """(JointConfig, channel) per robot joint: ``config/can_bridge.yaml`` where it names the
    joint, else node id = position + 1, 2^encoder_bits counts, rated = limit / 3, on
    ``channel``. The plant's encoder and the drive's counts must agree."""
    defaults = config_defaults('can_bridge') if defaults is None else defaults
    joints, channels = [], []
    for i, j in enumerate(robot.joints):
        if all(f'{j.name}.{k}' in defaults for k in _JOINT_KEYS):
            values = {k: defaults[f'{j.name}.{k}'] for k in _JOINT_KEYS}
            channels.append(defaults.get(f'{j.name}.channel') or defaults.get('channel', channel))
        else:
            values = dict(node_id=i + 1, counts_per_rev=2 ** j.encoder_bits,
                          rated_torque=j.torque_limit / 3, direction=1,
                          torque_limit=j.torque_limit)
            channels.append(channel)
        joints.append(JointConfig(
            name=j.name, node_id=int(values['node_id']),
            counts_per_rev=int(values['counts_per_rev']),
            rated_torque=float(values['rated_torque']), direction=int(values['direction']),
            torque_limit=float(values['torque_limit'])))
    return joints, channels


def bridge_overrides(joints: Sequence[JointConfig], channels: Sequence[str], period: float,
                     sync_mode: str, autostart: bool) -> list[Parameter]:
    """Bridge parameters for simulated drives on the virtual bus."""
    params = [Parameter('interface', value='virtual'), Parameter('channel', value=channels[0]),
              Parameter('period', value=float(period)),
              Parameter('sync_mode', value=sync_mode), Parameter('autostart', value=autostart),
              Parameter('joints', value=[j.name for j in joints])]
    for j, channel in zip(joints, channels):
        params += [Parameter(f'{j.name}.node_id', value=int(j.node_id)),
                   Parameter(f'{j.name}.counts_per_rev', value=int(j.counts_per_rev)),
                   Parameter(f'{j.name}.rated_torque', value=float(j.rated_torque)),
                   Parameter(f'{j.name}.direction', value=int(j.direction)),
                   Parameter(f'{j.name}.torque_limit', value=float(j.torque_limit)),
                   Parameter(f'{j.name}.channel', value=channel)]
    return params


@dataclass
class CanSystem:
    """The nodes and the simulated buses of one run (see :func:`make_can_nodes`)."""

    gain: GainServerNode
    controller: ControllerNode
    bridge: CanBridgeNode
    buses: dict[str, SimulatedBus]
    joints: list[JointConfig]

    @property
    def nodes(self) -> list:
        return [self.gain, self.controller, self.bridge]

    def close(self) -> None:
        for node in self.nodes:
            node.destroy_node()
        for bus in self.buses.values():
            bus.close()


def make_can_nodes(context, robot: RobotConfig, sync_mode: str = 'lockstep',
                   mode: str | None = None, plant_joints: Sequence[JointParams] | None = None,
                   controller_params: Sequence[Parameter] = (),
                   gain_params: Sequence[Parameter] = (), param_files: Sequence[Path] = (),
                   defaults: dict | None = None, autostart: bool = True, tap: bool = False,
                   services: bool = True, transport_delay: int = 1) -> CanSystem:
    """Gain server, controller and CAN bridge for ``robot`` over simulated drives.

    ``plant_joints`` are the true joints (default: the nominal ones). In lockstep the
    bridge and drives share a :class:`ManualClock` and the controller uses /clock; in
    ``timer`` mode both run on the monotonic clock. ``transport_delay`` is the
    controller's ``transport_delay_periods``: 1 (default) tells it that a torque acts one
    SYNC after it was computed, as it does here (CST); 0 runs it unaware.
    """
    joints, channels = bridge_joints(robot, defaults)
    plant_joints = list(plant_joints or robot.joints)
    lockstep = sync_mode == 'lockstep'
    manual = ManualClock()
    clock, sleep = (manual, manual.sleep) if lockstep else (time.monotonic, time.sleep)
    period = robot.controller.period
    buses = {}
    for channel in dict.fromkeys(channels):
        index = [i for i, c in enumerate(channels) if c == channel]
        buses[channel] = SimulatedBus([joints[i] for i in index],
                                      [plant_joints[i] for i in index], period, clock, tap)
    cli = ['--ros-args'] + [a for f in param_files for a in ('--params-file', str(f))]
    common = dict(context=context, cli_args=cli if param_files else None,
                  start_parameter_services=services)
    base = robot_overrides(robot)
    modes = [] if mode is None else [Parameter('mode', value=mode)]
    try:
        gain = GainServerNode(parameter_overrides=base + list(gain_params), **common)
        controller = ControllerNode(parameter_overrides=base + modes + [
            Parameter('use_sim_time', value=lockstep),
            Parameter('transport_delay_periods', value=int(transport_delay))]
            + list(controller_params), **common)
        # on the wall clock of a desktop (not a real-time PC) the drives' watchdogs get
        # 100 / 200 ms instead of 10 / 20 ms, so that scheduling delays do not stop them
        relaxed = [] if lockstep else [Parameter('drive_rpdo_timeout', value=0.1),
                                       Parameter('drive_consumer_time', value=0.2),
                                       Parameter('producer_heartbeat_period', value=0.02)]
        bridge = CanBridgeNode(
            buses={c: b.bus for c, b in buses.items()}, clock=clock, sleep=sleep,
            parameter_overrides=bridge_overrides(joints, channels, period, sync_mode,
                                                 autostart) + relaxed,
            context=context, start_parameter_services=services)
    except BaseException:
        for bus in buses.values():
            bus.close()
        raise
    return CanSystem(gain, controller, bridge, buses, joints)


# -------------------------------------------------------- sec. 4.1 over CAN ---

@dataclass
class CanRun:
    """One method's run over CAN; arrays (steps, N), sample i = reference sample i."""

    link: np.ndarray          # true link angle after step i (the offline convention)
    torque: np.ndarray        # TORQUE_COMMAND of tick i (the controller's output)
    bus_torque: np.ndarray    # decoded from the RPDO1 frames that carried it [N m]
    applied: np.ndarray       # what the drives applied for it (quantised, one period later)
    counters: dict


def run_method(method: str, robot: RobotConfig, corners, ref, gains: ex.GainBook,
               cache_file: Path | None = None, timeout: float = 300.0,
               tap: bool = False, transport_delay: int = 1) -> CanRun:
    """One method through controller -> CAN -> simulated drives -> controller, lockstep
    (``transport_delay``: the controller's ``transport_delay_periods``)."""
    mode, exact = METHOD_MODES[method]
    n = len(corners)
    vrobot = virtual_robot(robot, n)
    names = vrobot.names
    ratios = [c[0] for c in corners]
    period_ns = round(robot.controller.period * NS_PER_S)
    start_ns = START_TICKS * period_ns
    steps = len(ref.t)
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    system, nodes = None, []
    try:
        controller_params, gain_params = lockstep_params(
            robot, ratios, [gains.gain('exact', r) for r in ratios] if exact else None,
            cache_file)
        plant = true_joints(vrobot.joints, ratios, [c[1] for c in corners],
                            [c[2] for c in corners])
        system = make_can_nodes(context, vrobot, 'lockstep', mode, plant, controller_params,
                                gain_params, defaults={}, autostart=False, tap=tap,
                                services=False, transport_delay=transport_delay)
        recorder = Recorder(names, context=context, start_parameter_services=False)
        nodes = system.nodes + [recorder]
        for node in nodes:
            executor.add_node(node)
        servo, bridge = system.controller.servo, system.bridge
        (sim,) = system.buses.values()
        load_reference(executor, servo, recorder, reference_message(names, ref, start_ns),
                       ratios)
        spin_until(executor, lambda: bridge._encoder_pub.get_subscription_count() > 0, 30.0,
                   'the controller to subscribe to the encoders')
        if not bridge.start():
            raise RuntimeError(f'{method}: CAN bring-up failed: {bridge.fault}')
        sync0 = sim.drives.sync_count            # SYNC m (1-based) of tick 0
        last = START_TICKS + steps               # its SYNC applies the last tick's torque
        last_torque = start_ns + (steps - 1) * period_ns
        spin_until(executor, lambda: bridge.tick >= last and last_torque in recorder.torque,
                   timeout, f'{method} to finish')
        if servo.faulted or not bridge.operational:
            raise RuntimeError(f'{method}: faulted: {servo.watchdog.reason} {bridge.fault}')
        first = sync0 + START_TICKS               # SYNC of reference sample 0
        # the link at each sample's own SYNC (after step first - 1): scored at its own time
        link = np.array(sim.plant.link[first - 2:first - 2 + steps])
        applied = np.array(sim.plant.applied[first:first + steps])
        torque = np.array([recorder.torque[start_ns + i * period_ns] for i in range(steps)])
        bus_torque = np.full((steps, n), np.nan)
        if tap:
            permille = rpdo_permille_by_sync(sim.frames(), [j.node_id for j in system.joints])
            bus_torque = codec.permille_to_torque(
                permille[first:first + steps], [j.rated_torque for j in system.joints],
                [j.direction for j in system.joints])
        return CanRun(link, torque, bus_torque, applied, dict(bridge.counters))
    finally:
        executor.shutdown()
        for node in nodes[3:]:
            node.destroy_node()
        if system is not None:
            system.close()
        rclpy.try_shutdown(context=context)


def can_joint_step(out: Path | None, robot: RobotConfig | None = None, methods=ROS_METHODS,
                   jerk: float = ex.DEFAULT_JERK, corners=((1.0, 0.0, 0.0),),
                   damping: bool = True, cache_file: Path | None = None, tap: bool = False,
                   runs: dict | None = None, transport_delay: int = 1) -> list[dict]:
    """Sec. 4.1 over CAN (lockstep): one row per case, as ``experiments.grid.joint_step``.

    Default: the nominal axis-1 case. Per method one controller and one bridge of N
    virtual joints (copies of axis 1, one per corner), each a simulated drive on one
    virtual bus. Writes ``out/joint_step_can.csv`` when ``out`` is given; ``runs``
    (a dict) receives each method's :class:`CanRun`. ``transport_delay`` 1 (default): the
    controller compensates the one-SYNC CST delay; 0: it runs unaware of it.
    """
    robot = robot or load_robot()
    joint, controller = robot.joints[0], robot.controller
    ref = ex.axis_reference(joint, controller.period, jerk)
    gains = ex.GainBook(joint, controller)
    corners = [tuple(c) for c in corners]
    if out is not None and cache_file is None:
        cache_file = Path(out) / 'gain_schedule_can.json'
    rows = []
    for method in methods:
        result = run_method(method, robot, corners, ref, gains, cache_file, tap=tap,
                            transport_delay=transport_delay)
        if runs is not None:
            runs[method] = result
        rows += ex.corner_rows(method, corners, ref, result.link, result.torque, joint,
                               controller, gains, damping)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        ex.write_csv(Path(out) / 'joint_step_can.csv', rows)
    return rows


def offline_rows(rows: Sequence[dict], robot: RobotConfig, jerk: float) -> list[dict]:
    """The offline experiment (``fj_control.experiments.grid``) for the cases of ``rows``."""
    joint, controller = robot.joints[0], robot.controller
    ref = ex.axis_reference(joint, controller.period, jerk)
    cases = [ex.Case(r['inertia_ratio'], r['inertia_error'], r['stiffness_error'], r['method'])
             for r in rows]
    link, torque = ex.simulate(cases, joint, controller, ex.GainBook(joint, controller), ref)
    return [dataclasses.asdict(step_metrics(ref.t, ref.position, link[:, i], torque[:, i],
                                            ref.duration)) for i in range(len(cases))]


def comparison_table(rows: Sequence[dict], offline: Sequence[dict]) -> str:
    """Delay and settling over CAN beside the offline run, with the relative difference."""
    head = ['method', 'J/J_nom', 'dJ', 'dK', 'delay ms CAN', 'offline', 'diff',
            'settle ms CAN', 'offline', 'diff', 'peak Nm CAN', 'offline']
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r, o in zip(rows, offline):
        def rel(key):
            finite = math.isfinite(r[key]) and math.isfinite(o[key]) and o[key]
            return f'{100 * (r[key] / o[key] - 1):+.1f} %' if finite else 'n/a'
        lines.append('| ' + ' | '.join([
            r['method'], f"{r['inertia_ratio']:g}", f"{r['inertia_error']:+.0%}",
            f"{r['stiffness_error']:+.0%}", f"{r['servo_delay_ms']:.2f}",
            f"{o['servo_delay_ms']:.2f}", rel('servo_delay_ms'), f"{r['settling_ms']:.0f}",
            f"{o['settling_ms']:.0f}", rel('settling_ms'), f"{r['peak_torque_nm']:.2f}",
            f"{o['peak_torque_nm']:.2f}"]) + ' |')
    return '\n'.join(lines)


# ------------------------------------------------------------------------ CLI ---

def run(sync_mode: str, mode: str | None = None, record: str | None = None) -> int:
    """Bring the CAN system up (simulated drives, config files) and spin until Ctrl-C."""
    if record:
        from fj_control.recording import check_target
        check_target(record)
    stop = stop_on_signals()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    files = [f for f in (config_file('robot.yaml'), config_file('controller.yaml'))
             if f is not None]
    robot = load_robot(files[0]) if files else load_robot()
    system, recorder = None, None
    try:
        # the simulated drives are decoupled joints without gravity: no gravity feedforward
        no_gravity = [Parameter('gravity_feedforward', value=False)]
        system = make_can_nodes(None, robot, sync_mode, mode, controller_params=no_gravity,
                                param_files=files)
        channels = ', '.join(f'{c} ({len(b.drives.drives)} drives)'
                             for c, b in system.buses.items())
        system.bridge.get_logger().info(
            f'fj-can up: {sync_mode}, mode {system.controller.servo.settings.mode}, simulated '
            f'drives on virtual {channels}; Ctrl-C to stop')
        if record:                       # fj_control.recording: /fj/*, /diagnostics, /clock
            from fj_control.recording import RecorderNode
            recorder = RecorderNode(file=record, parameter_overrides=[
                Parameter('use_sim_time', value=sync_mode == 'lockstep')])
        spin_until_stopped(stop, *system.nodes, *([recorder] if recorder else []))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if recorder is not None:
            recorder.destroy_node()
        if system is not None:
            system.close()
        rclpy.try_shutdown()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='fj-can', description=__doc__.split('\n')[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n'
               '  fj-can                                   # nodes + CAN bridge + simulated drives\n'
               '  fj-can joint-step --out results --methods conventional robust_ff\n'
               '  fj-can joint-step --grid --unaware\n\n'
               'exit status: 0 done, 1 failed, 2 bad usage')
    sub = parser.add_subparsers(dest='command')
    up = sub.add_parser('run', help='controller, gain server, CAN bridge, simulated drives')
    up.add_argument('--realtime', action='store_true',
                    help='bridge on its 1 kHz timer (default lockstep)')
    up.add_argument('--mode', default=None, help='controller mode (default: controller.yaml)')
    up.add_argument('--record', metavar='FILE.mcap', default=None,
                    help='record /fj/*, /diagnostics and /clock to this MCAP file')
    step = sub.add_parser('joint-step', help='sec. 4.1 step over CAN, beside the offline run')
    step.add_argument('--out', type=Path, default=Path('results'), help='output folder')
    step.add_argument('--config', type=Path, default=None, help='robot YAML')
    step.add_argument('--jerk', type=float, default=ex.DEFAULT_JERK,
                      help='reference jerk limit [rad/s^3]')
    step.add_argument('--methods', nargs='+', default=list(ROS_METHODS),
                      choices=list(ROS_METHODS))
    step.add_argument('--grid', action='store_true',
                      help='all 45 poses x corners (default: the nominal case)')
    step.add_argument('--unaware', action='store_true',
                      help='controller without transport-delay compensation '
                           '(transport_delay_periods 0)')
    args = parser.parse_args(argv)
    if args.command in (None, 'run'):
        return run('timer' if getattr(args, 'realtime', False) else 'lockstep',
                   getattr(args, 'mode', None), getattr(args, 'record', None))
    robot = load_robot(args.config)
    from fj_control.bringup.sim import default_corners
    corners = default_corners() if args.grid else [(1.0, 0.0, 0.0)]
    start = time.perf_counter()
    rows = can_joint_step(args.out, robot, methods=tuple(args.methods), jerk=args.jerk,
                          corners=corners, transport_delay=0 if args.unaware else 1)
    elapsed = time.perf_counter() - start
    print(f'# sec. 4.1 joint step over CAN (lockstep, simulated CiA 402 drives, controller '
          f'{"unaware of" if args.unaware else "compensating"} the one-SYNC CST delay): '
          f'axis 1, {ex.MOVE_DEG:g} deg, jerk-limited at {args.jerk:g} rad/s^3\n')
    print(comparison_table(rows, offline_rows(rows, robot, args.jerk)))
    if 'conventional' in args.methods:
        print()
        print(ex.markdown_table(rows, tuple(args.methods)))
    print(f'\n{len(rows)} cases in {elapsed:.1f} s; table in {args.out / "joint_step_can.csv"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
