"""
Reading the accelerometer still in a pose: mean, spread and sample count.

`read_pose` asks the operator for the pose, lets the part settle, then averages
`samples` readings of the chip axes (m/s^2, through the given axis map, no other
correction). The mean's standard error is the spread / sqrt(n).
"""

import dataclasses
import math

import numpy as np

from twowheel_ros.devices.sca3000.driver import parse_axis_map

SETTLE_S = 0.3
SAMPLE_S = 0.004


@dataclasses.dataclass(frozen=True)
class PoseReading:
    """The mean reading of one still pose, m/s^2, with its standard error."""

    pose: str
    mean_mps2: tuple
    sigma_mps2: tuple
    samples: int


def read_pose(robot, pose, axis_map=('x', 'y', 'z'), samples=250):
    """Place the robot in `pose` and average the accelerometer there."""
    robot.stop_motors()
    robot.operator.place(pose)
    robot.advance(SETTLE_S)
    imu = robot.imu
    imu.axis_map = parse_axis_map(axis_map)
    data = np.empty((samples, 3))
    for k in range(samples):
        robot.advance(SAMPLE_S)
        data[k] = imu.read_accel_body_mps2()
    mean = data.mean(axis=0)
    sigma = data.std(axis=0, ddof=1) / math.sqrt(samples)
    # A quantised, noise-free reading has no spread; one code is the floor.
    floor = imu.gravity_mps2 / imu.counts_per_g / math.sqrt(12.0 * samples)
    return PoseReading(pose, tuple(float(v) for v in mean),
                       tuple(float(max(s, floor)) for s in sigma), samples)
