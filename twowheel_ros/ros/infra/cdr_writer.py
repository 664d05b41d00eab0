"""
The graph's per-sample messages written as CDR bytes, without rclpy message objects.

rclpy converts a Python message into its C form on every `publish`, a large share
of the publish for these small messages (`bench/perf/bench_publish_cost.py`,
doc/decisions/control-rate-and-cpu.md). `Publisher.publish` also takes the
serialized bytes, which skip that conversion. The three messages a
node sends every sample (joint_states of the wheels, imu/data, wheel_cmd) have a
layout that only changes with their strings (frame, joint names, the label), so
each writer lays the message out once (`_CdrBuilder`: the encapsulation header, then
every field in order, aligned to its size from the end of the header, as the rmw's
Fast CDR writes plain little-endian CDR) and then packs only the numbers into that
template. `test_cdr_writer.py` checks the bytes against rclpy's serialize_message.
"""

import struct

# Plain CDR, little endian (the encapsulation the rmw writes), options 0.
_HEADER = b'\x00\x01\x00\x00'
_STAMP = struct.Struct('<iI')


class _CdrBuilder:
    """Lay out one message field by field; remember where the named fields start."""

    def __init__(self):
        self.buf = bytearray(_HEADER)
        self.offsets = {}

    def done(self):
        """Pad the end to 8 bytes from the header, as the rmw's serialization ends."""
        self._align(8)
        return self

    def _align(self, size):
        pad = -(len(self.buf) - len(_HEADER)) % size
        self.buf += bytes(pad)

    def stamp(self, name):
        self._align(4)
        self.offsets[name] = len(self.buf)
        self.buf += bytes(_STAMP.size)

    def uint32(self, value):
        self._align(4)
        self.buf += struct.pack('<I', value)

    def string(self, text):
        data = text.encode('utf-8') + b'\x00'
        self.uint32(len(data))
        self.offsets.setdefault('strings', []).append(len(self.buf))
        self.buf += data

    def doubles(self, name, count):
        # Fast CDR aligns an array only when it has elements.
        if count:
            self._align(8)
        self.offsets[name] = len(self.buf)
        self.buf += bytes(8 * count)

    def double_sequence(self, name, count):
        self.uint32(count)
        self.doubles(name, count)


class JointStateWire:
    """sensor_msgs/JointState of fixed joints: position and velocity, no effort."""

    def __init__(self, frame_id, names):
        """Lay out the message for `names` (its header carries `frame_id`)."""
        names = tuple(names)
        out = _CdrBuilder()
        out.stamp('stamp')
        out.string(frame_id)
        out.uint32(len(names))
        for name in names:
            out.string(name)
        out.double_sequence('position', len(names))
        out.double_sequence('velocity', len(names))
        out.double_sequence('effort', 0)
        self._buf = out.done().buf
        self._stamp_at = out.offsets['stamp']
        self._position = (out.offsets['position'], struct.Struct(f'<{len(names)}d'))
        self._velocity = (out.offsets['velocity'], struct.Struct(f'<{len(names)}d'))

    def pack(self, stamp, positions, velocities):
        """Return the bytes of the message with `stamp` (builtin Time) and the values."""
        buf = self._buf
        _STAMP.pack_into(buf, self._stamp_at, stamp.sec, stamp.nanosec)
        offset, layout = self._position
        layout.pack_into(buf, offset, *positions)
        offset, layout = self._velocity
        layout.pack_into(buf, offset, *velocities)
        return bytes(buf)


class ImuWire:
    """sensor_msgs/Imu of one frame: every number after the header in one block."""

    # orientation (4), its covariance (9), angular velocity (3) and covariance (9),
    # linear acceleration (3) and covariance (9): contiguous doubles in the CDR.
    VALUES = 37

    def __init__(self, frame_id):
        """Lay out the message for `frame_id`."""
        out = _CdrBuilder()
        out.stamp('stamp')
        out.string(frame_id)
        out.doubles('values', self.VALUES)
        self._buf = out.done().buf
        self._stamp_at = out.offsets['stamp']
        self._values_at = out.offsets['values']
        self._values = struct.Struct(f'<{self.VALUES}d')

    def pack(self, stamp, values):
        """Return the bytes with `stamp` and the 37 values in message order."""
        buf = self._buf
        _STAMP.pack_into(buf, self._stamp_at, stamp.sec, stamp.nanosec)
        self._values.pack_into(buf, self._values_at, *values)
        return bytes(buf)


class Float64ArrayWire:
    """std_msgs/Float64MultiArray with one dimension whose label may change."""

    def __init__(self, size):
        """Write arrays of `size` doubles."""
        self._size = size
        self._data = struct.Struct(f'<{size}d')
        self._label_len = None

    def _layout(self, label):
        out = _CdrBuilder()
        out.uint32(1)  # one MultiArrayDimension
        out.string(label)
        out.uint32(self._size)  # size
        out.uint32(self._size)  # stride
        out.uint32(0)  # data_offset
        out.double_sequence('data', self._size)
        self._buf = out.done().buf
        self._label_at = out.offsets['strings'][0]
        self._data_at = out.offsets['data']
        self._label_len = len(label)

    def pack(self, label, values):
        """Return the bytes of [values] under the dimension `label` (ASCII)."""
        data = label.encode('ascii')
        if len(data) != self._label_len:
            self._layout(label)
        buf = self._buf
        buf[self._label_at:self._label_at + len(data)] = data
        self._data.pack_into(buf, self._data_at, *values)
        return bytes(buf)
