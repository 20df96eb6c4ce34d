# Controller and gain-server nodes (ROS 2 parameter format). The robot itself (joints,
# per-joint physics, controller design) comes from robot.yaml, loaded first; these are
# the nodes' own settings. Array parameters left out here default to [] (= none / 1.0).
controller:
  ros__parameters:
    # conventional | modified | robust | robust_ff (changeable only while holding)
    mode: robust
    # relative inertia-ratio change (from the gain server) that redesigns a joint's
    # observer and feedback; smaller changes only reschedule k
    redesign_threshold: 0.02
    # encoder silence before the zero-torque fault, in control periods of STEADY time;
    # lockstep runs slower than real time on a loaded machine, so keep it generous
    watchdog_periods: 500
    diagnostics_period: 1.0
    # hostile input (docs/safety.md): the largest trajectory accepted (rejected before it is
    # decoded; a MoveIt plan has a few thousand points), what to do with a dynamically
    # infeasible one (reject | scale: slow it down), and the shortest interval between two
    # applied gains messages (newer ones are coalesced)
    max_trajectory_points: 50000
    # trajectories, FollowJointTrajectory goals and gains are taken off DDS by a child
    # process (process) so that a huge message never holds the controller's interpreter
    # (docs/safety.md); thread = in this process
    trajectory_intake: process
    # mode robust_ff with the six-axis inverse model fed forward (robust_ff_coupled,
    # docs/coupled_feedforward.md); needs every joint in the model and gravity on all of them
    coupled_feedforward: false
    infeasible: reject
    gains_interval: 0.01
    # plausible encoders: a sample outside position_limits +- encoder_limit_margin [rad link]
    # or moving faster than encoder_velocity_margin x max_velocity trips the zero-torque
    # fault; a stamp more than future_stamp_tolerance [s] ahead of the clock is dropped
    encoder_limit_margin: 0.1
    encoder_velocity_margin: 1.5
    future_stamp_tolerance: 0.25
    # gravity feedforward g(q_d)/r at the drive and deflection-compensated reference
    # q_d + g(q_d)/K from the robot model (urdf_file "" = urdf/fj165.urdf; payload_mass
    # < 0 = the URDF's 165 kg) on these axes; [] = none. All six: g(q) is zero on an axis
    # that carries no gravity (axis 1), and the wrist carries the payload's off flange-down
    gravity_axes: [axis1, axis2, axis3, axis4, axis5, axis6]
    urdf_file: ""
    payload_mass: -1.0
    # robust_gain_override: [0.05]   # k for every joint instead of the schedule

gain_server:
  ros__parameters:
    # schedule cache, one file per key of every input of the build, checked before use
    # ("" = $XDG_CACHE_HOME/fj_control/gain_schedules or ~/.cache/...; "off" = none: every
    # start solves the LMIs, ~6-50 s on this machine; docs/performance.md)
    schedule_cache_dir: ""
    # a JSON file of the schedules instead (rebuilt and rewritten when it no longer
    # matches the design; "" = none); when set, schedule_cache_dir is not used
    cache_file: ""
    # cache_file: /var/cache/fj_control/gain_schedule.json
    # inertia_ratio: [1.0]           # load ratio per joint until /fj/load_inertia speaks
