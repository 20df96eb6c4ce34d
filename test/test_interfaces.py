"""The control_msgs interfaces (interfaces/control_msgs, or the ROS 2 installation's).

Field names, types and constants are checked against the published definitions
(ros-controls/control_msgs, jazzy branch, 5.8.0), and the RIHS01 type hashes compiled into
the C type support against hashes published from real ROS 2 systems:

- control_msgs/action/FollowJointTrajectory, _Goal and _Result: the rosidl-generated
  follow_joint_trajectory__description.c of a public colcon workspace (saahu27/aprs,
  aprs_ws/build/control_msgs/rosidl_generator_c/...);
- control_msgs/msg/JointTrajectoryControllerState: `ros2 topic info --verbose` of a
  running joint_trajectory_controller's ~/controller_state, in public notes. (That
  workspace's own state message predates speed_scaling_factor, control_msgs < 5.3, and
  hashes differently.)

Equal hashes mean MoveIt and other ROS 2 tools see the same types, on the wire too.
"""
import ctypes
from pathlib import Path

from builtin_interfaces.msg import Duration
from control_msgs.action import FollowJointTrajectory
from control_msgs.msg import (JointComponentTolerance, JointTolerance,
                              JointTrajectoryControllerState)
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

PUBLISHED_HASHES = {
    'action__FollowJointTrajectory':
        '738ebcb7a2d7cfa42f9f1001cc99ce3a4383d1cfe508015d9be8485e4b1c66f6',
    'action__FollowJointTrajectory_Goal':
        '8a9060704b269608f5a340934cc26e66869dd14bdac29e2e7fd9ec8b9882d205',
    'action__FollowJointTrajectory_Result':
        '8002e99ed2c14c6faa522f2a93c26d744c5982f254f9e98ff9c6f19789bdb220',
    'msg__JointTrajectoryControllerState':
        '51d8dd89cc624cbe9daaeeb4d80d6de9b86168ffdc3be41fefc0953e3c26e480',
}

GOAL_FIELDS = {
    'trajectory': 'trajectory_msgs/JointTrajectory',
    'multi_dof_trajectory': 'trajectory_msgs/MultiDOFJointTrajectory',
    'path_tolerance': 'sequence<control_msgs/JointTolerance>',
    'component_path_tolerance': 'sequence<control_msgs/JointComponentTolerance>',
    'goal_tolerance': 'sequence<control_msgs/JointTolerance>',
    'component_goal_tolerance': 'sequence<control_msgs/JointComponentTolerance>',
    'goal_time_tolerance': 'builtin_interfaces/Duration',
}
FEEDBACK_FIELDS = {
    'header': 'std_msgs/Header', 'joint_names': 'sequence<string>',
    'desired': 'trajectory_msgs/JointTrajectoryPoint',
    'actual': 'trajectory_msgs/JointTrajectoryPoint',
    'error': 'trajectory_msgs/JointTrajectoryPoint',
    'multi_dof_joint_names': 'sequence<string>',
    'multi_dof_desired': 'trajectory_msgs/MultiDOFJointTrajectoryPoint',
    'multi_dof_actual': 'trajectory_msgs/MultiDOFJointTrajectoryPoint',
    'multi_dof_error': 'trajectory_msgs/MultiDOFJointTrajectoryPoint',
}
STATE_FIELDS = {
    'header': 'std_msgs/Header', 'joint_names': 'sequence<string>',
    'reference': 'trajectory_msgs/JointTrajectoryPoint',
    'feedback': 'trajectory_msgs/JointTrajectoryPoint',
    'error': 'trajectory_msgs/JointTrajectoryPoint',
    'output': 'trajectory_msgs/JointTrajectoryPoint',
    'multi_dof_joint_names': 'sequence<string>',
    'multi_dof_reference': 'trajectory_msgs/MultiDOFJointTrajectoryPoint',
    'multi_dof_feedback': 'trajectory_msgs/MultiDOFJointTrajectoryPoint',
    'multi_dof_error': 'trajectory_msgs/MultiDOFJointTrajectoryPoint',
    'multi_dof_output': 'trajectory_msgs/MultiDOFJointTrajectoryPoint',
    'speed_scaling_factor': 'double',
}


def test_fields_in_published_order():
    assert FollowJointTrajectory.Goal.get_fields_and_field_types() == GOAL_FIELDS
    assert list(FollowJointTrajectory.Goal.get_fields_and_field_types()) == list(GOAL_FIELDS)
    assert FollowJointTrajectory.Result.get_fields_and_field_types() == {
        'error_code': 'int32', 'error_string': 'string'}
    assert list(FollowJointTrajectory.Feedback.get_fields_and_field_types()) == \
        list(FEEDBACK_FIELDS)
    assert FollowJointTrajectory.Feedback.get_fields_and_field_types() == FEEDBACK_FIELDS
    assert list(JointTrajectoryControllerState.get_fields_and_field_types()) == \
        list(STATE_FIELDS)
    assert JointTrajectoryControllerState.get_fields_and_field_types() == STATE_FIELDS
    assert JointTolerance.get_fields_and_field_types() == {
        'name': 'string', 'position': 'double', 'velocity': 'double', 'acceleration': 'double'}
    assert JointComponentTolerance.get_fields_and_field_types() == {
        'joint_name': 'string', 'component': 'uint16', 'position': 'double',
        'velocity': 'double', 'acceleration': 'double'}


def test_constants_as_published():
    result = FollowJointTrajectory.Result
    assert (result.SUCCESSFUL, result.INVALID_GOAL, result.INVALID_JOINTS,
            result.OLD_HEADER_TIMESTAMP, result.PATH_TOLERANCE_VIOLATED,
            result.GOAL_TOLERANCE_VIOLATED) == (0, -1, -2, -3, -4, -5)
    c = JointComponentTolerance
    assert (c.X_AXIS, c.Y_AXIS, c.Z_AXIS, c.TRANSLATION, c.ROTATION) == (1, 2, 3, 4, 5)


def test_goal_round_trips_through_the_c_type_support():
    from rclpy.serialization import deserialize_message, serialize_message
    goal = FollowJointTrajectory.Goal(
        trajectory=JointTrajectory(joint_names=['axis1', 'axis2'], points=[
            JointTrajectoryPoint(positions=[0.1, -0.2], time_from_start=Duration(sec=2))]),
        path_tolerance=[JointTolerance(name='axis1', position=0.05, velocity=-1.0)],
        goal_tolerance=[JointTolerance(name='axis2', position=1e-3)],
        goal_time_tolerance=Duration(sec=0, nanosec=500_000_000))
    back = deserialize_message(serialize_message(goal), FollowJointTrajectory.Goal)
    assert back == goal
    assert back.trajectory.points[0].positions.tolist() == [0.1, -0.2]
    assert back.path_tolerance[0].velocity == -1.0
    assert back.goal_time_tolerance.nanosec == 500_000_000


def _compiled_hash(library: ctypes.CDLL, suffix: str) -> str:
    """The RIHS01 hash a generated ``control_msgs__<suffix>__get_type_hash`` returns."""
    class TypeHash(ctypes.Structure):              # rosidl_type_hash_t
        _fields_ = [('version', ctypes.c_uint8), ('value', ctypes.c_uint8 * 32)]
    function = getattr(library, f'control_msgs__{suffix}__get_type_hash')
    function.restype = ctypes.POINTER(TypeHash)
    function.argtypes = [ctypes.c_void_p]
    found = function(None).contents
    assert found.version == 1
    return bytes(found.value).hex()


def test_compiled_type_hashes_equal_the_published_ones():
    import control_msgs
    lib = Path(control_msgs.__file__).resolve().parents[3]       # <prefix>/lib
    library = ctypes.CDLL(str(lib / 'libcontrol_msgs__rosidl_generator_c.so'))
    found = {suffix: _compiled_hash(library, suffix) for suffix in PUBLISHED_HASHES}
    assert found == PUBLISHED_HASHES


def test_state_topic_carries_the_published_hash():
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('interfaces_hash_probe', context=context)
        node.create_publisher(JointTrajectoryControllerState, '~/controller_state', 1)
        (info,) = node.get_publishers_info_by_topic('/interfaces_hash_probe/controller_state')
        assert info.topic_type == 'control_msgs/msg/JointTrajectoryControllerState'
        assert str(info.topic_type_hash) == \
            'RIHS01_' + PUBLISHED_HASHES['msg__JointTrajectoryControllerState']
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
