"""The real-time options of ``nodes/realtime.py`` as ROS parameters of a 1 kHz node.

Declared (read-only, prefix ``realtime.``) on the controller, the CAN bridge, the plant
and the composed process's controller; applied once, after the nodes are built and before
the executor spins (:func:`start_realtime`). The defaults change nothing. An option the
system refuses is logged as a warning with its cause and leaves the process as it was;
``realtime.gc_collect_period`` > 0 adds a steady timer that runs a generation-0 pass
(:func:`fj_control.nodes.realtime.collect_young`): the executor is single-threaded, so it
runs between ticks, never inside one (with ``realtime.gc_threshold0`` 0 that is the only
collection).
"""
from __future__ import annotations

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from fj_control.nodes import descriptor
from fj_control.nodes.realtime import RealtimeOptions, apply_realtime, collect_young

PREFIX = 'realtime.'


def declare_realtime(node: Node) -> tuple[RealtimeOptions, float]:
    """Declare the ``realtime.*`` parameters on ``node``: ``(options, gc_collect_period)``.

    Raises ValueError (the node's start-up fails with the reason) on a bad value."""
    def get(name, default, text, **kw):
        return node.declare_parameter(PREFIX + name, default,
                                      descriptor(text, read_only=True, **kw)).value
    priority = get('fifo_priority', 0, 'SCHED_FIFO priority of the process (0 = off; needs '
                   'CAP_SYS_NICE or an rtprio limit, else logged as refused)', low=0, high=99,
                   integer=True)
    lock = get('lock_memory', False, 'mlockall(MCL_CURRENT | MCL_FUTURE) (needs CAP_IPC_LOCK '
               'or a memlock limit)')
    cpus = get('cpus', Parameter.Type.INTEGER_ARRAY, 'CPU affinity of the process (unset or '
               '[] = off)') or ()
    freeze = get('gc_freeze', False, 'gc.collect() + gc.freeze() after start-up: later '
                 'passes scan only what the loop allocates')
    threshold = get('gc_threshold0', -1, 'generation-0 GC threshold (-1 = leave at 700; 0 = '
                    'no automatic collection: set gc_collect_period)', low=-1,
                    high=10_000_000, integer=True)
    period = get('gc_collect_period', 0.0, 'a generation-0 GC pass every this many seconds '
                 '(steady timer, between ticks; 0 = off)', low=0.0, high=60.0)
    switch = get('switch_interval', 0.0, 'sys.setswitchinterval [s]: longest GIL hold of '
                 'another thread (0 = leave at 5 ms)', low=0.0, high=1.0)
    options = RealtimeOptions(gc_freeze=bool(freeze),
                              gc_threshold0=None if threshold < 0 else int(threshold),
                              fifo_priority=int(priority), lock_memory=bool(lock),
                              cpus=tuple(int(c) for c in cpus),
                              switch_interval=float(switch) if switch > 0 else None)
    return options, float(period)


def start_realtime(node: Node, options: RealtimeOptions | None = None,
                   collect_period: float | None = None) -> dict[str, str]:
    """Apply the options (declared on ``node`` unless given) and start the GC timer; returns
    :func:`apply_realtime`'s outcome, plus ``gc_collect_period``."""
    if options is None:
        options, collect_period = declare_realtime(node)
    outcome = apply_realtime(options, node.get_logger())
    if collect_period:
        node.create_timer(collect_period, collect_young,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        node.get_logger().info(f'real-time option gc_collect_period applied (a generation-0 '
                               f'pass every {collect_period:g} s between ticks)')
        outcome['gc_collect_period'] = 'applied'
    else:
        outcome['gc_collect_period'] = 'off'
    return outcome
