"""The rclpy nodes of twowheel_ros: thin wiring of the core to the ROS graph."""
