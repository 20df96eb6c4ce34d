"""Test-session setup shared by every test: DDS stays on loopback, in a domain of its own."""
import os

# Set before any rclpy import: discovery only on this machine, never multicast to the network.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
os.environ.setdefault('MPLBACKEND', 'Agg')


import pytest  # noqa: E402


@pytest.fixture(scope='session')
def robot():
    """The package's robot (config/robot.yaml)."""
    from fj_control.core.params import load_robot
    return load_robot()


@pytest.fixture(scope='session')
def model():
    """The six-axis rigid-body model (urdf/fj165.urdf, 165 kg payload). Treat as read-only."""
    from fj_control.core.robot_model import RobotModel
    return RobotModel()
