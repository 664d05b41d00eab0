"""
The graph's per-sample inputs read from their CDR bytes, without rclpy message objects.

A take that builds the rclpy message object costs several times a raw take of the
same bytes (`bench/perf/bench_take_cost.py`). The inputs a node takes every sample (joint_states,
imu/data, wheel_cmd) are therefore taken raw and read here into plain objects with
the message's field names (`header.stamp.sec`, `name`, `position`,
`orientation.w`, `layout.dim[0].label`, `data`, ...), which is all the conversions
functions read; arrays come back as tuples. `raw_reader(callback, reader, log)`
wraps an input's callback so that the executor and `PolledInputs` hand it the view.

Bytes that are not a message of the type (too short, a length past the end, a string
that is not UTF-8) raise ValueError naming the field; the wrapper logs that (once a
second) and drops the message. `test_cdr_reader.py` checks every field against
rclpy's deserialization.
"""

import struct
from types import SimpleNamespace

_ENDIAN = {0x00: '>', 0x01: '<'}  # CDR_BE, CDR_LE (plain CDR)
_HEADER_BYTES = 4


_STRUCTS = {}


def _struct(fmt):
    layout = _STRUCTS.get(fmt)
    if layout is None:
        layout = _STRUCTS[fmt] = struct.Struct(fmt)
    return layout


class _Cdr:
    """A cursor over one message's CDR bytes (alignment from the end of the header)."""

    __slots__ = ('_buf', '_end', '_pos', '_what', '_uint32', '_stamp')

    def __init__(self, data, what):
        if len(data) < _HEADER_BYTES or data[1] not in _ENDIAN:
            raise ValueError(f'{what}: not a CDR message')
        self._buf = data
        self._end = _ENDIAN[data[1]]
        self._pos = _HEADER_BYTES
        self._what = what
        self._uint32 = _struct(self._end + 'I')
        self._stamp = _struct(self._end + 'iI')

    def _at(self, size, align):
        """Return the aligned position of a field of `size` bytes and move past it."""
        pos = self._pos
        pos += -(pos - _HEADER_BYTES) % align
        if pos + size > len(self._buf):
            raise ValueError(f'{self._what}: message ends inside a field')
        self._pos = pos + size
        return pos

    def uint32(self):
        return self._uint32.unpack_from(self._buf, self._at(4, 4))[0]

    def doubles(self, count):
        # Fast CDR aligns an array only when it has elements.
        pos = self._at(8 * count, 8 if count else 1)
        return _struct(f'{self._end}{count}d').unpack_from(self._buf, pos)

    def count(self, item_bytes):
        count = self.uint32()
        if count * item_bytes > len(self._buf) - self._pos:
            raise ValueError(f'{self._what}: a sequence of {count} items does not fit in '
                             f'the {len(self._buf)}-byte message')
        return count

    def string(self):
        length = self.uint32()
        pos = self._pos
        if pos + length > len(self._buf):
            raise ValueError(f'{self._what}: message ends inside a string')
        self._pos = pos + length
        try:
            return self._buf[pos:pos + max(length - 1, 0)].decode('utf-8')
        except UnicodeDecodeError:
            raise ValueError(f'{self._what}: a string is not UTF-8') from None

    def double_sequence(self):
        return self.doubles(self.count(8))

    def header(self):
        sec, nanosec = self._stamp.unpack_from(self._buf, self._at(8, 4))
        stamp = SimpleNamespace(sec=sec, nanosec=nanosec)
        return SimpleNamespace(stamp=stamp, frame_id=self.string())

    def vector3(self):
        x, y, z = self.doubles(3)
        return SimpleNamespace(x=x, y=y, z=z)


def joint_state(data):
    """Return a sensor_msgs/JointState's fields from its CDR bytes."""
    cdr = _Cdr(data, 'joint_states')
    header = cdr.header()
    names = tuple(cdr.string() for _ in range(cdr.count(5)))
    return SimpleNamespace(header=header, name=names, position=cdr.double_sequence(),
                           velocity=cdr.double_sequence(), effort=cdr.double_sequence())


def imu(data):
    """Return a sensor_msgs/Imu's fields from its CDR bytes."""
    cdr = _Cdr(data, 'imu/data')
    header = cdr.header()
    x, y, z, w = cdr.doubles(4)
    orientation = SimpleNamespace(x=x, y=y, z=z, w=w)
    orientation_covariance = cdr.doubles(9)
    angular_velocity = cdr.vector3()
    angular_velocity_covariance = cdr.doubles(9)
    linear_acceleration = cdr.vector3()
    return SimpleNamespace(
        header=header, orientation=orientation,
        orientation_covariance=orientation_covariance, angular_velocity=angular_velocity,
        angular_velocity_covariance=angular_velocity_covariance,
        linear_acceleration=linear_acceleration,
        linear_acceleration_covariance=cdr.doubles(9))


def float64_multi_array(data):
    """Return a std_msgs/Float64MultiArray's fields from its CDR bytes."""
    cdr = _Cdr(data, 'Float64MultiArray')
    dims = []
    for _ in range(cdr.count(12)):
        label = cdr.string()
        dims.append(SimpleNamespace(label=label, size=cdr.uint32(), stride=cdr.uint32()))
    layout = SimpleNamespace(dim=dims, data_offset=cdr.uint32())
    return SimpleNamespace(layout=layout, data=cdr.double_sequence())


def raw_reader(callback, reader, log):
    """
    Return a raw-subscription callback that hands `callback` the message `reader` reads.

    Bytes `reader` refuses are logged on `log` (an rclpy logger, throttled to once a
    second) and dropped.
    """
    def on_bytes(data):
        try:
            view = reader(data)
        except ValueError as exc:
            log.warning(f'message dropped: {exc}', throttle_duration_sec=1.0)
            return None
        return callback(view)
    return on_bytes
