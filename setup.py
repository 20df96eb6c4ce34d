"""ament_python build of fj_control (one ROS 2 package at the repository root)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'fj_control'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['fj_control', 'fj_control.*', 'fj_msgs_py', 'fj_msgs_py.*',
                                    'fj_plant_sim', 'fj_plant_sim.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/config/examples', glob('config/examples/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE + '/urdf', glob('urdf/*.urdf')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='fj_control developers',
    maintainer_email='fj-control@example.com',
    description='Robust input modification for flexible-joint robots (ROS 2 Jazzy).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'fj-experiment = fj_control.experiments.cli:main',
            'fj-sim = fj_control.bringup.sim:main',
            'controller_node = fj_control.nodes.controller_node:main',
            'plant_node = fj_control.nodes.plant_node:main',
            'gain_server_node = fj_control.nodes.gain_server_node:main',
            'can_bridge_node = fj_control.nodes.can_bridge_node:main',
            'fj-can = fj_control.bringup.can:main',
            'recorder_node = fj_control.recording:main',
            'fj-identify = fj_control.identify.cli:main',
        ],
    },
)
