# Plant simulator node (ROS 2 parameter format); the nominal robot comes from robot.yaml.
# The true plant is nominal.at_inertia(inertia_ratio).scaled(1 + inertia_error,
# 1 + stiffness_error), per joint; arrays: [x] = every joint, or one value per joint.
plant:
  ros__parameters:
    sim_mode: lockstep        # lockstep (publishes /clock) | realtime
    substeps: 4
    quantise: true
    autostart: true           # lockstep: first tick once the controller subscribes
    resend_timeout: 1.0       # lockstep: resend a tick unanswered for this long [s]
    inertia_ratio: [1.0]
    inertia_error: [0.0]
    stiffness_error: [0.0]
    diagnostics_period: 1.0
