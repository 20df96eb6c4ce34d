# control_msgs/msg/JointTrajectoryControllerState, field for field as published by
# ros-controls/control_msgs (jazzy branch, 5.3 and later: with speed_scaling_factor).
# The state of a joint trajectory controller at one update.

std_msgs/Header header   # stamp: the controller update this state belongs to

string[] joint_names
trajectory_msgs/JointTrajectoryPoint reference   # set point
trajectory_msgs/JointTrajectoryPoint feedback    # latest measurement
trajectory_msgs/JointTrajectoryPoint error       # reference - feedback
trajectory_msgs/JointTrajectoryPoint output      # what the controller commands

string[] multi_dof_joint_names
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_reference
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_feedback
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_error
trajectory_msgs/MultiDOFJointTrajectoryPoint multi_dof_output
# scaling applied to the trajectory's time (1.0 = as planned)
float64 speed_scaling_factor
