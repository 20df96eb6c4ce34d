# An example "true robot" for fj-identify sim (docs/identification.md): the reference robot
# of config/robot.yaml with every axis off by amounts the identifier is not told:
# stiffness K -25 %, link inertia J_L +35 %, motor inertia J_m +10 %, spring, motor and
# link damping x2, motor Coulomb friction 0.5 N m on axes 1-3 (x2 on axes 4-6). The plant
# node runs with this file (encoder quantisation on, plant.yaml's default); the identifier
# and the controller start from config/robot.yaml.
/**:
  ros__parameters:
    joints: [axis1, axis2, axis3, axis4, axis5, axis6]
    axis1:
      gear_ratio: 200.0
      motor_inertia: 0.0088
      motor_damping: 0.01
      stiffness: 1875000.0
      spring_damping: 4000.0
      link_damping: 400.0
      link_inertia: 1350.0
      inertia_range: [0.2, 2.0]
      torque_limit: 75.0
      coulomb_friction: 0.5
      max_velocity: 1.919862
      max_acceleration: 5.0
      position_limits: [-3.141593, 3.141593]
      encoder_bits: 20
    axis2:
      gear_ratio: 220.0
      motor_inertia: 0.0088
      motor_damping: 0.01
      stiffness: 3000000.0
      spring_damping: 6000.0
      link_damping: 400.0
      link_inertia: 1019.25
      inertia_range: [0.3, 2.0]
      torque_limit: 120.0
      coulomb_friction: 0.5
      max_velocity: 1.745329
      max_acceleration: 5.0
      position_limits: [-1.047198, 1.32645]
      encoder_bits: 20
    axis3:
      gear_ratio: 180.0
      motor_inertia: 0.0055
      motor_damping: 0.008
      stiffness: 1500000.0
      spring_damping: 3000.0
      link_damping: 200.0
      link_inertia: 639.9
      inertia_range: [0.4, 2.0]
      torque_limit: 50.0
      coulomb_friction: 0.5
      max_velocity: 1.745329
      max_acceleration: 6.0
      position_limits: [-3.054326, 1.22173]
      encoder_bits: 20
    axis4:
      gear_ratio: 120.0
      motor_inertia: 0.0022
      motor_damping: 0.004
      stiffness: 225000.0
      spring_damping: 300.0
      link_damping: 20.0
      link_inertia: 23.76
      inertia_range: [0.3, 2.0]
      torque_limit: 20.0
      coulomb_friction: 0.16
      max_velocity: 3.141593
      max_acceleration: 12.0
      position_limits: [-5.235988, 5.235988]
      encoder_bits: 20
    axis5:
      gear_ratio: 120.0
      motor_inertia: 0.0022
      motor_damping: 0.004
      stiffness: 225000.0
      spring_damping: 300.0
      link_damping: 20.0
      link_inertia: 45.63
      inertia_range: [0.5, 2.0]
      torque_limit: 20.0
      coulomb_friction: 0.16
      max_velocity: 3.141593
      max_acceleration: 12.0
      position_limits: [-2.181662, 2.181662]
      encoder_bits: 20
    axis6:
      gear_ratio: 100.0
      motor_inertia: 0.0011
      motor_damping: 0.002
      stiffness: 75000.0
      spring_damping: 100.0
      link_damping: 10.0
      link_inertia: 6.939
      inertia_range: [0.5, 2.0]
      torque_limit: 10.0
      coulomb_friction: 0.08
      max_velocity: 4.537856
      max_acceleration: 20.0
      position_limits: [-6.108652, 6.108652]
      encoder_bits: 20
