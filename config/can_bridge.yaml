# CAN bridge to six CiA 402 servo drives in cyclic synchronous torque mode (0x6060 = 10).
# ROS 2 parameter format; fj_control.can.settings.bridge_settings reads it (the joints with
# fj_control.can.bridge_core.joints_from_parameters). Per drive: rated_torque = peak / 3
# (the axis data sheet, docs/robot_model.md), torque_limit = peak motor torque, 20-bit motor encoders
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
# The node refuses a bus whose cycle does not fit the period: RPDO1s + SYNC, drive_latency,
# TPDO1s + TPDO2s with worst-case stuffing (codec.cycle_wire_time: 990 us for three drives
# at 20 us latency; 3 drives per bus fit at 1 kHz, 6 at 500 Hz), interface 'virtual'
# excepted. Other ways out: a 2 ms period, or dropping TPDO2 (the controller uses only
# positions).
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
    rx_timeout: 0.0                # longest wait for a cycle's TPDOs [s]; 0 = derived: the
                                   # worst-case wire time of the busiest bus (990 us here)
    drive_latency: 0.00002         # SYNC -> a drive's first TPDO [s] (check the drive's manual)
    bring_up_timeout: 2.0          # SDO + NMT start + walk to SWITCHED_ON + enable [s]
    # Drive-side protection, written into every drive at bring-up and read back:
    heartbeat_node_id: 127         # the bridge's heartbeat: COB-ID 0x77F
    producer_heartbeat_period: 0.005   # [s]
    drive_consumer_time: 0.02      # 0x1016:01 = 127 << 16 | 20 ms: the drive's consumer time
    drive_rpdo_timeout: 0.01       # 0x1400:05 = 10 ms: RPDO1 deadline (0 = not written)
    abort_connection_option: 3     # 0x6007 = 3: quick stop when either watchdog fires
    # Drive settings read and checked at bring-up (a mismatch refuses it):
    quick_stop_option: 2           # 0x605A must be this (1..4: ends in SWITCH_ON_DISABLED)
    check_drive_settings: true     # 0x6076, 0x6072, 0x605A, 0x1017, PDO records
    configure_pdos: false          # true: write the PDO records first (CiA 301 procedure)
    error_frame_limit: 10          # error frames per window before a trip (passive/bus off: at once)
    error_frame_window: 1.0        # [s]
    diagnostics_period: 1.0        # per-drive status on /diagnostics [s]
    joints: [axis1, axis2, axis3, axis4, axis5, axis6]
    axis1: {node_id: 1, counts_per_rev: 1048576, rated_torque: 25.0, direction: 1, torque_limit: 75.0}
    axis2: {node_id: 2, counts_per_rev: 1048576, rated_torque: 40.0, direction: 1, torque_limit: 120.0}
    axis3: {node_id: 3, counts_per_rev: 1048576, rated_torque: 16.666667, direction: 1, torque_limit: 50.0}
    axis4: {node_id: 4, counts_per_rev: 1048576, rated_torque: 6.666667, direction: 1, torque_limit: 20.0, channel: can1}
    axis5: {node_id: 5, counts_per_rev: 1048576, rated_torque: 6.666667, direction: 1, torque_limit: 20.0, channel: can1}
    axis6: {node_id: 6, counts_per_rev: 1048576, rated_torque: 3.333333, direction: 1, torque_limit: 10.0, channel: can1}
