"""
cdr_reader: the fields read from a message's bytes are rclpy's, and bad bytes are refused.

Every field the reader returns must equal rclpy's deserialization of the same bytes
(arrays as tuples); the conversions give the same results on the view as on the
message; bytes cut short or with a length past the end raise ValueError.
"""

import math

import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from twowheel_ros.ros.infra import cdr_reader
from twowheel_ros.ros.infra import conversions

STAMP = conversions.stamp_from_ns(1_797_536_755_128_420_086)


def _joint_states():
    wheels = conversions.wheel_joint_state(STAMP, (1.25, -0.5), (0.1, -2.0))
    payload = conversions.payload_joint_state(STAMP, 0.012, -0.001)
    # Positions and efforts without velocities, a frame and a name that is not ASCII.
    other = JointState(name=['a', 'bé', 'c'], position=[1.0, 2.0, 3.0],
                       effort=[4.0, 5.0, 6.0])
    other.header.stamp = STAMP
    other.header.frame_id = 'base_link'
    empty = conversions.joint_state_msg(STAMP, (), (), ())
    return wheels, payload, other, empty


def test_joint_state_fields_are_rclpys():
    for msg in _joint_states():
        view = cdr_reader.joint_state(serialize_message(msg))
        assert (view.header.stamp.sec, view.header.stamp.nanosec) == (
            msg.header.stamp.sec, msg.header.stamp.nanosec)
        assert view.header.frame_id == msg.header.frame_id
        assert list(view.name) == list(msg.name)
        for field in ('position', 'velocity', 'effort'):
            assert list(getattr(view, field)) == list(getattr(msg, field))
        assert conversions.joint_values(view) == conversions.joint_values(msg)


def test_imu_fields_are_rclpys():
    for accel, var in (((0.1, -0.2, 9.8), 0.01), (None, None)):
        msg = conversions.imu_estimate_msg(STAMP, 'imu_link', 0.05, -0.3, 1e-4, 2e-3,
                                           accel, var)
        view = cdr_reader.imu(serialize_message(msg))
        assert view.header.frame_id == 'imu_link'
        assert view.header.stamp.nanosec == msg.header.stamp.nanosec
        for name in ('orientation', 'angular_velocity', 'linear_acceleration'):
            for axis in ('x', 'y', 'z') + (('w',) if name == 'orientation' else ()):
                assert getattr(getattr(view, name), axis) == getattr(getattr(msg, name), axis)
        for name in ('orientation_covariance', 'angular_velocity_covariance',
                     'linear_acceleration_covariance'):
            assert list(getattr(view, name)) == list(getattr(msg, name))
        assert conversions.tilt_from_imu(view) == conversions.tilt_from_imu(msg)


def test_float64_multi_array_fields_are_rclpys():
    for stamp in (STAMP, None):
        msg = conversions.wheel_cmd_msg(1.5, -math.pi, stamp)
        view = cdr_reader.float64_multi_array(serialize_message(msg))
        assert [(d.label, d.size, d.stride) for d in view.layout.dim] == [
            (d.label, d.size, d.stride) for d in msg.layout.dim]
        assert view.layout.data_offset == msg.layout.data_offset
        assert list(view.data) == list(msg.data)
        assert conversions.wheel_cmd_volts(view, 12.0) == conversions.wheel_cmd_volts(msg, 12.0)
        assert conversions.wheel_cmd_sample_ns(view) == conversions.wheel_cmd_sample_ns(msg)


@pytest.mark.parametrize('reader, msg', [
    (cdr_reader.joint_state, _joint_states()[0]),
    (cdr_reader.imu, conversions.imu_estimate_msg(STAMP, 'imu_link', 0.0, 0.0, 1.0, 1.0)),
    (cdr_reader.float64_multi_array, conversions.wheel_cmd_msg(1.0, 2.0, STAMP)),
])
def test_bytes_cut_short_are_refused(reader, msg):
    data = serialize_message(msg)
    for cut in (0, 3, 4, 9, len(data) // 2, len(data) - 8):
        with pytest.raises(ValueError):
            reader(data[:cut])


def test_a_sequence_longer_than_the_message_is_refused():
    data = bytearray(serialize_message(conversions.wheel_cmd_msg(1.0, 2.0)))
    # The dimension count (the first field) claims a million dimensions.
    data[4:8] = (1_000_000).to_bytes(4, 'little')
    with pytest.raises(ValueError, match='does not fit'):
        cdr_reader.float64_multi_array(bytes(data))


def test_raw_reader_hands_the_view_and_drops_bad_bytes():
    got = []
    warnings = []

    class _Log:

        def warning(self, text, throttle_duration_sec=None):
            warnings.append(text)

    callback = cdr_reader.raw_reader(got.append, cdr_reader.float64_multi_array, _Log())
    callback(serialize_message(conversions.wheel_cmd_msg(3.0, 4.0)))
    callback(b'\x00\x01')
    assert [tuple(view.data) for view in got] == [(3.0, 4.0)]
    assert len(warnings) == 1 and 'not a CDR message' in warnings[0]


def _joint_state_fields(view):
    return ((view.header.stamp.sec, view.header.stamp.nanosec), view.header.frame_id,
            tuple(view.name), tuple(view.position), tuple(view.velocity), tuple(view.effort))


def test_messages_of_a_structure_read_before_give_their_own_values():
    # The second message of each pair has the first one's structure (lengths, counts),
    # other numbers and other text of the same length: it is read from the kept layout.
    first = JointState(name=['wheel_l', 'wheel_r'], position=[1.0, 2.0], velocity=[3.0, 4.0])
    first.header.frame_id = 'base'
    second = JointState(name=['wheel_a', 'wheel_b'], position=[-1.5, 7.0],
                        velocity=[0.25, -9.0])
    second.header.frame_id = 'body'
    second.header.stamp = STAMP
    for msg in (first, second, first):
        assert _joint_state_fields(cdr_reader.joint_state(serialize_message(msg))) == (
            (msg.header.stamp.sec, msg.header.stamp.nanosec), msg.header.frame_id,
            tuple(msg.name), tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))
    for sec in (1, 2):
        stamp = conversions.stamp_from_ns(sec * 1_000_000_000 + 123)
        msg = conversions.wheel_cmd_msg(sec * 1.5, -sec, stamp)
        view = cdr_reader.float64_multi_array(serialize_message(msg))
        assert view.layout.dim[0].label == msg.layout.dim[0].label
        assert list(view.data) == list(msg.data)
        assert conversions.wheel_cmd_sample_ns(view) == sec * 1_000_000_000 + 123
    for theta in (0.05, -0.2):
        msg = conversions.imu_estimate_msg(STAMP, 'imu_link', theta, 0.3, 1e-4, 2e-3)
        view = cdr_reader.imu(serialize_message(msg))
        assert conversions.tilt_from_imu(view) == conversions.tilt_from_imu(msg)


def test_a_message_of_the_same_length_and_another_structure_is_read_in_full():
    # Names 'ab', 'c' and 'a', 'bc': one length, other string lengths.
    msgs = [JointState(name=names, position=[1.0, 2.0]) for names in (['ab', 'c'], ['a', 'bc'])]
    data = [serialize_message(msg) for msg in msgs]
    assert len(data[0]) == len(data[1])
    for msg, raw in zip(msgs, data):
        assert list(cdr_reader.joint_state(raw).name) == list(msg.name)


def test_bad_text_in_a_structure_read_before_is_refused():
    msg = JointState(name=['wheel_l'], position=[1.0])
    data = serialize_message(msg)
    cdr_reader.joint_state(data)
    bad = bytearray(data)
    bad[data.index(b'wheel_l')] = 0xff
    with pytest.raises(ValueError, match='not UTF-8'):
        cdr_reader.joint_state(bytes(bad))
