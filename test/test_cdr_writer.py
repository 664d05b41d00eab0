"""
cdr_writer: the bytes of the per-sample messages are the messages rclpy would send.

Each writer's bytes must deserialize (rclpy's own typesupport) to the message the
conversions build for the same values, and have the length of rclpy's serialization
(padding bytes are not compared: rclpy leaves them uninitialised). rclpy's length of
a JointState without joints is its size estimate, longer than the data.
"""

import math

from rclpy.serialization import deserialize_message
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Imu
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra.cdr_writer import Float64ArrayWire
from twowheel_ros.ros.infra.cdr_writer import ImuWire
from twowheel_ros.ros.infra.cdr_writer import JointStateWire

STAMPS_NS = (0, 1, 999_999_999, 1_000_000_000, 12_345_678_901, 1_797_536_755_128_420_086)


def _same(data, msg, msg_type, same_length=True):
    if same_length:
        assert len(data) == len(serialize_message(msg))
    assert deserialize_message(data, msg_type) == msg


def test_wheel_joint_state_bytes_are_the_message():
    wire = conversions.wheel_joint_state_wire()
    for i, t_ns in enumerate(STAMPS_NS):
        stamp = conversions.stamp_from_ns(t_ns)
        angles = (0.5 * i - 1.25, -3.0e5 * i)
        rates = (math.pi * i, -1e-9)
        _same(wire.pack(stamp, angles, rates),
              conversions.wheel_joint_state(stamp, angles, rates), JointState)


def test_joint_state_bytes_for_other_names_and_frames():
    for frame, names in (('', ()), ('base_link', ('a',)), ('odd', ('j1', 'joint_two', 'x3'))):
        wire = JointStateWire(frame, names)
        stamp = conversions.stamp_from_ns(42)
        values = tuple(float(k) for k in range(len(names)))
        msg = conversions.joint_state_msg(stamp, names, values, values)
        msg.header.frame_id = frame
        # rclpy's length is its size estimate, which counts padding empty arrays lack.
        _same(wire.pack(stamp, values, values), msg, JointState, same_length=bool(names))


def test_imu_estimate_bytes_are_the_message():
    wire = ImuWire(conversions.IMU_FRAME)
    for t_ns in STAMPS_NS:
        stamp = conversions.stamp_from_ns(t_ns)
        for accel, var in (((0.1, -0.2, 9.8), 0.01), (None, None)):
            args = (0.05, -0.3, 1e-4, 2e-3, accel, var)
            msg = conversions.imu_estimate_msg(stamp, conversions.IMU_FRAME, *args)
            _same(wire.pack(stamp, conversions.imu_estimate_values(*args)), msg, Imu)


def test_imu_estimate_msg_refilled_equals_a_new_one():
    stamp = conversions.stamp_from_ns(7)
    msg = conversions.imu_estimate_msg(stamp, 'imu_link', 0.2, 0.1, 1.0, 2.0, (1.0, 2.0, 3.0),
                                       0.5)
    again = conversions.imu_estimate_msg(stamp, 'imu_link', -0.1, 0.0, 3.0, 4.0, msg=msg)
    assert again == conversions.imu_estimate_msg(stamp, 'imu_link', -0.1, 0.0, 3.0, 4.0)


def test_wheel_cmd_bytes_are_the_message_whatever_the_label_length():
    wire = Float64ArrayWire(2)
    for t_ns in STAMPS_NS + (None, 5, 1_000_000_000):
        stamp = None if t_ns is None else conversions.stamp_from_ns(t_ns)
        volts = (1.5, -11.25) if t_ns else (0.0, 0.0)
        _same(wire.pack(conversions.wheel_cmd_label(stamp), volts),
              conversions.wheel_cmd_msg(volts[0], volts[1], stamp), Float64MultiArray)
