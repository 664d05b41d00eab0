"""
twowheel_ros: a ROS 2 stack for a two-wheeled self-balancing payload vehicle.

The modules directly in this package are the ROS-free core (parameters, dynamics,
simulation, drivers, estimation, control, trajectories, metrics); `twowheel_ros.nodes`
holds the thin rclpy nodes that wire the core to topics, parameters and services.
"""

__version__ = '0.1.0'
