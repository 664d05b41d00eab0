"""Build script for the twowheel_ros ament_python package."""

from glob import glob
import os

from setuptools import find_packages
from setuptools import setup

package_name = 'twowheel_ros'

# Executable name -> module:function. The same names are installed to
# lib/twowheel_ros/ by colcon (setup.cfg) and as console scripts by pip.
EXECUTABLES = {
    'md25_driver': 'twowheel_ros.ros.md25_driver_node:main',
    'sca3000_imu': 'twowheel_ros.ros.sca3000_imu_node:main',
    'linear_actuator': 'twowheel_ros.ros.linear_actuator_node:main',
    'balance_controller': 'twowheel_ros.ros.balance_controller_node:main',
    'sim': 'twowheel_ros.ros.sim_node:main',
    'wheel_trajectory': 'twowheel_ros.ros.wheel_trajectory_node:main',
    'teleop_keyboard': 'twowheel_ros.ros.teleop_keyboard_node:main',
    'twowheel_bringup': 'twowheel_ros.ros.bringup:main',
    'twowheel_design': 'twowheel_ros.model.design:main',
    'twowheel_gains': 'twowheel_ros.control.gain_design:main',
    'twowheel_scenario': 'twowheel_ros.scenarios.runner:main',
    'twowheel_report': 'twowheel_ros.ros.recording.report:main',
    'twowheel_commission': 'twowheel_ros.commission.cli:main',
}

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='twowheel_ros maintainers',
    maintainer_email='twowheel-ros@example.com',
    description='ROS 2 stack for a two-wheeled self-balancing payload vehicle.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
