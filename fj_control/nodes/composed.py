"""The composed process: the controller and the node that owns the control clock (the CAN
bridge, or the plant simulator) in ONE process and one executor, with no DDS hop in the
1 kHz path.

Two-process layout (``launch/can.launch.py`` as before)::

    bridge cycle -> MOTOR_ENCODERS --DDS--> controller tick -> TORQUE_COMMAND --DDS--> bridge

Composed (``composed:=true``; executables ``can_composed``, ``sim_composed``)::

    bridge cycle -> encoder_sink -> controller.on_encoder_sample -> torque_sink
                 -> bridge.apply_torque            (one call chain, same thread)

:class:`DirectLoop` is the whole coupling: it sets the source's ``encoder_sink`` and the
controller's ``torque_sink`` (both nodes still publish MOTOR_ENCODERS and TORQUE_COMMAND
for observers and recording) and removes the two subscriptions of the loop path, so
nothing is applied twice. The nodes are unchanged otherwise: the controller's watchdog
timer, its zero torque on exit (``safe_stop``: now also handed to the bridge directly),
the bridge's CAN-side fail-safe (its heartbeat producer, the drives' RPDO deadline and
heartbeat consumer written at bring-up, the command watchdog, the quick stop in
``destroy_node``) all run as in two processes.

In lockstep the source answers a torque with the next sample at once; handing it to the
controller from inside the torque call would recurse without end and starve the executor
(trajectories, gains, timers). So a sample that arrives while a tick is running is queued
and :func:`spin_composed` hands it to the executor as a task (:class:`TickTasks`): it
runs in the executor's next turn, after whatever (messages, timers) was ready before it,
one tick per turn, in the same order as two processes, so the same torques (tested). A
task, not a ``spin_once(timeout_sec=0)`` per tick and the tick after it: with nothing
else ready, the EventsExecutor's zero-timeout ``spin_once`` costs ~60 us here (it waits
out its timeout machinery), a task and the ``spin_once`` that runs it ~10 us.
"""
from __future__ import annotations

import sys
import threading

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg

from fj_msgs_py import topics


def _drop_subscription(node: Node, topic: str) -> None:
    """Destroy ``node``'s subscription(s) to ``topic`` (the DDS path the coupling replaces)."""
    name = node.resolve_topic_name(topic)
    found = [s for s in node.subscriptions if s.topic_name == name]
    if not found:
        raise ValueError(f'{node.get_name()} has no subscription to {name}')
    for sub in found:
        node.destroy_subscription(sub)


def _permutation(into: list[str], source: list[str], what: str) -> np.ndarray | None:
    """Indices ``i`` with ``into[k] == source[i[k]]`` (None for the identity)."""
    if sorted(into) != sorted(source) or len(set(into)) != len(into):
        raise ValueError(f'{what}: joints differ: controller {into}, source {source}')
    index = np.array([source.index(name) for name in into], dtype=np.intp)
    return None if np.array_equal(index, np.arange(len(into))) else index


class DirectLoop:
    """Couples ``controller`` (a ControllerNode) and ``source`` (a CanBridgeNode or
    PlantNode, anything with ``encoder_sink``, ``apply_torque`` and ``_encoder_msg``) in
    one process: the source's fresh sample calls the controller's tick, whose torque goes
    straight back to the source. Joint orders may differ (mapped by name)."""

    def __init__(self, controller, source) -> None:
        self.controller, self.source = controller, source
        ctrl = list(controller.robot.names)
        src = list(source._encoder_msg.name)
        self._to_controller = _permutation(ctrl, src, 'encoders')
        self._to_source = _permutation(src, ctrl, 'torques')
        n = len(ctrl)
        self._position, self._torque = np.empty(n), np.empty(n)    # no allocation per tick
        self._queued_stamp: int | None = None
        self._queued = np.empty(n)
        self._busy = False
        self.ticks = 0          # samples handed to the controller
        _drop_subscription(controller, topics.MOTOR_ENCODERS)
        _drop_subscription(source, topics.TORQUE_COMMAND)
        # lockstep: the source publishes /clock = the sample's stamp just before the sample.
        # Over DDS the controller's clock would lag the direct samples by a growing number
        # of ticks (then its future-stamp check drops them), so its time source is fed the
        # same stamp directly and its /clock subscription removed (rclpy's TimeSource).
        self._time_source = None
        lockstep = getattr(source, 'lockstep', getattr(source, 'sim_mode', '') == 'lockstep')
        time_source = getattr(controller, '_time_source', None)
        if lockstep and time_source is not None and time_source.ros_time_is_active:
            if time_source._clock_sub is not None:
                controller.destroy_subscription(time_source._clock_sub)
                time_source._clock_sub = None
            self._time_source, self._clock_msg = time_source, ClockMsg()
        source.encoder_sink = self._on_sample
        controller.torque_sink = self._on_torque

    # --- the path -----------------------------------------------------------------------

    def _on_sample(self, stamp_ns: int, position: np.ndarray) -> None:
        if self._to_controller is None:
            self._position[:] = position
        else:
            np.take(position, self._to_controller, out=self._position)
        if self._busy:           # lockstep: the answer to a torque; run it next turn
            self._queued_stamp = int(stamp_ns)
            self._queued[:] = self._position
            return
        self._tick(int(stamp_ns), self._position)

    def _tick(self, stamp_ns: int, position: np.ndarray) -> None:
        self._busy = True
        try:
            if self._time_source is not None:
                c = self._clock_msg.clock
                c.sec, c.nanosec = divmod(stamp_ns, 1_000_000_000)
                self._time_source.clock_callback(self._clock_msg)
            self.ticks += 1
            self.controller.on_encoder_sample(stamp_ns, position)
        finally:
            self._busy = False

    def _on_torque(self, stamp_ns: int, torque: np.ndarray) -> None:
        if self._to_source is None:
            self._torque[:] = torque
        else:
            np.take(torque, self._to_source, out=self._torque)
        self.source.apply_torque(stamp_ns, self._torque)

    @property
    def pending(self) -> bool:
        """A sample is queued (lockstep): :meth:`run_pending` runs it."""
        return self._queued_stamp is not None

    def run_pending(self) -> bool:
        """Run the queued sample's tick, if any (may queue the next one)."""
        if self._queued_stamp is None or self._busy:
            return False
        stamp, self._queued_stamp = self._queued_stamp, None
        self._tick(stamp, self._queued.copy())
        return True

    def start(self) -> None:
        """What ``autostart`` would do once the controller is matched (it is, by
        construction): the bridge's bring-up, the lockstep plant's first tick."""
        if getattr(self.source, 'autostart', True):
            self.source.start()


class TickTasks:
    """Runs ``loop``'s queued lockstep tick as a task of ``executor``: :meth:`post` before
    each ``spin_once``. At most one task is posted at a time; after :meth:`close` a task
    still in the executor's queue does nothing (a test may spin the executor on)."""

    def __init__(self, loop: DirectLoop, executor) -> None:
        self.loop, self.executor = loop, executor
        self._posted = self._closed = False
        self._error: BaseException | None = None

    def post(self) -> None:
        """Post the queued tick, if one is queued and none is posted."""
        if self.loop.pending and not self._posted:
            self._posted = True
            self.executor.create_task(self._run)

    def _run(self) -> None:
        self._posted = False
        if self._closed:
            return
        try:
            self.loop.run_pending()
        except BaseException as exc:  # noqa: BLE001 - raised by check(), in the spinning code
            self._error = exc

    def check(self) -> None:
        """Raise what the last tick raised (a task's exception stays in the task)."""
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def close(self) -> None:
        self._closed = True


def spin_composed(stop: threading.Event, loop: DirectLoop, nodes, executor,
                  until=None, start: bool = True) -> None:
    """Spin ``nodes`` until ``stop``, shutdown or ``until()``; the queued lockstep tick
    runs as the executor's task (:class:`TickTasks`), one per turn. ``start``: the
    loop's :meth:`DirectLoop.start` first. The executor is shut down only when ``until``
    is None (a test keeps it to spin on)."""
    for node in nodes:
        if node not in executor.get_nodes():
            executor.add_node(node)
    tasks = TickTasks(loop, executor)
    try:
        if start:
            loop.start()
        while not stop.is_set() and executor.context.ok() and not (until and until()):
            tasks.post()
            executor.spin_once(timeout_sec=0.1)
            tasks.check()
    finally:
        tasks.close()
        if until is None:
            executor.shutdown(timeout_sec=1.0)


def run_composed(build, name: str, args=None, events: bool = True) -> None:
    """The ``main()`` idiom of ``nodes.run_node`` for the composed process.

    ``build(context) -> (controller, source)``. The ``realtime.*`` parameters are the
    controller's (``nodes/realtime_params.py``), applied after both nodes are built. On
    every exit: the controller's ``safe_stop`` (zero torque, published and handed to the
    source), then the source's ``destroy_node`` (the bridge: quick stop with torque 0 on
    every bus), then the controller's. A failed start is one line and status 2.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from fj_control.nodes import _fail_startup, stop_on_signals
    from fj_control.nodes.realtime_params import start_realtime
    argv = list(sys.argv if args is None else args)
    debug = '--debug' in argv
    argv = [a for a in argv if a != '--debug']
    stop = stop_on_signals()
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - e.g. an unreadable parameter file
        _fail_startup(name, exc, argv, debug)
    context = rclpy.get_default_context()
    controller = source = None
    try:
        controller, source = build(context)
        loop = DirectLoop(controller, source)
        start_realtime(controller)
    except Exception as exc:  # noqa: BLE001 - a bad parameter: one line, rc 2
        for node in (source, controller):
            if node is not None:
                node.destroy_node()
        rclpy.try_shutdown()
        _fail_startup(name, exc, argv, debug)
    except BaseException:
        rclpy.try_shutdown()
        raise
    try:
        if events:
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor(context=context)
        else:
            executor = SingleThreadedExecutor(context=context)
        spin_composed(stop, loop, (source, controller), executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        try:
            controller.safe_stop()
        except Exception as exc:  # noqa: BLE001 - never hide the original exit
            print(f'{name}: safe_stop failed: {exc}', file=sys.stderr)
        source.destroy_node()
        controller.destroy_node()
        rclpy.try_shutdown()


def _controller(context, source, source_sim_time: bool):
    """The controller on the source's time base: /clock when the source is in lockstep
    (or on sim time), else the system clock, whatever a ``/**`` dict said."""
    from fj_control.nodes.controller_node import ControllerNode
    return ControllerNode(context=context, parameter_overrides=[
        Parameter('use_sim_time', value=bool(source_sim_time))])


def build_can(context):
    """Controller + CAN bridge (the bridge opens the configured buses)."""
    from fj_control.nodes.can_bridge_node import CanBridgeNode
    bridge = CanBridgeNode(context=context)
    try:
        sim_time = bridge.lockstep or bool(bridge.get_parameter('use_sim_time').value)
        return _controller(context, bridge, sim_time), bridge
    except BaseException:
        bridge.destroy_node()
        raise


def build_sim(context):
    """Controller + plant simulator (the plant on the system clock, as in sim.launch.py)."""
    from fj_control.nodes.plant_node import PlantNode
    plant = PlantNode(context=context, parameter_overrides=[
        Parameter('use_sim_time', value=False)])
    try:
        return _controller(context, plant, plant.sim_mode == 'lockstep'), plant
    except BaseException:
        plant.destroy_node()
        raise


def main_can(args=None) -> None:
    """``can_composed``: controller + CAN bridge in one process."""
    run_composed(build_can, 'can_composed', args)


def main_sim(args=None) -> None:
    """``sim_composed``: controller + plant simulator in one process."""
    run_composed(build_sim, 'sim_composed', args)
