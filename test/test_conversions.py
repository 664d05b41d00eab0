"""Tests of twowheel_ros.ros.infra.conversions, qos and params_decl (no DDS traffic)."""

import math

from geometry_msgs.msg import Quaternion
import pytest
from rclpy.qos import ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_msgs.msg import MultiArrayDimension

from twowheel_ros.control.param_schema import ParamSpec
from twowheel_ros.ros.infra import conversions
from twowheel_ros.ros.infra import qos
from twowheel_ros.ros.infra.params_decl import descriptor


def test_stamp_round_trip_and_negative_refused():
    stamp = conversions.stamp_from_ns(12_345_678_901)
    assert (stamp.sec, stamp.nanosec) == (12, 345_678_901)
    assert conversions.stamp_to_ns(stamp) == 12_345_678_901
    assert conversions.stamp_to_ns(conversions.stamp_from_s(0.005)) == 5_000_000
    assert conversions.clock_msg(7).clock.nanosec == 7
    with pytest.raises(ValueError, match='negative'):
        conversions.stamp_from_ns(-1)


def test_wheel_and_payload_joint_states_parse_back():
    stamp = conversions.stamp_from_ns(5)
    wheels = conversions.wheel_joint_state(stamp, (0.5, -0.25), (1.0, 2.0))
    assert list(wheels.name) == ['left_wheel_joint', 'right_wheel_joint']
    assert wheels.header.stamp.nanosec == 5
    assert conversions.wheel_angles_from_joint_state(wheels) == ((0.5, -0.25), (1.0, 2.0))
    assert conversions.payload_from_joint_state(wheels) is None
    payload = conversions.payload_joint_state(stamp, 0.024, -0.001)
    assert conversions.payload_from_joint_state(payload) == (0.024, -0.001)
    assert conversions.wheel_angles_from_joint_state(payload) is None


def test_joint_values_refuse_malformed_messages():
    msg = conversions.wheel_joint_state(conversions.stamp_from_ns(0), (0.0, 0.0), (0.0, 0.0))
    msg.position = [0.0]
    with pytest.raises(ValueError, match='2 names but 1 positions'):
        conversions.joint_values(msg)
    msg.position = [0.0, math.nan]
    with pytest.raises(ValueError, match='non-finite'):
        conversions.joint_values(msg)
    with pytest.raises(ValueError, match='same length'):
        conversions.joint_state_msg(conversions.stamp_from_ns(0), ['a'], [1.0, 2.0], [0.0])


def test_wheel_cmd_round_trip_with_sample_stamp():
    stamp = conversions.stamp_from_ns(3_005_000_000)
    msg = conversions.wheel_cmd_msg(1.5, -2.0, stamp)
    assert msg.layout.dim[0].label == 'volts@3.005000000'
    assert conversions.wheel_cmd_volts(msg, 12.0) == (1.5, -2.0)
    assert conversions.wheel_cmd_sample_ns(msg) == 3_005_000_000
    plain = conversions.wheel_cmd_msg(0.0, 0.0)
    assert conversions.wheel_cmd_sample_ns(plain) is None
    assert conversions.wheel_cmd_sample_ns(Float64MultiArray(data=[0.0, 0.0])) is None


@pytest.mark.parametrize('data, reason', [
    ([1.0], 'exactly 2 values'),
    ([1.0, 2.0, 3.0], 'exactly 2 values'),
    ([], 'exactly 2 values'),
    ([math.nan, 0.0], 'left value nan is not finite'),
    ([0.0, math.inf], 'right value inf is not finite'),
    ([12.5, 0.0], 'exceeds the limit of 12.000 V'),
    ([0.0, -13.0], 'right value -13.000 V exceeds'),
])
def test_wheel_cmd_validation_gives_the_reason(data, reason):
    with pytest.raises(ValueError, match=reason):
        conversions.wheel_cmd_volts(Float64MultiArray(data=data), 12.0)


def test_wheel_cmd_bad_label_is_refused():
    msg = Float64MultiArray(data=[0.0, 0.0])
    msg.layout.dim = [MultiArrayDimension(label='volts@abc', size=2, stride=2)]
    with pytest.raises(ValueError, match='neither'):
        conversions.wheel_cmd_sample_ns(msg)


def test_imu_raw_follows_rep145():
    msg = conversions.imu_raw_msg(conversions.stamp_from_ns(0), 'imu_link', (0.1, 0.2, 9.8),
                                  0.0004)
    assert msg.orientation_covariance[0] == -1.0
    assert msg.angular_velocity_covariance[0] == -1.0
    assert msg.linear_acceleration.z == pytest.approx(9.8)
    assert list(msg.linear_acceleration_covariance)[::4] == [0.0004] * 3
    assert msg.header.frame_id == 'imu_link'


@pytest.mark.parametrize('theta', [-0.6, -0.05, 0.0, 0.1, 1.2])
def test_imu_estimate_pitch_quaternion_round_trip(theta):
    msg = conversions.imu_estimate_msg(conversions.stamp_from_ns(0), 'imu_link', theta, 0.3,
                                       1e-4, 2e-3)
    q = msg.orientation
    assert q.x == 0.0 and q.z == 0.0
    assert q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2 == pytest.approx(1.0)
    got = conversions.tilt_from_imu(msg)
    assert got[0] == pytest.approx(theta, abs=1e-12)
    assert got[1:] == (pytest.approx(0.3), pytest.approx(1e-4), pytest.approx(2e-3))
    assert msg.orientation_covariance[4] == pytest.approx(1e-4)
    assert msg.linear_acceleration_covariance[0] == -1.0


def test_positive_pitch_tips_x_down_rep103():
    # Rotating the body x axis by +pitch about y must give a negative z component.
    x, y, z, w = conversions.pitch_quaternion(0.3)
    # z component of R(q) * [1, 0, 0] is 2 (xz - wy).
    assert 2.0 * (x * z - w * y) == pytest.approx(-math.sin(0.3))


def test_tilt_from_imu_refuses_a_non_unit_quaternion():
    msg = conversions.imu_estimate_msg(conversions.stamp_from_ns(0), 'imu_link', 0.0, 0.0,
                                       1.0, 1.0)
    msg.orientation = Quaternion(x=0.0, y=0.0, z=0.0, w=2.0)
    with pytest.raises(ValueError, match='unit quaternion'):
        conversions.tilt_from_imu(msg)


def test_odometry_yaw_pitch_and_covariance():
    msg = conversions.odometry_msg(conversions.stamp_from_ns(0), 1.0, 2.0, math.pi / 2,
                                   pitch_rad=0.1, v_m_s=0.5, pose_variance=[1, 2, 3, 4, 5, 6])
    q = msg.pose.pose.orientation
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y ** 2 + q.z ** 2))
    assert yaw == pytest.approx(math.pi / 2)
    assert conversions.pitch_from_quaternion(q) == pytest.approx(0.1)
    assert msg.header.frame_id == 'odom' and msg.child_frame_id == 'base_footprint'
    assert list(msg.pose.covariance)[::7] == [1, 2, 3, 4, 5, 6]
    with pytest.raises(ValueError, match='6 variances'):
        conversions.odometry_msg(conversions.stamp_from_ns(0), 0, 0, 0, pose_variance=[1])


def test_diagnostics_and_encoder_ticks():
    status = conversions.diagnostic_status('n', 'hw', conversions.DIAG_WARN, 'msg',
                                           {'battery_v': 11.5, 'errors': 3})
    pairs = [(kv.key, kv.value) for kv in status.values]
    assert pairs == [('battery_v', '11.5'), ('errors', '3')]
    with pytest.raises(ValueError, match='diagnostic level'):
        conversions.diagnostic_status('n', 'hw', 7, 'msg')
    ticks = conversions.encoder_ticks_msg(-5, 2 ** 31 - 1)
    assert list(ticks.data) == [-5, 2 ** 31 - 1]
    with pytest.raises(ValueError, match='int32'):
        conversions.encoder_ticks_msg(2 ** 31, 0)


def test_qos_table():
    assert qos.qos_for('imu/data').reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos.qos_for('imu/data').depth == 5
    assert qos.qos_for('wheel_cmd').reliability == ReliabilityPolicy.RELIABLE
    assert qos.qos_for('wheel_cmd').depth == 10
    with pytest.raises(ValueError, match='no QoS'):
        qos.qos_for('wheel_cmds')


def test_param_spec_validation_reasons():
    spec = ParamSpec('command_timeout', 0.25, 'timeout', 's', 0.01, 10.0)
    assert spec.validate(1) == 1.0
    with pytest.raises(ValueError, match='below the minimum 0.01'):
        spec.validate(0.0)
    with pytest.raises(ValueError, match="'fast' is not of type float"):
        spec.validate('fast')
    with pytest.raises(ValueError, match='not finite'):
        spec.validate(math.nan)
    choice = ParamSpec('transport', 'i2c', 'how', choices=('i2c', 'serial'))
    with pytest.raises(ValueError, match='not one of i2c, serial'):
        choice.validate('usb')
    desc = descriptor(spec)
    assert desc.floating_point_range[0].to_value == 10.0
    assert '[s]' in desc.description


def test_reused_messages_equal_fresh_ones():
    from builtin_interfaces.msg import Time
    est = raw = joints = cmd = None
    cases = [(0.1, (1.0, 0.0, 9.0), 1e-3), (-0.2, None, None), (0.3, (0.5, 0.1, 9.7), 2e-3)]
    for k, (theta, accel, var) in enumerate(cases):
        stamp = Time(sec=k, nanosec=5 * k)
        est = conversions.imu_estimate_msg(stamp, 'imu_link', theta, 2 * theta, 1e-6, 1e-4,
                                           accel, var, msg=est)
        assert est == conversions.imu_estimate_msg(stamp, 'imu_link', theta, 2 * theta,
                                                   1e-6, 1e-4, accel, var)
        if accel is not None:
            raw = conversions.imu_raw_msg(stamp, 'imu_link', accel, var, msg=raw)
            assert raw == conversions.imu_raw_msg(stamp, 'imu_link', accel, var)
        joints = conversions.wheel_joint_state(stamp, (theta, -theta), (1.0, k), msg=joints)
        assert joints == conversions.wheel_joint_state(stamp, (theta, -theta), (1.0, k))
        cmd = conversions.wheel_cmd_msg(theta, k, stamp if k != 1 else None, msg=cmd)
        assert cmd == conversions.wheel_cmd_msg(theta, k, stamp if k != 1 else None)
