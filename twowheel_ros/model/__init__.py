"""The vehicle model: parameters, dynamics, forces, linearisation, plant, odometry."""
