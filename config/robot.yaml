# The reference robot (shared/robot-axis-data.md): a 165 kg-payload, 6-axis
# articulated robot with elastic joints. ROS 2 parameter format; every node reads it.
# SI units; link side unless named motor_*. Velocities and limits in rad, rad/s.
# coulomb_friction (motor side, plant only) and position_limits are this project's
# choices (not in the axis table): ~0.4 % of peak torque and typical ranges of the class.
/**:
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
      position_limits: [-3.141593, 3.141593]  # -180..180 deg
      encoder_bits: 20
    axis2:
      gear_ratio: 220.0
      motor_inertia: 0.008
      motor_damping: 0.005
      stiffness: 4000000.0
      spring_damping: 3000.0
      link_damping: 200.0
      link_inertia: 1500.0
      inertia_range: [0.4, 2.0]
      torque_limit: 120.0
      coulomb_friction: 0.4
      max_velocity: 1.745329  # 100 deg/s
      max_acceleration: 5.0
      position_limits: [-1.047198, 1.326450]  # -60..76 deg
      encoder_bits: 20
    axis3:
      gear_ratio: 180.0
      motor_inertia: 0.005
      motor_damping: 0.004
      stiffness: 2000000.0
      spring_damping: 1500.0
      link_damping: 100.0
      link_inertia: 400.0
      inertia_range: [0.4, 2.0]
      torque_limit: 50.0
      coulomb_friction: 0.2
      max_velocity: 1.745329  # 100 deg/s
      max_acceleration: 6.0
      position_limits: [-3.054326, 1.221730]  # -175..70 deg
      encoder_bits: 20
    axis4:
      gear_ratio: 120.0
      motor_inertia: 0.002
      motor_damping: 0.002
      stiffness: 300000.0
      spring_damping: 150.0
      link_damping: 10.0
      link_inertia: 20.0
      inertia_range: [0.5, 2.0]
      torque_limit: 20.0
      coulomb_friction: 0.08
      max_velocity: 3.141593  # 180 deg/s
      max_acceleration: 12.0
      position_limits: [-5.235988, 5.235988]  # -300..300 deg
      encoder_bits: 20
    axis5:
      gear_ratio: 120.0
      motor_inertia: 0.002
      motor_damping: 0.002
      stiffness: 300000.0
      spring_damping: 150.0
      link_damping: 10.0
      link_inertia: 15.0
      inertia_range: [0.5, 2.0]
      torque_limit: 20.0
      coulomb_friction: 0.08
      max_velocity: 3.141593  # 180 deg/s
      max_acceleration: 12.0
      position_limits: [-2.181662, 2.181662]  # -125..125 deg
      encoder_bits: 20
    axis6:
      gear_ratio: 100.0
      motor_inertia: 0.001
      motor_damping: 0.001
      stiffness: 100000.0
      spring_damping: 50.0
      link_damping: 5.0
      link_inertia: 5.0
      inertia_range: [0.5, 2.0]
      torque_limit: 10.0
      coulomb_friction: 0.04
      max_velocity: 4.537856  # 260 deg/s
      max_acceleration: 20.0
      position_limits: [-6.108652, 6.108652]  # -350..350 deg
      encoder_bits: 20
