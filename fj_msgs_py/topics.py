"""Topic and service names of fj_control, with the message type each one carries.

Every node takes its names from here so a rename happens in one place.
Absolute names (``/fj/...``) are shared by all nodes; ``~/`` names are private
to the node that offers them (``/controller/reset``). Remapping still works.

Units on the wire are SI. Motor side: angle [rad] and velocity [rad/s] at the
motor shaft, torque [N m] at the motor. Link side: angle [rad] at the link.
"""
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

#: In: link-side trajectory for all configured joints (trajectory_msgs/JointTrajectory).
JOINT_TRAJECTORY = '/fj/joint_trajectory'
#: Plant -> controller: sensor_msgs/JointState, name, position = motor angle [rad],
#: velocity = motor velocity [rad/s], header.stamp = sample time of the tick.
MOTOR_ENCODERS = '/fj/motor_encoders'
#: Controller -> plant: sensor_msgs/JointState, name, effort = motor torque [N m],
#: header.stamp = the stamp of the encoder message it answers (the plant matches the tick).
TORQUE_COMMAND = '/fj/torque_command'
#: Plant -> evaluation only (never fed back): sensor_msgs/JointState, link angle [rad]
#: and link velocity [rad/s]. A real robot has no such topic.
LINK_STATE_TRUE = '/fj/link_state_true'
#: Controller -> monitoring: labelled Float64MultiArray, fields CONTROLLER_STATE_FIELDS.
CONTROLLER_STATE = '/fj/controller_state'
#: Gain server -> controller, latched: labelled Float64MultiArray, fields GAIN_FIELDS.
ROBUST_GAINS = '/fj/robust_gains'
#: Load inertia per joint, latched: labelled Float64MultiArray, field 'load_inertia'
#: (link side [kg m^2]).
LOAD_INERTIA = '/fj/load_inertia'
#: diagnostic_msgs/DiagnosticArray, the ROS-wide diagnostics topic.
DIAGNOSTICS = '/diagnostics'
#: rosgraph_msgs/Clock, published by the plant in lockstep mode (nodes use use_sim_time).
CLOCK = '/clock'

#: std_srvs/Trigger: put the node back to its initial state (controller: hold, observer reset).
RESET_SERVICE = '~/reset'
#: std_srvs/Trigger: gain server recomputes its gain schedule.
REBUILD_SCHEDULE_SERVICE = '~/rebuild_schedule'

#: The message (or service) type carried by each name.
TOPIC_TYPES = {
    JOINT_TRAJECTORY: JointTrajectory,
    MOTOR_ENCODERS: JointState,
    TORQUE_COMMAND: JointState,
    LINK_STATE_TRUE: JointState,
    CONTROLLER_STATE: Float64MultiArray,
    ROBUST_GAINS: Float64MultiArray,
    LOAD_INERTIA: Float64MultiArray,
    DIAGNOSTICS: DiagnosticArray,
    CLOCK: Clock,
}
SERVICE_TYPES = {
    RESET_SERVICE: Trigger,
    REBUILD_SCHEDULE_SERVICE: Trigger,
}
