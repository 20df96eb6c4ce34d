# control_msgs/msg/JointComponentTolerance, field for field as published by
# ros-controls/control_msgs (jazzy branch): JointTolerance for one component of a
# multi-DOF joint. X/Y/Z_AXIS: along that axis; TRANSLATION: Euclidean distance (m, m/s,
# m/s^2); ROTATION: angle between the quaternions (rad, rad/s, rad/s^2). Z_AXIS only for
# floating joints.

uint16 X_AXIS=1
uint16 Y_AXIS=2
uint16 Z_AXIS=3
uint16 TRANSLATION=4
uint16 ROTATION=5

string joint_name
uint16 component
float64 position
float64 velocity
float64 acceleration
