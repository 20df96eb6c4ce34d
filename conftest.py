"""Test-session setup shared by every test: DDS stays on loopback, in a domain of its own."""
import os

# Set before any rclpy import: discovery only on this machine, never multicast to the network.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))
os.environ.setdefault('MPLBACKEND', 'Agg')
