# The reference robot (the project's axis data sheet; its values and where they were
# changed are in docs/robot_model.md): a 165 kg-payload, 6-axis
# articulated robot with elastic joints. ROS 2 parameter format; every node reads it.
# SI units; link side unless named motor_*. Velocities and limits in rad, rad/s.
# coulomb_friction (motor side, plant only), position_limits and max_jerk are this project's
# choices (not in the axis table): ~0.4 % of peak torque, typical ranges of the class, and a
# jerk limit for accepted trajectories that the shipped references keep (the sec. 4.1 step
# peaks at 250 rad/s^3 between its points, the sec. 4.2 path at 388 on axis 1).
# link_inertia and inertia_range of axes 2-6 follow the rigid-body model urdf/fj165.urdf
# (M_ii at pose iii; a range containing M_ii over the flange-down workspace at the rated
# payload), not the data file: docs/robot_model.md, "Achieved inertias", says why.
# Section "/**/*" (every node, any namespace), not "/**": rclpy applies a node's sections in
# the order their names first appear, and "/**" is the name under which `-p name:=value`
# and launch-file parameters arrive; so "/**" must first appear after the node-named
# sections of controller.yaml/plant.yaml, or those beat the command line (docs/launch.md).
/**/*:
  ros__parameters:
    joints: [axis1, axis2, axis3, axis4, axis5, axis6]
    axis1:
      gear_ratio: 200.0
      motor_inertia: 0.008
      motor_damping: 0.005
      stiffness: 2500000.0
      spring_damping: 2000.0
      link_damping: 200.0
      link_inertia: 1000.0
      inertia_range: [0.2, 2.0]
      torque_limit: 75.0
      coulomb_friction: 0.3
      max_velocity: 1.919862  # 110 deg/s
      max_acceleration: 5.0
      max_jerk: 500.0
      position_limits: [-3.141593, 3.141593]  # -180..180 deg
      encoder_bits: 20
    axis2:
      gear_ratio: 220.0
      motor_inertia: 0.008
      motor_damping: 0.005
      stiffness: 4000000.0
      spring_damping: 3000.0
      link_damping: 200.0
      link_inertia: 755.0  # model M_22 at pose iii (data file: 1500)
      inertia_range: [0.3, 2.0]  # model 0.339-1.911 (data file: 0.4-2.0)
      torque_limit: 120.0
      coulomb_friction: 0.4
      max_velocity: 1.745329  # 100 deg/s
      max_acceleration: 5.0
      max_jerk: 500.0
      position_limits: [-1.047198, 1.326450]  # -60..76 deg
      encoder_bits: 20
    axis3:
      gear_ratio: 180.0
      motor_inertia: 0.005
      motor_damping: 0.004
      stiffness: 2000000.0
      spring_damping: 1500.0
      link_damping: 100.0
      link_inertia: 474.0  # model M_33 at pose iii (data file: 400)
      inertia_range: [0.4, 2.0]  # model 0.509-1.129
      torque_limit: 50.0
      coulomb_friction: 0.2
      max_velocity: 1.745329  # 100 deg/s
      max_acceleration: 6.0
      max_jerk: 500.0
      position_limits: [-3.054326, 1.221730]  # -175..70 deg
      encoder_bits: 20
    axis4:
      gear_ratio: 120.0
      motor_inertia: 0.002
      motor_damping: 0.002
      stiffness: 300000.0
      spring_damping: 150.0
      link_damping: 10.0
      link_inertia: 17.6  # model M_44 at pose iii (data file: 20)
      inertia_range: [0.3, 2.0]  # model 0.333-1.946 (data file: 0.5-2.0)
      torque_limit: 20.0
      coulomb_friction: 0.08
      max_velocity: 3.141593  # 180 deg/s
      max_acceleration: 12.0
      max_jerk: 500.0
      position_limits: [-5.235988, 5.235988]  # -300..300 deg
      encoder_bits: 20
    axis5:
      gear_ratio: 120.0
      motor_inertia: 0.002
      motor_damping: 0.002
      stiffness: 300000.0
      spring_damping: 150.0
      link_damping: 10.0
      link_inertia: 33.8  # model M_55, pose-independent (data file: 15)
      inertia_range: [0.5, 2.0]  # payload only (model 1.0 at 165 kg)
      torque_limit: 20.0
      coulomb_friction: 0.08
      max_velocity: 3.141593  # 180 deg/s
      max_acceleration: 12.0
      max_jerk: 500.0
      position_limits: [-2.181662, 2.181662]  # -125..125 deg
      encoder_bits: 20
    axis6:
      gear_ratio: 100.0
      motor_inertia: 0.001
      motor_damping: 0.001
      stiffness: 100000.0
      spring_damping: 50.0
      link_damping: 5.0
      link_inertia: 5.14  # model M_66, pose-independent (data file: 5)
      inertia_range: [0.5, 2.0]  # payload only (model 1.0 at 165 kg)
      torque_limit: 10.0
      coulomb_friction: 0.04
      max_velocity: 4.537856  # 260 deg/s
      max_acceleration: 20.0
      max_jerk: 500.0
      position_limits: [-6.108652, 6.108652]  # -350..350 deg
      encoder_bits: 20
