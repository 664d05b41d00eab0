"""The rclpy layer: one module per node executable, bringup and the node graph."""
