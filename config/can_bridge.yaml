# CAN bridge to six CiA 402 servo drives in cyclic synchronous torque mode (0x6060 = 10).
# ROS 2 parameter format; fj_control.can.bridge_core.joints_from_parameters reads the joints.
# Per drive: rated_torque = peak / 3 (shared/robot-axis-data.md), torque_limit = peak motor
# torque, 20-bit motor encoders (1048576 counts per revolution). Torques in N·m at the motor.
#
# Bus load: per 1 ms period one SYNC plus RPDO1 + TPDO1 + TPDO2 per drive is
# 47 + 6 x 253 = 1565 bits without stuffing (codec.cycle_bus_load): 157 % of a 1 Mbit/s bus.
# Six drives at 1 kHz do not fit on one classic CAN bus; split them over two buses
# (three drives: 81 %), drop TPDO2 (velocity from the observer), or use a 2 ms period.
can_bridge:
  ros__parameters:
    interface: socketcan
    channel: can0
    bitrate: 1000000
    period: 0.001                  # control period [s], one SYNC each
    heartbeat_timeout: 0.03        # heartbeat consumer time per drive [s] (drives produce every 10 ms)
    command_timeout_periods: 5     # torque command older than this: torque 0; twice as old: quick stop
    feedback_timeout_periods: 3    # cycles without a drive's TPDOs before a trip
    rx_timeout: 0.0005             # longest wait for a cycle's TPDOs [s]
    bring_up_timeout: 2.0          # NMT start + SDO + walk to OPERATION_ENABLED [s]
    joints: [axis1, axis2, axis3, axis4, axis5, axis6]
    axis1: {node_id: 1, counts_per_rev: 1048576, rated_torque: 25.0, direction: 1, torque_limit: 75.0}
    axis2: {node_id: 2, counts_per_rev: 1048576, rated_torque: 40.0, direction: 1, torque_limit: 120.0}
    axis3: {node_id: 3, counts_per_rev: 1048576, rated_torque: 16.666667, direction: 1, torque_limit: 50.0}
    axis4: {node_id: 4, counts_per_rev: 1048576, rated_torque: 6.666667, direction: 1, torque_limit: 20.0}
    axis5: {node_id: 5, counts_per_rev: 1048576, rated_torque: 6.666667, direction: 1, torque_limit: 20.0}
    axis6: {node_id: 6, counts_per_rev: 1048576, rated_torque: 3.333333, direction: 1, torque_limit: 10.0}
