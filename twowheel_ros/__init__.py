"""
twowheel_ros: a ROS 2 stack for a two-wheeled self-balancing payload vehicle.

The subpackages name the parts. ``model`` (vehicle parameters, dynamics, plant), ``sim``
(the simulator), ``devices`` (drivers and emulators), ``control`` (estimation and control)
and ``scenarios`` (references, metrics, the headless runner) are the ROS-free core;
``ros`` holds the thin rclpy nodes that wire the core to topics, parameters and services.
"""

__version__ = '0.1.0'
