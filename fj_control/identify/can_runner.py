"""The identification run over CAN: CAN bridge node + simulated CiA 402 drives, lockstep.

The pieces of ``fj_control.bringup.can`` (the bridge's parameters, a virtual bus with
:class:`fj_plant_sim.cia402_drive.SimulatedDriveBus` stepping a ``JointPlant`` of the true
joints on each SYNC) with :class:`runner.IdentifierNode` in the controller's place. The
drives apply a torque one SYNC after the position it answers (CST), so the fit should
find a transport delay of one period; the torque travels quantised to 1 per mille of the
rated torque.
"""
from __future__ import annotations

import os

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from fj_control.core.params import RobotConfig  # noqa: E402

from .experiment import Run, Settings  # noqa: E402
from .runner import (LOCKSTEP_WATCHDOG_S, IdentifierNode, add_recorder,  # noqa: E402
                     drain_recorder, recorder_ready, spin_run, spin_until)


def run_can(true_robot: RobotConfig, config: RobotConfig, settings: Settings,
            timeout: float = 900.0, record=None) -> Run:
    """The run through the CAN bridge over simulated drives of ``true_robot``; ``record``
    as in ``runner.run_sim``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from fj_control.bringup.can import SimulatedBus, bridge_joints, bridge_overrides
    from fj_control.can.settings import ManualClock
    from fj_control.nodes.can_bridge_node import CanBridgeNode
    joints, channels = bridge_joints(config, defaults={})
    period = config.controller.period
    clock = ManualClock()
    buses = {}
    for channel in dict.fromkeys(channels):
        index = [i for i, c in enumerate(channels) if c == channel]
        buses[channel] = SimulatedBus([joints[i] for i in index],
                                      [true_robot.joints[i] for i in index], period, clock)
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes = []
    try:
        bridge = CanBridgeNode(buses={c: b.bus for c, b in buses.items()}, clock=clock,
                               sleep=clock.sleep,
                               parameter_overrides=bridge_overrides(joints, channels, period,
                                                                    'lockstep', False),
                               context=context, start_parameter_services=False)
        nodes.append(bridge)
        ident = IdentifierNode(config, settings, context=context,
                               watchdog_s=LOCKSTEP_WATCHDOG_S, start_parameter_services=False)
        nodes.append(ident)
        recorder = add_recorder(record, context, sim_time=True)
        if recorder is not None:
            nodes.append(recorder)
        for node in nodes:
            executor.add_node(node)
        spin_until(executor, lambda: bridge._encoder_pub.get_subscription_count() > 0
                   and recorder_ready(recorder), 30.0,
                   'the identifier (and the recorder) to subscribe')
        if not bridge.start():
            raise RuntimeError(f'CAN bring-up failed: {bridge.fault}')
        spin_run(executor, ident.run, timeout, 'the identification run over CAN')
        drain_recorder(executor, recorder, ident)
        if not bridge.operational:
            raise RuntimeError(f'CAN bridge faulted: {bridge.fault}')
        return ident.run
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        for bus in buses.values():
            bus.close()
        rclpy.try_shutdown(context=context)
