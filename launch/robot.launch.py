"""
Launch the twowheel_ros graph: the real robot, or the simulator with use_sim:=true.

The node list, names, parameter files and options come from `twowheel_ros.ros.graph`,
the same description `twowheel_bringup` starts, so both start the same graph.

Arguments: `use_sim` (false: md25_driver, sca3000_imu, linear_actuator; true: sim on
the same topics, as TurtleBot3 swaps in its fake node), `namespace`, `params_file`
(default: config/robot.yaml or config/sim.yaml by use_sim), `lockstep` (sim only),
`scenario` (for wheel_trajectory; empty = its parameter file's choice),
`use_trajectory` (false leaves wheel_trajectory out).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.actions import OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from twowheel_ros.ros import graph


def _truthy(text):
    return text.strip().lower() in ('1', 'true', 'yes', 'on')


def _nodes(context):
    use_sim = _truthy(LaunchConfiguration('use_sim').perform(context))
    variant = 'sim' if use_sim else 'robot'
    params_file = LaunchConfiguration('params_file').perform(context)
    scenario = LaunchConfiguration('scenario').perform(context)
    lockstep = _truthy(LaunchConfiguration('lockstep').perform(context))
    entries = graph.launch_entries(
        variant,
        params_files=[params_file] if params_file else None,
        namespace=LaunchConfiguration('namespace').perform(context),
        lockstep=True if (use_sim and lockstep) else None,
        scenario=scenario or None,
        trajectory=_truthy(LaunchConfiguration('use_trajectory').perform(context)))
    return [Node(**entry) for entry in entries]


def generate_launch_description():
    """Return the launch description of the robot (or, with use_sim, the sim) graph."""
    return LaunchDescription([
        DeclareLaunchArgument('use_sim', default_value='false',
                              description='true: the simulator instead of the hardware nodes'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole robot, e.g. /robot1'),
        DeclareLaunchArgument('params_file', default_value='',
                              description='parameter file (default: the variant default)'),
        DeclareLaunchArgument('lockstep', default_value='false',
                              description='sim only: lockstep with the controller'),
        DeclareLaunchArgument('scenario', default_value='',
                              description='scenario name or reference file for wheel_trajectory'),
        DeclareLaunchArgument('use_trajectory', default_value='true',
                              description='false: do not start wheel_trajectory'),
        OpaqueFunction(function=_nodes),
    ])
