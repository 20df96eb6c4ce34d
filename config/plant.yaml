# Plant simulator node (ROS 2 parameter format); the nominal robot comes from robot.yaml.
# plant_model decoupled: the true plant is nominal.at_inertia(inertia_ratio).scaled(
# 1 + inertia_error, 1 + stiffness_error), per joint; arrays: [x] = every joint, or one
# value per joint. plant_model coupled: the six axes on the URDF's rigid-body model
# (M(q), Coriolis, gravity); inertia_ratio and inertia_error must then stay [1.0], [0.0]
# (the inertia is the model's), stiffness_error still applies.
# The controller's gravity feedforward (controller.yaml gravity_axes, same URDF) holds the
# coupled arm where it starts.
plant:
  ros__parameters:
    sim_mode: lockstep        # lockstep (publishes /clock) | realtime
    plant_model: coupled      # decoupled (independent joints) | coupled (the six-axis robot)
    substeps: 4
    quantise: true
    autostart: true           # lockstep: first tick once the controller subscribes
    resend_timeout: 1.0       # lockstep: resend a tick unanswered for this long [s]
    command_timeout_periods: 10   # realtime: zero torque after this many ticks without a command
    inertia_ratio: [1.0]
    inertia_error: [0.0]
    stiffness_error: [0.0]
    # initial link angles [rad]; [] = 0. Pose iii (flange down, mid-workspace):
    # initial_position: [0.0, 0.523599, 0.349066, 0.0, 0.698132, 0.0]
    urdf_file: ""             # coupled: "" = the package's urdf/fj165.urdf
    payload_mass: -1.0        # coupled: [kg], < 0 = the URDF's (165 kg)
    gravity: true             # coupled: gravity acts on the links
    preload: true             # coupled: start in static equilibrium (spring carries g(q))
    diagnostics_period: 1.0
