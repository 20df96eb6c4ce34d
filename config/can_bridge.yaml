# CAN bridge to six CiA 402 servo drives in cyclic synchronous torque mode (0x6060 = 10).
# ROS 2 parameter format; fj_control.can.settings.bridge_settings reads it (the joints with
# fj_control.can.bridge_core.joints_from_parameters). Per drive: rated_torque = peak / 3
# (shared/robot-axis-data.md), torque_limit = peak motor torque, 20-bit motor encoders
# (1048576 counts per revolution). Torques in N·m at the motor.
#
# Two buses. Per 1 ms period the bridge sends one SYNC per bus plus, per drive, RPDO1 (4
# bytes) and receives TPDO1 (6) and TPDO2 (4): 47 + 253 bits per drive without stuffing
# (codec.cycle_bus_load). Six drives on one 1 Mbit/s bus would need 1565 bits per ms,
# 156.5 %: they do not fit. Three drives per bus take 806 bits, 80.6 % (97.0 % with
# worst-case bit stuffing; heartbeats add 1.7 %), so axes 1-3 are on can0, 4-6 on can1
# (a joint's 'channel'; the others use the node's). ONE node drives both buses: it sends
# both SYNCs at the same instant and publishes one encoder message with all six joints,
# which is what the controller takes; a fault on either bus quick-stops all six drives.
# The node refuses a bus whose nominal load exceeds 100 % (interface 'virtual' excepted).
# Other ways out: a 2 ms period, or dropping TPDO2 (the controller uses only positions).
can_bridge:
  ros__parameters:
    interface: socketcan
    channel: can0                  # bus of every joint that names none
    bitrate: 1000000               # set on the interface: ip link set can0 type can bitrate 1000000
    period: 0.001                  # control period [s], one SYNC per bus each
    sync_mode: timer               # timer (real drives) | lockstep (simulated drives, fj-can)
    autostart: true                # bring-up once the controller is matched (else ~/reset)
    heartbeat_timeout: 0.03        # heartbeat consumer time per drive [s] (drives produce every 10 ms)
    command_timeout_periods: 5     # torque command older than this: torque 0; twice as old: quick stop
    feedback_timeout_periods: 3    # cycles without a drive's TPDOs before a trip
    rx_timeout: 0.0005             # longest wait for a cycle's TPDOs [s]
    bring_up_timeout: 2.0          # NMT start + SDO + walk to OPERATION_ENABLED [s]
    diagnostics_period: 1.0        # per-drive status on /diagnostics [s]
    joints: [axis1, axis2, axis3, axis4, axis5, axis6]
    axis1: {node_id: 1, counts_per_rev: 1048576, rated_torque: 25.0, direction: 1, torque_limit: 75.0}
    axis2: {node_id: 2, counts_per_rev: 1048576, rated_torque: 40.0, direction: 1, torque_limit: 120.0}
    axis3: {node_id: 3, counts_per_rev: 1048576, rated_torque: 16.666667, direction: 1, torque_limit: 50.0}
    axis4: {node_id: 4, counts_per_rev: 1048576, rated_torque: 6.666667, direction: 1, torque_limit: 20.0, channel: can1}
    axis5: {node_id: 5, counts_per_rev: 1048576, rated_torque: 6.666667, direction: 1, torque_limit: 20.0, channel: can1}
    axis6: {node_id: 6, counts_per_rev: 1048576, rated_torque: 3.333333, direction: 1, torque_limit: 10.0, channel: can1}
