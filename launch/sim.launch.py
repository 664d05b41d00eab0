"""
Launch the twowheel_ros graph on the simulator (robot.launch.py with use_sim:=true).

The same arguments as robot.launch.py; `use_sim` defaults to true here, and
`use_sim_time` comes from config/sim.yaml. The nodes come from `twowheel_ros.ros.graph`.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration

from twowheel_ros.ros import graph

_FORWARDED = ('namespace', 'params_file', 'lockstep', 'scenario', 'use_trajectory')


def generate_launch_description():
    """Return the launch description of the sim graph."""
    robot_launch = os.path.join(get_package_share_directory(graph.PACKAGE), 'launch',
                                'robot.launch.py')
    arguments = [
        DeclareLaunchArgument('use_sim', default_value='true',
                              description='true: the simulator instead of the hardware nodes'),
        DeclareLaunchArgument('namespace', default_value=''),
        DeclareLaunchArgument('params_file', default_value=''),
        DeclareLaunchArgument('lockstep', default_value='false'),
        DeclareLaunchArgument('scenario', default_value=''),
        DeclareLaunchArgument('use_trajectory', default_value='true'),
    ]
    forwarded = {name: LaunchConfiguration(name) for name in ('use_sim',) + _FORWARDED}
    return LaunchDescription(arguments + [
        IncludeLaunchDescription(PythonLaunchDescriptionSource(robot_launch),
                                 launch_arguments=forwarded.items()),
    ])
